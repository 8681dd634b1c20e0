"""Motion modes (§5): holonomic waypoints and line-of-sight pure pursuit (eq. 19-20).

LOS, read as intended: the bearing to the waypoint is the desired yaw sent to the pose
controller together with the desired depth, and the heading error decides the surge::

    dx, dy = x' - x, y' - y                                        # eq. (19)
    bearing = atan2(dy, dx);  psi_e = wrap(bearing - psi)
    u' = min(dist / approach_factor, 1) * (1 - abs(psi_e) / angle_error) * max_surge
         if abs(psi_e) < angle_error else 0                         # eq. (20)

The vehicle turns on the spot while it faces away, then drives with surge that falls off
near the waypoint. While it turns, :class:`LosGuidance` holds the point where the turn began
(``los.turn_hold_gain_per_s``)::

    [u', v'] = k * R(psi)^T (p_turn - p),  clipped to max_surge       (|psi_e| >= angle_error)

LOS leaves a larger final error than holonomic mode and does not reach the waypoint's yaw
(§5); the mission switches to holonomic mode for the final approach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config.control import ArrivalConfig, ControlConfig, LosConfig
from ..config.vehicle import VehicleConfig
from ..geometry.rotations import wrap_angle
from ..interfaces.controller import VelocityRequest, WaypointRequest
from ..types import VehicleState


def los_bearing(dn_m: float, de_m: float) -> float:
    """Bearing [rad] of the horizontal offset (north, east) [m] to the waypoint (eq. 19)."""
    return math.atan2(de_m, dn_m)


def los_surge(
    distance_m: float,
    heading_error_rad: float,
    angle_error_rad: float,
    approach_factor_m: float,
    max_surge_m_s: float,
) -> float:
    """Desired surge [m/s] of eq. (20); zero when ``abs(heading_error) >= angle_error``."""
    if abs(heading_error_rad) >= angle_error_rad:
        return 0.0
    ramp = min(distance_m / approach_factor_m, 1.0)
    return ramp * (1.0 - abs(heading_error_rad) / angle_error_rad) * max_surge_m_s


@dataclass(frozen=True)
class LosOutput:
    """One LOS guidance evaluation."""

    bearing_rad: float
    """Desired yaw: bearing to the waypoint [rad]."""
    heading_error_rad: float
    """wrap(bearing - yaw) [rad]."""
    distance_m: float
    """Horizontal distance to the waypoint [m]."""
    surge_m_s: float
    """Desired surge [m/s] (after the configured limit precedence)."""


def los_guidance(
    north_m: float,
    east_m: float,
    yaw_rad: float,
    waypoint: WaypointRequest,
    los: LosConfig,
    surge_limit_m_s: float = math.inf,
) -> LosOutput:
    """LOS pure pursuit (eq. 19-20) from the vehicle's horizontal pose to ``waypoint``."""
    dn, de = waypoint.north_m - north_m, waypoint.east_m - east_m
    bearing = los_bearing(dn, de)  # eq. (19)
    psi_e = float(wrap_angle(bearing - yaw_rad))
    dist = math.hypot(dn, de)
    u = los_surge(dist, psi_e, los.angle_error_rad, los.approach_factor_m, los.max_surge_m_s)
    return LosOutput(bearing, psi_e, dist, min(u, surge_limit_m_s))


def los_surge_limit(control: ControlConfig, vehicle: VehicleConfig) -> float:
    """The surge bound LOS obeys [m/s]: the vehicle's when it takes precedence, else LOS's own."""
    if control.limits.precedence == "vehicle":
        return min(control.guidance.los.max_surge_m_s, vehicle.velocity_limits.surge_m_s)
    return control.guidance.los.max_surge_m_s


@dataclass(frozen=True)
class WaypointErrors:
    """Errors of a pose with respect to a waypoint (waypoint minus vehicle)."""

    north_m: float
    east_m: float
    down_m: float
    yaw_rad: float
    speed_m_s: float
    """Translational speed of the vehicle [m/s]."""

    @property
    def horizontal_m(self) -> float:
        """Horizontal distance [m]."""
        return math.hypot(self.north_m, self.east_m)


