"""Pose steps in closed loop on any vehicle, the EKF in the loop (to check a design).

The vehicle starts idle until the EKF initialises, holds its pose for ``settle_s``, then the
waypoint steps by ``step`` on one axis (metres along the body's initial heading for surge,
its starboard for sway, down for heave; radians for yaw) and is held for ``duration_s``.
The controller only sees the EKF estimate; ``truth`` (the simulator's ground truth, when
there is one) is sampled alongside for scoring, never used to decide anything.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..control.tuning import AXES
from ..geometry.rotations import wrap_angle
from ..interfaces.controller import WaypointRequest
from ..types import FloatArray, NedPose, VehicleState
from .onboard import OnboardStack, VehicleFactory


@dataclass(frozen=True)
class PoseStepTrace:
    """One closed-loop pose step, sampled each control tick after the step."""

    axis: str
    step: float
    """Step size [m] ([rad] for yaw)."""
    t_s: FloatArray
    """Time since the step [s]."""
    estimated: FloatArray
    """Response of the axis from the EKF: displacement from the start along the axis [m] (yaw
    change [rad])."""
    true: FloatArray | None
    """The same from ground truth, when a ``truth`` source was given."""


def _axis_response(axis: str, pose: FloatArray, start: FloatArray) -> float:
    """Displacement of ``pose`` (n e d r p y) from ``start`` along the axis of ``start``'s heading."""
    if axis == "yaw":
        return float(wrap_angle(pose[5] - start[5]))
    if axis == "heave":
        return float(pose[2] - start[2])
    c, s = math.cos(start[5]), math.sin(start[5])
    dn, de = pose[0] - start[0], pose[1] - start[1]
    return c * dn + s * de if axis == "surge" else -s * dn + c * de


def run_pose_step(
    cfg: Config,
    vehicle_factory: VehicleFactory,
    axis: str,
    step: float,
    duration_s: float,
    truth: Callable[[], NedPose] | None = None,
    settle_s: float = 2.0,
    init_timeout_s: float = 10.0,
) -> PoseStepTrace:
    """A pose step of ``step`` on ``axis`` with the configured controller and the EKF.

    ``truth``, when given, is called each tick (after the vehicle advanced) for scoring.

    Raises
    ------
    RuntimeError
        The EKF did not initialise within ``init_timeout_s``.
    """
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, is {axis!r}")
    vehicle = vehicle_factory()
    try:
        stack = OnboardStack(cfg, vehicle)
        t0 = stack.t_s
        state: VehicleState | None = None
        while state is None:
            if stack.t_s - t0 > init_timeout_s:
                raise RuntimeError(f"pose step ({axis}): the EKF did not initialise in time")
            stack.tick(None)
            state = stack.state()
        p = state.pose
        start = np.array([*p.position, *p.rpy])
        true_start = None
        hold = WaypointRequest(p.north_m, p.east_m, p.down_m, p.yaw_rad)
        t_settle = stack.t_s + settle_s
        while stack.t_s < t_settle - 1e-9:
            stack.tick(hold)
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        dn, de, dd, dy = 0.0, 0.0, 0.0, 0.0
        if axis == "surge":
            dn, de = c * step, s * step
        elif axis == "sway":
            dn, de = -s * step, c * step
        elif axis == "heave":
            dd = step
        else:
            dy = step
        goal = WaypointRequest(
            p.north_m + dn, p.east_m + de, p.down_m + dd, float(wrap_angle(p.yaw_rad + dy))
        )
        if truth is not None:
            tp = truth()
            true_start = np.array([*tp.position, *tp.rpy])
            true_start[5] = start[5] if axis != "yaw" else true_start[5]
        t_step = stack.t_s
        ts, est, tru = [], [], []
        while stack.t_s < t_step + duration_s - 1e-9:
            st = stack.tick(goal)
            ts.append(stack.t_s - t_step)
            if st is None:
                est.append(math.nan)
            else:
                pose = np.array([*st.pose.position, *st.pose.rpy])
                est.append(_axis_response(axis, pose, start))
            if truth is not None and true_start is not None:
                tp = truth()
                tru.append(_axis_response(axis, np.array([*tp.position, *tp.rpy]), true_start))
    finally:
        vehicle.close()
    return PoseStepTrace(
        axis=axis,
        step=step,
        t_s=np.array(ts),
        estimated=np.array(est),
        true=np.array(tru) if truth is not None else None,
    )
