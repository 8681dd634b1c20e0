"""The float-arithmetic PID cascade and allocator equal straightforward numpy references to 1e-12.

:class:`~iauv_toolbox.control.pid.Pid`, :class:`PidCascadeController` and
:meth:`Allocator.solve` are written per axis in Python floats for speed
(``benchmarks/pid_step.py``). The references below are the equations written plainly with
matrices and the module's pure numpy functions (:func:`pid_update`, ``polynomial_feedforward``,
``net_buoyancy_compensation``, ``allocate_prioritised``, ``setpoint_of_forces``). Tolerance
1e-12 absolute [N, m/s, m, rad]: only the summation order of small matrix products differs.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from iauv_toolbox.config import load_config
from iauv_toolbox.control.allocation import Allocator, allocate_prioritised
from iauv_toolbox.control.cascade import PidCascadeController
from iauv_toolbox.control.feedforward import net_buoyancy_compensation, polynomial_feedforward
from iauv_toolbox.control.pid import Pid, PidParameters, PidState, pid_update
from iauv_toolbox.geometry.rotations import euler_yaw_rate, rpy_to_matrix, wrap_angle
from iauv_toolbox.interfaces.controller import (
    ForceRequest,
    Request,
    VelocityRequest,
    WaypointRequest,
)
from iauv_toolbox.types import BodyTwist, BodyWrench, NedPose, VehicleState

FloatArray = NDArray[np.float64]
TOL = 1e-12


def _partial_reset(s: PidState, mask: NDArray[np.bool_]) -> PidState:
    """``Pid.reset(mask)``: integral and rate of the masked axes to zero, their memory dropped."""
    return replace(
        s,
        integral=np.where(mask, 0.0, s.integral),
        rate=np.where(mask, 0.0, s.rate),
        has_last=s.has_last & ~mask,
    )


def _yaw_frame(yaw: float, ne: FloatArray) -> FloatArray:
    """R(psi)^T [n, e] of eq. (17)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]]).T @ ne


