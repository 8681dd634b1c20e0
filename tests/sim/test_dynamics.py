"""Rigid-body and hydrodynamic behaviour of the simulated vehicle, in MuJoCo.

Reference numbers come from the configuration (REFERENCE §2): dry mass 98 kg, added mass
49 kg, quadratic damping 148 N s^2/m^2, CB 5 cm above the CG, neutrally buoyant.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.interfaces.measurements import ThrusterCommand
from iauv_toolbox.types import BodyTwist, BodyWrench, NedPose
from sim import Simulator

STILL = {"sim": {"current": {"variation_std_m_s": [0.0, 0.0, 0.0]}}}
"""Still water: no random current variation."""
MID = NedPose(6.0, 4.0, 2.5, 0.0, 0.0, 0.0)
"""Open water in the middle of the tank, far from walls and panel."""


def _sim(overrides: dict | None = None, seed: int = 0) -> Simulator:
    ov = dict(STILL)
    if overrides:
        ov = {**ov, **overrides}
    return Simulator(load_config(overrides=ov), seed=seed, camera=False)


def test_zero_thrust_holds_depth_within_5cm_over_60s() -> None:
    """Neutral buoyancy, with the default (random) current: depth stays within 5 cm."""
    sim = Simulator(load_config(), seed=3, camera=False)
    sim.reset(MID)
    depths = []
    for k in range(1, 61):
        sim.advance(float(k))
        depths.append(sim.true_state().pose.down_m)
    assert max(abs(d - MID.down_m) for d in depths) < 0.05


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_initial_acceleration_is_force_over_mass_plus_added_mass_within_5pc(axis: int) -> None:
    """A 60 N step along surge, sway or heave accelerates at F / (m + m_A) (98 + 49 kg)."""
    sim = _sim()
    cfg = sim.cfg.vehicle
    sim.reset(MID)
    w = np.zeros(6)
    w[axis] = 60.0
    sim.set_external_wrench(BodyWrench.from_array(w))
    dt = 0.05
    sim.advance(dt)
    v = sim.true_state().twist.as_array()[axis]
    expected = 60.0 / (cfg.mass_kg + cfg.added_mass[axis])
    assert v / dt == pytest.approx(expected, rel=0.05)


def test_steady_surge_speed_under_constant_thrust_matches_damping_within_5pc() -> None:
    """Both surge thrusters at setpoint 0.4: X = 2 * 95 * 0.4^2 N; u = sqrt(X / d_quad) in
    still water (linear surge damping is 0 by default, the general root is used)."""
    sim = _sim()
    v = sim.cfg.vehicle
    sim.reset(NedPose(2.0, 4.0, 2.5, 0.0, 0.0, 0.0))
    sim.command(ThrusterCommand(0.0, np.array([0.4, 0.4, 0.0, 0.0, 0.0])))
    sim.advance(12.0)
    X = float(sim.thruster_forces_n()[:2].sum())
    a, b = v.damping_quadratic[0], v.damping_linear[0]
    u_expected = (-b + math.sqrt(b * b + 4 * a * X)) / (2 * a)
    assert X == pytest.approx(2 * 95.0 * 0.16, rel=1e-3)
    assert sim.true_state().twist.u_m_s == pytest.approx(u_expected, rel=0.05)


def test_roll_and_pitch_return_to_level_within_0p2deg_after_20s() -> None:
    """Released at roll 17 deg, pitch 11 deg, rolling at 0.5 rad/s: buoyancy at the CB
    brings both back to level (|angle| < 0.2 deg after 20 s)."""
    sim = _sim()
    sim.reset(NedPose(6.0, 4.0, 2.5, 0.3, 0.2, 0.5), BodyTwist(p_rad_s=0.5))
    sim.advance(20.0)
    pose = sim.true_state().pose
    assert abs(math.degrees(pose.roll_rad)) < 0.2
    assert abs(math.degrees(pose.pitch_rad)) < 0.2


def test_restoring_moment_comes_from_buoyancy_at_the_cb_within_2pc() -> None:
    """Held at roll 0.2 rad from rest, the initial roll acceleration is
    -B |z_cb| sin(phi) / (I_xx + K_pdot) (weight at the CG makes no moment)."""
    sim = _sim()
    v = sim.cfg.vehicle
    phi = 0.2
    sim.reset(NedPose(6.0, 4.0, 2.5, phi, 0.0, 0.0))
    dt = 0.02
    sim.advance(dt)
    p = sim.true_state().twist.p_rad_s
    B = v.mass_kg * v.gravity_m_s2 + v.net_buoyancy_n
    expected = (
        -B * abs(v.center_of_buoyancy_m[2]) * math.sin(phi) / (v.inertia_kg_m2[0] + v.added_mass[3])
    )
    # roll damping (130 N m s/rad) slows the first 20 ms a little: compare with the exact
    # linear response p(t) = a tau (1 - exp(-t / tau)), tau = I / d
    tau = (v.inertia_kg_m2[0] + v.added_mass[3]) / v.damping_linear[3]
    assert p == pytest.approx(expected * tau * (1 - math.exp(-dt / tau)), rel=0.02)


def test_positive_net_buoyancy_rises_as_quadratic_drag_predicts_within_2pc() -> None:
    """10 N of net buoyancy from rest: w(t) = -w_t tanh(t / T), w_t = sqrt(10 / d_quad_z),
    T = (m + m_A) / (d_quad_z w_t), the exact solution with quadratic heave damping."""
    sim = _sim({"vehicle": {"net_buoyancy_n": 10.0}})
    v = sim.cfg.vehicle
    sim.reset(NedPose(6.0, 4.0, 4.0, 0.0, 0.0, 0.0))
    t = 6.0
    sim.advance(t)
    w_t = math.sqrt(10.0 / v.damping_quadratic[2])
    T = (v.mass_kg + v.added_mass[2]) / (v.damping_quadratic[2] * w_t)
    assert sim.true_state().twist.w_m_s == pytest.approx(-w_t * math.tanh(t / T), rel=0.02)


def test_vehicle_moving_with_the_current_feels_no_damping_within_1pc() -> None:
    """Damping acts on the velocity relative to the water: drifting with a 0.2 m/s current
    at the current's speed, the vehicle keeps it (over 20 s)."""
    sim = _sim()
    sim.set_current([0.0, 0.2, 0.0])  # kept across the reset
    start = NedPose(6.0, 1.5, 2.5)
    sim.reset(start, BodyTwist(v_m_s=0.2))
    sim.advance(20.0)
    st = sim.true_state()
    assert st.twist.v_m_s == pytest.approx(0.2, rel=0.01)
    assert st.pose.east_m - start.east_m == pytest.approx(4.0, rel=0.01)


