"""The rendered camera: geometry consistent with the camera model, an upright unmirrored
target, and water that attenuates colour and contrast with distance and turbidity."""

from __future__ import annotations

import math
import os
from collections.abc import Iterator

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from iauv_toolbox.config import Config, load_config  # noqa: E402
from iauv_toolbox.config.water import WaterOpticsConfig  # noqa: E402
from iauv_toolbox.geometry.camera import (  # noqa: E402
    camera_matrix,
    camera_to_body_rotation,
    project_points,
)
from iauv_toolbox.geometry.layout import panel_frame, pose_in_front  # noqa: E402
from iauv_toolbox.geometry.rotations import rpy_to_matrix  # noqa: E402
from iauv_toolbox.types import NedPose  # noqa: E402
from sim import Simulator  # noqa: E402
from sim.camera import CameraRenderer, ray_length_factor, underwater_image  # noqa: E402
from sim.mjcf_world import resolve_data_file  # noqa: E402

CLEAR = {"sim": {"optics": {"model": "clear", "pixel_noise_std": 0.0}}}


@pytest.fixture(scope="module")
def renderer(sim: Simulator) -> Iterator[CameraRenderer]:
    """One renderer for the module (an OpenGL context costs ~0.3-1 s to make)."""
    with CameraRenderer(sim.model, sim.cfg) as rr:
        yield rr


def _optics(overrides: dict | None = None) -> WaterOpticsConfig:
    return load_config(overrides=overrides).sim.optics


@pytest.fixture()
def r(renderer: CameraRenderer, cfg: Config) -> Iterator[CameraRenderer]:
    """The module renderer with default optics and a fresh seed 0."""
    renderer.set_optics(cfg.sim.optics)
    renderer.reset(np.random.default_rng(0))
    yield renderer
    renderer.set_optics(cfg.sim.optics)


def _pose(cfg: Config, distance_m: float, dy_m: float = 0.0, dyaw_deg: float = 0.0) -> NedPose:
    _, Rp = panel_frame(cfg.panel)
    p, yaw = pose_in_front(cfg.panel, distance_m)
    p = p + dy_m * Rp[:, 1]
    return NedPose(*(float(v) for v in p), 0.0, 0.0, yaw + math.radians(dyaw_deg))


def _target_corners_px(cfg: Config, pose: NedPose) -> np.ndarray:
    """Target corners (TL, TR, BR, BL as seen by a docked vehicle) projected to pixels."""
    p0, Rp = panel_frame(cfg.panel)
    w, h = cfg.panel.target.width_m / 2, cfg.panel.target.height_m / 2
    yz = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
    pts = p0 + (np.column_stack([np.zeros(4), yz]) @ Rp.T)
    R = rpy_to_matrix(*pose.rpy)
    cam = cfg.vehicle.camera
    R_bc = camera_to_body_rotation(np.radians(cam.mount_rpy_deg))
    body = (pts - pose.position) @ R
    opt = (body - np.array(cam.position_m)) @ R_bc
    uv, front = project_points(camera_matrix(cam.hfov_deg, cam.width_px, cam.height_px), opt)
    assert front.all()
    return uv


def _quad_mask(uv: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    # pixel (i, j) covers [j, j+1) x [i, i+1): its centre is at (j + 0.5, i + 0.5)
    pts = np.round((uv - 0.5) * 16).astype(np.int32)
    cv2.fillPoly(m, [pts], 1, lineType=cv2.LINE_8, shift=4)
    return m.astype(bool)


def _target_mask(r: CameraRenderer, sim: Simulator) -> np.ndarray:
    gid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "target")
    return r.render_geom_ids(sim.data) == gid


@pytest.mark.parametrize(
    ("distance_m", "dy_m", "dyaw_deg"), [(2.0, 0.15, 8.0), (0.7, 0.0, 0.0), (0.7, -0.03, -2.0)]
)
def test_target_pixels_match_projected_corners_iou_above_0p9(
    sim: Simulator, r: CameraRenderer, cfg: Config, distance_m: float, dy_m: float, dyaw_deg: float
) -> None:
    """The rendered target region overlaps the quadrilateral its corners project to through
    camera_matrix / camera_to_body_rotation with IoU > 0.9 (2 m off-axis, 0.7 m pre-docking)."""
    pose = _pose(cfg, distance_m, dy_m, dyaw_deg)
    sim.reset(pose)
    seen = _target_mask(r, sim)
    want = _quad_mask(_target_corners_px(cfg, pose), seen.shape)
    iou = (seen & want).sum() / (seen | want).sum()
    assert iou > 0.9, iou
    assert seen.sum() > 5000