class ReferenceCascade:
    """eq. (16)-(18) with matrices and :func:`pid_update`, for the configuration of ``ctrl``."""

    def __init__(self, ctrl: PidCascadeController) -> None:
        self.c = ctrl
        self.pose = PidState.zero(4)
        self.vel = PidState.zero(4)
        self.sway = PidState.zero(1)
        self.yaw = PidState.zero(1)
        self.pitch = PidState.zero(1)
        self.hold_active = False
        self.push_sway: float | None = None  # sway integral when force requests began
        self.engaged: np.ndarray | None = None  # velocity integral at the first compliant step

    def _reset_hold(self) -> None:
        self.sway, self.yaw, self.hold_active = PidState.zero(1), PidState.zero(1), False

    def _contact_hold(self, st: VehicleState, req: ForceRequest) -> tuple[float, float]:
        if req.hold_position_ne_m is None:
            if self.hold_active:
                self._reset_hold()
            return 0.0, 0.0
        self.hold_active = True
        p, t = st.pose, st.twist
        hold = np.array(req.hold_position_ne_m)
        e_y = _yaw_frame(p.yaw_rad, hold - np.array([p.north_m, p.east_m]))[1]
        v_ned = rpy_to_matrix(p.roll_rad, p.pitch_rad, p.yaw_rad) @ [t.u_m_s, t.v_m_s, t.w_m_s]
        v_y = _yaw_frame(p.yaw_rad, v_ned[:2])[1]
        e_psi = float(wrap_angle(req.hold_yaw_rad - p.yaw_rad))
        dpsi = euler_yaw_rate(p.roll_rad, p.pitch_rad, t.q_rad_s, t.r_rad_s)
        zero = np.zeros(1)
        hold_pid = self.c.contact_hold
        y, self.sway, _ = pid_update(
            hold_pid.sway.params, self.sway, st.stamp_s, np.array([e_y]), zero, np.array([v_y])
        )
        n, self.yaw, _ = pid_update(
            hold_pid.yaw.params, self.yaw, st.stamp_s, np.array([e_psi]), zero, np.array([dpsi])
        )
        return float(y[0]), float(n[0])

    def step(self, st: VehicleState, req: Request) -> dict[str, FloatArray]:
        p, t = st.pose, st.twist
        c = self.c
        lim = c.velocity_limit
        all4 = np.ones(4, dtype=bool)
        vel_m = all4
        nu_req = np.zeros(4)
        open_loop = np.zeros(4)
        if not isinstance(req, ForceRequest):
            self._reset_hold()
            self.push_sway = None
        if isinstance(req, WaypointRequest):
            pose_m = all4
            target = np.array([req.north_m, req.east_m, req.down_m, req.yaw_rad])
        elif isinstance(req, VelocityRequest):
            pose_m = np.array(
                [False, False, req.hold_depth_m is not None, req.hold_yaw_rad is not None]
            )
            target = np.array(
                [
                    p.north_m,
                    p.east_m,
                    p.down_m if req.hold_depth_m is None else req.hold_depth_m,
                    p.yaw_rad if req.hold_yaw_rad is None else req.hold_yaw_rad,
                ]
            )
            nu_req = np.clip([req.u_m_s, req.v_m_s, req.w_m_s, req.r_rad_s], -lim, lim)
        else:
            target = np.array([p.north_m, p.east_m, req.hold_depth_m, req.hold_yaw_rad])
            y_hold, n_hold = self._contact_hold(st, req)
            contact = req.hold_position_ne_m is not None
            pose_m = np.array([False, False, True, not contact])
            vel_m = pose_m
            if self.push_sway is None:
                self.push_sway = float(self.vel.integral[1])
            open_loop = np.array([req.x_n, req.y_n + y_hold + self.push_sway, 0.0, n_hold])

        # eq. (17): setpoint and feedback in the yaw frame, the measured rate likewise
        R = rpy_to_matrix(p.roll_rad, p.pitch_rad, p.yaw_rad)
        v_ned = R @ np.array([t.u_m_s, t.v_m_s, t.w_m_s])
        yaw_rate = euler_yaw_rate(p.roll_rad, p.pitch_rad, t.q_rad_s, t.r_rad_s)
        sp = np.r_[_yaw_frame(p.yaw_rad, target[:2]), target[2:]]
        fb = np.r_[_yaw_frame(p.yaw_rad, np.array([p.north_m, p.east_m])), p.down_m, p.yaw_rad]
        rate = np.r_[_yaw_frame(p.yaw_rad, v_ned[:2]), v_ned[2], yaw_rate]
        nu_pose, self.pose, terms = pid_update(
            c.pose_pid.params, self.pose, st.stamp_s, sp, fb, rate
        )
        self.pose = _partial_reset(self.pose, ~pose_m)
        e_pose = np.where(pose_m, terms.error, 0.0)
        nu_d = np.where(vel_m, np.where(pose_m, nu_pose, nu_req), 0.0)

        # eq. (18): tau' = PID(nu, nu') + Model(nu')
        ff = np.zeros(4)
        if c.feedforward.enabled:
            ff = polynomial_feedforward(nu_d, c.feedforward.coefficients)
            ff = ff + net_buoyancy_compensation(c.feedforward.net_buoyancy_n, R)
        ff = np.where(vel_m, ff, 0.0)
        nu = np.array([t.u_m_s, t.v_m_s, t.w_m_s, t.r_rad_s])
        compliant = isinstance(req, ForceRequest) and req.compliant_yaw
        if not compliant:
            self.engaged = None
        elif self.engaged is None:
            self.engaged = self.vel.integral.copy()
        tau, self.vel, _ = pid_update(
            c.velocity_pid.params, self.vel, st.stamp_s, nu_d, nu, None, ff
        )
        if self.engaged is not None:  # compliant: the yaw integral held at engagement
            held = self.vel.integral.copy()
            held[3] = self.engaged[3]
            self.vel = replace(self.vel, integral=held)
        self.vel = _partial_reset(self.vel, ~vel_m)
        tau = np.where(vel_m, tau, np.clip(open_loop, c.wrench_min, c.wrench_max))
        # pitch levelling: M = PID(theta_sp - theta), derivative on q cos(phi) - r sin(phi)
        theta_rate = t.q_rad_s * math.cos(p.roll_rad) - t.r_rad_s * math.sin(p.roll_rad)
        m = np.zeros(1)
        if c.pitch_hold.enabled:
            m, self.pitch, _ = pid_update(
                c.pitch_hold.pid.params,
                self.pitch,
                st.stamp_s,
                np.array([c.pitch_hold.setpoint_rad - p.pitch_rad]),
                np.zeros(1),
                np.array([theta_rate]),
            )
        return {
            "wrench": np.array([tau[0], tau[1], tau[2], 0.0, float(m[0]), tau[3]]),
            "pose_error": e_pose,
            "desired_velocity": nu_d,
            "velocity_error": np.where(vel_m, nu_d - nu, 0.0),
            "feedforward": ff,
            "pose_integral": self.pose.integral,
            "velocity_integral": self.vel.integral,
            "pitch_integral": self.pitch.integral,
        }