def test_current_pushes_a_resting_vehicle_with_quadratic_drag_within_5pc() -> None:
    """At rest in a 0.3 m/s east current, the initial acceleration is d_quad v_c^2 / (m + m_A)."""
    sim = _sim()
    sim.reset(MID)
    sim.set_current([0.0, 0.3, 0.0])
    dt = 0.1
    sim.advance(dt)
    v = sim.cfg.vehicle
    acc = sim.true_state().twist.v_m_s / dt
    assert acc == pytest.approx(
        v.damping_quadratic[1] * 0.09 / (v.mass_kg + v.added_mass[1]), rel=0.05
    )


def _manoeuvre(substeps: int) -> np.ndarray:
    sim = _sim({"sim": {"hydro_substeps": substeps, "current": {"variation_std_m_s": [0, 0, 0]}}})
    sim.reset(NedPose(4.0, 3.0, 2.5, 0.1, -0.1, 0.3), BodyTwist(0.1, 0.0, 0.0, 0.2, 0.0, 0.1))
    sim.set_current([0.05, -0.05, 0.0])
    pattern = [
        (0.0, [0.6, 0.4, 0.3, -0.3, 0.5]),
        (5.0, [-0.5, 0.5, -0.4, -0.4, -0.6]),
        (10.0, [0.3, 0.3, 0.6, 0.5, 0.0]),
    ]
    for t0, s in pattern:
        sim.advance(t0)
        sim.command(ThrusterCommand(t0, np.array(s)))
    sim.advance(15.0)
    st = sim.true_state()
    return np.concatenate([st.pose.position, st.pose.rpy, st.twist.as_array()])


def test_holding_hydro_over_5_substeps_matches_every_step_within_5mm_and_0p02deg() -> None:
    """15 s of mixed thrust (surge, sway, heave, yaw, with roll/pitch excited): hydrodynamics
    recomputed every 5 physics steps (default) vs every step: positions within 5 mm (a quarter
    of the paper's 2 cm pre-docking spread), attitude within 0.02 deg, velocities within
    1 mm/s. (Measured: 1.6 mm, 0.001 deg, 0.2 mm/s.)"""
    a, b = _manoeuvre(5), _manoeuvre(1)
    assert np.max(np.abs(a[:3] - b[:3])) < 0.005
    assert np.degrees(np.max(np.abs(a[3:6] - b[3:6]))) < 0.02
    assert np.max(np.abs(a[6:9] - b[6:9])) < 0.001


def test_yaw_rate_under_full_yaw_thrust_matches_damping_within_5pc() -> None:
    """Surge pair at +-1 gives N = 95 * 0.259 + 105 * 0.259 N m; steady r solves
    N = (d_lin + d_quad r) r (REFERENCE: r tops out near 0.26 rad/s)."""
    sim = _sim()
    v = sim.cfg.vehicle
    sim.reset(MID)
    sim.command(ThrusterCommand(0.0, np.array([1.0, -1.0, 0.0, 0.0, 0.0])))
    sim.advance(6.0)
    N = float(sim.wrench_breakdown().thrusters.n_nm)
    a, b = v.damping_quadratic[5], v.damping_linear[5]
    r = (-b + math.sqrt(b * b + 4 * a * abs(N))) / (2 * a)
    assert abs(N) == pytest.approx(200.0 * 0.259, rel=1e-3)
    assert abs(sim.true_state().twist.r_rad_s) == pytest.approx(r, rel=0.05)


def test_anisotropic_added_mass_gives_per_axis_inertia_within_5pc() -> None:
    """Added mass (30, 49, 68) kg: the mean is folded into the body, the remainder applied
    explicitly; the acceleration under a 60 N step (measured from 0.05 to 0.15 s, after the
    first tick's finite-difference start-up) is F / (m + m_A,i) on each axis."""
    ov = {"vehicle": {"added_mass": [30.0, 49.0, 68.0, 0.0, 0.0, 0.0]}}
    for axis, ma in enumerate((30.0, 49.0, 68.0)):
        sim = _sim(ov)
        sim.reset(MID)
        w = np.zeros(6)
        w[axis] = 60.0
        sim.set_external_wrench(BodyWrench.from_array(w))
        sim.advance(0.05)
        v0 = sim.true_state().twist.as_array()[axis]
        sim.advance(0.15)
        v1 = sim.true_state().twist.as_array()[axis]
        assert (v1 - v0) / 0.1 == pytest.approx(60.0 / (98.0 + ma), rel=0.05), axis
