"""How the mission decides DOCKED: every probe tip at its stop throughout the settle window, and
the report says whether a fresh camera measurement or only the EKF decided it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.geometry.rotations import rot_z
from iauv_toolbox.interfaces.detection import PanelDetection
from iauv_toolbox.mission.docking import DockingMission, MissionInputs, pose_in_front_of
from iauv_toolbox.mission.outcomes import Phase
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState

PANEL = NedPose(14.6, 4.0, 3.0, 0.0, 0.0, 0.0)
DT = 0.05


class Landmark:
    def __init__(self, pose: NedPose) -> None:
        self.pose = pose


def _pushing(mission: DockingMission) -> None:
    mission.reset(PANEL)
    mission._enter(Phase.PUSH, 0.0, "test: pushing")  # the state under test


def _seated_state(mission: DockingMission, t: float, yaw_rad: float = 0.0) -> VehicleState:
    p, _ = pose_in_front_of(PANEL, mission.seated_distance_m)
    return VehicleState(t, NedPose(p[0], p[1], p[2], 0.0, 0.0, yaw_rad))


def _detection(state: VehicleState, t: float) -> PanelDetection:
    R = rot_z(state.pose.yaw_rad)
    rel = R.T @ (PANEL.position - state.pose.position)
    return PanelDetection(
        t, "panel", rel, np.array([0.0, 0.0, -state.pose.yaw_rad]), np.eye(6) * 1e-6, 100, 0.5
    )


def _push_until_decided(m: DockingMission, state_at, detect, t_max_s: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    """Step the pushing mission with ``state_at(t)`` and ``detect(state, t)`` (None = no
    detection) every ``DT`` until it leaves PUSH or ``t_max_s`` passes."""
    t = 0.0
    while m.status.phase is Phase.PUSH and t < t_max_s:
        t += DT
        s = state_at(t)
        m.step(MissionInputs(t, s, Landmark(PANEL), detect(s, t)))


def test_docked_from_the_ekf_alone_is_reported_as_such() -> None:
    """No fresh detection: the mission may still decide from the EKF's vehicle and panel
    estimates, and then says so (``docked_source == "ekf"``)."""
    m = DockingMission(load_config(None))
    _pushing(m)
    t = 0.0
    while m.status.phase is Phase.PUSH and t < 10.0:
        t += DT
        m.step(MissionInputs(t, _seated_state(m, t), Landmark(PANEL), None))
    assert m.status.phase is Phase.DOCKED
    assert m.status.docked_source == "ekf"
    assert "from ekf" in m.status.changes[-1].reason


def test_docked_from_fresh_detections_is_reported_as_camera() -> None:
    m = DockingMission(load_config(None))
    _pushing(m)
    t = 0.0
    while m.status.phase is Phase.PUSH and t < 10.0:
        t += DT
        s = _seated_state(m, t)
        m.step(MissionInputs(t, s, Landmark(PANEL), _detection(s, t)))
    assert m.status.phase is Phase.DOCKED and m.status.docked_source == "camera"


def test_a_probe_backing_out_at_the_end_of_the_window_blocks_docked() -> None:
    """Seed 4244's failure: the window's mean tip shortfall is small while the latest
    measurements show a side probe 1.2 cm short (the vehicle yawed about the seated centre by
    atan(1.2 cm / the side tip's lateral offset)). DOCKED must wait: the tip moved by 1.2 cm
    within the window, more than ``tip_motion_tol_m``."""
    cfg = load_config(None)
    m = DockingMission(cfg)
    tol = cfg.mission.dock_detection.tip_shortfall_tol_m
    side_y = max(abs(pr.tip_m[1]) for pr in cfg.vehicle.probes)
    yaw_short = math.atan2(0.012, side_y)  # yaw that puts a side tip 1.2 cm short
    _pushing(m)
    t = 0.0
    settle = cfg.mission.dock_detection.settle_s
    # 1.8 s seated, then 0.2 s with one side probe 1.2 cm out: mean shortfall < tol
    while t < settle - 0.2:
        t += DT
        s = _seated_state(m, t)
        m.step(MissionInputs(t, s, Landmark(PANEL), _detection(s, t)))
    assert 0.2 / settle * 0.012 < tol  # the mean over the window would have passed
    assert 0.012 > cfg.mission.dock_detection.tip_motion_tol_m
    for _ in range(int(round(0.25 / DT))):
        t += DT
        s = _seated_state(m, t, yaw_rad=yaw_short)
        m.step(MissionInputs(t, s, Landmark(PANEL), _detection(s, t)))
        assert m.status.phase is Phase.PUSH, f"declared DOCKED at {t:.2f} s with a probe out"


def test_a_camera_mounted_off_in_pitch_does_not_hide_a_seated_probe() -> None:
    """A camera pitched 1 deg off its calibration (the hard profile's extrinsic error) measures
    the panel pitched by 1 deg: placed with that pitch, the bottom tip (0.65 m below the side
    ones) would read 1.1 cm off its stop on a seated vehicle. The tips are placed with the
    AHRS's gravity-referenced roll and pitch (the panel stands level), so a seated vehicle is
    DOCKED from the camera."""
    m = DockingMission(load_config(None))
    _pushing(m)
    t = 0.0
    while m.status.phase is Phase.PUSH and t < 10.0:
        t += DT
        s = _seated_state(m, t)
        det = _detection(s, t)
        det = dataclasses.replace(
            det, rpy_body_rad=det.rpy_body_rad + np.array([0.0, math.radians(1.0), 0.0])
        )
        m.step(MissionInputs(t, s, Landmark(PANEL), det))
    assert m.status.phase is Phase.DOCKED and m.status.docked_source == "camera"


@pytest.mark.parametrize(
    ("drift_m_s", "docked"), [(0.0, True), (0.015, False)], ids=["still", "sliding"]
)
def test_at_rest_is_judged_from_the_mean_velocity_not_the_mean_speed(
    drift_m_s: float, docked: bool
) -> None:
    """1 cm/s of zero-mean noise per axis on the DVL-driven velocity of a still vehicle makes
    its mean speed about 1.6 cm/s, which once kept a seated vehicle from ever being at rest
    (hard profile, seed 1: three pushes seated for 10 s, all called jams). The mean velocity
    is unbiased: a still vehicle is at rest, one sliding at 1.5 cm/s is not."""
    m = DockingMission(load_config(None))
    rng = np.random.default_rng(7)
    _pushing(m)
    t = 0.0
    while m.status.phase is Phase.PUSH and t < 10.0:
        t += DT
        u, v, w = rng.normal(0.0, 0.01, 3) + np.array([drift_m_s, 0.0, 0.0])
        s = _seated_state(m, t)
        s = VehicleState(t, s.pose, BodyTwist(u, v, w, 0.0, 0.0, 0.0))
        m.step(MissionInputs(t, s, Landmark(PANEL), _detection(s, t)))
    assert (m.status.phase is Phase.DOCKED) is docked


@pytest.mark.parametrize("seed", [4244])
def test_seed_4244_is_never_declared_docked_with_a_probe_short(seed: int) -> None:
    """The trial that once reported ``false_docked`` (a probe 1.2 cm from its back stop when
    DOCKED was declared): rendered camera and ORB in the loop, hold shortened to 5 s."""
    from sim.trial import TrialOptions, run_trial

    cfg = load_config(None, overrides={"mission": {"hold_s": 5.0}})
    r = run_trial(cfg, TrialOptions(seed=seed, perturbation=False))
    assert r["outcome"] == "DOCKED"
    assert r["seated_at_declare"] is True
    assert not r["false_docked"]
    assert r["docked_source"] == "camera"
    assert r["stopped_by"] == "mission"
    assert r["provenance"]["config_sha256"] and r["profile"] == "nominal"


def _push_request(m: DockingMission, t: float, s: VehicleState, fresh: bool = True):  # type: ignore[no-untyped-def]
    return m.step(MissionInputs(t, s, Landmark(PANEL), _detection(s, t) if fresh else None))


def test_once_engaged_the_push_holds_depth_and_yaw_where_the_funnels_put_the_vehicle() -> None:
    """Far from the funnels the push holds the pre-docking depth and yaw; within
    ``compliant_within_m`` of the seated range it holds the vehicle's own (estimated) depth and
    yaw, so a set-point off the funnels' axis by the calibration errors (here 0.5 deg and 1 cm)
    no longer drives the heading and depth loops against the back stops."""
    cfg = load_config(None)
    m = DockingMission(cfg)
    _pushing(m)
    # pre-docking set-points biased by the calibration
    m._push_depth, m._push_yaw = PANEL.down_m + 0.01, math.radians(0.5)
    within = cfg.mission.dock_detection.compliant_within_m
    p, _ = pose_in_front_of(PANEL, m.seated_distance_m + within + 0.05)  # probes in the mouths
    far = VehicleState(0.05, NedPose(p[0], p[1], p[2] - 0.004, 0.0, 0.0, math.radians(0.3)))
    req = _push_request(m, 0.05, far)
    assert req.hold_depth_m == pytest.approx(PANEL.down_m + 0.01, abs=1e-12)
    assert req.hold_yaw_rad == pytest.approx(math.radians(0.5), abs=1e-12)
    assert req.compliant_yaw is False  # the heading loop keeps the probes on the mouths
    # engaged: 1 cm from the seated range, the funnels have turned the vehicle to 0.1 deg
    p, _ = pose_in_front_of(PANEL, m.seated_distance_m + 0.01)
    near = VehicleState(0.10, NedPose(p[0], p[1], p[2] + 0.002, 0.0, 0.0, math.radians(0.1)))
    req = _push_request(m, 0.10, near)
    assert req.hold_depth_m == pytest.approx(near.pose.down_m, abs=1e-12)
    assert req.hold_yaw_rad == pytest.approx(near.pose.yaw_rad, abs=1e-12)
    assert req.compliant_yaw is True  # yaw only damped: the funnels set the heading
    # latched for the rest of the push: a probe levered back out keeps following, no snap back
    back = VehicleState(0.15, NedPose(*far.pose.position, 0.0, 0.0, math.radians(-0.2)))
    req = _push_request(m, 0.15, back, fresh=False)
    assert req.hold_yaw_rad == pytest.approx(math.radians(-0.2), abs=1e-12)
    assert req.compliant_yaw is True


@pytest.mark.parametrize("seed", [5036, 5018, 5043])
def test_hard_seeds_are_declared_docked_only_with_every_probe_seated(seed: int) -> None:
    """Hard profile, perturbed, rendered camera and ORB in the loop, hold 5 s. Each seed was
    a failure of the 100-trial campaign:

    - 5036: with the heading held through the engaged push (the yaw-rate integral holding
      the heading of engagement) the port probe rested 15 mm short against its bore wall and
      DOCKED was declared falsely (the camera's 0.8 deg extrinsic yaw error hides 0.9 deg);
    - 5018: with that integral zeroed instead, the moment it held against a 76 % starboard
      surge thruster under the push was gone, the vehicle turned and a side probe stayed 1 cm
      short: DOCKED falsely. Held at its value of engagement, it seats;
    - 5043: the push dropped the sway force that held the perturbation thruster's jet, which
      moved the vehicle 3 cm sideways onto the funnel rims: four jams, ABORTED_RETRIES.
    """
    from sim.trial import TrialOptions, run_trial

    cfg = load_config(None, overrides={"mission": {"hold_s": 5.0}})
    r = run_trial(cfg, TrialOptions(seed=seed, perturbation=True, profile="hard"))
    assert r["outcome"] == "DOCKED"
    assert r["seated_at_declare"] is True and r["seated_fraction_while_holding"] == 1.0
    assert not r["false_docked"]
    assert r["hold_worst_retraction_m"] < 0.01  # the seat tolerance


def test_compliance_can_be_switched_off() -> None:
    cfg = load_config(overrides={"mission": {"dock_detection": {"compliant_within_m": 0.0}}})
    m = DockingMission(cfg)
    _pushing(m)
    m._push_depth, m._push_yaw = PANEL.down_m, math.radians(0.5)
    p, _ = pose_in_front_of(PANEL, m.seated_distance_m + 0.01)
    s = VehicleState(0.05, NedPose(p[0], p[1], p[2], 0.0, 0.0, 0.0))
    req = _push_request(m, 0.05, s)
    assert req.hold_yaw_rad == pytest.approx(math.radians(0.5), abs=1e-12)


def _detection_off(state: VehicleState, t: float, dx_m: float) -> PanelDetection:
    """A detection whose camera calibration puts the panel ``dx_m`` farther along the docking
    axis than it is (a constant offset, as a camera mounted a few mm off or a focal length 1 %
    off gives)."""
    det = _detection(state, t)
    return dataclasses.replace(det, position_body_m=det.position_body_m + np.array([dx_m, 0, 0]))


def test_a_constant_calibration_offset_of_the_tips_does_not_block_docked() -> None:
    """Realistic profile, 5 of 12 trials: seated vehicles whose camera placed every tip 6-10 mm
    short, push after push (a calibration offset), were called jammed against a 6 mm limit.
    Constant offsets inside the bore (here 9 mm) are seated; the tips do not move."""
    m = DockingMission(load_config(None))
    _pushing(m)
    _push_until_decided(m, lambda t: _seated_state(m, t), lambda s, t: _detection_off(s, t, 0.009))
    assert m.status.phase is Phase.DOCKED and m.status.docked_source == "camera"


def test_a_probe_held_on_a_funnel_rim_is_not_docked() -> None:
    """The bottom probe held on its funnel's rim, the vehicle pitched about the side tips so
    that tip is 8 cm short (the AHRS's pitch), everything still: never DOCKED, a jam."""
    cfg = load_config(None)
    m = DockingMission(cfg)
    bottom = max(cfg.vehicle.probes, key=lambda pr: pr.tip_m[2])
    side_z = min(pr.tip_m[2] for pr in cfg.vehicle.probes)
    pitch = math.atan2(0.08, bottom.tip_m[2] - side_z)  # nose-up: the bottom tip held back
    _pushing(m)

    def pitched(t: float) -> VehicleState:
        return VehicleState(t, NedPose(*_seated_state(m, t).pose.position, 0.0, pitch, 0.0))

    _push_until_decided(m, pitched, _detection, t_max_s=20.0)
    assert m.status.phase is not Phase.DOCKED
    assert m.status.jams >= 1


@pytest.mark.parametrize(("pitch_deg", "docked"), [(0.2, True), (-1.0, False)])
def test_a_bottom_probe_held_short_by_the_trim_is_seen_in_the_ahrs_pitch(
    pitch_deg: float, docked: bool
) -> None:
    """Hard profile, seed 3001: trimmed nose-down by its centre of buoyancy, the vehicle rested
    with its bottom probe 11-15 mm short (pitch -0.8 to -1.1 deg) and the camera's tips, off by
    their calibration, read it inside the bore: declared DOCKED, false. Pitch from the AHRS puts
    the bottom tip 0.65 m x sin(1 deg) = 11 mm behind the side ones: not DOCKED; 0.2 deg
    (2.3 mm) is seated."""
    cfg = load_config(None)
    m = DockingMission(cfg)
    _pushing(m)
    pitch = math.radians(pitch_deg)

    def pitched(t: float) -> VehicleState:
        return VehicleState(t, NedPose(*_seated_state(m, t).pose.position, 0.0, pitch, 0.0))

    _push_until_decided(m, pitched, _detection)
    assert (m.status.phase is Phase.DOCKED) is docked
    spread = m.attitude_tip_spread_m(0.0, pitch)
    assert (spread <= cfg.mission.dock_detection.tip_attitude_tol_m) is docked
