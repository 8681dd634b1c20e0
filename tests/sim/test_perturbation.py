"""The §7 perturbation thruster: schedule, jet physics, force felt at the pre-docking point."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.geometry.layout import pose_in_front
from iauv_toolbox.types import BodyWrench, NedPose
from sim import Simulator
from sim.perturbation import KGF_N, PerturbationThruster, jet_exit_speed_m_s, jet_velocity

STILL = {"sim": {"current": {"variation_std_m_s": [0.0, 0.0, 0.0]}}}


def _predock_pose(cfg) -> NedPose:  # type: ignore[no-untyped-def]
    p, yaw = pose_in_front(cfg.panel, cfg.mission.predock_distance_m)
    return NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw)


def test_setpoint_redrawn_every_20s_uniformly_in_30_to_70pc() -> None:
    """Over 1000 s: draws at multiples of 20 s, all within [0.3, 0.7], spread over the range
    (min < 0.35, max > 0.65: fails with probability < 1e-5 for 50 uniform draws)."""
    cfg = load_config()
    pt = PerturbationThruster(
        cfg.sim.perturbation, cfg.panel, cfg.vehicle, 1000.0, np.random.default_rng(5)
    )
    for k in range(1, 100_001):
        pt.step(k * 0.01, 0.01)
    times = np.array([t for t, _ in pt.draws])
    values = np.array([s for _, s in pt.draws])
    assert times == pytest.approx(20.0 * np.arange(len(times)))
    assert len(times) == 51
    assert values.min() >= 0.3 and values.max() <= 0.7
    assert values.min() < 0.35 and values.max() > 0.65
    assert pt.max_thrust_n == pytest.approx(14.0 * KGF_N)


def test_same_seed_same_schedule_other_seed_other_schedule() -> None:
    cfg = load_config()

    def draws(seed: int) -> list[float]:
        pt = PerturbationThruster(
            cfg.sim.perturbation, cfg.panel, cfg.vehicle, 1000.0, np.random.default_rng(seed)
        )
        pt.step(100.0, 0.01)
        return [s for _, s in pt.draws]

    assert draws(1) == draws(1)
    assert draws(1) != draws(2)


def test_jet_conserves_momentum_flux_within_15pc_and_decays_as_one_over_x() -> None:
    """Far field of the round-jet model: integral of rho u^2 over a cross-section is the
    thrust (self-similar Gaussian profile: 4 B^2 S^2 / (2 ln 2) = 0.86 of it), and the
    centre-line speed halves when the distance doubles."""
    T, rho, d, B, S = 80.0, 1000.0, 0.15, 5.8, 0.094
    x = 3.0
    ys = np.linspace(-1.5, 1.5, 301)
    Y, Z = np.meshgrid(ys, ys)
    pts = np.column_stack([np.full(Y.size, x), Y.ravel(), Z.ravel()])
    u = jet_velocity(pts, np.zeros(3), np.array([1.0, 0.0, 0.0]), T, rho, d, B, S)[:, 0]
    flux = rho * np.sum(u**2) * (ys[1] - ys[0]) ** 2
    assert flux == pytest.approx(T, rel=0.15)
    c = jet_velocity(
        np.array([[x, 0, 0], [2 * x, 0, 0]]), np.zeros(3), np.array([1.0, 0, 0]), T, rho, d, B, S
    )[:, 0]
    assert c[1] / c[0] == pytest.approx(0.5, rel=1e-9)
    assert c[0] == pytest.approx(jet_exit_speed_m_s(T, rho, d) * B * d / x, rel=1e-9)


def test_stationary_vehicle_at_predock_feels_3_to_20N_over_five_redraws() -> None:
    """In MuJoCo, a vehicle moored at the 0.7 m pre-docking point (stiff PD through the
    external wrench, so it stays within a few cm) feels a perturbation force within the
    paper's 3-20 N at every control period over 100 s (five redraws), the force changes with the
    redraws (spread > 3 N), and the mooring carries it (mean mooring force matches the
    mean jet force within 10 %)."""
    cfg = load_config(
        overrides={**STILL, "sim": {**STILL["sim"], "perturbation": {"enabled": True}}}
    )
    sim = Simulator(cfg, seed=11, camera=False)
    home = _predock_pose(cfg)
    sim.reset(home)
    p0 = home.position
    forces, moor = [], []
    dt = 0.1
    for k in range(1, int(100.0 / dt) + 1):
        sim.advance(k * dt)
        st = sim.true_state()
        R = st.pose.rpy
        c, s = math.cos(R[2]), math.sin(R[2])
        e_ned = p0 - st.pose.position
        e_body = np.array([c * e_ned[0] + s * e_ned[1], -s * e_ned[0] + c * e_ned[1], e_ned[2]])
        v = st.twist.as_array()
        w = np.zeros(6)
        w[:3] = 2000.0 * e_body - 800.0 * v[:3]
        w[5] = -200.0 * (st.pose.yaw_rad - home.yaw_rad) - 100.0 * v[5]
        sim.set_external_wrench(BodyWrench.from_array(w))
        if k * dt > 5.0:
            f = sim.perturbation_force_on_vehicle_n()
            forces.append(np.linalg.norm(f))
            moor.append(np.linalg.norm(w[:3]))
            assert np.linalg.norm(e_ned) < 0.05
    forces_a = np.array(forces)
    assert forces_a.min() >= 3.0 and forces_a.max() <= 20.0
    assert forces_a.max() - forces_a.min() > 3.0
    assert np.mean(moor) == pytest.approx(np.mean(forces_a), rel=0.10)
    assert len(sim.perturbation.draws) == 5  # type: ignore[union-attr]  # t = 0, 20, ..., 80


def test_disabled_perturbation_exerts_no_force() -> None:
    cfg = load_config(overrides=STILL)
    sim = Simulator(cfg, seed=0, camera=False, perturbation=False)
    sim.reset(_predock_pose(cfg))
    sim.advance(1.0)
    assert np.all(sim.perturbation_force_on_vehicle_n() == 0.0)
    assert sim.perturbation is None
