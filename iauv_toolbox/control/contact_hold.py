"""Docked hold: PIDs from millimetre position and heading errors straight to sway force and yaw moment.

Seated, the probes leave the vehicle only the throat clearance (a few millimetres) of lateral
play and none in yaw, so a lateral load must be cancelled from millimetre errors and the
heading held without an integrator (``control.contact_hold`` explains both). The free-flight
cascade (pose PID to velocity, velocity PID to force) is tuned for metres; these loops work in
force units::

    e_y = (R(psi)^T (p_hold - p))_y                    across-track error, yaw frame [m]
    Y = kp * (e_y + 1/ti * int(e_y)) - kp * td * v_y   [N], v_y = yaw-frame lateral rate
    N = kp * wrap(psi_hold - psi) - kp * td * dpsi/dt  [N m]

bounded by ``max_force_n`` / ``max_moment_nm``. Both back ends use them for a
:class:`~iauv_toolbox.interfaces.controller.ForceRequest` that carries ``hold_position_ne_m``:
``Y`` is added to the request's open-loop ``y_n`` and ``N`` replaces their heading hold.
"""

from __future__ import annotations

import math

import numpy as np

from ..config.control import ContactHoldConfig, PidGains
from ..geometry.rotations import euler_yaw_rate, rpy_to_matrix, wrap_angle
from ..interfaces.controller import ForceRequest
from ..types import VehicleState
from .pid import Pid, PidParameters


def across_track_error_m(state: VehicleState, hold_ne_m: tuple[float, float]) -> float:
    """y of ``R(psi)^T (p_hold - p)``: how far the hold point is to starboard [m]."""
    p = state.pose
    dn, de = hold_ne_m[0] - p.north_m, hold_ne_m[1] - p.east_m
    return -math.sin(p.yaw_rad) * dn + math.cos(p.yaw_rad) * de


def pid_from_gains(g: PidGains, bound: float, max_dt_s: float) -> Pid:
    """A one-axis :class:`Pid` with gains ``g`` and its output bounded to +-``bound``."""
    return Pid(
        PidParameters.create(
            kp=g.kp,
            ti_s=g.ti_s,
            td_s=g.td_s,
            integral_limit=g.integral_limit,
            tracking_time_s=g.tracking_time_s or 0.0,
            out_min=-bound,
            out_max=bound,
            max_dt_s=max_dt_s,
        )
    )


class ContactHold:
    """Stateful shell around two one-axis :class:`~iauv_toolbox.control.pid.Pid` loops.

    Parameters
    ----------
    cfg : ContactHoldConfig
        Gains and bounds.
    max_dt_s : float
        A longer control interval resets the loops [s].
    """

    def __init__(self, cfg: ContactHoldConfig, max_dt_s: float) -> None:
        self.sway = pid_from_gains(cfg.sway, cfg.max_force_n, max_dt_s)
        self.yaw = pid_from_gains(cfg.yaw, cfg.max_moment_nm, max_dt_s)
        self.active = False

    def reset(self) -> None:
        """Forget the integrals and the derivative memory."""
        self.sway.reset()
        self.yaw.reset()
        self.active = False

    @staticmethod
    def applies(request: object) -> bool:
        """Whether ``request`` asks for the contact hold."""
        return isinstance(request, ForceRequest) and request.hold_position_ne_m is not None

    def wrench(self, state: VehicleState, request: ForceRequest) -> tuple[float, float]:
        """(sway force [N], yaw moment [N m]) for ``request``; (0, 0) and a reset when it
        holds no position."""
        if request.hold_position_ne_m is None:
            if self.active:
                self.reset()
            return 0.0, 0.0
        self.active = True
        p, t = state.pose, state.twist
        e_y = across_track_error_m(state, request.hold_position_ne_m)
        # yaw-frame lateral rate of the centre: body velocity to NED, then R(psi)^T
        vn, ve, _ = rpy_to_matrix(p.roll_rad, p.pitch_rad, p.yaw_rad) @ np.array(
            [t.u_m_s, t.v_m_s, t.w_m_s]
        )
        v_y = -math.sin(p.yaw_rad) * vn + math.cos(p.yaw_rad) * ve
        e_psi = float(wrap_angle(request.hold_yaw_rad - p.yaw_rad))
        dpsi = euler_yaw_rate(p.roll_rad, p.pitch_rad, t.q_rad_s, t.r_rad_s)
        # setpoint = error, feedback = 0: the derivative acts on the measurement through
        # its rate (d feedback / dt = v_y, dpsi/dt)
        y = self.sway.compute(state.stamp_s, np.array([e_y]), np.zeros(1), feedback_rate=[v_y])
        n = self.yaw.compute(state.stamp_s, np.array([e_psi]), np.zeros(1), feedback_rate=[dpsi])
        return float(y[0]), float(n[0])
