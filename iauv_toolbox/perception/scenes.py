"""Synthetic underwater scenes with a known truth, for testing and benchmarking the detector.

``target_scene`` renders the target at a known pose over a textured seabed with the things
that make detection hard in the field, each optional and sized by :class:`SceneConditions`:

* occlusion: a manipulator-arm-like bar with a gripper end in front of the target, hiding a
  chosen fraction (a quarter) of its area;
* motion blur: a linear kernel of a given length in any direction;
* turbidity: contrast loss toward the water colour, ``I = J t + B (1 - t)`` with
  transmission ``t = exp(-c r)`` over the range ``r`` (Jaffe-McGlamery's direct term plus
  backscatter), a backscatter glow toward the light, and sensor noise;
* oblique views: the panel turned about its vertical (yaw) and horizontal (pitch) axes;
* uneven lighting: a spotlight gradient and vignetting.

``negative_scene`` renders the same seabed holding *other* printed pictures (procedural
collages of shapes and words, smooth "landscape" images, stripes and checkers, and
matplotlib's sample photograph when it is installed) but not the target: the detector must
report nothing there.

All pixels are RGB uint8; the camera is a pinhole ``K`` without distortion, so the pose a
scene is made with is the ground truth of its image. Every random draw comes from the
``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .blur import motion_blur_kernel
from .synthetic import panel_pose_in_camera, template_to_image_homography, warp_template

FloatArray = NDArray[np.float64]
UInt8Image = NDArray[np.uint8]

#: water colour (RGB, 0..255) toward which turbid water pulls every pixel: blue-green
WATER_RGB = (40.0, 110.0, 120.0)

#: words printed on the negative scenes' collages (none of the target's own words)
_OTHER_WORDS = ("SEABED", "ROV 7", "PIPE", "NORTH", "DANGER", "FLOW", "ZONE 3", "CABLE", "KEEP")


@dataclass(frozen=True)
class SceneConditions:
    """What one synthetic scene shows (the target's pose and the degradations).

    Attributes
    ----------
    range_m : camera-to-target-centre distance [m].
    yaw_deg, pitch_deg : turn of the panel about its vertical / horizontal axis away from
        facing the camera [deg] (an oblique view).
    lateral_m, vertical_m : offset of the target centre from the optical axis [m].
    occluded_fraction : fraction of the target's area hidden by the arm [-] (0: none).
    blur_px : length of the linear motion-blur kernel [px] (0: none).
    blur_angle_rad : direction of the motion blur in the image [rad].
    turbidity_per_m : attenuation coefficient c of the water [1/m] (0: clear).
    lighting : spotlight gradient and vignetting.
    noise_sigma : additive Gaussian sensor noise [grey levels].
    """

    range_m: float
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    lateral_m: float = 0.0
    vertical_m: float = 0.0
    occluded_fraction: float = 0.0
    blur_px: float = 0.0
    blur_angle_rad: float = 0.0
    turbidity_per_m: float = 0.0
    lighting: bool = False
    noise_sigma: float = 2.0


@dataclass(frozen=True)
class SyntheticScene:
    """A rendered scene and its truth (``R_cam_panel``/``t_cam_panel_m`` ``None``: no target)."""

    image: UInt8Image
    K: FloatArray
    R_cam_panel: FloatArray | None
    t_cam_panel_m: FloatArray | None
    conditions: SceneConditions | None
    label: str = ""


# -- textures ----------------------------------------------------------------------------


def fractal_noise(
    width_px: int, height_px: int, rng: np.random.Generator, octaves: int = 6
) -> FloatArray:
    """Smooth multi-scale noise in [0, 1] (sum of upsampled random grids, 1/f amplitudes)."""
    out = np.zeros((height_px, width_px), np.float64)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        n = 2 ** (o + 2)
        grid = rng.random((max(2, n * height_px // width_px), n)).astype(np.float32)
        out += amp * cv2.resize(grid, (width_px, height_px), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= 0.55
    out /= total
    lo, hi = float(out.min()), float(out.max())
    return (out - lo) / max(hi - lo, 1e-9)


def seabed_texture(width_px: int, height_px: int, rng: np.random.Generator) -> UInt8Image:
    """A textured seabed: sand (fractal noise and ripples) with scattered shaded rocks."""
    n = fractal_noise(width_px, height_px, rng)
    yy, xx = np.mgrid[0:height_px, 0:width_px].astype(np.float64)
    a = rng.uniform(0, math.pi)
    period = rng.uniform(12.0, 40.0)
    ripples = 0.5 + 0.5 * np.sin(2 * math.pi * (xx * math.cos(a) + yy * math.sin(a)) / period)
    grain = rng.random((height_px, width_px))
    lum = 0.55 * n + 0.25 * ripples * rng.uniform(0.2, 1.0) + 0.2 * grain
    sand = np.array([rng.uniform(150, 200), rng.uniform(140, 180), rng.uniform(100, 140)])
    img = (0.5 + 0.6 * (lum[..., None] - 0.5)) * sand[None, None, :]
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(6, 25))):  # rocks: dark shaded ellipses with a lit edge
        c = (int(rng.integers(0, width_px)), int(rng.integers(0, height_px)))
        ax = (int(rng.integers(6, 50)), int(rng.integers(5, 35)))
        ang = float(rng.uniform(0, 180))
        col = tuple(float(v) for v in rng.uniform(40, 120) * np.array([1.0, 0.95, 0.85]))
        cv2.ellipse(img, c, ax, ang, 0, 360, col, -1, cv2.LINE_AA)
        hl = tuple(min(255.0, 1.6 * v) for v in col)
        cv2.ellipse(img, c, ax, ang, 200, 290, hl, 2, cv2.LINE_AA)
    return img


def _collage(rng: np.random.Generator, w: int = 480, h: int = 360) -> UInt8Image:
    """A printed-poster-like collage of blocks, discs, bars and words (not the target)."""
    img = np.full((h, w, 3), int(rng.integers(180, 250)), np.uint8)
    for _ in range(int(rng.integers(10, 30))):
        col = tuple(int(v) for v in rng.integers(0, 255, 3))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        kind = rng.integers(0, 3)
        if kind == 0:
            cv2.rectangle(
                img,
                (x, y),
                (x + int(rng.integers(20, 150)), y + int(rng.integers(20, 120))),
                col,
                -1,
            )
        elif kind == 1:
            cv2.circle(img, (x, y), int(rng.integers(6, 50)), col, -1)
        else:
            q = (x + int(rng.integers(-120, 120)), y + int(rng.integers(-120, 120)))
            cv2.line(img, (x, y), q, col, int(rng.integers(2, 12)))
    for _ in range(int(rng.integers(3, 12))):
        word = _OTHER_WORDS[int(rng.integers(0, len(_OTHER_WORDS)))]
        col = tuple(int(v) for v in rng.integers(0, 200, 3))
        org = (int(rng.integers(0, w - 60)), int(rng.integers(20, h)))
        cv2.putText(
            img,
            word,
            org,
            int(rng.integers(0, 8)),
            float(rng.uniform(0.5, 2.0)),
            col,
            int(rng.integers(1, 4)),
        )
    return img


def _landscape(rng: np.random.Generator, w: int = 480, h: int = 360) -> UInt8Image:
    """A smooth natural-looking picture: fractal colour fields with a horizon."""
    chans = [fractal_noise(w, h, rng) for _ in range(3)]
    img = np.stack(chans, axis=-1) * 255.0
    horizon = int(rng.integers(h // 4, 3 * h // 4))
    img[:horizon] = 0.5 * img[:horizon] + 0.5 * np.array([120.0, 170.0, 230.0])
    return np.clip(img, 0, 255).astype(np.uint8)


def _stripes(rng: np.random.Generator, w: int = 480, h: int = 360) -> UInt8Image:
    """Stripes or a checkerboard (signage, calibration boards)."""
    yy, xx = np.mgrid[0:h, 0:w]
    p = int(rng.integers(12, 60))
    if rng.random() < 0.5:
        m = ((xx // p + yy // p) % 2).astype(np.float64)
    else:
        a = rng.uniform(0, math.pi)
        m = ((xx * math.cos(a) + yy * math.sin(a)) // p % 2).astype(np.float64)
    c0, c1 = rng.integers(0, 255, 3), rng.integers(0, 255, 3)
    img = m[..., None] * c0[None, None, :] + (1 - m[..., None]) * c1[None, None, :]
    return img.astype(np.uint8)


@lru_cache(maxsize=1)
def _sample_photo() -> UInt8Image | None:
    """matplotlib's sample photograph (a public-domain portrait), RGB, or ``None``."""
    try:
        from matplotlib import cbook

        path = cbook.get_sample_data("grace_hopper.jpg", asfileobj=False)
    except Exception:  # noqa: BLE001 - an optional picture: any failure means "not there"
        return None
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return None if img is None else np.ascontiguousarray(img[:, :, ::-1])


def other_picture(rng: np.random.Generator) -> UInt8Image:
    """A printed picture that is not the target (collage, landscape, stripes or a photo)."""
    kind = int(rng.integers(0, 4))
    if kind == 3:
        photo = _sample_photo()
        if photo is not None:
            return photo
        kind = 0
    return (_collage, _landscape, _stripes)[kind](rng)


# -- degradations --------------------------------------------------------------------------


def lighting_gain(width_px: int, height_px: int, rng: np.random.Generator) -> FloatArray:
    """(H, W) illumination gain: an off-centre spotlight and cos^4-like vignetting."""
    yy, xx = np.mgrid[0:height_px, 0:width_px].astype(np.float64)
    cx, cy = rng.uniform(0.1, 0.9) * width_px, rng.uniform(0.1, 0.9) * height_px
    sigma = rng.uniform(0.25, 0.6) * width_px
    spot = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sigma**2))
    rx, ry = (xx - width_px / 2) / (width_px / 2), (yy - height_px / 2) / (height_px / 2)
    vignette = 1.0 / (1.0 + 0.35 * (rx**2 + ry**2)) ** 2
    return (0.3 + 1.0 * spot) * vignette


