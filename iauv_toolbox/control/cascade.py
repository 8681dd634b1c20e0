"""The paper's PID cascade (§5, eq. 16-18) as the ``pid`` back end of the Controller contract.

    waypoint --pose PID (eq. 16-17)--> nu' --velocity PID + Model(nu') (eq. 18)--> tau'

Four degrees of freedom are controlled (surge, sway, heave, yaw); roll is passive (K is zero)
and pitch is levelled by :mod:`.pitch_hold` (M; zero when ``control.pitch_hold`` is off). Requests:

* :class:`WaypointRequest`: full cascade (holonomic motion mode).
* :class:`VelocityRequest`: the velocity loop on the requested body velocity; heave and/or yaw
  rate are replaced by the pose loop's output when ``hold_depth_m`` / ``hold_yaw_rad`` are given
  (LOS sends surge with a desired depth and yaw).
* :class:`ForceRequest`: X (and Y) open loop, straight to the allocator; depth and yaw held
  through the cascade (the final push of §6); with ``hold_position_ne_m`` (docked) the contact
  hold (:mod:`.contact_hold`) sets sway force and yaw moment instead, depth stays in the cascade.

Cost: a step is Python floats from end to end (four axes: a numpy call, ~0.5-1 us, costs more
than the arithmetic it would do): the rotations of eq. (17) are written out, each PID is fed
float tuples it need not re-check (:meth:`Pid.update`, the state having been checked once),
axis masks are constant tuples, and a loop whose axes are all active skips the per-axis reset.
The intermediates (:attr:`PidCascadeController.last`, the PIDs' ``state`` and ``terms``) are
kept as numbers and built as arrays when first read. ``tests/control/test_cascade_reference.py``
checks a step against the equations written with matrices and :func:`~.pid.pid_update` (1e-12);
``benchmarks/pid_step.py`` times it.

Limits: desired velocities are bounded by ``vehicle.velocity_limits`` (or LOS's max_surge when
``control.limits.precedence == "guidance"``) and by the speed the max wrench can hold against
the configured damping; the wrench is bounded by the max wrench per axis the allocation can
produce from the thruster configuration. Axes that a request does not control are reset each
step, so they start clean (no stale integral) when a later request uses them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config.control import AxisGains, PidLoopConfig
from ..config.root import Config
from ..geometry.rotations import euler_yaw_rate, wrap_angle
from ..interfaces.controller import (
    ForceRequest,
    Request,
    VelocityRequest,
    WaypointRequest,
    invalid_input,
)
from ..types import BodyWrench, VehicleState
from .allocation import Allocator
from .contact_hold import ContactHold
from .feedforward import AXES_6DOF, FeedForward
from .latency import LatencyPredictor
from .pid import Pid, PidParameters
from .pitch_hold import PitchHold

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

AXIS_NAMES = ("surge", "sway", "heave", "yaw")


Mask = tuple[bool, bool, bool, bool]
"""Active axes (surge, sway, heave, yaw)."""

_ALL: Mask = (True, True, True, True)
_NONE: Mask = (False, False, False, False)
_DEPTH_YAW: Mask = (False, False, True, True)
_DEPTH: Mask = (False, False, True, False)
_YAW: Mask = (False, False, False, True)
_VELOCITY_HOLDS: dict[tuple[bool, bool], Mask] = {
    (False, False): _NONE,
    (True, False): _DEPTH,
    (False, True): (False, False, False, True),
    (True, True): _DEPTH_YAW,
}
"""Pose axes active in velocity mode by (hold_depth_m given, hold_yaw_rad given)."""


def _mask_array(active: Mask) -> BoolArray:
    m = np.array(active, dtype=bool)
    m.flags.writeable = False  # shared between steps (CascadeStep.pose_active): read-only
    return m


_MASK_ARRAYS = {
    m: _mask_array(m) for m in (_ALL, _NONE, _DEPTH_YAW, _DEPTH, *_VELOCITY_HOLDS.values())
}
_INVERSE = {m: tuple(not a for a in m) for m in _MASK_ARRAYS}
_INVERSE_ARRAYS = {m: ~a for m, a in _MASK_ARRAYS.items()}
_REQUEST_TYPES = (WaypointRequest, VelocityRequest, ForceRequest)


def _finite_sum(state: VehicleState, request: object) -> bool:
    """True if the state's and the request's numbers add up to a finite value (so each is
    finite); False when in doubt (the caller then runs the full :func:`invalid_input`)."""
    p, t = state.pose, state.twist
    try:
        total = (
            state.stamp_s
            + p.north_m
            + p.east_m
            + p.down_m
            + p.roll_rad
            + p.pitch_rad
            + p.yaw_rad
            + t.u_m_s
            + t.v_m_s
            + t.w_m_s
            + t.p_rad_s
            + t.q_rad_s
            + t.r_rad_s
        )
        for v in vars(request).values():
            if v is None:
                continue
            total += sum(v) if isinstance(v, tuple) else v
        return math.isfinite(total)
    except (TypeError, ValueError):
        return False


def rotation_2d(yaw_rad: float) -> FloatArray:
    """2-D rotation R(psi) of eq. (17) (yaw frame -> world, horizontal)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])


