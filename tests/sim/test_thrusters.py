"""Thrusters in the simulator: curve, saturation, first-order lag, body wrench, bad commands."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.control.thruster_model import ThrusterModel
from iauv_toolbox.interfaces.measurements import ThrusterCommand
from iauv_toolbox.types import NedPose
from sim import Simulator
from sim.thrusters import lag_step

POSE = NedPose(6.0, 4.0, 2.5, 0.0, 0.0, 0.7)


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator(load_config(), seed=0, camera=False)


def test_thruster_force_reaches_63pc_at_tau_within_5pc(sim: Simulator) -> None:
    """Step to setpoint 0.8 at t = 0: at t = tau (0.2 s) each produced force is
    (1 - 1/e) = 63.2 % of the commanded one."""
    sim.reset(POSE)
    sp = np.array([0.8, -0.8, 0.8, -0.8, 0.8])
    sim.command(ThrusterCommand(0.0, sp))
    tau = sim.cfg.vehicle.thrusters[0].time_constant_s
    sim.advance(tau)
    cmd = ThrusterModel(sim.cfg.vehicle).force(sp)
    assert sim.thruster_forces_n() / cmd == pytest.approx(np.full(5, 1 - math.exp(-1)), rel=0.05)


def test_steady_thruster_force_follows_the_thruster_model_curve_within_0p1pc(
    sim: Simulator,
) -> None:
    """After 10 tau, produced forces equal ThrusterModel.force (nonlinear, asymmetric)."""
    sim.reset(POSE)
    sp = np.array([0.3, -0.5, 1.0, -1.0, 0.7])
    sim.command(ThrusterCommand(0.0, sp))
    sim.advance(2.0)
    expected = ThrusterModel(sim.cfg.vehicle).force(sp)
    assert expected[2] == pytest.approx(95.0) and expected[3] == pytest.approx(-105.0)
    assert sim.thruster_forces_n() == pytest.approx(expected, rel=1e-3)


def test_lag_step_is_the_exact_first_order_response_to_1e_12() -> None:
    """100 steps of 2 ms from 0 towards 50 N give 50 (1 - exp(-0.2 / tau))."""
    f = np.zeros(1)
    for _ in range(100):
        f = lag_step(f, np.array([50.0]), 0.002, np.array([0.2]))
    assert f[0] == pytest.approx(50.0 * (1 - math.exp(-1.0)), abs=1e-12)


def test_thruster_forces_give_the_geometric_body_wrench_within_1e_6(sim: Simulator) -> None:
    """MuJoCo's generalised actuator force on the free joint, expressed in the body frame,
    equals sum_i [f_i d_i, r_i x f_i d_i] computed here from the configured geometry."""
    sim.reset(POSE)
    sp = np.array([0.9, 0.2, -0.6, 0.4, -0.8])
    sim.command(ThrusterCommand(0.0, sp))
    sim.advance(0.5)
    f = sim.thruster_forces_n()
    expected = np.zeros(6)
    for fi, t in zip(f, sim.cfg.vehicle.thrusters, strict=True):
        d = np.array(t.direction)
        r = np.array(t.position_m)
        expected[:3] += fi * d
        expected[3:] += np.cross(r, fi * d)
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    q = d.qfrc_actuator[:6]
    # free joint: force in MuJoCo world axes, torque in MuJoCo body axes
    R_mj = d.xmat[sim._body].reshape(3, 3)
    flip = np.array([1.0, -1.0, -1.0])  # MuJoCo (z up) -> FRD, written out independently
    force_body = flip * (R_mj.T @ q[:3])
    torque_body = flip * q[3:6]
    assert np.concatenate([force_body, torque_body]) == pytest.approx(expected, abs=1e-6)
    b = sim.wrench_breakdown().thrusters.as_array()
    assert b == pytest.approx(expected, abs=1e-6)


def test_command_with_wrong_length_is_rejected_counted_and_previous_setpoints_kept(
    sim: Simulator,
) -> None:
    sim.reset(POSE)
    good = np.array([0.5, 0.5, 0.0, 0.0, 0.0])
    sim.command(ThrusterCommand(0.0, good))
    before = sim.rejected_commands
    with pytest.raises(ValueError, match=r"shape \(5,\)"):
        sim.command(ThrusterCommand(0.0, np.zeros(4)))
    assert sim.rejected_commands == before + 1
    assert sim.thrusters.setpoints == pytest.approx(good)
    sim.advance(0.1)  # and the simulator carries on


def test_nan_setpoint_is_rejected_with_a_clear_error() -> None:
    with pytest.raises(ValueError, match="finite"):
        ThrusterCommand(0.0, np.array([0.0, np.nan, 0.0, 0.0, 0.0]))


def test_command_of_wrong_type_is_rejected(sim: Simulator) -> None:
    with pytest.raises(TypeError, match="ThrusterCommand"):
        sim.command(np.zeros(5))  # type: ignore[arg-type]


def test_setpoints_outside_unit_range_are_rejected(sim: Simulator) -> None:
    """A command bypassing ThrusterCommand's own check is still refused by the bank."""
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        sim.thrusters.set(np.array([0.0, 1.5, 0.0, 0.0, 0.0]))