def water(
    image: FloatArray,
    range_m: float,
    turbidity_per_m: float,
    rng: np.random.Generator,
    water_rgb: tuple[float, float, float] = WATER_RGB,
) -> FloatArray:
    """Turbid water: ``I = J t + B (1 - t)``, ``t = exp(-c r)``, with a backscatter glow.

    The backscatter ``B`` is the water colour brightened toward a random side (the light)."""
    h, w = image.shape[:2]
    t = math.exp(-turbidity_per_m * range_m)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    a = rng.uniform(0, 2 * math.pi)
    glow = 0.5 + 0.5 * ((xx / w - 0.5) * math.cos(a) + (yy / h - 0.5) * math.sin(a))
    B = np.asarray(water_rgb)[None, None, :] * (0.8 + 0.5 * glow[..., None])
    return np.asarray(image * t + B * (1.0 - t), dtype=np.float64)


def _arm_mask(
    quad_px: FloatArray, size: tuple[int, int], fraction: float, rng: np.random.Generator
) -> NDArray[np.uint8]:
    """Mask (255 = arm) of a bar from outside the image over the target, with a gripper end,
    whose width is chosen so that it hides ``fraction`` of the target's area."""
    w, h = size
    quad_mask = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(quad_mask, np.round(quad_px * 16).astype(np.int32), 255, cv2.LINE_8, 4)
    area = float(np.count_nonzero(quad_mask))
    centre = quad_px.mean(axis=0)
    span = float(np.max(np.linalg.norm(quad_px - centre, axis=1)))
    ang = rng.uniform(0, 2 * math.pi)
    u = np.array([math.cos(ang), math.sin(ang)])  # the arm comes from direction u
    nrm = np.array([-u[1], u[0]])
    # the arm's axis passes off the centre so it hides an edge/corner region, its tip inside
    off = rng.uniform(-0.4, 0.4) * span
    tip = centre + nrm * off + u * rng.uniform(-0.3, 0.1) * span
    base = tip + u * (3.0 * span + w + h)

    def mask_for(width: float) -> NDArray[np.uint8]:
        m = np.zeros((h, w), np.uint8)
        a, b = nrm * width / 2, nrm * width / 2
        poly = np.array([tip + a, base + a, base - b, tip - b])
        cv2.fillConvexPoly(m, np.round(poly * 16).astype(np.int32), 255, cv2.LINE_8, 4)
        # gripper: two jaws beyond the tip
        for s in (-1.0, 1.0):
            j0 = tip + s * nrm * width * 0.35
            j1 = j0 - u * width * 0.6
            cv2.line(
                m,
                tuple(np.round(j0).astype(int)),
                tuple(np.round(j1).astype(int)),
                255,
                max(2, round(width * 0.2)),
            )
        return m

    lo, hi = 1.0, 4.0 * span
    for _ in range(18):  # bisection on the hidden fraction
        mid = 0.5 * (lo + hi)
        hidden = np.count_nonzero(mask_for(mid) & quad_mask) / max(area, 1.0)
        if hidden < fraction:
            lo = mid
        else:
            hi = mid
    return mask_for(hi)


