"""Closed-loop behaviour of the controller back ends in MuJoCo (ground-truth state).

Every test runs over ``BACKENDS`` (conftest): ``pid`` now, ``mpc`` once helper E's
``iauv_toolbox.control.mpc`` exists (strict expected failure until then). The loop runs at
``control.rate_hz`` in still water; disturbances are applied as external body wrenches.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np
import pytest
from closed_loop_harness import BACKENDS, ClosedLoop, Trace

from iauv_toolbox.control.guidance import LosGuidance
from iauv_toolbox.geometry.layout import pose_in_front
from iauv_toolbox.interfaces.controller import ForceRequest, WaypointRequest
from iauv_toolbox.types import BodyWrench, NedPose

MakeLoop = Callable[..., ClosedLoop]

#: a pose mid-tank, clear of walls and panel
START = NedPose(6.0, 4.0, 2.0, 0.0, 0.0, 0.0)
HOLD = WaypointRequest(START.north_m, START.east_m, START.down_m, START.yaw_rad)


def settling_time_s(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """First time after which abs(err) stays within ``band`` (inf if it never does)."""
    out = np.nonzero(np.abs(err) > band)[0]
    if out.size == 0:
        return float(t[0])
    if out[-1] + 1 >= t.size:
        return math.inf
    return float(t[out[-1] + 1])


def contact_force_on_vehicle_ned(loop: ClosedLoop) -> np.ndarray:
    """Sum of the MuJoCo contact forces acting on the vehicle body, NED [N]."""
    m, d = loop.sim.model, loop.sim.data
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "vehicle")
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
        if body not in (b1, b2):
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        f_world = c.frame.reshape(3, 3).T @ f6[:3]  # force of geom1 on geom2, MuJoCo world
        total += f_world if b2 == body else -f_world
    return np.diag([1.0, -1.0, -1.0]) @ total  # MuJoCo world (z up) -> NED


@pytest.mark.parametrize("backend", BACKENDS)
def test_surge_step_1m_settles_within_2cm_in_15s_with_at_most_10pct_overshoot(
    closed_loop: MakeLoop, backend: str
) -> None:
    loop = closed_loop(backend)
    loop.reset(START)
    goal = WaypointRequest(START.north_m + 1.0, START.east_m, START.down_m, 0.0)
    tr = loop.run(goal, 20.0)
    err = tr.position[:, 0] - goal.north_m
    overshoot = max(0.0, float(err.max())) / 1.0
    assert overshoot <= 0.10, f"overshoot {100 * overshoot:.1f} %"
    t_s = settling_time_s(tr.t_s, err, 0.02)
    assert t_s <= 15.0, f"settling time {t_s:.2f} s"


@pytest.mark.parametrize("backend", BACKENDS)
def test_yaw_step_30deg_settles_within_1deg_in_10s(closed_loop: MakeLoop, backend: str) -> None:
    loop = closed_loop(backend)
    loop.reset(START)
    goal = WaypointRequest(START.north_m, START.east_m, START.down_m, math.radians(30.0))
    tr = loop.run(goal, 12.0)
    err = np.degrees(tr.rpy[:, 2]) - 30.0
    t_s = settling_time_s(tr.t_s, err, 1.0)
    assert t_s <= 10.0, f"settling time {t_s:.2f} s"


def _lateral_push(closed_loop: MakeLoop, backend: str) -> Trace:
    loop = closed_loop(backend)
    loop.reset(START)
    loop.run(HOLD, 2.0)
    loop.sim.set_external_wrench(BodyWrench(y_n=20.0))
    return loop.run(HOLD, 30.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_waypoint_held_within_1cm_steady_state_under_constant_20N_lateral_force(
    closed_loop: MakeLoop, backend: str
) -> None:
    """Steady state = the last 5 s of 30 s with the force on; horizontal error <= 1 cm."""
    tr = _lateral_push(closed_loop, backend)
    m = tr.after(tr.t_s[-1] - 5.0)
    err = np.hypot(tr.position[m, 0] - HOLD.north_m, tr.position[m, 1] - HOLD.east_m)
    assert err.max() <= 0.01, f"steady-state error {100 * err.max():.2f} cm"


@pytest.mark.parametrize("backend", BACKENDS)
def test_waypoint_peak_error_at_most_5cm_after_a_20N_lateral_force_step(
    closed_loop: MakeLoop, backend: str
) -> None:
    tr = _lateral_push(closed_loop, backend)
    err = np.hypot(tr.position[:, 0] - HOLD.north_m, tr.position[:, 1] - HOLD.east_m)
    assert err.max() <= 0.05, f"peak error {100 * err.max():.2f} cm"


@pytest.mark.parametrize("backend", BACKENDS)
def test_los_reaches_a_waypoint_10m_away_with_the_paper_constants(
    closed_loop: MakeLoop, backend: str
) -> None:
    """angle_error 0.3 rad, approach_factor 4 m, max_surge 0.6 m/s; the vehicle starts facing
    90 deg away; it must get within the LOS arrival radius (0.5 m) and depth tolerance in 90 s."""
    loop = closed_loop(backend)
    los_cfg = loop.cfg.control.guidance.los
    assert (los_cfg.angle_error_rad, los_cfg.approach_factor_m, los_cfg.max_surge_m_s) == (
        0.3,
        4.0,
        0.6,
    )
    start = NedPose(3.0, 4.0, 2.0, 0.0, 0.0, math.radians(90.0))
    loop.reset(start)
    goal = WaypointRequest(13.0, 4.0, 2.5, 0.0)
    los = LosGuidance(loop.cfg.control, loop.cfg.vehicle)
    tr = loop.run(lambda s: los.request(s, goal), 90.0, stop=lambda s: los.arrived(s, goal))
    assert los.arrived(loop.state(), goal), f"ended at {loop.state().pose} after {tr.t_s[-1]:.1f} s"


#: the hard profile's weak thruster: the port surge thruster at 65 % of its modelled thrust
WEAK_PORT_SURGE = {"sim": {"plant": {"thrusters": {"gain": [0.65, 1.0, 1.0, 1.0, 1.0]}}}}


def _turn_drift_m(loop: ClosedLoop) -> float:
    """Largest horizontal distance from the start while LOS turns from facing 80 deg away
    towards a waypoint 8 m north (until the heading is within 17 deg, eq. 20 drives)."""
    loop.reset(NedPose(4.0, 4.0, 2.0, 0.0, 0.0, math.radians(80.0)))
    los = LosGuidance(loop.cfg.control, loop.cfg.vehicle)
    goal = WaypointRequest(12.0, 4.0, 2.0, 0.0)
    tr = loop.run(lambda s: los.request(s, goal), 10.0)
    turning = np.abs(np.degrees(tr.rpy[:, 2])) >= 17.0
    assert turning[0] and not turning[-1]
    return float(np.linalg.norm(tr.position[turning, :2] - [4.0, 4.0], axis=1).max())


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_turn_on_the_spot_with_a_weak_surge_thruster_stays_within_0p4m(
    closed_loop: MakeLoop, backend: str
) -> None:
    """Turning on the spot at full yaw moment, a 65 % port surge thruster turns the yaw
    differential into a net surge force. The allocator's surge reserve keeps X able to cancel
    it and LOS holds where the turn began: within 0.4 m, the clearance the mission's 1.3 m
    wall margin leaves beyond the 0.86 m the hull ends sweep (measured PID 0.14, MPC 0.27 m)."""
    assert _turn_drift_m(closed_loop(backend, WEAK_PORT_SURGE)) <= 0.4


def test_without_reserve_and_turn_hold_the_weak_thruster_drives_the_vehicle_off(
    closed_loop: MakeLoop,
) -> None:
    """The cause the test above guards against (PID): with strict priority yaw takes the whole
    surge pair, X's request is dropped, and the vehicle drives on while it turns (measured
    1.04 m before the heading is within 17 deg; hard seed 3005 hit the tank wall this way)."""
    plain = {
        **WEAK_PORT_SURGE,
        "control": {
            "allocation": {"reserve": {"x": 0.0}},
            "guidance": {"los": {"turn_hold_gain_per_s": 0.0}},
        },
    }
    assert _turn_drift_m(closed_loop("pid", plain)) >= 0.8


@pytest.mark.parametrize("backend", BACKENDS)
def test_force_request_holds_40N_within_2N_on_the_panel_with_depth_2cm_and_yaw_1deg(
    closed_loop: MakeLoop, backend: str
) -> None:
    """From the 0.7 m pre-docking pose, push 40 N into the funnels while holding depth and yaw.
    After 15 s the contact force on the vehicle along the docking axis and the produced
    thrust X are both 40 +- 2 N; depth and yaw stay within 2 cm / 1 deg over the whole run."""
    loop = closed_loop(backend)
    cfg = loop.cfg
    p, yaw = pose_in_front(cfg.panel, cfg.mission.predock_distance_m)
    loop.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))
    push = ForceRequest(x_n=cfg.mission.push_force_n, hold_depth_m=float(p[2]), hold_yaw_rad=yaw)
    tr = loop.run(push, 15.0)
    dock_axis = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    contact_x = -float(contact_force_on_vehicle_ned(loop) @ dock_axis)
    assert abs(contact_x - 40.0) <= 2.0, f"contact force {contact_x:.2f} N"
    thrust_x = tr.thrust_wrench[tr.after(10.0), 0]
    assert np.all(np.abs(thrust_x - 40.0) <= 2.0), (
        f"thrust X {thrust_x.min():.2f}..{thrust_x.max():.2f} N"
    )
    assert np.abs(tr.position[:, 2] - p[2]).max() <= 0.02
    yaw_err = np.degrees(np.abs(np.angle(np.exp(1j * (tr.rpy[:, 2] - yaw)))))
    assert yaw_err.max() <= 1.0, f"yaw error {yaw_err.max():.3f} deg"


@pytest.mark.parametrize("backend", BACKENDS)
def test_force_request_seats_all_probes_without_hull_collision(
    closed_loop: MakeLoop, backend: str
) -> None:
    """The 40 N push from the pre-docking pose ends with every probe seated at its throat
    (the contact monitor's seated test) and no hull/frame collision event."""
    loop = closed_loop(backend)
    cfg = loop.cfg
    p, yaw = pose_in_front(cfg.panel, cfg.mission.predock_distance_m)
    loop.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))
    loop.run(ForceRequest(cfg.mission.push_force_n, float(p[2]), yaw), 10.0)
    report = loop.sim.contact_report()
    assert all(pr.seated for pr in report.probes), report.probes
    assert report.collision_events == 0
