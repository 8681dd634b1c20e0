"""The PID cascade controller on its own (no simulator): contract, modes, limits, feed-forward."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.control.cascade import PidCascadeController, pose_error
from iauv_toolbox.control.factory import backend_override, make_controller
from iauv_toolbox.control.feedforward import FeedForward
from iauv_toolbox.interfaces.controller import (
    Controller,
    ForceRequest,
    VelocityRequest,
    WaypointRequest,
)
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState


def _state(t: float = 0.0, yaw: float = 0.0, **tw: float) -> VehicleState:
    return VehicleState(t, NedPose(5.0, 4.0, 2.0, 0.0, 0.0, yaw), BodyTwist(**tw))


def test_factory_builds_the_pid_back_end_named_pid() -> None:
    c = make_controller(load_config())
    assert isinstance(c, PidCascadeController) and isinstance(c, Controller) and c.name == "pid"


def test_controller_option_becomes_a_backend_override() -> None:
    assert backend_override("mpc") == {"control": {"backend": "mpc"}}
    with pytest.raises(ValueError, match="unknown back end"):
        backend_override("lqr")


def test_pose_error_is_rotated_into_the_yaw_frame_to_1e_12() -> None:
    """eq. (17): heading east, a waypoint 1 m north is 1 m to port (e_y = -1)."""
    e = pose_error(0.0, 0.0, 0.0, math.pi / 2, WaypointRequest(1.0, 0.0, 0.5, -math.pi / 2))
    np.testing.assert_allclose(e, [0.0, -1.0, 0.5, -math.pi], atol=1e-12)


def test_default_feedforward_is_the_configured_damping_to_1e_9() -> None:
    """Model(nu') = d_lin v + d_quad v|v|: surge 0.5 m/s -> 148 * 0.25 = 37 N; yaw 0.2 rad/s ->
    130 * 0.2 + 180 * 0.04 = 33.2 N m."""
    cfg = load_config()
    ff = FeedForward(cfg.vehicle, cfg.control.feedforward)
    np.testing.assert_allclose(ff([0.5, 0.0, 0.0, 0.2]), [37.0, 0.0, 0.0, 33.2], atol=1e-9)


def test_feedforward_follows_a_changed_damping_configuration() -> None:
    cfg = load_config(overrides={"vehicle": {"damping_quadratic": [200, 148, 148, 180, 180, 180]}})
    assert abs(FeedForward(cfg.vehicle, cfg.control.feedforward)([0.5, 0, 0, 0])[0] - 50.0) < 1e-9


def test_explicit_feedforward_coefficients_are_used_when_configured() -> None:
    cfg = load_config(overrides={"control": {"feedforward": {"source": "explicit"}}})
    ff = FeedForward(cfg.vehicle, cfg.control.feedforward)
    assert abs(ff([0.5, 0, 0, 0])[0] - (40 * 0.5 + 163 * 0.25)) < 1e-9


def test_output_has_zero_roll_and_pitch_moment() -> None:
    c = PidCascadeController(load_config())
    w = c.step(_state(), WaypointRequest(6.0, 5.0, 3.0, 1.0))
    assert w.k_nm == 0.0 and w.m_nm == 0.0


def test_wrench_is_bounded_by_the_allocation_max_wrench() -> None:
    """A 10 m error saturates X at the 190 N the two surge thrusters give forward."""
    c = PidCascadeController(load_config())
    w = c.step(_state(), WaypointRequest(15.0, 4.0, 2.0, 0.0))
    assert w.x_n <= 190.0 + 1e-9
    assert c.wrench_max[0] == pytest.approx(190.0)


def test_desired_velocity_respects_vehicle_limits_and_yaw_authority() -> None:
    """Surge bounded by 0.5 m/s; yaw rate by 0.9 x the ~0.26 rad/s that 46-49 N m can hold."""
    c = PidCascadeController(load_config())
    c.step(_state(), WaypointRequest(15.0, 4.0, 2.0, 3.0))
    assert c.last is not None
    assert c.last.desired_velocity[0] == pytest.approx(0.5)
    assert 0.2 < c.last.desired_velocity[3] < 0.26


def test_force_request_passes_x_open_loop_and_holds_depth() -> None:
    """40 N X requested; 10 cm too shallow -> the depth loop asks for positive (down) Z."""
    c = PidCascadeController(load_config())
    w = c.step(_state(), ForceRequest(x_n=40.0, hold_depth_m=2.1, hold_yaw_rad=0.0))
    assert w.x_n == 40.0 and w.z_n > 0.0


def test_a_compliant_push_holds_the_yaw_integral_of_engagement() -> None:
    """A push holding yaw where the vehicle is (setpoint = the current heading every step)
    while the funnels turn it at 0.02 rad/s. For 20 steps before engagement the yaw-rate
    integral learns a moment; then, held (``compliant_yaw`` False), it goes on building up
    the heading change and the moment grows against the turn; compliant, the integral stays
    at its value of engagement exactly (neither zeroed nor growing) and the moment is that
    integral plus the rate damping, the same at every step (1e-9). A push request without
    the flag afterwards integrates again."""
    moments, engaged = {}, {}
    no_latency = load_config(overrides={"control": {"latency_compensation_s": 0.0}})
    for compliant in (False, True):
        c = PidCascadeController(no_latency)
        n = []
        for k in range(60):
            yaw = 0.02 * 0.05 * k
            req = ForceRequest(40.0, 2.0, yaw, compliant_yaw=compliant and k >= 20)
            if k == 20:
                engaged[compliant] = c.velocity_pid.state.integral[3]
            n.append(c.step(_state(0.05 * k, yaw=yaw, r_rad_s=0.02), req).n_nm)
        moments[compliant] = n
        integral = c.velocity_pid.state.integral[3]
        assert engaged[compliant] < 0.0  # learnt before engagement
        if compliant:
            assert integral == engaged[compliant]
        else:
            assert integral < engaged[compliant]
    assert moments[False][-1] < moments[False][21] < 0.0  # the integral holds the heading
    assert moments[True][-1] == pytest.approx(moments[True][21], abs=1e-9)
    assert moments[True][21] < 0.0
    c.step(_state(3.0, yaw=0.06, r_rad_s=0.02), ForceRequest(40.0, 2.0, 0.06))
    assert c.velocity_pid.state.integral[3] < engaged[True]  # released: integrates again


def test_the_push_keeps_the_sway_force_that_held_the_lateral_load() -> None:
    """A waypoint held 5 cm to port of the vehicle for 2 s (a lateral load the sway loop's
    integral has been answering) and then a push: its open-loop sway force is that integral,
    exactly, for the whole push (the paper's push drops it to y_n = 0 at once); a waypoint
    request afterwards ends it and a new push learns it again."""
    c = PidCascadeController(load_config(overrides={"control": {"latency_compensation_s": 0.0}}))
    hold = WaypointRequest(5.0, 3.95, 2.0, 0.0)
    for k in range(40):
        c.step(_state(0.05 * k), hold)
    learnt = c.velocity_pid.state.integral[1]
    assert learnt < -1.0  # pulled to port
    push = ForceRequest(40.0, 2.0, 0.0)
    ys = [c.step(_state(2.0 + 0.05 * k), push).y_n for k in range(20)]
    assert ys == [learnt] * 20
    c.step(_state(3.0), WaypointRequest(5.0, 4.0, 2.0, 0.0))
    again = c.velocity_pid.state.integral[1]
    assert again != learnt
    assert c.step(_state(3.05), push).y_n == again
    fresh = PidCascadeController(load_config())
    assert fresh.step(_state(), push).y_n == 0.0  # nothing learnt: the paper's push


def test_velocity_request_with_yaw_hold_turns_toward_the_held_heading() -> None:
    c = PidCascadeController(load_config())
    w = c.step(_state(), VelocityRequest(u_m_s=0.3, hold_yaw_rad=0.5))
    assert c.last is not None and c.last.desired_velocity[3] > 0.0 and w.n_nm > 0.0
    assert c.last.desired_velocity[0] == pytest.approx(0.3)


def test_unused_axes_start_clean_after_a_mode_change() -> None:
    """Surge integral built in waypoint mode is dropped in force mode (X is open loop there)."""
    c = PidCascadeController(load_config())
    for k in range(40):
        c.step(_state(0.05 * k), WaypointRequest(5.5, 4.0, 2.0, 0.0))
    assert c.velocity_pid.state.integral[0] != 0.0
    c.step(_state(2.0), ForceRequest(x_n=40.0, hold_depth_m=2.0, hold_yaw_rad=0.0))
    assert c.velocity_pid.state.integral[0] == 0.0


def test_non_finite_state_is_rejected_counted_and_survived() -> None:
    c = PidCascadeController(load_config())
    with pytest.raises(ValueError, match="state"):
        c.step(_state(u_m_s=math.nan), WaypointRequest(5.0, 4.0, 2.0, 0.0))
    assert c.rejected_inputs == 1
    c.step(_state(0.05), WaypointRequest(5.0, 4.0, 2.0, 0.0))  # still works