def test_tilted_camera_mount_moves_the_image_as_the_model_says_iou_above_0p9(
    sim: Simulator,
) -> None:
    """A camera pitched up 6 deg and yawed 3 deg on its mount: the renderer re-mounts the
    MuJoCo camera from the configuration and the projection still agrees (IoU > 0.9)."""
    c = load_config(overrides={"vehicle": {"camera": {"mount_rpy_deg": [0.0, 6.0, 3.0]}}})
    pose = _pose(c, 1.5)
    sim.reset(pose)
    with CameraRenderer(sim.model, c) as tilted:
        seen = _target_mask(tilted, sim)
    want = _quad_mask(_target_corners_px(c, pose), seen.shape)
    assert (seen & want).sum() / (seen | want).sum() > 0.9


def test_target_is_upright_and_not_mirrored_ncc_above_0p8(
    sim: Simulator, r: CameraRenderer, cfg: Config
) -> None:
    """Rectified with the projected corners, the rendered target correlates with the template
    (NCC > 0.8) and its mirror images do not (NCC < 0.3)."""
    pose = _pose(cfg, 1.2)
    sim.reset(pose)
    r.set_optics(_optics(CLEAR))
    img = r.render(sim.data, 0.0).image
    W, H = 400, 300
    Hm = cv2.getPerspectiveTransform(
        _target_corners_px(cfg, pose).astype(np.float32),
        np.array([[0, 0], [W, 0], [W, H], [0, H]], np.float32),
    )
    rect = cv2.cvtColor(cv2.warpPerspective(img, Hm, (W, H)), cv2.COLOR_RGB2GRAY)
    tpl = cv2.imread(str(resolve_data_file(cfg.panel.target.template_file)), cv2.IMREAD_GRAYSCALE)
    tpl = cv2.resize(tpl, (W, H), interpolation=cv2.INTER_AREA)

    def ncc(a: np.ndarray, b: np.ndarray) -> float:
        a = a[8:-8, 8:-8].astype(float)
        b = b[8:-8, 8:-8].astype(float)
        a, b = a - a.mean(), b - b.mean()
        return float((a * b).sum() / math.sqrt((a * a).sum() * (b * b).sum()))

    assert ncc(rect, tpl) > 0.8
    assert ncc(rect, tpl[:, ::-1]) < 0.3
    assert ncc(rect, tpl[::-1, :]) < 0.3


def test_range_at_image_centre_equals_distance_to_target_within_2mm(
    sim: Simulator, r: CameraRenderer, cfg: Config
) -> None:
    pose = _pose(cfg, 2.0)
    sim.reset(pose)
    rng = r.render_range(sim.data)
    expected = 2.0 - cfg.vehicle.camera.position_m[0]
    assert rng[240, 320] == pytest.approx(expected, abs=0.002)


def test_frame_carries_configured_intrinsics_extrinsics_and_size(
    sim: Simulator, r: CameraRenderer, cfg: Config
) -> None:
    cam = cfg.vehicle.camera
    sim.reset(_pose(cfg, 2.0))
    f = r.render(sim.data, 1.25)
    assert f.image.shape == (cam.height_px, cam.width_px, 3) and f.image.dtype == np.uint8
    assert f.stamp_s == 1.25
    assert np.allclose(f.K, camera_matrix(cam.hfov_deg, cam.width_px, cam.height_px))
    assert np.allclose(f.R_body_camera, camera_to_body_rotation(np.radians(cam.mount_rpy_deg)))
    assert np.allclose(f.t_body_camera_m, cam.position_m)


def _target_stats(
    sim: Simulator, r: CameraRenderer, cfg: Config, distance_m: float, overrides: dict
) -> tuple:
    """(RMS contrast of the target's grey values, mean R / mean G) at ``distance_m``."""
    sim.reset(_pose(cfg, distance_m))
    r.set_optics(_optics(overrides))
    mask = _target_mask(r, sim)
    img = r.render(sim.data, 0.0).image.astype(float)
    mask = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    grey = img.mean(axis=2)[mask]
    return grey.std() / grey.mean(), img[:, :, 0][mask].mean() / img[:, :, 1][mask].mean()


def _water(turbidity: float) -> dict:
    return {"sim": {"optics": {"turbidity": turbidity, "pixel_noise_std": 0.0}}}


def test_turbidity_shortens_visibility_target_contrast_at_4m_halves(
    sim: Simulator, r: CameraRenderer, cfg: Config
) -> None:
    """At 4 m the target's RMS contrast at turbidity 8 is under half of that at turbidity 1,
    and in clean water it is lower at 4 m than at 1 m (haze grows with distance)."""
    c1_4, _ = _target_stats(sim, r, cfg, 4.0, _water(1.0))
    c8_4, _ = _target_stats(sim, r, cfg, 4.0, _water(8.0))
    c1_1, _ = _target_stats(sim, r, cfg, 1.0, _water(1.0))
    assert c8_4 < 0.5 * c1_4
    assert c1_4 < 0.8 * c1_1
    assert load_config(overrides=_water(8.0)).sim.optics.visibility_m() < 0.5 * (
        cfg.sim.optics.visibility_m()
    )