def pose_error(
    north_m: float,
    east_m: float,
    down_m: float,
    yaw_rad: float,
    waypoint: WaypointRequest,
) -> FloatArray:
    """(4,) pose error of eq. (17): [e_x, e_y] = R(psi)^T (p' - p) in the yaw frame, e_z, wrapped e_psi."""
    exy = rotation_2d(yaw_rad).T @ np.array([waypoint.north_m - north_m, waypoint.east_m - east_m])
    return np.array(
        [
            exy[0],
            exy[1],
            waypoint.down_m - down_m,
            float(wrap_angle(waypoint.yaw_rad - yaw_rad)),
        ]
    )


def _loop_params(
    loop: PidLoopConfig,
    out_min: FloatArray,
    out_max: FloatArray,
    wrap: tuple[bool, ...],
    max_dt_s: float,
) -> PidParameters:
    g: AxisGains = loop.gains
    axes = (g.surge, g.sway, g.heave, g.yaw)
    return PidParameters.create(
        kp=[a.kp for a in axes],
        ti_s=[a.ti_s for a in axes],
        td_s=[a.td_s for a in axes],
        integral_limit=[a.integral_limit for a in axes],
        tracking_time_s=[a.tracking_time_s or 0.0 for a in axes],
        out_min=out_min,
        out_max=out_max,
        wrap=wrap,
        derivative_filter_s=loop.derivative_filter_s,
        max_dt_s=max_dt_s,
    )


def velocity_limits(
    cfg: Config, feedforward: FeedForward, wrench_lo: FloatArray, wrench_hi: FloatArray
) -> FloatArray:
    """(4,) bounds on desired |u|, |v|, |w| [m/s], |r| [rad/s] for the cascade.

    The vehicle's limits (surge raised to LOS's max_surge when guidance takes precedence),
    and at most ``achievable_velocity_fraction`` of the speed the max wrench holds against the
    damping model.
    """
    vl = cfg.vehicle.velocity_limits
    lim = np.array([vl.surge_m_s, vl.sway_m_s, vl.heave_m_s, vl.yaw_rate_rad_s])
    if cfg.control.limits.precedence == "guidance":
        lim[0] = max(lim[0], cfg.control.guidance.los.max_surge_m_s)
    authority = np.minimum(np.abs(wrench_lo), np.abs(wrench_hi))
    achievable = feedforward.steady_velocity(authority)
    return np.minimum(lim, cfg.control.limits.achievable_velocity_fraction * achievable)


@dataclass(frozen=True)
class CascadeStep:
    """Intermediates of one cascade step (all (4,) arrays in surge, sway, heave, yaw order;
    built when :attr:`PidCascadeController.last` is first read after the step)."""

    mode: str
    """"waypoint", "velocity", "force" or "contact" (force request with the contact hold)."""
    pose_active: BoolArray
    pose_error: FloatArray
    """Pose error (eq. 17) of the active pose axes [m, m, m, rad] (0 elsewhere)."""
    desired_velocity: FloatArray
    """nu' [m/s, m/s, m/s, rad/s]."""
    velocity_error: FloatArray
    feedforward: FloatArray
    """Model(nu') [N, N, N, N m]."""
    wrench: FloatArray
    """(6,) output [X Y Z K M N]."""


