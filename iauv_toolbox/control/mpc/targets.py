"""Requests to references and weights for the MPC's optimal-control problem (pure).

A :class:`MpcTarget` says what one solve asks for: the pose and velocity references, their
weights, and the body X / Y force and yaw moment a force request or a docked contact fixes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...config.mpc import MpcConfig
from ...geometry.rotations import wrap_angle
from ...interfaces.controller import ForceRequest, Request, VelocityRequest, WaypointRequest
from ...types import VehicleState

FloatArray = NDArray[np.float64]

N_REF = 4
"""Length of each reference / weight block (surge-or-along, sway-or-across, heave/depth, yaw)."""


# ---------------------------------------------------------------------------------------------
# Requests -> references and weights (pure)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MpcTarget:
    """What a request asks of the optimiser (all (4,) arrays, DoF order surge, sway, heave, yaw).

    Attributes
    ----------
    mode : str
        ``"waypoint"``, ``"velocity"``, ``"force"`` or ``"contact"`` (docked force request).
    pose_ref : [north, east, down, yaw] [m, rad]; yaw unwrapped to within pi of the state's.
    velocity_ref : [u, v, w, r] [m/s, rad/s].
    pose_weight, velocity_weight : weights of the pose and velocity errors.
    force_fixed : (3,) body X, Y force [N] and yaw moment N [N m] the plan must produce, NaN
        where free.
    """

    mode: str
    pose_ref: FloatArray
    velocity_ref: FloatArray
    pose_weight: FloatArray
    velocity_weight: FloatArray
    force_fixed: FloatArray


def request_target(
    request: Request,
    state: VehicleState,
    cfg: MpcConfig,
    velocity_limit: FloatArray,
    contact_xyn: tuple[float, float, float] | None = None,
    compliant_n: float | None = None,
    force_y: float | None = None,
) -> MpcTarget:
    """Translate a request into references and weights for the optimiser.

    Waypoint: pose error weighted, velocity towards zero. Velocity: velocity error weighted
    (clipped to ``velocity_limit``), heave / yaw replaced by holding ``hold_depth_m`` /
    ``hold_yaw_rad`` when given. Force: body X (and Y) force fixed, sway free, depth and yaw
    held; with ``contact_xyn`` (docked: the push, the contact hold's sway force [N] and yaw
    moment [N m], as the thrusters can produce them together) X, Y and N are fixed to those
    and only depth is held. ``compliant_n`` (a push with ``compliant_yaw``): the yaw moment
    is fixed to it [N m] (the PID fallback's yaw: rate damped, integral held at engagement),
    yaw is not held. ``force_y`` (a push): the sway force [N] in place of ``y_n`` (the PID
    fallback's, which keeps the lateral load learnt before the push).
    """
    p = state.pose
    qp = np.asarray(cfg.pose_weight, dtype=np.float64)
    qv = np.asarray(cfg.velocity_weight, dtype=np.float64)
    qt = np.asarray(cfg.velocity_tracking_weight, dtype=np.float64)
    zero = np.zeros(N_REF)
    free = np.full(3, np.nan)

    def unwrap(yaw: float) -> float:
        return p.yaw_rad + float(wrap_angle(yaw - p.yaw_rad))

    if isinstance(request, WaypointRequest):
        ref = np.array([request.north_m, request.east_m, request.down_m, unwrap(request.yaw_rad)])
        return MpcTarget("waypoint", ref, zero.copy(), qp.copy(), qv.copy(), free)
    if isinstance(request, VelocityRequest):
        vel = np.clip(
            [request.u_m_s, request.v_m_s, request.w_m_s, request.r_rad_s],
            -velocity_limit,
            velocity_limit,
        )
        ref = np.array([p.north_m, p.east_m, p.down_m, p.yaw_rad])
        wp = zero.copy()
        wv = qt.copy()
        for i, hold in ((2, request.hold_depth_m), (3, request.hold_yaw_rad)):
            if hold is not None:
                ref[i] = hold if i == 2 else unwrap(hold)
                wp[i], wv[i], vel[i] = qp[i], qv[i], 0.0
        return MpcTarget("velocity", ref, vel, wp, wv, free)
    if isinstance(request, ForceRequest):
        ref = np.array([p.north_m, p.east_m, request.hold_depth_m, unwrap(request.hold_yaw_rad)])
        wp = np.array([0.0, 0.0, qp[2], qp[3]])
        wv = np.array([0.0, 0.0, qv[2], qv[3]])
        if contact_xyn is not None:
            # N fixed leaves yaw no freedom; its weights stay (they change nothing but keep
            # the reduced Hessian well conditioned: without them qrqp finds no descent)
            fixed = np.array(contact_xyn, dtype=np.float64)
            return MpcTarget("contact", ref, zero.copy(), wp, wv, fixed)
        n = np.nan if compliant_n is None else compliant_n
        fixed = np.array([request.x_n, request.y_n if force_y is None else force_y, n])
        return MpcTarget("force", ref, zero.copy(), wp, wv, fixed)
    raise TypeError(f"controller: unknown request type {type(request).__name__}")
