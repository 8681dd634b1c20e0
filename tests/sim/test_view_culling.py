"""Geoms the camera cannot see are left out of the scene, and the image stays the same.

The geometric tests are checked on hand-placed spheres and boxes (margins of a few mm
stated per case); the renderer's use of them (compiled, equal to the numpy functions) is
checked by rendering the same states with and without culling: colour, depth and
segmentation must be equal byte for byte.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.config import Config
from iauv_toolbox.geometry.layout import panel_frame
from iauv_toolbox.types import NedPose
from sim.camera import CameraRenderer
from sim.simulator import Simulator
from sim.view_culling import GeomBounds, behind_rectangle, outside_view

#: Camera at the origin looking along world -z (MuJoCo camera axes = world axes).
CAM_POS = np.zeros(3)
CAM_MAT = np.eye(3)
FOV = (math.tan(math.radians(30.0)), math.tan(math.radians(20.0)))


def _spheres(centers: list[tuple[float, float, float]], r: float) -> GeomBounds:
    n = len(centers)
    return GeomBounds(
        centers=np.array(centers, dtype=float),
        axes=np.tile(np.eye(3), (n, 1, 1)),
        half=np.zeros((n, 3)),
        radii=np.full(n, r),
        is_box=np.zeros(n, dtype=bool),
    )


def test_spheres_in_view_or_grazing_it_are_kept_and_those_beyond_a_boundary_culled() -> None:
    t = FOV[0]
    edge_x = 5.0 * t  # the right side plane at depth 5 m
    r = 0.1
    # distance from the side plane of a centre at x: (x - edge_x) cos a
    c = 1.0 / math.sqrt(1.0 + t * t)
    b = _spheres(
        [
            (0.0, 0.0, -5.0),  # straight ahead
            (0.0, 0.0, 0.5),  # behind the camera
            (edge_x + (r + 0.01) / c, 0.0, -5.0),  # 1 cm beyond the right side
            (edge_x + (r - 0.01) / c, 0.0, -5.0),  # 1 cm into the view
            (0.0, 0.0, -40.0),  # beyond the 30 m far plane
            (0.0, 0.0, 0.05),  # straddles the camera plane
        ],
        r,
    )
    out = outside_view(b, CAM_POS, CAM_MAT, FOV, far_m=30.0)
    assert out.tolist() == [False, True, True, False, True, False]


def test_a_long_box_reaching_into_the_view_is_kept_though_its_centre_is_outside() -> None:
    # a 4 m long, 2 cm thick box whose centre is 1.5 m right of the view edge at 2 m depth
    b = GeomBounds(
        centers=np.array([[2.0 * FOV[0] + 1.5, 0.0, -2.0], [2.0 * FOV[0] + 2.5, 0.0, -2.0]]),
        axes=np.tile(np.eye(3), (2, 1, 1)),
        half=np.array([[2.0, 0.01, 0.01], [0.4, 0.01, 0.01]]),
        radii=np.array([2.0, 0.4]),
        is_box=np.ones(2, dtype=bool),
    )
    assert outside_view(b, CAM_POS, CAM_MAT, FOV, far_m=30.0).tolist() == [False, True]


def test_a_rectangle_hides_only_what_lies_wholly_behind_it_inside_its_silhouette() -> None:
    rect_pos = np.array([0.0, 0.0, -1.0])
    rect_mat = np.eye(3)  # normal +z, towards the camera
    half = (0.2, 0.15)
    b = _spheres(
        [
            (0.0, 0.0, -2.0),  # behind its centre: hidden
            (0.0, 0.0, -1.03),  # 3 cm behind it with a 5 cm radius: pokes through
            (0.0, 0.0, -0.5),  # in front of it
            (0.45, 0.0, -2.0),  # behind the plane, outside the silhouette (0.4 m at 2 m)
            (0.33, 0.0, -2.0),  # inside the silhouette by 7 cm: hidden
        ],
        0.05,
    )
    hidden = behind_rectangle(b, CAM_POS, CAM_MAT, FOV, rect_pos, rect_mat, half, near_m=0.02)
    assert hidden.tolist() == [True, False, False, False, True]


def test_a_rectangle_covering_the_view_hides_all_behind_its_plane() -> None:
    rect_mat = np.eye(3)
    half = (2.0, 2.0)  # at 1 m: wider than the view (0.58 x 0.36 m half extents)
    b = _spheres([(3.0, 0.0, -2.0), (0.0, 0.0, -0.9)], 0.05)
    hidden = behind_rectangle(
        b, CAM_POS, CAM_MAT, FOV, np.array([0.0, 0.0, -1.0]), rect_mat, half, near_m=0.02
    )
    assert hidden.tolist() == [True, False]
    # closer than the near clip (it could be clipped): it hides nothing
    close = behind_rectangle(
        b, CAM_POS, CAM_MAT, FOV, np.array([0.0, 0.0, -0.01]), rect_mat, half, near_m=0.02
    )
    assert not close.any()


def _poses(cfg: Config) -> list[NedPose]:
    p0, R = panel_frame(cfg.panel)
    out = []
    for ahead, right, down, yaw_deg in (
        (6.0, 1.5, 0.5, 25.0),
        (3.0, -0.8, -0.3, -20.0),
        (1.5, 0.3, 0.2, 8.0),
        (0.9, 0.05, 0.02, -3.0),
        (0.62, 0.0, 0.0, 0.5),
        (0.57, 0.0, 0.0, 0.0),
        (2.0, 0.0, 0.0, 180.0),  # looking away from the panel, at the tank
    ):
        pos = p0 + R @ np.array([-ahead, right, down])
        yaw = math.radians(cfg.panel.pose.yaw_deg + yaw_deg)
        out.append(NedPose.from_arrays(pos, (0.0, 0.0, yaw)))
    return out


@pytest.mark.parametrize("plant", [False, True], ids=["calibrated", "plant_camera"])
def test_images_with_culling_equal_those_without_byte_for_byte(plant: bool) -> None:
    cfg = Config()
    if plant:  # a wider rendered pinhole, resampled (the view test uses the rendered one)
        cfg = Config.model_validate(
            {
                "sim": {
                    "plant": {
                        "camera": {"focal_length_frac": -0.04, "radial_distortion": (-0.1, 0.0)}
                    }
                }
            }
        )
    with Simulator(cfg, seed=0, camera=False) as sim:
        r = CameraRenderer(sim.model, cfg, plant=cfg.sim.plant.camera)
        culled_any = 0
        try:
            for pose in _poses(cfg):
                sim.reset(pose)
                r._render_pass(sim.data, depth=True)
                culled = r._culled(sim.data)
                culled_any += len(culled) > 0
                # the compiled test is the numpy one
                assert np.array_equal(culled, r._culled_numpy(sim.data))
                rgb, depth = r._rgb.copy(), r._depth.copy()
                ids = r.render_geom_ids(sim.data)
                cull = r._culled
                r._culled = lambda data: np.zeros(0, dtype=np.intp)  # type: ignore[method-assign]
                try:
                    r._render_pass(sim.data, depth=True)
                    assert np.array_equal(r._rgb, rgb) and np.array_equal(r._depth, depth)
                    assert np.array_equal(r.render_geom_ids(sim.data), ids)
                finally:
                    r._culled = cull  # type: ignore[method-assign]
        finally:
            r.close()
    assert culled_any == len(_poses(cfg))  # every pose left something out
