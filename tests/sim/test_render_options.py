"""``sim.render`` options: they change the image, and only by a little.

``texture_filter`` other than MuJoCo's trilinear filter must reach the OpenGL textures (the
docked frame, where the target's texture fills the view, changes) and keep the frame within
35 dB PSNR of the trilinear one (the sensor noise of 1.5 counts alone is ~44.6 dB).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.config import Config
from iauv_toolbox.geometry.layout import docked_distance_m, pose_in_front
from iauv_toolbox.types import NedPose
from sim.simulator import Simulator


def _docked_frame(texture_filter: str) -> np.ndarray:
    cfg = Config.model_validate({"sim": {"render": {"texture_filter": texture_filter}}})
    p, yaw = pose_in_front(cfg.panel, docked_distance_m(cfg.vehicle, cfg.panel) + 0.01)
    with Simulator(cfg, seed=3, camera=True) as sim:
        sim.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))
        return sim.render_camera().image


def _psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return math.inf if mse == 0.0 else 10.0 * math.log10(255.0**2 / mse)


@pytest.mark.parametrize("texture_filter", ["bilinear_mipmap", "bilinear"])
def test_texture_filter_changes_the_docked_frame_keeping_psnr_above_35db(
    texture_filter: str,
) -> None:
    ref = _docked_frame("trilinear")
    img = _docked_frame(texture_filter)
    assert not np.array_equal(img, ref)  # the filter reached the textures
    assert _psnr_db(img, ref) > 35.0