def _finish(
    img: FloatArray, cond: SceneConditions, rng: np.random.Generator, range_for_water_m: float
) -> UInt8Image:
    """Lighting, water, motion blur and noise, in the order light meets them."""
    h, w = img.shape[:2]
    if cond.lighting:
        img = img * lighting_gain(w, h, rng)[..., None]
    if cond.turbidity_per_m > 0:
        img = water(img, range_for_water_m, cond.turbidity_per_m, rng)
    if cond.blur_px > 1.0:
        img = cv2.filter2D(  # type: ignore[assignment]
            img,
            -1,
            motion_blur_kernel(cond.blur_px, cond.blur_angle_rad),
            borderType=cv2.BORDER_REFLECT,
        )
    if cond.noise_sigma > 0:
        img = img + rng.normal(0.0, cond.noise_sigma, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def target_scene(
    template_rgb: UInt8Image,
    width_m: float,
    height_m: float,
    K: ArrayLike,
    image_size: tuple[int, int],
    cond: SceneConditions,
    rng: np.random.Generator,
    label: str = "",
) -> SyntheticScene:
    """The target at the pose of ``cond`` over a seabed, degraded as ``cond`` says.

    Parameters
    ----------
    template_rgb : (h, w, 3) uint8 target image.
    width_m, height_m : metric target size [m].
    K : (3, 3) intrinsics.
    image_size : (width_px, height_px).
    cond : pose and degradations.
    rng : random generator (seabed, arm, lighting, noise).
    """
    Km = np.asarray(K, dtype=np.float64)
    w, h = image_size
    R, t = panel_pose_in_camera(
        cond.range_m,
        yaw_rad=math.radians(cond.yaw_deg),
        lateral_m=cond.lateral_m,
        vertical_m=cond.vertical_m,
        pitch_rad=math.radians(cond.pitch_deg),
    )
    # keep the target centre at range_m from the camera
    t = t * (cond.range_m / float(np.linalg.norm(t)))
    bg = seabed_texture(w, h, rng)
    img = warp_template(template_rgb, width_m, height_m, Km, R, t, image_size, bg, rng).astype(
        np.float64
    )
    if cond.occluded_fraction > 0:
        H = template_to_image_homography(Km, R, t, template_rgb.shape[:2], width_m, height_m)
        th, tw = template_rgb.shape[:2]
        c = np.array([[-0.5, -0.5], [tw - 0.5, -0.5], [tw - 0.5, th - 0.5], [-0.5, th - 0.5]])
        quad = np.asarray(cv2.perspectiveTransform(c.reshape(-1, 1, 2), H), np.float64).reshape(
            -1, 2
        )
        m = _arm_mask(quad, image_size, cond.occluded_fraction, rng)
        # a painted metal arm, shaded across its width
        shade = fractal_noise(w, h, rng, octaves=3)[..., None]
        arm = np.array(rng.uniform(60, 200) * np.array([1.0, 0.9, 0.6]))[None, None, :] * (
            0.7 + 0.5 * shade
        )
        a = (cv2.GaussianBlur(m, (3, 3), 0).astype(np.float64) / 255.0)[..., None]
        img = a * arm + (1.0 - a) * img
    out = _finish(img, cond, rng, cond.range_m)
    return SyntheticScene(out, Km, R, t, cond, label)


def negative_scene(
    K: ArrayLike,
    image_size: tuple[int, int],
    rng: np.random.Generator,
    cond: SceneConditions | None = None,
    label: str = "negative",
) -> SyntheticScene:
    """A seabed holding one to three printed pictures that are not the target.

    The pictures (0.2-0.6 m wide) stand at 1-4 m, turned up to 40 deg, degraded by ``cond``
    (its range is ignored: each picture's own range is used for the water)."""
    Km = np.asarray(K, dtype=np.float64)
    w, h = image_size
    img = seabed_texture(w, h, rng)
    for _ in range(int(rng.integers(1, 4))):
        pic = other_picture(rng)
        pw = float(rng.uniform(0.2, 0.6))
        ph = pw * pic.shape[0] / pic.shape[1]
        rng_m = float(rng.uniform(1.0, 4.0))
        R, t = panel_pose_in_camera(
            rng_m,
            yaw_rad=math.radians(rng.uniform(-40, 40)),
            lateral_m=float(rng.uniform(-0.4, 0.4)) * rng_m,
            vertical_m=float(rng.uniform(-0.3, 0.3)) * rng_m,
            pitch_rad=math.radians(rng.uniform(-20, 20)),
        )
        img = warp_template(pic, pw, ph, Km, R, t, image_size, img, rng)
    c = cond if cond is not None else SceneConditions(range_m=2.0)
    out = _finish(img.astype(np.float64), c, rng, 2.0)
    return SyntheticScene(out, Km, None, None, cond, label)


# -- the named conditions of the robustness benchmark and test ------------------------------

#: single degradations and the combinations a camera meets together
CONDITION_NAMES = (
    "clean",
    "occlusion",
    "blur",
    "turbid",
    "oblique",
    "lighting",
    "occlusion+blur",
    "blur+turbid",
    "oblique+turbid",
    "occlusion+lighting",
    "oblique+blur+lighting",
    "all",
)

#: sizes of the degradations: a quarter hidden, blur 5-9 px, c = 0.15-0.35 /m (a third to
#: two thirds of the contrast lost at 3 m), 25-40 deg oblique
OCCLUDED_FRACTION = 0.25
BLUR_PX = (5.0, 9.0)
TURBIDITY_PER_M = (0.15, 0.35)
OBLIQUE_DEG = (25.0, 40.0)


def draw_conditions(name: str, range_m: float, rng: np.random.Generator) -> SceneConditions:
    """Random conditions of the named kind (``CONDITION_NAMES``; ``+`` joins kinds).

    Every scene has a base pose: the target turned up to 15 deg (yaw) and 5 deg (pitch),
    its centre up to 0.15 range off the optical axis; the named kinds add to it.
    """
    kinds = set(name.split("+"))
    if "all" in kinds:
        kinds = {"occlusion", "blur", "turbid", "oblique", "lighting"}
    unknown = kinds - {"clean", "occlusion", "blur", "turbid", "oblique", "lighting"}
    if unknown:
        raise ValueError(f"unknown scene condition(s) {sorted(unknown)} in {name!r}")
    sign = 1.0 if rng.random() < 0.5 else -1.0
    yaw = sign * rng.uniform(*OBLIQUE_DEG) if "oblique" in kinds else rng.uniform(-15, 15)
    pitch = rng.uniform(-15, 15) if "oblique" in kinds else rng.uniform(-5, 5)
    return SceneConditions(
        range_m=range_m,
        yaw_deg=float(yaw),
        pitch_deg=float(pitch),
        lateral_m=float(rng.uniform(-0.15, 0.15) * range_m),
        vertical_m=float(rng.uniform(-0.1, 0.1) * range_m),
        occluded_fraction=OCCLUDED_FRACTION if "occlusion" in kinds else 0.0,
        blur_px=float(rng.uniform(*BLUR_PX)) if "blur" in kinds else 0.0,
        blur_angle_rad=float(rng.uniform(0, math.pi)),
        turbidity_per_m=float(rng.uniform(*TURBIDITY_PER_M)) if "turbid" in kinds else 0.0,
        lighting="lighting" in kinds,
        noise_sigma=float(rng.uniform(1.0, 4.0)),
    )


def pose_errors(rvec: ArrayLike, tvec: ArrayLike, scene: SyntheticScene) -> tuple[float, float]:
    """(position error / range [-], orientation error [deg]) of a camera-frame pose."""
    if scene.R_cam_panel is None or scene.t_cam_panel_m is None:
        raise ValueError("scene has no target")
    t = np.asarray(tvec, np.float64).reshape(3)
    rel = float(np.linalg.norm(t - scene.t_cam_panel_m) / np.linalg.norm(scene.t_cam_panel_m))
    R, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
    d = R.T @ scene.R_cam_panel
    c = max(-1.0, min(1.0, (float(np.trace(d)) - 1.0) / 2.0))
    return rel, math.degrees(math.acos(c))
