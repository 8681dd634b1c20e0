"""The renderer's compiled per-pixel passes (:mod:`sim.pixel_kernels`) give the image of the
OpenCV passes they replace, bit for bit: water model, pixel noise, rounding, a plant camera's
remap, for every optics model, on an image whose rows are not a multiple of the SIMD width."""

from __future__ import annotations

import copy
import os
from collections.abc import Iterator
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from iauv_toolbox.config import Config, load_config  # noqa: E402
from iauv_toolbox.config.plant import CameraPlantConfig  # noqa: E402
from iauv_toolbox.geometry.layout import pose_in_front  # noqa: E402
from iauv_toolbox.types import NedPose  # noqa: E402
from sim import Simulator, pixel_kernels  # noqa: E402
from sim.camera import CameraRenderer, _water  # noqa: E402

#: 451 x 637 px: a last strip of 3 rows, rows of 1911 values (not a multiple of 8 or 16)
ODD = {"vehicle": {"camera": {"width_px": 637, "height_px": 451}}}
#: a real camera off its calibration in every way the plant model has
PLANT = CameraPlantConfig(
    focal_length_frac=0.03,
    principal_point_offset_px=(4.0, -3.0),
    radial_distortion=(-0.05, 0.01),
    rotation_offset_deg=(0.5, 0.0, -0.3),
)


def reference_image(r: CameraRenderer, rng: np.random.Generator) -> NDArray[np.uint8]:
    """The frame of the renderer's last pass as it was made before the kernels: whole-image
    OpenCV passes on its colour and depth buffers (water model ``_water``, ``cv2.remap``,
    ``cv2.scaleAdd`` of the noise bank crop, ``cv2.convertScaleAbs``, ``cv2.flip``), the noise
    crop drawn from ``rng`` as the renderer draws it from its generator."""
    o = r.optics
    h, w = r.height_px, r.width_px
    noise = None
    if o.pixel_noise_std > 0.0:
        i, j = rng.integers(0, r._pad, size=2)
        k = r._pad - int(i)
        noise = r._noise_up[k : k + h, j : j + w]
    water = o.model == "beer_lambert"
    img: Any = (
        _water(r._rgb, r._transmission_up(), r._tables)
        if water
        else np.asarray(r._rgb, dtype=np.float32)
    )
    if r._remap is not None:
        img = cv2.remap(img, *r._remap, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if noise is not None:
        img = cv2.scaleAdd(noise, float(o.pixel_noise_std), img)
    return np.asarray(cv2.flip(cv2.convertScaleAbs(img), 0))


@pytest.fixture(scope="module")
def odd_sim() -> Iterator[Simulator]:
    s = Simulator(load_config(overrides=ODD), seed=0, camera=False)
    yield s
    s.close()


def _views(s: Simulator) -> Iterator[None]:
    """The vehicle far from, near and very near the panel (the view full of structure)."""
    for k, d in enumerate((2.5, 1.0, 0.45)):
        p, yaw = pose_in_front(s.cfg.panel, d)
        s.reset(NedPose(float(p[0]), float(p[1]) + 0.04 * k, float(p[2]), 0.0, 0.0, yaw - 0.05 * k))
        yield


def _cfg_with(cfg: Config, **optics: object) -> Config:
    o = cfg.sim.optics.model_copy(update=optics)
    return cfg.model_copy(update={"sim": cfg.sim.model_copy(update={"optics": o})})


@pytest.mark.parametrize(
    "optics",
    [
        {},
        {"pixel_noise_std": 0.0},
        {"turbidity": 6.0, "pixel_noise_std": 4.0},
        {"model": "mujoco_fog"},
        {"model": "clear"},
    ],
    ids=["default", "no_noise", "turbid_noisy", "mujoco_fog", "clear"],
)
@pytest.mark.parametrize("plant", [None, PLANT], ids=["calibrated", "plant_camera"])
def test_frames_equal_the_opencv_passes_bit_for_bit(
    odd_sim: Simulator, optics: dict[str, object], plant: CameraPlantConfig | None
) -> None:
    """Three views per case, the same seed for both paths: every byte of every frame equal."""
    cfg = _cfg_with(odd_sim.cfg, **optics)
    with CameraRenderer(odd_sim.model, cfg, rng=np.random.default_rng(11), plant=plant) as r:
        for _ in _views(odd_sim):
            # the reference works on the same colour and depth buffers (another OpenGL context
            # may rasterise a pixel differently) with the same noise crop
            rng = copy.deepcopy(r._rng)
            img = r.render_image(odd_sim.data)
            expected = reference_image(r, rng)
            assert img.shape == (451, 637, 3) and img.dtype == np.uint8
            assert np.array_equal(img, expected), f"{int((img != expected).sum())} values differ"


def test_noise_and_rounding_equal_scaleadd_and_convertscaleabs() -> None:
    """The noise step and the rounding on values that reach every branch: halves (ties to even),
    negatives (taken as absolute values), above 255 (saturated), sums a rounding away from a
    half count, a crop of a wider noise bank."""
    k = pixel_kernels.load()
    rng = np.random.default_rng(5)
    h, w3 = 7, 3 * 1001
    img = (rng.random((h, w3)) * 320.0 - 30.0).astype(np.float32)
    img[0, :8] = [0.5, 1.5, 2.5, 254.5, 255.5, -0.5, -1.5, 3e9]
    bank = rng.standard_normal((h + 3, w3 + 9)).astype(np.float32)
    # noise that lands v just off a half count, where rounding the product n std apart from the
    # sum (or not, as cv2.scaleAdd does here) decides the count
    n = bank[3, 6 : 6 + w3]
    img[1] = np.float32(100.5) - n * np.float32(1.7)
    for std, has_noise in ((1.7, True), (0.0, False)):
        expected_f: Any = img.copy()
        if has_noise:
            expected_f = cv2.scaleAdd(bank[2 : 2 + h, 6 : 6 + w3], std, img)
        expected = cv2.flip(cv2.convertScaleAbs(expected_f), 0)
        out = np.zeros((h, w3), np.uint8)
        k["finish_rows"](
            img.copy(), bank, 2, 6, np.float32(std), has_noise, pixel_kernels.SCALEADD_FUSED, out, 0
        )
        assert np.array_equal(out, expected)
