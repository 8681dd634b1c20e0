"""LOS pure pursuit (eq. 19-20), limit precedence and arrival tolerances."""

from __future__ import annotations

import math

import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.control.guidance import (
    HolonomicGuidance,
    LosGuidance,
    los_bearing,
    los_surge,
)
from iauv_toolbox.interfaces.controller import WaypointRequest
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState


def _state(n: float, e: float, d: float, yaw: float, u: float = 0.0) -> VehicleState:
    return VehicleState(0.0, NedPose(n, e, d, 0.0, 0.0, yaw), BodyTwist(u_m_s=u))


def test_bearing_is_atan2_of_east_over_north_to_1e_12() -> None:
    """eq. (19): a waypoint due east is at +90 deg."""
    assert abs(los_bearing(0.0, 5.0) - math.pi / 2) < 1e-12


def test_surge_far_and_on_course_is_max_surge_to_1e_12() -> None:
    """eq. (20) with the paper's constants: 10 m away, heading error 0 -> 0.6 m/s."""
    assert abs(los_surge(10.0, 0.0, 0.3, 4.0, 0.6) - 0.6) < 1e-12


def test_surge_ramps_with_distance_and_heading_error_to_1e_12() -> None:
    """2 m away (factor 0.5), heading error 0.15 rad (factor 0.5): 0.6 * 0.25 = 0.15 m/s."""
    assert abs(los_surge(2.0, 0.15, 0.3, 4.0, 0.6) - 0.15) < 1e-12


@pytest.mark.parametrize("psi_e", [0.3, -0.3, 1.0, -3.0])
def test_surge_is_zero_when_heading_error_reaches_angle_error(psi_e: float) -> None:
    assert los_surge(10.0, psi_e, 0.3, 4.0, 0.6) == 0.0


def test_los_request_holds_the_bearing_as_yaw_and_the_waypoint_depth() -> None:
    """Vehicle heading north, waypoint to the north-east: desired yaw = 45 deg, depth held."""
    cfg = load_config()
    los = LosGuidance(cfg.control, cfg.vehicle)
    req = los.request(_state(0, 0, 1, 0.0), WaypointRequest(10, 10, 2.5, 0.0))
    assert req.hold_yaw_rad is not None and abs(req.hold_yaw_rad - math.pi / 4) < 1e-12
    assert req.hold_depth_m == 2.5
    assert req.u_m_s == 0.0  # 45 deg off course > angle_error


def test_turning_on_the_spot_holds_where_the_turn_began() -> None:
    """Facing east, waypoint north: eq. (20) gives no surge; pushed 0.2 m east (ahead of the
    vehicle) and 0.1 m north (to its port) during the turn, LOS asks for 0.5 1/s x the way
    back in the yaw frame: u = -0.1, v = +0.05 m/s. Back on course, it drives and forgets."""
    cfg = load_config()
    los = LosGuidance(cfg.control, cfg.vehicle)
    wp = WaypointRequest(10, 0, 1, 0)
    first = los.request(_state(0, 0, 1, math.pi / 2), wp)
    assert first.u_m_s == 0.0 and first.v_m_s == 0.0 and los.turn_point == (0.0, 0.0)
    req = los.request(_state(0.1, 0.2, 1, math.pi / 2), wp)
    assert abs(req.u_m_s - -0.1) < 1e-12 and abs(req.v_m_s - 0.05) < 1e-12
    on_course = los.request(_state(0.1, 0.2, 1, 0.0), wp)
    assert on_course.u_m_s > 0.0 and on_course.v_m_s == 0.0 and los.turn_point is None
    off = load_config(overrides={"control": {"guidance": {"los": {"turn_hold_gain_per_s": 0}}}})
    plain = LosGuidance(off.control, off.vehicle)
    plain.request(_state(0, 0, 1, math.pi / 2), wp)
    req = plain.request(_state(0.1, 0.2, 1, math.pi / 2), wp)
    assert req.u_m_s == 0.0 and req.v_m_s == 0.0  # the paper's eq. (20) alone


def test_heading_error_is_wrapped_across_plus_minus_pi() -> None:
    """Heading 179 deg, bearing -179 deg: 2 deg off course, so the vehicle drives (u > 0)."""
    cfg = load_config()
    los = LosGuidance(cfg.control, cfg.vehicle)
    st = _state(0, 0, 1, math.radians(179))
    wp = WaypointRequest(-10 * math.cos(math.radians(1)), -10 * math.sin(math.radians(1)), 1, 0)
    req = los.request(st, wp)
    assert los.last is not None and abs(los.last.heading_error_rad - math.radians(2)) < 1e-9
    assert req.u_m_s > 0.0


def test_vehicle_surge_limit_wins_by_default_0_5_m_s() -> None:
    """precedence: vehicle -> LOS max_surge 0.6 is cut to the 0.5 m/s vehicle limit."""
    cfg = load_config()
    req = LosGuidance(cfg.control, cfg.vehicle).request(
        _state(0, 0, 1, 0.0), WaypointRequest(10, 0, 1, 0)
    )
    assert abs(req.u_m_s - 0.5) < 1e-12


def test_guidance_precedence_lets_max_surge_through_0_6_m_s() -> None:
    cfg = load_config(overrides={"control": {"limits": {"precedence": "guidance"}}})
    req = LosGuidance(cfg.control, cfg.vehicle).request(
        _state(0, 0, 1, 0.0), WaypointRequest(10, 0, 1, 0)
    )
    assert abs(req.u_m_s - 0.6) < 1e-12


def test_holonomic_arrival_needs_every_axis_within_tolerance() -> None:
    """Tolerances 5 cm / 2 deg by default: 4 cm north is arrived, 6 cm east is not."""
    cfg = load_config()
    h = HolonomicGuidance(cfg.control)
    wp = WaypointRequest(5.0, 3.0, 2.0, 0.0)
    assert h.arrived(_state(5.04, 3.0, 2.0, 0.0), wp)
    assert not h.arrived(_state(5.0, 3.06, 2.0, 0.0), wp)
    assert not h.arrived(_state(5.0, 3.0, 2.0, math.radians(3)), wp)


def test_holonomic_arrival_needs_the_vehicle_slow() -> None:
    """At the waypoint but moving at 0.2 m/s (> 0.05 m/s): not arrived."""
    cfg = load_config()
    wp = WaypointRequest(5.0, 3.0, 2.0, 0.0)
    assert not HolonomicGuidance(cfg.control).arrived(_state(5.0, 3.0, 2.0, 0.0, u=0.2), wp)


def test_los_arrival_uses_its_radius() -> None:
    """0.4 m short of the waypoint is inside the 0.5 m LOS arrival radius."""
    cfg = load_config()
    los = LosGuidance(cfg.control, cfg.vehicle)
    assert los.arrived(_state(9.6, 0, 1, 0), WaypointRequest(10, 0, 1, 0))
    assert not los.arrived(_state(9.0, 0, 1, 0), WaypointRequest(10, 0, 1, 0))
