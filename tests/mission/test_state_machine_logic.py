"""The docking state machine's logic alone, driven by hand-made estimates (no physics).

Each test walks the machine through one branch of paper Fig. 3 by feeding it the estimate a
perfect vehicle would have after obeying the previous goal. The closed-loop versions of the
same branches, in the simulator, are in ``test_mission_sim.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.geometry.rotations import rot_z
from iauv_toolbox.interfaces.controller import ForceRequest, WaypointRequest
from iauv_toolbox.interfaces.detection import PanelDetection
from iauv_toolbox.mission.docking import DockingMission, MissionInputs, pose_in_front_of
from iauv_toolbox.mission.outcomes import LosGoal, Outcome, Phase
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState

PANEL = NedPose(14.6, 4.0, 3.0, 0.0, 0.0, 0.0)


class Landmark:
    def __init__(self, pose: NedPose) -> None:
        self.pose = pose


def at(goal: object, t: float) -> VehicleState:
    """The state of a vehicle sitting exactly on a goal, at rest."""
    if isinstance(goal, WaypointRequest):
        return VehicleState(t, NedPose(goal.north_m, goal.east_m, goal.down_m, 0, 0, goal.yaw_rad))
    if isinstance(goal, LosGoal):
        return VehicleState(t, NedPose(goal.north_m, goal.east_m, goal.down_m))
    raise AssertionError(f"unexpected goal {goal}")


def detection_from(state: VehicleState, panel: NedPose, t: float) -> PanelDetection:
    """What a perfect detector reports of ``panel`` from ``state`` (yaw-only geometry)."""
    R = rot_z(state.pose.yaw_rad)
    p = R.T @ (panel.position - state.pose.position)
    return PanelDetection(
        t,
        "panel",
        p,
        np.array([0, 0, panel.yaw_rad - state.pose.yaw_rad]),
        np.eye(6) * 1e-6,
        100,
        0.5,
    )


def run(
    mission: DockingMission,
    steps: int,
    dt: float,
    panel_seen: bool,
    *,
    stall_push_at_m: float | None = None,
    blind_after_homing_s: float | None = None,
    mapped_pose: NedPose = PANEL,
) -> list[object]:
    """Drive the machine with a perfect vehicle; during the push the vehicle stops at the seated
    distance (or at ``stall_push_at_m`` to emulate a jam). The EKF's mapped panel is
    ``mapped_pose``; the camera sees the true one, ``PANEL``."""
    cfg = mission.cfg
    t = 0.0
    state = VehicleState(0.0, NedPose(5.0, 4.0, 2.0))
    goals = []
    mapped = None
    det = None
    homing_t: float | None = None
    for _ in range(steps):
        t += dt
        if panel_seen and mission.status.phase in (Phase.SEARCH, Phase.TRANSIT):
            mapped = Landmark(mapped_pose)
        if mission.status.phase is Phase.HOMING and homing_t is None:
            homing_t = t
        blind = (
            blind_after_homing_s is not None
            and homing_t is not None
            and t - homing_t >= blind_after_homing_s
            and mission.status.phase is Phase.HOMING
        )
        if mapped is not None and not blind:
            det = detection_from(state, PANEL, t)
        goal = mission.step(MissionInputs(t, state, mapped, det))
        goals.append(goal)
        if goal is None:
            if mission.status.outcome is not None:
                break
            continue
        if isinstance(goal, ForceRequest):
            stop = stall_push_at_m if stall_push_at_m is not None else mission.seated_distance_m
            p, yaw = pose_in_front_of(PANEL, stop)
            state = VehicleState(t, NedPose(p[0], p[1], p[2], 0, 0, yaw), BodyTwist())
        else:
            state = at(goal, t)
        if blind_after_homing_s is not None and mission.status.phase is Phase.RECOVERY:
            blind_after_homing_s = None  # camera back after the recovery
    del cfg
    return goals


def mission_with(**mission_overrides: object) -> DockingMission:
    cfg = load_config(overrides={"mission": mission_overrides}) if mission_overrides else Config()
    m = DockingMission(cfg)
    m.reset(NedPose(13.5, 3.0, 3.2, 0, 0, math.radians(20)))
    return m


def test_no_panel_aborts_after_the_configured_viewpoints() -> None:
    m = mission_with(search={"max_waypoints": 3, "dwell_s": 1.0})
    run(m, 2000, 0.1, panel_seen=False)
    assert m.status.outcome is Outcome.ABORTED_NO_PANEL
    assert m.status.search_waypoints == 3


def test_mapped_panel_leads_to_docked_after_hold() -> None:
    m = mission_with(hold_s=5.0)
    run(m, 5000, 0.1, panel_seen=True)
    assert m.status.outcome is Outcome.DOCKED
    phases = [c.phase for c in m.status.changes]
    for ph in (Phase.APPROACH, Phase.ALIGN, Phase.HOMING, Phase.PREDOCK, Phase.PUSH, Phase.DOCKED):
        assert ph in phases
    assert m.status.recoveries == 0


def test_push_stopped_at_the_rim_is_a_jam_never_docked() -> None:
    """A vehicle stopped 10 cm short of the seated distance is jammed: retries, then aborts."""
    m = mission_with(max_recoveries=2)
    seated = m.seated_distance_m
    run(m, 8000, 0.1, panel_seen=True, stall_push_at_m=seated + 0.10)
    assert m.status.outcome is Outcome.ABORTED_RETRIES
    assert m.status.docked_s is None
    assert m.status.jams == 3


def test_lost_detection_while_homing_returns_to_recovery_then_docks() -> None:
    m = mission_with(hold_s=2.0)
    goals = run(m, 8000, 0.1, panel_seen=True, blind_after_homing_s=3.0)
    phases = [c.phase for c in m.status.changes]
    assert Phase.RECOVERY in phases
    assert m.status.recoveries >= 1
    assert m.status.outcome is Outcome.DOCKED
    assert goals  # ran


def test_the_push_is_the_configured_force_with_depth_and_yaw_held() -> None:
    m = mission_with(hold_s=1.0)
    goals = run(m, 5000, 0.1, panel_seen=True)
    pushes = [g for g in goals if isinstance(g, ForceRequest)]
    assert pushes
    p, yaw = pose_in_front_of(PANEL, m.cfg.mission.predock_distance_m)
    assert pushes[0].x_n == pytest.approx(40.0)
    assert pushes[0].hold_depth_m == pytest.approx(p[2], abs=1e-9)
    assert pushes[0].hold_yaw_rad == pytest.approx(yaw, abs=1e-9)


def test_estimator_that_never_initialises_is_an_estimator_failure() -> None:
    m = mission_with()
    t = 0.0
    while m.status.outcome is None and t < 100:
        t += 0.1
        m.step(MissionInputs(t, None, None, None))
    assert m.status.outcome is Outcome.ESTIMATOR_FAILURE
    assert t == pytest.approx(m.cfg.mission.estimator_init_timeout_s, abs=0.2)


def test_mission_times_out() -> None:
    m = mission_with(timeout_s=20.0)
    state = VehicleState(0.0, NedPose(5.0, 4.0, 2.0))
    t = 0.0
    while m.status.outcome is None and t < 100:
        t += 0.1
        m.step(MissionInputs(t, state, None, None))  # never moves, never sees the panel
    assert m.status.outcome is Outcome.TIMEOUT


def test_search_viewpoints_stay_clear_of_the_tank_walls() -> None:
    """A rough fix 1.2 m from the east wall, 30 deg off: the 25 / 50 deg viewpoints at 3.5 m
    would lie beyond the wall; every viewpoint keeps ``wall_margin_m`` from every wall and the
    moved ones face the rough fix."""
    cfg = Config()
    m = DockingMission(cfg)
    rough = NedPose(14.0, 6.8, 3.0, 0, 0, math.radians(30))
    m.reset(rough)
    margin = cfg.mission.search.wall_margin_m
    n, e = cfg.tank.size_m[:2]
    moved = 0
    for p, heading in m._viewpoints:
        assert margin - 1e-9 <= p[0] <= n - margin + 1e-9
        assert margin - 1e-9 <= p[1] <= e - margin + 1e-9
        bearing = math.atan2(rough.east_m - p[1], rough.north_m - p[0])
        if abs(p[1] - (e - margin)) < 1e-9:
            moved += 1
            assert abs(math.remainder(heading - bearing, 2 * math.pi)) < 1e-9
    assert moved > 0


def test_search_viewpoints_stay_clear_of_the_tank_fixtures() -> None:
    """Realistic seed 7050's rough fix (north 15.76, east 3.06, 26 deg): the wall margin moved
    a viewpoint to 0.3 m from the perturbation thruster, whose duct the hull then struck in
    the yaw sweep. Every viewpoint keeps ``wall_margin_m`` beyond the fixture's radius (and
    from the walls); without the fixture one lies within 0.5 m of it."""
    cfg = Config()
    rough = NedPose(15.765, 3.055, 2.547, 0, 0, 0.4558)
    (fixture,) = cfg.tank.fixtures
    centre = np.array([fixture.north_m, fixture.east_m])
    margin = cfg.mission.search.wall_margin_m
    n, e = cfg.tank.size_m[:2]
    m = DockingMission(cfg)
    m.reset(rough)
    assert len(m._viewpoints) == cfg.mission.search.max_waypoints
    for p, _ in m._viewpoints:
        assert np.linalg.norm(p[:2] - centre) >= fixture.radius_m + margin - 1e-9
        assert margin - 1e-9 <= p[0] <= n - margin + 1e-9
        assert margin - 1e-9 <= p[1] <= e - margin + 1e-9
    bare = DockingMission(
        cfg.model_copy(update={"tank": cfg.tank.model_copy(update={"fixtures": ()})})
    )
    bare.reset(rough)
    assert min(np.linalg.norm(p[:2] - centre) for p, _ in bare._viewpoints) < 0.5


def test_a_fixture_leaving_no_viewpoint_is_refused_by_name() -> None:
    """Fixtures whose keep-outs cover the whole tank leave no search viewpoint: the mission
    refuses to start, naming the settings, instead of searching from inside an obstacle."""
    posts = [
        {"name": f"post {n}", "north_m": n, "east_m": 4.0, "radius_m": 5.0} for n in (3, 8, 13)
    ]
    m = DockingMission(load_config(overrides={"tank": {"fixtures": posts}}))
    with pytest.raises(ValueError, match=r"mission\.search.*tank\.fixtures"):
        m.reset(NedPose(14.0, 4.0, 3.0, 0, 0, 0.0))


def test_docked_hold_holds_the_seated_lateral_position() -> None:
    """While DOCKED the push carries the hold point for the contact hold; a perfect vehicle
    at its seated pose gets its own position back (zero deviation). ``hold_sway: false``
    leaves sway free."""
    m = mission_with(hold_s=2.0)
    goals = run(m, 5000, 0.1, panel_seen=True)
    assert m.status.outcome is Outcome.DOCKED
    held = [g for g in goals if isinstance(g, ForceRequest) and g.hold_position_ne_m is not None]
    assert len(held) >= 10
    p, _ = pose_in_front_of(PANEL, m.seated_distance_m)
    for g in held:
        assert g.hold_position_ne_m == pytest.approx((p[0], p[1]), abs=1e-6)
    m2 = mission_with(hold_s=2.0, hold_sway=False)
    goals2 = run(m2, 5000, 0.1, panel_seen=True)
    assert m2.status.outcome is Outcome.DOCKED
    assert all(g.hold_position_ne_m is None for g in goals2 if isinstance(g, ForceRequest))


def test_los_hands_over_to_the_holonomic_waypoint_at_the_configured_distance() -> None:
    """LOS (eq. 20 ramps its surge to zero at the waypoint) flies the approach only while the
    2 m waypoint is farther than ``mission.los_handover_m``; nearer, the pose controller's
    holonomic waypoint takes over (the align phase)."""
    m = mission_with()
    handover = m.cfg.mission.los_handover_m
    wp_p, wp_yaw = pose_in_front_of(PANEL, m.cfg.mission.approach_distance_m)
    panel = Landmark(PANEL)
    t = 0.0
    m.step(MissionInputs(t, VehicleState(t, NedPose(5.0, 4.0, 3.0)), None, None))
    assert m.status.phase is Phase.TRANSIT
    # mapped; the vehicle 0.3 m farther from the approach waypoint than the handover distance
    t += 0.1
    far = VehicleState(t, NedPose(wp_p[0] - handover - 0.3, wp_p[1], wp_p[2]))
    goal = m.step(MissionInputs(t, far, panel, None))
    assert m.status.phase is Phase.APPROACH
    assert isinstance(goal, LosGoal)
    # 0.3 m nearer than the handover distance: holonomic, facing the panel
    t += 0.1
    near = VehicleState(t, NedPose(wp_p[0] - handover + 0.3, wp_p[1], wp_p[2]))
    goal = m.step(MissionInputs(t, near, panel, None))
    assert m.status.phase is Phase.ALIGN
    assert isinstance(goal, WaypointRequest)
    assert goal.yaw_rad == pytest.approx(wp_yaw)


# the EKF's panel 2 deg and 3 cm (across) off the true one: the compass disturbed near the panel
MAPPED_OFF = NedPose(14.6, 4.03, 3.0, 0.0, 0.0, math.radians(2.0))


def test_the_predock_setpoint_is_placed_from_the_camera() -> None:
    """The mapped panel is 2 deg / 3 cm off the one the camera sees. With the camera reference
    (the default) the pre-docking set-point moves to where the camera's error is zero, so the
    perfect vehicle settles there and pushes: its push holds the true panel's heading (0.01
    deg) from the true pre-docking point (1 mm). With the EKF reference it settles in front of
    the mapped panel, which the camera's 1 deg settle tolerance refuses: no push."""
    m = mission_with(hold_s=1.0)
    assert m.cfg.mission.predock_reference == "camera"
    goals = run(m, 5000, 0.1, panel_seen=True, mapped_pose=MAPPED_OFF)
    assert m.status.outcome is Outcome.DOCKED and m.status.recoveries == 0
    push = next(g for g in goals if isinstance(g, ForceRequest))
    assert math.degrees(push.hold_yaw_rad) == pytest.approx(0.0, abs=0.01)
    k = goals.index(push)
    last_wp = goals[k - 1]
    assert isinstance(last_wp, WaypointRequest)
    p, _ = pose_in_front_of(PANEL, m.cfg.mission.predock_distance_m)
    assert np.allclose([last_wp.north_m, last_wp.east_m, last_wp.down_m], p, atol=1e-3)
    ekf = mission_with(hold_s=1.0, predock_reference="ekf", max_recoveries=0)
    goals = run(ekf, 1500, 0.1, panel_seen=True, mapped_pose=MAPPED_OFF)
    assert not any(isinstance(g, ForceRequest) for g in goals)


def test_a_vehicle_not_settled_at_the_predock_waypoint_recovers_then_aborts() -> None:
    """Held off the camera's tolerances (the EKF reference of the test above), the vehicle goes
    back to the recovery waypoint after ``tolerances.predock_timeout_s`` and homes again, each
    time a recovery; with ``max_recoveries`` 1 the second timeout is ABORTED_RETRIES."""
    m = mission_with(
        predock_reference="ekf", max_recoveries=1, tolerances={"predock_timeout_s": 20.0}
    )
    run(m, 5000, 0.1, panel_seen=True, mapped_pose=MAPPED_OFF)
    ch = m.status.changes
    timeouts = [c for c in ch if "not settled at the pre-docking waypoint within 20 s" in c.reason]
    assert [c.phase for c in timeouts] == [Phase.RECOVERY, Phase.DONE]
    predock = [c.stamp_s for c in ch if c.phase is Phase.PREDOCK]
    assert timeouts[0].stamp_s - predock[0] == pytest.approx(20.0, abs=0.15)
    assert m.status.outcome is Outcome.ABORTED_RETRIES and m.status.recoveries == 2