def waypoint_errors(state: VehicleState, waypoint: WaypointRequest) -> WaypointErrors:
    """Per-axis errors of ``state`` to ``waypoint`` (yaw wrapped)."""
    p = state.pose
    t = state.twist
    return WaypointErrors(
        north_m=waypoint.north_m - p.north_m,
        east_m=waypoint.east_m - p.east_m,
        down_m=waypoint.down_m - p.down_m,
        yaw_rad=float(wrap_angle(waypoint.yaw_rad - p.yaw_rad)),
        speed_m_s=float(np.linalg.norm([t.u_m_s, t.v_m_s, t.w_m_s])),
    )


def holonomic_arrived(errors: WaypointErrors, tol: ArrivalConfig) -> bool:
    """All of north, east, down and yaw within their tolerances and the vehicle slow."""
    return (
        abs(errors.north_m) <= tol.north_m
        and abs(errors.east_m) <= tol.east_m
        and abs(errors.down_m) <= tol.down_m
        and abs(errors.yaw_rad) <= math.radians(tol.yaw_deg)
        and errors.speed_m_s <= tol.max_speed_m_s
    )


def los_arrived(errors: WaypointErrors, los: LosConfig, tol: ArrivalConfig) -> bool:
    """Horizontal distance within the LOS arrival radius and depth within its tolerance."""
    return errors.horizontal_m <= los.arrival_radius_m and abs(errors.down_m) <= tol.down_m


class LosGuidance:
    """LOS pure pursuit as a request generator: waypoint -> :class:`VelocityRequest`.

    The request carries the eq. (20) surge, zero sway, and holds the bearing as yaw and the
    waypoint's depth, so any controller back end executes it.

    Parameters
    ----------
    control : ControlConfig
    vehicle : VehicleConfig
        For the surge limit when ``control.limits.precedence == "vehicle"``.
    """

    def __init__(self, control: ControlConfig, vehicle: VehicleConfig) -> None:
        self.los = control.guidance.los
        self.tolerances = control.guidance.arrival
        self.surge_limit_m_s = los_surge_limit(control, vehicle)
        self.last: LosOutput | None = None
        self.turn_point: tuple[float, float] | None = None
        """Where the current turn on the spot began (north, east) [m]; None while driving."""

    def reset(self) -> None:
        """Forget the turn in progress (a new leg starts)."""
        self.turn_point = None

    def request(self, state: VehicleState, waypoint: WaypointRequest) -> VelocityRequest:
        """The velocity request that pursues ``waypoint`` from ``state``."""
        p = state.pose
        out = los_guidance(p.north_m, p.east_m, p.yaw_rad, waypoint, self.los, self.surge_limit_m_s)
        self.last = out
        u, v = out.surge_m_s, 0.0
        k = self.los.turn_hold_gain_per_s
        if k > 0.0 and abs(out.heading_error_rad) >= self.los.angle_error_rad:
            if self.turn_point is None:
                self.turn_point = (p.north_m, p.east_m)
            dn, de = self.turn_point[0] - p.north_m, self.turn_point[1] - p.east_m
            c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
            lim = self.surge_limit_m_s
            u = min(max(k * (c * dn + s * de), -lim), lim)
            v = min(max(k * (-s * dn + c * de), -lim), lim)
        else:
            self.turn_point = None
        return VelocityRequest(
            u_m_s=u,
            v_m_s=v,
            hold_depth_m=waypoint.down_m,
            hold_yaw_rad=out.bearing_rad,
        )

    def arrived(self, state: VehicleState, waypoint: WaypointRequest) -> bool:
        """Within ``los.arrival_radius_m`` horizontally and the depth tolerance."""
        return los_arrived(waypoint_errors(state, waypoint), self.los, self.tolerances)


class HolonomicGuidance:
    """Holonomic motion mode: the waypoint goes to the pose controller as it is."""

    def __init__(self, control: ControlConfig) -> None:
        self.tolerances = control.guidance.arrival

    def request(self, state: VehicleState, waypoint: WaypointRequest) -> WaypointRequest:
        """The request for ``waypoint`` (the full cascade acts on it)."""
        return waypoint

    def arrived(self, state: VehicleState, waypoint: WaypointRequest) -> bool:
        """All per-axis tolerances met and the vehicle slow."""
        return holonomic_arrived(waypoint_errors(state, waypoint), self.tolerances)