class PidCascadeController:
    """Pose PID -> velocity PID + feed-forward (paper §5); implements ``Controller`` as ``"pid"``.

    Parameters
    ----------
    cfg : Config
        ``cfg.control`` (gains, feed-forward, limits, allocation) and ``cfg.vehicle``
        (damping, velocity limits, thrusters).
    allocator : Allocator, optional
        Shared allocator whose max wrench bounds the output; built from ``cfg`` if omitted.

    Attributes
    ----------
    pose_pid, velocity_pid : Pid
        The two loops (inspect ``.terms``, retune with ``.set_parameters``).
    velocity_limit : (4,) bounds on the desired velocity
    wrench_min, wrench_max : (4,) bounds on the output [X Y Z N]
    last : CascadeStep or None
    rejected_inputs : int
        Requests or states refused as non-finite (the controller state is left untouched).
    """

    name = "pid"

    def __init__(
        self, cfg: Config, allocator: Allocator | None = None, *, compensate_latency: bool = True
    ) -> None:
        c = cfg.control
        self.cfg = cfg
        # control.latency_compensation_s: the state the command will act on (off for the
        # MPC's fallback, which is given the MPC's predicted state)
        self.latency = LatencyPredictor(cfg)
        if not compensate_latency:
            self.latency.delay_s = 0.0
        self.allocator = allocator or Allocator(cfg.vehicle, c.allocation)
        lo6, hi6 = self.allocator.max_wrench()
        frac = c.limits.wrench_fraction
        self.wrench_min = frac * lo6[AXES_6DOF]
        self.wrench_max = frac * hi6[AXES_6DOF]
        self.feedforward = FeedForward(cfg.vehicle, c.feedforward)
        self.velocity_limit = velocity_limits(
            cfg, self.feedforward, self.wrench_min, self.wrench_max
        )
        self.pose_pid = Pid(
            _loop_params(
                c.pose,
                -self.velocity_limit,
                self.velocity_limit,
                (False, False, False, True),
                c.max_dt_s,
            )
        )
        self.velocity_pid = Pid(
            _loop_params(
                c.velocity,
                self.wrench_min,
                self.wrench_max,
                (False, False, False, False),
                c.max_dt_s,
            )
        )
        self.contact_hold = ContactHold(c.contact_hold, c.max_dt_s)
        self.pitch_hold = PitchHold(c.pitch_hold, c.max_dt_s)
        for a in (self.wrench_min, self.wrench_max, self.velocity_limit):
            a.flags.writeable = False  # copied as floats below
        self._wrench_min = self.wrench_min.tolist()
        self._wrench_max = self.wrench_max.tolist()
        self._velocity_limit = self.velocity_limit.tolist()
        self._last: CascadeStep | None = None
        self._last_raw: tuple[Any, ...] | None = None
        # the velocity PID's integral at the first compliant push step (held while compliant)
        self._engaged_yaw_integral: list[float] | None = None
        # the sway force that held the lateral load when force requests began [N]
        self._push_sway_n: float | None = None
        self.rejected_inputs = 0

    def reset(self) -> None:
        """Forget both loops' integrals and derivative memory."""
        self.pose_pid.reset()
        self.velocity_pid.reset()
        self.contact_hold.reset()
        self.pitch_hold.reset()
        self.latency.reset()
        self._last = self._last_raw = None
        self._engaged_yaw_integral = None
        self._push_sway_n = None

    # ------------------------------------------------------------------ helpers
    def _check(self, state: VehicleState, request: Request) -> None:
        if type(request) in _REQUEST_TYPES and _finite_sum(state, request):
            return  # the common case, without building arrays
        err = invalid_input(state, request)
        if err is not None:
            self.rejected_inputs += 1
            raise err

    def _pose_loop(
        self,
        state: VehicleState,
        target: tuple[float, float, float, float],
        active: Mask,
    ) -> tuple[list[float], list[float]]:
        """Desired velocity (4,) of the pose PID and the pose error (eq. 16-17), as lists
        (0 on inactive axes); ``target`` is (north, east, down [m], yaw [rad])."""
        p, t = state.pose, state.twist
        cy, sy = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        cr, sr = math.cos(p.roll_rad), math.sin(p.roll_rad)
        cp, sp = math.cos(p.pitch_rad), math.sin(p.pitch_rad)
        u, v, w = t.u_m_s, t.v_m_s, t.w_m_s
        # NED velocity R(rpy) [u v w]' with R = Rz Ry Rx (rows of rpy_to_matrix)
        vn = cy * cp * u + (cy * sp * sr - sy * cr) * v + (cy * sp * cr + sy * sr) * w
        ve = sy * cp * u + (sy * sp * sr + cy * cr) * v + (sy * sp * cr - cy * sr) * w
        vd = -sp * u + cp * sr * v + cp * cr * w
        # eq. (17): errors in the yaw frame, as setpoint R(psi)' p' minus feedback R(psi)' p
        tn, te, td, tyaw = target
        pn, pe = p.north_m, p.east_m
        setpoint = (cy * tn + sy * te, cy * te - sy * tn, td, tyaw)
        feedback = (cy * pn + sy * pe, cy * pe - sy * pn, p.down_m, p.yaw_rad)
        # derivative on the measurement: its rate in the yaw frame
        rate = (
            cy * vn + sy * ve,
            cy * ve - sy * vn,
            vd,
            euler_yaw_rate(p.roll_rad, p.pitch_rad, t.q_rad_s, t.r_rad_s),
        )
        pid = self.pose_pid
        nu_d = pid.update(float(state.stamp_s), setpoint, feedback, rate)
        err = pid.last_error()
        if active is _ALL:
            return nu_d, err
        pid.reset_axes(_INVERSE[active])
        return (
            [x if a else 0.0 for a, x in zip(active, nu_d, strict=True)],
            [x if a else 0.0 for a, x in zip(active, err, strict=True)],
        )

    # ------------------------------------------------------------------ contract
    @property
    def last(self) -> CascadeStep | None:
        """Intermediates of the last step (built as arrays on first read), None before it."""
        s = self._last
        if s is None and self._last_raw is not None:
            mode, pose_active, vel_active, e_pose, nu_d, nu, ff, wrench = self._last_raw
            block = np.array((e_pose, nu_d, nu, ff), dtype=np.float64)
            block[2] = block[1] - block[2]  # velocity error nu' - nu
            if vel_active is not _ALL:
                block[2, _INVERSE_ARRAYS[vel_active]] = 0.0
            s = self._last = CascadeStep(
                mode=mode,
                pose_active=_MASK_ARRAYS[pose_active],
                pose_error=block[0],
                desired_velocity=block[1],
                velocity_error=block[2],
                feedforward=block[3],
                wrench=np.array(wrench, dtype=np.float64),
            )
        return s

    def step(self, state: VehicleState, request: Request) -> BodyWrench:
        """Body wrench for ``request`` at ``state.stamp_s`` (K is zero, M levels the pitch).

        Raises
        ------
        ValueError, TypeError
            Non-finite state or request, unknown request type (counted in ``rejected_inputs``).
        """
        self._check(state, request)
        stamp = float(state.stamp_s)
        state = self.latency.predict(state)
        p, t = state.pose, state.twist
        vel_active = _ALL
        open_loop: tuple[float, float, float, float] | None = None
        nu_req: list[float] | None = None

        if not isinstance(request, ForceRequest):
            self.contact_hold.reset()
            self._push_sway_n = None
        if isinstance(request, WaypointRequest):
            mode = "waypoint"
            pose_active = _ALL
            target = (request.north_m, request.east_m, request.down_m, request.yaw_rad)
        elif isinstance(request, VelocityRequest):
            mode = "velocity"
            depth, yaw = request.hold_depth_m, request.hold_yaw_rad
            pose_active = _VELOCITY_HOLDS[(depth is not None, yaw is not None)]
            target = (
                p.north_m,
                p.east_m,
                p.down_m if depth is None else depth,
                p.yaw_rad if yaw is None else yaw,
            )
            req = (request.u_m_s, request.v_m_s, request.w_m_s, request.r_rad_s)
            nu_req = [_clip(x, -m, m) for x, m in zip(req, self._velocity_limit, strict=True)]
        else:
            mode = "force"
            target = (p.north_m, p.east_m, request.hold_depth_m, request.hold_yaw_rad)
            y_hold, n_hold = self.contact_hold.wrench(state, request)
            if ContactHold.applies(request):
                # docked: sway and yaw from the contact hold, depth through the cascade
                mode = "contact"
                pose_active = _DEPTH
            else:
                pose_active = _DEPTH_YAW
            vel_active = pose_active
            if self._push_sway_n is None:
                # Sway goes open loop: keep the force that held the vehicle against its
                # lateral load until now (the sway velocity integral), as the paper's push
                # would drop it at once (hard seed 5043: the perturbation thruster's jet then
                # moved the vehicle 3 cm sideways in the push's first half second, its probes
                # onto the funnel rims, four jams)
                self._push_sway_n = self.velocity_pid.integral_list()[1]
            open_loop = (request.x_n, request.y_n + y_hold + self._push_sway_n, 0.0, n_hold)

        nu_d, e_pose = self._pose_loop(state, target, pose_active)
        if pose_active is not _ALL:
            if nu_req is not None:
                nu_d = [x if a else q for a, x, q in zip(pose_active, nu_d, nu_req, strict=True)]
            if vel_active is not _ALL:
                nu_d = [x if a else 0.0 for a, x in zip(vel_active, nu_d, strict=True)]

        # Model(nu') (eq. 18) with the net-buoyancy term from the attitude
        ff = self.feedforward.evaluate_floats(nu_d, p.roll_rad, p.pitch_rad)
        if vel_active is not _ALL:
            ff = [x if a else 0.0 for a, x in zip(vel_active, ff, strict=True)]
        nu = (t.u_m_s, t.v_m_s, t.w_m_s, t.r_rad_s)
        # eq. (18): tau' = PID(nu, nu') + Model(nu'), bounded by the max wrench
        vpid = self.velocity_pid
        compliant = isinstance(request, ForceRequest) and request.compliant_yaw
        if compliant and self._engaged_yaw_integral is None:
            self._engaged_yaw_integral = vpid.integral_list()
        elif not compliant:
            self._engaged_yaw_integral = None
        tau4 = vpid.update(float(state.stamp_s), nu_d, nu, None, ff)
        if self._engaged_yaw_integral is not None:
            # Compliant push: the yaw-rate integral is frozen at its value of engagement.
            # Integrating on, it is the heading change since engagement and holds that
            # heading against the funnels (hard seed 5036: a probe 15 mm short, DOCKED
            # falsely); zeroed, it drops the steady moment it had learnt, e.g. a weak surge
            # thruster's yaw moment under the push, which then turns the vehicle and levers
            # a side probe out (hard seeds 5018, 5097: false DOCKED with the integral reset)
            vpid.set_integral_axes(_YAW, self._engaged_yaw_integral)
        if vel_active is not _ALL:
            vpid.reset_axes(_INVERSE[vel_active])
            assert open_loop is not None
            tau4 = [
                x if a else _clip(f, lo, hi)
                for a, x, f, lo, hi in zip(
                    vel_active, tau4, open_loop, self._wrench_min, self._wrench_max, strict=True
                )
            ]
        x_n, y_n, z_n, n_nm = tau4
        wrench = (x_n, y_n, z_n, 0.0, self.pitch_hold.moment(state), n_nm)
        self._last = None
        self._last_raw = (mode, pose_active, vel_active, e_pose, nu_d, nu, ff, wrench)
        self.latency.record(stamp, (x_n, y_n, z_n, n_nm))
        return BodyWrench(*wrench)


def _clip(x: float, lo: float, hi: float) -> float:
    """``x`` clipped to [lo, hi] (as ``np.minimum(np.maximum(x, lo), hi)``)."""
    x = lo if x < lo else x
    return hi if x > hi else x
