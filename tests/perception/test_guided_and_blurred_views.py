"""The detector's second looks after a weak first match: the motion-blurred template views
and guided matching (:mod:`iauv_toolbox.perception.guided`)."""

from __future__ import annotations

import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.geometry.camera import camera_matrix
from iauv_toolbox.perception import PanelDetector
from iauv_toolbox.perception.features import image_features
from iauv_toolbox.perception.guided import guided_matches
from iauv_toolbox.perception.homography import target_quad_px
from iauv_toolbox.perception.scenes import SceneConditions, target_scene
from iauv_toolbox.perception.synthetic import (
    pixel_to_panel_matrix,
    template_to_image_homography,
)
from iauv_toolbox.perception.template import (
    make_orb,
    read_image,
    resolve_template_path,
    to_gray,
    with_blurred_views,
)
from iauv_toolbox.perception.tracking import quad_width_px, scales_near


@pytest.fixture(scope="module")
def cfg() -> Config:
    """The detector with its recovery stages for hard scenes on (``perception.blur_views`` and
    ``perception.guided``, off by default)."""
    return load_config(
        overrides={"perception": {"blur_views": {"enabled": True}, "guided": {"enabled": True}}}
    )


def _scene(cfg: Config, blur_px: float, seed: int):
    cam, t = cfg.vehicle.camera, cfg.panel.target
    size = (cam.width_px, cam.height_px)
    K = camera_matrix(cam.hfov_deg, *size)
    tpl = read_image(resolve_template_path(t.template_file), cfg.perception.max_image_pixels)
    cond = SceneConditions(range_m=2.0, yaw_deg=10.0, blur_px=blur_px, blur_angle_rad=0.7)
    return target_scene(tpl, t.width_m, t.height_m, K, size, cond, np.random.default_rng(seed))


def test_blurred_views_keep_the_sharp_features_first_and_share_their_geometry(
    cfg: Config,
) -> None:
    """The template with 4 blurred views holds the sharp template's features unchanged first,
    then more features on the same scales, every one of them on the target (within its
    metric outline)."""
    det = PanelDetector.from_config(cfg)
    tpl = det.template
    both = with_blurred_views(tpl, cfg.perception, 9.0, 4)
    n = tpl.n_keypoints
    assert both.n_keypoints > 2 * n
    assert np.array_equal(both.descriptors[:n], tpl.descriptors)
    assert np.array_equal(both.points_panel_m[:n], tpl.points_panel_m)
    assert set(np.unique(both.scale_index)) == set(np.unique(tpl.scale_index))
    half = np.array([tpl.width_m, tpl.height_m]) / 2
    assert np.all(np.abs(both.points_panel_m[:, 1:]) <= half + 1e-9)
    assert np.all(both.points_panel_m[:, 0] == 0.0)


def test_guided_matches_from_the_true_homography_are_mostly_right(cfg: Config) -> None:
    """On a 9 px motion-blurred view at 2 m, guided matching from the true homography (8 px
    gate, Hamming <= 48, template scales near the target's size) pairs keypoints of which at
    least 200, and at least 60 %, lie within 3 px (the RANSAC threshold) of where the true
    homography puts their template point (the rest are near look-alikes inside the gate; a
    robust fit needs only ``min_inlier_ratio`` = 15 %)."""
    sc = _scene(cfg, 9.0, 3)
    p = cfg.perception
    det = PanelDetector.from_config(cfg)
    tpl = with_blurred_views(det.template, p, p.blur_views.length_px, p.blur_views.directions)
    uv, desc = image_features(to_gray(sc.image), make_orb(p, p.orb.image_features, 3))
    assert desc is not None
    H_px = template_to_image_homography(
        sc.K, sc.R_cam_panel, sc.t_cam_panel_m, tpl.gray.shape, tpl.width_m, tpl.height_m
    )
    # panel (y, z) [m] -> template pixel -> image pixel
    A = pixel_to_panel_matrix(tpl.gray.shape[1], tpl.gray.shape[0], tpl.width_m, tpl.height_m)
    H = H_px @ np.linalg.inv(A)
    width_px = quad_width_px(target_quad_px(H, tpl))
    scales = scales_near(tpl.widths_px, width_px, p.guided.scale_window)
    subset = np.flatnonzero(np.isin(tpl.scale_index, scales)).astype(np.int64)
    fm = guided_matches(H, uv, desc, tpl, subset, p.guided.radius_px, p.guided.max_distance)
    assert fm.n_matches >= 20
    yz1 = np.column_stack([fm.points_panel_m[:, 1:], np.ones(fm.n_matches)])
    q = (H @ yz1.T).T
    err = np.linalg.norm(q[:, :2] / q[:, 2:] - fm.uv_px, axis=1)
    assert np.sum(err <= 3.0) >= 200, np.sort(err)
    assert np.mean(err <= 3.0) >= 0.6, np.sort(err)
