"""Template building, image reading and the detector on warped (non-rendered) images.

The detector must work on templates it has never seen (users run it on their own targets and
photographs): these tests use a target generated with another seed and shape, seen through a
photo-like warp.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from perception_scenes import make_unseen_template, photo_like, png_header_only

from iauv_toolbox.config import load_config
from iauv_toolbox.geometry.camera import camera_matrix
from iauv_toolbox.perception import PanelDetector, TemplateError, build_template, read_image
from iauv_toolbox.perception import pose as pz
from iauv_toolbox.perception.synthetic import panel_pose_in_camera, water_background

PCFG = load_config().perception
K = camera_matrix(60.0, 800, 600)


@pytest.fixture(scope="module")
def unseen() -> tuple[np.ndarray, PanelDetector]:
    img = make_unseen_template(600, 600, seed=123)
    return img, PanelDetector(PCFG, build_template(img, 0.30, 0.30, PCFG))


def test_featureless_template_is_rejected_with_a_clear_error() -> None:
    """A uniform grey template raises TemplateError saying it is featureless/uniform."""
    with pytest.raises(TemplateError, match="uniform|featureless"):
        build_template(np.full((300, 400, 3), 128, np.uint8), 0.4, 0.3, PCFG)


def test_smooth_gradient_template_is_rejected_as_featureless() -> None:
    """A smooth gradient (no corners) yields too few ORB keypoints: TemplateError."""
    g = np.tile(np.linspace(0, 255, 400), (300, 1)).astype(np.uint8)
    with pytest.raises(TemplateError, match="featureless"):
        build_template(np.dstack([g, g, g]), 0.4, 0.3, PCFG)


def test_template_aspect_must_match_metric_size_within_2_percent() -> None:
    """A 4:3 image declared 1:1 is refused (the metric map would be wrong)."""
    img = make_unseen_template(400, 300, seed=5)
    with pytest.raises(TemplateError, match="aspect"):
        build_template(img, 0.3, 0.3, PCFG)


def test_template_keypoints_lie_on_the_target_in_metres() -> None:
    """Every template keypoint maps inside the 0.30 x 0.30 m target, on the plane x = 0."""
    tpl = build_template(make_unseen_template(600, 600, seed=9), 0.3, 0.3, PCFG)
    P = tpl.points_panel_m
    assert np.all(P[:, 0] == 0.0)
    assert np.all(np.abs(P[:, 1:]) <= 0.15 + 1e-9)
    assert tpl.n_keypoints >= PCFG.template.min_keypoints


@pytest.mark.parametrize("yaw_deg", [-35.0, 0.0, 25.0])
def test_unseen_template_photo_like_view_within_1cm_and_1deg(
    unseen: tuple[np.ndarray, PanelDetector], yaw_deg: float
) -> None:
    """An unseen 0.30 m target 1.2 m away in a blurred, noisy, low-contrast, unevenly lit JPEG
    over clutter: pose within 1 cm and 1 deg."""
    img, det = unseen
    R, t = panel_pose_in_camera(1.2, math.radians(yaw_deg), 0.08, -0.05, math.radians(8))
    photo = photo_like(img, 0.30, K, R, t, (800, 600), seed=int(yaw_deg) + 100)
    res = det.detect_in_camera(photo, K)
    assert res is not None, det.last_debug.reason
    assert np.linalg.norm(res.tvec - t) <= 0.01
    assert pz.rotation_angle_deg(res.R_cam_panel, R) <= 1.0


def test_clutter_without_the_target_gives_no_detection(
    unseen: tuple[np.ndarray, PanelDetector],
) -> None:
    """20 cluttered backgrounds (rectangles, bars, discs) without the target: no detection."""
    _, det = unseen
    rng = np.random.default_rng(4)
    for i in range(20):
        img = water_background(800, 600, rng, clutter=60)
        if i % 2:
            other = make_unseen_template(400, 400, seed=1000 + i)  # a different texture
            img[100:500, 200:600] = other
        assert det.detect_in_camera(img, K) is None, f"false detection on background {i}"


def test_mirrored_target_is_not_detected(unseen: tuple[np.ndarray, PanelDetector]) -> None:
    """The target seen in a mirror (flipped left-right) gives no detection (ORB descriptors
    are not mirror-invariant, and a mirrored homography fails the winding check)."""
    img, det = unseen
    R, t = panel_pose_in_camera(1.0)
    photo = photo_like(img, 0.30, K, R, t, (800, 600), seed=3)
    assert det.detect_in_camera(np.ascontiguousarray(photo[:, ::-1]), K) is None


def test_read_image_refuses_empty_corrupt_and_huge_files(tmp_path: Path) -> None:
    """Empty file, random bytes and a 100000 x 100000 px header each raise TemplateError with
    a message naming the problem (no pixel buffer is allocated for the huge one)."""
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(TemplateError, match="empty"):
        read_image(empty, PCFG.max_image_pixels)
    junk = tmp_path / "junk.jpg"
    junk.write_bytes(np.random.default_rng(0).integers(0, 255, 4000, dtype=np.uint8).tobytes())
    with pytest.raises(TemplateError, match="corrupt|readable"):
        read_image(junk, PCFG.max_image_pixels)
    huge = tmp_path / "huge.png"
    png_header_only(huge, 100_000, 100_000)
    with pytest.raises(TemplateError, match="large|limit"):
        read_image(huge, PCFG.max_image_pixels)


def test_read_image_returns_rgb(tmp_path: Path) -> None:
    """A pure-red PNG written by OpenCV (BGR on disk) reads back as RGB (255, 0, 0)."""
    p = tmp_path / "red.png"
    bgr = np.zeros((20, 30, 3), np.uint8)
    bgr[..., 2] = 255
    cv2.imwrite(str(p), bgr)
    img = read_image(p, PCFG.max_image_pixels)
    assert img.shape == (20, 30, 3) and tuple(img[0, 0]) == (255, 0, 0)


def test_malformed_image_or_intrinsics_raise_value_error(
    unseen: tuple[np.ndarray, PanelDetector],
) -> None:
    """A float image, a NaN in K and a (2, 3) K are refused with ValueError naming the input."""
    _, det = unseen
    with pytest.raises(ValueError, match="uint8"):
        det.detect_in_camera(np.zeros((48, 64, 3)), K)
    Kn = K.copy()
    Kn[0, 2] = np.nan
    with pytest.raises(ValueError, match="K must"):
        det.detect_in_camera(np.zeros((48, 64, 3), np.uint8), Kn)
    with pytest.raises(ValueError, match="K must"):
        det.detect_in_camera(np.zeros((48, 64, 3), np.uint8), K[:2])
