"""The renderer's per-pixel passes run on strips of rows: the image is the water model of the
whole frame, whatever the strip height, including a last strip shorter than the others."""

from __future__ import annotations

import os
from collections.abc import Iterator

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import sim.camera as camera  # noqa: E402
from iauv_toolbox.config import load_config  # noqa: E402
from iauv_toolbox.geometry.layout import pose_in_front  # noqa: E402
from iauv_toolbox.types import NedPose  # noqa: E402
from sim import Simulator  # noqa: E402
from sim.camera import CameraRenderer, underwater_image  # noqa: E402

#: 451 rows: 14 strips of 32 and a last one of 3 rows; 637 px: rows not a multiple of 16 values
ODD = {"vehicle": {"camera": {"width_px": 637, "height_px": 451}}}


@pytest.fixture(scope="module")
def odd_sim() -> Iterator[Simulator]:
    cfg = load_config(overrides=ODD)
    s = Simulator(cfg, seed=0, camera=False)
    p, yaw = pose_in_front(cfg.panel, 2.0)
    s.reset(NedPose(float(p[0]), float(p[1]) + 0.1, float(p[2]), 0.0, 0.0, yaw + 0.1))
    yield s
    s.close()


def test_noise_free_frame_is_the_water_model_of_the_whole_pass_within_one_count(
    odd_sim: Simulator,
) -> None:
    """Without pixel noise, every pixel equals :func:`underwater_image` of the same colour and
    range buffers, rounded, to 1 count (the two evaluate the transmission in different
    float32 orders); the last, shorter strip included."""
    cfg = odd_sim.cfg
    optics = cfg.sim.optics.model_copy(update={"pixel_noise_std": 0.0})
    with CameraRenderer(odd_sim.model, cfg) as r:
        r.set_optics(optics)
        img = r.render_image(odd_sim.data)
        rng_m = r.render_range(odd_sim.data)  # the same state: the same pass
        rgb = np.ascontiguousarray(r._rgb[::-1])
    expected = np.clip(np.rint(underwater_image(rgb, rng_m, optics)), 0, 255)
    diff = np.abs(img.astype(np.int16) - expected.astype(np.int16))
    assert img.shape == (451, 637, 3)
    assert int(diff.max()) <= 1
    assert int(diff[-3:].max()) <= 1  # the short last strip


def test_image_does_not_depend_on_the_strip_height(
    odd_sim: Simulator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Strips of 32, 7 and all 451 rows give the same image bit for bit (noise on, same seed)."""
    images = []
    for rows in (32, 7, 451):
        monkeypatch.setattr(camera, "_STRIP_ROWS", rows)
        with CameraRenderer(odd_sim.model, odd_sim.cfg, rng=np.random.default_rng(3)) as r:
            images.append(r.render_image(odd_sim.data))
    assert np.array_equal(images[0], images[1])
    assert np.array_equal(images[0], images[2])