REQUESTS: list[Request] = [
    WaypointRequest(9.0, 4.0, 2.5, 0.0),
    WaypointRequest(1.0, -2.0, 3.0, 3.1),
    VelocityRequest(u_m_s=0.3, hold_depth_m=2.5, hold_yaw_rad=0.0),
    VelocityRequest(u_m_s=0.2, v_m_s=-0.1, w_m_s=0.05, r_rad_s=0.1),
    VelocityRequest(u_m_s=0.9, v_m_s=0.5, r_rad_s=-0.5, hold_depth_m=2.0),
    VelocityRequest(u_m_s=-0.1, hold_yaw_rad=-3.0),
    ForceRequest(x_n=40.0, hold_depth_m=2.5, hold_yaw_rad=0.0),
    ForceRequest(40.0, 2.5, 0.05, compliant_yaw=True),
    ForceRequest(40.0, 2.5, 0.1, y_n=-5.0, hold_position_ne_m=(8.0, 4.4)),
    WaypointRequest(8.0, 4.5, 2.5, -3.0),
]


def _sequence(n: int) -> list[tuple[VehicleState, Request]]:
    """Every request kind and mode switch, noisy states (all attitudes, yaw across +-pi), time
    steps that jump (> max_dt) and go backwards."""
    rng = np.random.default_rng(7)
    scale = np.array([2, 2, 1, 0.1, 0.1, 3, 0.5, 0.3, 0.2, 0.05, 0.05, 0.3])
    t, out = 0.0, []
    for k in range(n):
        t += -0.01 if k % 211 == 0 and k else 0.5 if k % 97 == 0 else 0.05
        x = rng.normal(size=12) * scale
        pose = NedPose(8 + x[0], 4 + x[1], 2.5 + x[2], x[3], x[4], x[5])
        out.append(
            (VehicleState(t, pose, BodyTwist(*x[6:12])), REQUESTS[(k // 40) % len(REQUESTS)])
        )
    return out


_POSE_INTEGRATORS = {
    "control": {
        "pose": {
            "gains": {
                a: {"ti_s": 4.0, "integral_limit": 0.1} for a in ("surge", "sway", "heave", "yaw")
            }
        }
    }
}
"""Pose loops with integrators (the default has none), so that their resets are observable."""


_PITCH_HOLD = {
    "control": {
        "pitch_hold": {
            "enabled": True,
            "gains": {"kp": 200.0, "ti_s": 2.0, "td_s": 0.3, "integral_limit": 15.0},
        }
    }
}
"""Pitch levelling on (off by default), with a derivative on the measured pitch rate."""


@pytest.mark.parametrize(
    "overrides",
    [None, _POSE_INTEGRATORS, _PITCH_HOLD],
    ids=["default", "pose-integral", "pitch-hold"],
)
def test_cascade_equals_the_numpy_reference_over_900_steps_to_1e_12(
    overrides: dict[str, object] | None,
) -> None:
    # the state as given (the latency prediction in front of the loops is test_latency.py's)
    over: dict[str, Any] = copy.deepcopy(overrides or {})
    over.setdefault("control", {})["latency_compensation_s"] = 0.0
    ctrl = PidCascadeController(load_config(overrides=over))
    ref = ReferenceCascade(ctrl)
    for k, (st, req) in enumerate(_sequence(900)):
        w = ctrl.step(st, req)
        r = ref.step(st, req)
        last = ctrl.last
        assert last is not None
        got = {
            "wrench": np.array([w.x_n, w.y_n, w.z_n, w.k_nm, w.m_nm, w.n_nm]),
            "pose_error": last.pose_error,
            "desired_velocity": last.desired_velocity,
            "velocity_error": last.velocity_error,
            "feedforward": last.feedforward,
            "pose_integral": ctrl.pose_pid.state.integral,
            "velocity_integral": ctrl.velocity_pid.state.integral,
            "pitch_integral": ctrl.pitch_hold.pid.state.integral,
        }
        for name, want in r.items():
            np.testing.assert_allclose(got[name], want, rtol=0, atol=TOL, err_msg=f"{name} @ {k}")
        np.testing.assert_array_equal(last.wrench, got["wrench"])


def test_pid_shell_equals_pid_update_with_rates_feedforward_wraps_and_resets_to_1e_12() -> None:
    """Measured and finite-differenced rates, a wrapped axis, saturation, feed-forward, time
    jumps, partial resets and a replaced state (the MPC's bumpless transfer)."""
    params = PidParameters.create(
        kp=[1.5, 0.7, 2.0],
        ti_s=[2.0, 0.0, 0.5],
        td_s=[0.3, 0.1, 0.2],
        integral_limit=[0.5, 0.5, 0.2],
        tracking_time_s=[0.0, 0.0, 0.1],
        out_min=-1.0,
        out_max=[1.0, np.inf, 0.8],
        wrap=[False, False, True],
        derivative_filter_s=0.05,
        max_dt_s=0.2,
    )
    pid, state = Pid(params), PidState.zero(3)
    rng = np.random.default_rng(2)
    t = 0.0
    for k in range(1500):
        t += 0.3 if k % 101 == 50 else -0.05 if k % 173 == 0 else 0.02
        sp, fb = rng.normal(size=3) * 2.0, rng.normal(size=3) * 2.0
        rate = rng.normal(size=3) if k % 3 == 0 else None
        ff = rng.normal(size=3) * 0.5 if k % 2 == 0 else None
        u1 = pid.compute(t, sp, fb, feedback_rate=rate, feedforward=ff)
        u2, state, terms = pid_update(params, state, t, sp, fb, rate, ff)
        np.testing.assert_allclose(u1, u2, rtol=0, atol=TOL)
        assert pid.terms is not None
        for name in ("error", "p", "i", "d", "feedforward", "unsaturated", "output"):
            np.testing.assert_allclose(getattr(pid.terms, name), getattr(terms, name), atol=TOL)
        np.testing.assert_array_equal(pid.terms.saturated, terms.saturated)
        assert pid.terms.dt_s == pytest.approx(terms.dt_s, abs=TOL)
        assert pid.terms.reset == terms.reset
        for name in ("integral", "last_feedback", "rate", "has_last"):
            np.testing.assert_allclose(getattr(pid.state, name), getattr(state, name), atol=TOL)
        assert pid.state.last_time_s == state.last_time_s
        if k % 37 == 0:
            mask = rng.random(3) < 0.5
            pid.reset(mask)
            state = _partial_reset(state, mask)
        if k % 59 == 0:
            state = replace(state, integral=rng.normal(size=3) * 0.1)
            pid.state = state


def test_allocator_equals_the_numpy_reference_on_feasible_and_saturating_wrenches_to_1e_12() -> (
    None
):
    cfg = load_config()
    alloc = Allocator(cfg.vehicle, cfg.control.allocation)
    tm = alloc.thruster_model
    rng = np.random.default_rng(3)
    saturated = 0
    for k in range(2000):
        tau = rng.normal(size=6) * [10.0, 50.0, 200.0, 400.0][k % 4]
        f, scale = allocate_prioritised(
            alloc.pinv, tau, alloc.force_min_n, alloc.force_max_n, alloc.order, None, alloc.reserve
        )
        res = alloc.solve(BodyWrench(*tau) if k % 2 else tau)
        np.testing.assert_allclose(res.forces_n, f, rtol=0, atol=TOL)
        np.testing.assert_array_equal(res.axis_scale, scale)
        np.testing.assert_allclose(res.setpoints, tm.setpoint_of_forces(f), rtol=0, atol=TOL)
        np.testing.assert_allclose(res.achieved, alloc.tam @ f, rtol=0, atol=TOL)
        saturated += res.saturated
    assert 200 < saturated < 1800  # both paths taken


def test_cascade_still_rejects_a_non_finite_request_by_name() -> None:
    ctrl = PidCascadeController(load_config())
    st = VehicleState(0.0, NedPose(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="request must be finite"):
        ctrl.step(st, WaypointRequest(1.0, math.inf, 2.0, 0.0))
    assert ctrl.rejected_inputs == 1 and ctrl.last is None