def test_red_fades_faster_than_green_with_distance(
    sim: Simulator, r: CameraRenderer, cfg: Config
) -> None:
    """Red/green ratio of the target drops by > 20 % from 1 m to 4 m (water absorbs red)."""
    _, rg1 = _target_stats(sim, r, cfg, 1.0, _water(1.0))
    _, rg4 = _target_stats(sim, r, cfg, 4.0, _water(1.0))
    assert rg4 < 0.8 * rg1


def test_pixel_noise_std_within_10pct_and_seeded(
    sim: Simulator, r: CameraRenderer, cfg: Config
) -> None:
    """Noisy minus noise-free frame: std = pixel_noise_std (10 %) away from saturation; the
    same seed gives the same frame, another seed another one."""
    sim.reset(_pose(cfg, 2.0))
    r.reset(np.random.default_rng(3))
    fa = r.render(sim.data, 0.0).image
    r.reset(np.random.default_rng(3))
    fb = r.render(sim.data, 0.0).image
    r.reset(np.random.default_rng(4))
    fc = r.render(sim.data, 0.0).image
    assert np.array_equal(fa, fb) and not np.array_equal(fa, fc)
    r.set_optics(_optics({"sim": {"optics": {"pixel_noise_std": 0.0}}}))
    f0 = r.render(sim.data, 0.0).image
    ok = (f0 > 10) & (f0 < 245)
    diff = fa.astype(float)[ok] - f0.astype(float)[ok]
    # rounding to integers adds 1/12 count^2 of variance
    expected = math.sqrt(cfg.sim.optics.pixel_noise_std**2 + 1.0 / 12.0)
    assert diff.std() == pytest.approx(expected, rel=0.1)


def test_water_model_matches_the_equation_in_float64_within_0p01_counts(cfg: Config) -> None:
    """underwater_image (folded float32 OpenCV passes) equals 255 sqrt(J t + B (1 - t)) with
    J = (v / 255)^2, t = exp(-beta r), evaluated in float64, to 0.01 counts."""
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    r_m = rng.uniform(0.05, 30.0, (48, 64)).astype(np.float32)
    o = _optics(_water(4.0))
    t = np.exp(-np.asarray(o.attenuation_rgb_1_m()) * r_m[..., None].astype(float))
    J = (rgb / 255.0) ** 2
    want = 255.0 * np.sqrt(J * t + np.asarray(o.veiling_light_rgb) * (1.0 - t))
    assert np.abs(underwater_image(rgb, r_m, o) - want).max() < 0.01


def test_frame_equals_reference_pipeline_on_the_read_buffers_within_1_count(
    sim: Simulator, r: CameraRenderer, cfg: Config
) -> None:
    """The frame (water on the bottom-up GL buffers, noise from the flipped bank, one final
    flip) equals the plain top-down pipeline on the same buffers to 1 count: same
    orientation, same noise pixels for the seed."""
    sim.reset(_pose(cfg, 1.5, 0.1, 5.0))
    seed, o = 7, cfg.sim.optics
    r.reset(np.random.default_rng(seed))
    img = r.render(sim.data, 0.0).image.astype(float)
    rgb = r._rgb[::-1]
    n, f = o.near_clip_m, o.far_clip_m
    z = (2.0 * f * n / (f - n)) / (2.0 * r._depth[::-1].astype(float) - 1.0 + (f + n) / (f - n))
    ray = ray_length_factor(r.K, r.width_px, r.height_px)
    t = np.exp(-np.asarray(o.attenuation_rgb_1_m()) * (z * ray)[..., None])
    want = 255.0 * np.sqrt((rgb / 255.0) ** 2 * t + np.asarray(o.veiling_light_rgb) * (1.0 - t))
    g = np.random.default_rng(seed)
    bank = g.standard_normal((r.height_px + r._pad, r.width_px + r._pad, 3), dtype=np.float32)
    i, j = g.integers(0, r._pad, size=2)
    want = want + o.pixel_noise_std * bank[i : i + r.height_px, j : j + r.width_px]
    assert np.abs(img - np.clip(np.round(want), 0, 255)).max() <= 1.0


def test_without_antialiasing_mean_change_below_0p5_counts_and_under_3pct_pixels_over_3(
    sim: Simulator, cfg: Config
) -> None:
    """The default (no MSAA, much faster in software OpenGL) against 4x MSAA at the 2 m
    approach point, noise off: mean |difference| < 0.5 counts and fewer than 3 % of the
    pixel channels differ by more than 3 counts (only edges change)."""
    sim.reset(_pose(cfg, 2.0))
    frames = []
    for samples in (0, 4):
        c = load_config(
            overrides={"sim": {"optics": {"antialias_samples": samples, "pixel_noise_std": 0.0}}}
        )
        with CameraRenderer(sim.model, c) as rr:
            frames.append(rr.render(sim.data, 0.0).image.astype(float))
    d = np.abs(frames[0] - frames[1])
    assert d.mean() < 0.5
    assert (d > 3.0).mean() < 0.03
