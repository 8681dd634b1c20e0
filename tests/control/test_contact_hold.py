"""The docked contact hold (control.contact_hold): sway PID and heading P+D in force units,
used by both back ends for a ForceRequest with ``hold_position_ne_m``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.control.cascade import PidCascadeController
from iauv_toolbox.control.contact_hold import ContactHold, across_track_error_m
from iauv_toolbox.control.mpc import MpcController
from iauv_toolbox.interfaces.controller import ForceRequest
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState


def _state(t: float, yaw: float = 0.0, n: float = 8.0, e: float = 4.0) -> VehicleState:
    return VehicleState(t, NedPose(n, e, 2.5, 0.0, 0.0, yaw), BodyTwist())


def test_across_track_error_is_the_yaw_frame_y_of_the_hold_point() -> None:
    """Heading east (90 deg), a hold point 1 cm further south is 1 cm to starboard."""
    st = _state(0.0, yaw=math.pi / 2)
    assert across_track_error_m(st, (8.0 - 0.01, 4.0)) == pytest.approx(0.01, abs=1e-12)
    assert across_track_error_m(st, (8.0, 4.5)) == pytest.approx(0.0, abs=1e-12)


def test_sway_integrates_and_heading_does_not() -> None:
    """A constant 2 mm / 0.1 deg error at rest for 4 s: the sway force grows by kp / ti * e * dt
    every step (an integral), the yaw moment stays kp * e (no integral to wind up against the
    back stops), both within 1e-9."""
    cfg = Config().control.contact_hold
    hold = ContactHold(cfg, max_dt_s=0.2)
    e_y, e_psi = 0.002, math.radians(0.1)
    req = ForceRequest(40.0, 2.5, e_psi, hold_position_ne_m=(8.0, 4.0 + e_y))
    out = [hold.wrench(_state(0.05 * k), req) for k in range(81)]
    y = np.array([o[0] for o in out])
    n = np.array([o[1] for o in out])
    g = cfg.sway
    assert y[0] == pytest.approx(g.kp * e_y, abs=1e-9)
    assert np.allclose(np.diff(y[1:]), g.kp / g.ti_s * e_y * 0.05, atol=1e-9)
    assert np.allclose(n, cfg.yaw.kp * e_psi, atol=1e-9)


def test_cascade_docked_takes_sway_and_yaw_from_the_contact_hold_and_keeps_depth() -> None:
    cfg = Config()
    ctrl = PidCascadeController(cfg)
    req = ForceRequest(40.0, 2.6, 0.01, hold_position_ne_m=(8.0, 4.003))
    w = ctrl.step(_state(0.0), req)
    assert ctrl.last is not None and ctrl.last.mode == "contact"
    assert w.x_n == pytest.approx(40.0)
    assert w.y_n == pytest.approx(cfg.control.contact_hold.sway.kp * 0.003, abs=1e-9)
    assert w.n_nm == pytest.approx(cfg.control.contact_hold.yaw.kp * 0.01, abs=1e-9)
    assert w.z_n > 0.0  # 10 cm too shallow: heave down through the cascade
    # without a hold point the same request is the plain push: yaw through the cascade
    ctrl2 = PidCascadeController(cfg)
    ctrl2.step(_state(0.0), ForceRequest(40.0, 2.6, 0.01))
    assert ctrl2.last is not None and ctrl2.last.mode == "force"


def test_mpc_docked_plans_the_contact_hold_sway_force_and_yaw_moment() -> None:
    """The MPC fixes Y and N of every planned stage to the contact hold's values (1e-6) and
    solves (no fallback); X stays the push. (Inside the thrusters' joint limits: 40 N of push
    leaves the surge pair about 39 N m of yaw moment.)"""
    cfg = load_config(overrides={"control": {"backend": "mpc"}})
    ctrl = MpcController(cfg)
    req = ForceRequest(40.0, 2.6, 0.002, hold_position_ne_m=(8.0, 4.003))
    w = ctrl.step(_state(0.0), req)
    assert ctrl.last is not None and not ctrl.last.used_fallback, ctrl.last.reason
    assert ctrl.last.mode == "contact"
    tau = ctrl.params.tam @ ctrl.last.solution.forces_n.T
    hold = cfg.control.contact_hold
    assert np.allclose(tau[0], 40.0, atol=1e-6)
    assert np.allclose(tau[1], hold.sway.kp * 0.003, atol=1e-6)
    assert np.allclose(tau[5], hold.yaw.kp * 0.002, atol=1e-6)
    assert w.n_nm == pytest.approx(hold.yaw.kp * 0.002, abs=1e-6)
