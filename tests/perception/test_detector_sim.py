"""The ORB detector on frames rendered by the MuJoCo simulator (issue items 4-5).

Distances are body centre to target centre (the paper's convention; the camera is 0.2 m
ahead of the centre). Bearing = angle of the viewpoint off the panel normal = the panel's
relative yaw as seen from the vehicle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from perception_scenes import Scene, View, negative_views, sweep_views, views_at_2m

from iauv_toolbox.interfaces.detection import PanelDetection
from iauv_toolbox.perception import PanelDetector

#: a detection off by more than this is false (issue item 5)
FALSE_POS_M, FALSE_ANG_DEG = 0.05, 3.0


def detect_cold(detector: PanelDetector, v: View) -> PanelDetection | None:
    """Single-frame detection: no prior from the previous (unrelated) frame."""
    detector.reset_tracking()
    return detector.detect(v.frame)


@pytest.fixture(scope="module")
def views_2m(scene: Scene) -> list[View]:
    return views_at_2m(scene)


@pytest.fixture(scope="module")
def views_sweep(scene: Scene, cfg) -> list[View]:
    return sweep_views(scene, cfg)


@pytest.fixture(scope="module")
def views_negative(scene: Scene, cfg) -> list[View]:
    return negative_views(scene, cfg)


def test_pose_at_2m_within_2cm_and_1deg(detector: PanelDetector, views_2m: list[View]) -> None:
    """At 2 m over relative yaw -30..30 deg: position error <= 2 cm, orientation <= 1 deg."""
    for v in views_2m:
        det = detect_cold(detector, v)
        assert det is not None, f"{v.label}: not detected ({detector.last_debug.reason})"
        dp, da = v.errors(det)
        assert dp <= 0.02, f"{v.label}: position error {dp * 100:.2f} cm"
        assert da <= 1.0, f"{v.label}: orientation error {da:.2f} deg"


def test_detection_rate_1_to_4m_at_least_95_percent(
    detector: PanelDetector, views_sweep: list[View]
) -> None:
    """Over 24 seeded poses, 1-4 m and +-30 deg with the panel in view, >= 95 % are detected
    (23 of 24), each within the false-detection bounds (5 cm, 3 deg)."""
    hits, bad = 0, []
    for v in views_sweep:
        det = detect_cold(detector, v)
        if det is None:
            continue
        hits += 1
        dp, da = v.errors(det)
        if dp > FALSE_POS_M or da > FALSE_ANG_DEG:
            bad.append(f"{v.label}: {dp * 100:.1f} cm, {da:.1f} deg")
    assert hits >= math.ceil(0.95 * len(views_sweep)), f"{hits}/{len(views_sweep)} detected"
    assert not bad, bad


def test_no_false_detection_without_panel_or_partial_view(
    detector: PanelDetector, views_negative: list[View]
) -> None:
    """54 frames (walls, floor, structure without target, partial views): no detection is off
    by more than 5 cm or 3 deg; frames without the target give no detection at all."""
    false = []
    for v in views_negative:
        det = detect_cold(detector, v)
        if det is None:
            continue
        dp, da = v.errors(det)
        if v.label != "partial" or dp > FALSE_POS_M or da > FALSE_ANG_DEG:
            false.append(f"{v.label}: {dp * 100:.1f} cm, {da:.1f} deg")
    assert not false, false


def test_predock_detection_at_0_7m_within_1cm_and_1deg(
    scene: Scene, detector: PanelDetector
) -> None:
    """At the 0.7 m pre-docking waypoint (and 3 cm / 2 deg off it) the panel is detected to
    1 cm and 1 deg."""
    d = scene.cfg.mission.predock_distance_m
    for kw in ({}, {"lateral_m": 0.03}, {"heading_rad": math.radians(-2.0), "vertical_m": -0.03}):
        v = scene.view(d, **kw, label=f"pre-dock {kw}")
        det = detect_cold(detector, v)
        assert det is not None, f"{v.label}: not detected ({detector.last_debug.reason})"
        dp, da = v.errors(det)
        assert dp <= 0.01 and da <= 1.0, f"{v.label}: {dp * 100:.2f} cm, {da:.2f} deg"


@pytest.mark.parametrize("block", ["position", "orientation"])
def test_covariance_consistent_with_errors(
    detector: PanelDetector, views_sweep: list[View], block: str
) -> None:
    """NEES (3 dof) of position / orientation over the sweep: >= 90 % below the chi^2(3) 99 %
    bound (11.34) and mean between 0.3 and 6 (neither over-confident nor uselessly inflated;
    ideal 3)."""
    sl = slice(0, 3) if block == "position" else slice(3, 6)
    nees = []
    for v in views_sweep:
        det = detect_cold(detector, v)
        if det is None:
            continue
        if block == "position":
            e = det.position_body_m - v.position_body_m
        else:
            e = (det.rpy_body_rad - v.rpy_body_rad + np.pi) % (2 * np.pi) - np.pi
        nees.append(float(e @ np.linalg.solve(det.covariance[sl, sl], e)))
    a = np.array(nees)
    assert np.mean(a < 11.34) >= 0.9, np.round(a, 2)
    assert 0.3 <= a.mean() <= 6.0, np.round(a, 2)


def test_tracking_over_an_approach_agrees_with_single_frames_within_2mm(
    scene: Scene, detector: PanelDetector
) -> None:
    """An approach from 3 m to 0.7 m at 10 Hz (0.25 m per frame): every frame is detected with
    the previous detection as prior (no fallback to the full search); its position agrees with
    the single-frame detection within 2 mm, and its orientation error against the truth is
    at most 0.1 deg above the single-frame one (tracking costs no accuracy).

    Orientation is compared through the truth because the two are different estimates (the
    prior finds more inliers): on the 0.32 m target their yaw differs by up to 0.15 deg at
    2.5 m (the tracked one being the closer to the truth), within either's noise."""
    import dataclasses

    detector.reset_tracking()
    fallbacks, hits = detector.tracking_fallbacks, detector.tracked_detections
    views = [
        scene.view(float(d), math.radians(8.0), vertical_m=0.03, label=f"{d:.2f} m")
        for d in np.arange(3.0, 0.69, -0.25)
    ]
    tracked = []
    for i, v in enumerate(views):
        tracked.append(detector.detect(dataclasses.replace(v.frame, stamp_s=0.1 * i)))
    assert detector.tracking_fallbacks == fallbacks
    assert detector.tracked_detections - hits == len(views) - 1
    for v, t in zip(views, tracked, strict=True):
        assert t is not None, v.label
        c = detect_cold(detector, v)
        assert c is not None, v.label
        assert np.linalg.norm(t.position_body_m - c.position_body_m) <= 0.002, v.label
        assert v.errors(t)[1] <= v.errors(c)[1] + 0.1, v.label
