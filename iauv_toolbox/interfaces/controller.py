"""The controller contract that the PID cascade and the MPC both satisfy.

A controller turns a request and the estimated state into a body wrench; one shared
allocator then turns the wrench into thruster setpoints. Requests follow the Girona
control software (§5): a waypoint (holonomic mode), a body velocity, or a body force along X
with depth and yaw held (the final push of §6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from ..types import BodyWrench, VehicleState


@dataclass(frozen=True)
class WaypointRequest:
    """Go to / hold a pose: NED position [m] and yaw [rad] (holonomic motion mode)."""

    north_m: float
    east_m: float
    down_m: float
    yaw_rad: float


@dataclass(frozen=True)
class VelocityRequest:
    """Body velocity: surge, sway, heave [m/s], yaw rate [rad/s].

    ``hold_depth_m`` / ``hold_yaw_rad``, when given, replace heave / yaw rate by holding
    that depth or heading (LOS mode sends surge with a desired depth and yaw).
    """

    u_m_s: float = 0.0
    v_m_s: float = 0.0
    w_m_s: float = 0.0
    r_rad_s: float = 0.0
    hold_depth_m: float | None = None
    hold_yaw_rad: float | None = None


@dataclass(frozen=True)
class ForceRequest:
    """Constant body force along X [N] while depth [m] and yaw [rad] are held.

    Sway is free (``y_n`` open loop) unless ``hold_position_ne_m`` gives a (north, east) point
    [m]: then the across-track component of the error to it (y of the yaw frame) is held by
    the contact hold (``control.contact_hold``), added to ``y_n``; the along-track component
    is ignored (X is the open-loop push). The docked hold sends it so that a lateral load is
    taken by the sway thruster rather than by the funnels.

    ``compliant_yaw`` (the push once the probes are engaged): the heading is not held, only
    its rate damped, so the funnels rather than the heading loop set the final heading; the
    yaw integral (or disturbance estimate) is held at its value of engagement, so a steady
    moment it had learnt (a weak surge thruster under the push) stays compensated but it
    does not grow against the funnels.
    """

    x_n: float
    hold_depth_m: float
    hold_yaw_rad: float
    y_n: float = 0.0
    hold_position_ne_m: tuple[float, float] | None = None
    compliant_yaw: bool = False


Request = WaypointRequest | VelocityRequest | ForceRequest


def invalid_input(state: VehicleState, request: object) -> ValueError | TypeError | None:
    """The error a controller raises for this input (non-finite state or request, unknown
    request type), or None when the input is usable. Shared by every back end."""
    p, t = state.pose, state.twist
    vals = [state.stamp_s, *p.position, *p.rpy, *t.as_array()]
    if not all(math.isfinite(float(v)) for v in vals):
        return ValueError(f"controller: state must be finite, is {state}")
    if not isinstance(request, WaypointRequest | VelocityRequest | ForceRequest):
        return TypeError(f"controller: unknown request type {type(request).__name__}")
    rvals: list[float] = []
    for v in vars(request).values():
        if isinstance(v, tuple):
            rvals.extend(v)
        elif v is not None:
            rvals.append(v)
    if not all(math.isfinite(float(v)) for v in rvals):
        return ValueError(f"controller: request must be finite, is {request}")
    return None


@runtime_checkable
class Controller(Protocol):
    """A control back end (``pid`` or ``mpc``)."""

    name: str

    def reset(self) -> None:
        """Forget integrators, plans and filters (e.g. after a mode change)."""
        ...

    def step(self, state: VehicleState, request: Request) -> BodyWrench:
        """Body wrench for ``request`` at ``state.stamp_s`` (time comes from the state's stamp)."""
        ...
