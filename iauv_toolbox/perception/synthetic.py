"""Synthetic views of a planar target: warp a template into a camera image with a known pose.

Used to check a template before it goes on a panel (does the detector find it from 4 m?),
to test the detector without a renderer and to give the ``iauv detect`` tests a photo-like
image of a template the detector has never seen. The warp is exact for a pinhole camera,
so the pose it is made with is the ground truth of the image.

Target pixel convention (OpenCV): pixel ``(u, v)`` has its centre at integer coordinates, so
an image ``W`` px wide spans ``u in [-0.5, W - 0.5]`` and the target's metric point is
``y = ((u + 0.5) / W - 0.5) * width_m``, ``z = ((v + 0.5) / H - 0.5) * height_m`` in the
panel frame (x = 0 on the target surface, y right, z down).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry.camera import camera_to_body_rotation
from ..geometry.rotations import rpy_to_matrix

FloatArray = NDArray[np.float64]
UInt8Image = NDArray[np.uint8]


def pixel_to_panel_matrix(
    width_px: int, height_px: int, width_m: float, height_m: float
) -> FloatArray:
    """3 x 3 affine map from template pixels ``(u, v, 1)`` to panel-plane ``(y, z, 1)`` [m]."""
    sx, sy = width_m / width_px, height_m / height_px
    return np.array(
        [[sx, 0.0, 0.5 * sx - 0.5 * width_m], [0.0, sy, 0.5 * sy - 0.5 * height_m], [0.0, 0.0, 1.0]]
    )


def template_to_image_homography(
    K: ArrayLike,
    R_cam_panel: ArrayLike,
    t_cam_panel_m: ArrayLike,
    template_shape: tuple[int, int],
    width_m: float,
    height_m: float,
) -> FloatArray:
    """Homography taking template pixels to image pixels for a given panel pose.

    Parameters
    ----------
    K : (3, 3) intrinsic matrix.
    R_cam_panel : (3, 3) rotation, panel frame -> camera optical frame.
    t_cam_panel_m : (3,) target centre in the optical frame [m].
    template_shape : (height_px, width_px) of the template image.
    width_m, height_m : metric size of the target [m].
    """
    R = np.asarray(R_cam_panel, dtype=np.float64)
    t = np.asarray(t_cam_panel_m, dtype=np.float64).reshape(3)
    # a panel-plane point (0, y, z) maps to R[:, 1] y + R[:, 2] z + t in the camera
    H_plane = np.asarray(K, dtype=np.float64) @ np.column_stack([R[:, 1], R[:, 2], t])
    h, w = template_shape
    H = H_plane @ pixel_to_panel_matrix(w, h, width_m, height_m)
    return np.asarray(H / H[2, 2], dtype=np.float64)


def panel_pose_in_camera(
    range_m: float,
    yaw_rad: float = 0.0,
    lateral_m: float = 0.0,
    vertical_m: float = 0.0,
    pitch_rad: float = 0.0,
    roll_rad: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Panel pose seen from a forward camera: ``(R_cam_panel, t_cam_panel_m)``.

    The panel centre sits ``range_m`` ahead of the camera, ``lateral_m`` to its right and
    ``vertical_m`` below; the panel is turned by ``roll, pitch, yaw`` (ZYX, panel frame axes)
    from facing the camera squarely.
    """
    R_oc = camera_to_body_rotation().T  # body-like axes -> optical
    R_rel = rpy_to_matrix(roll_rad, pitch_rad, yaw_rad)
    R_cam_panel = R_oc @ R_rel
    t = np.array([lateral_m, vertical_m, range_m], dtype=np.float64)
    return R_cam_panel, t


def water_background(
    width_px: int, height_px: int, rng: np.random.Generator, clutter: int = 12
) -> UInt8Image:
    """A blue-green gradient with faint blobs and bars: the structure-poor look of a tank."""
    yy, xx = np.mgrid[0:height_px, 0:width_px].astype(np.float64)
    base = np.stack(
        [
            60 + 40 * yy / height_px,  # R
            110 + 30 * xx / width_px,  # G
            120 + 50 * (1 - yy / height_px),  # B
        ],
        axis=-1,
    )
    img = np.clip(base, 0, 255).astype(np.uint8)
    for _ in range(clutter):
        c = tuple(int(v) for v in rng.integers(40, 200, 3))
        p = (int(rng.integers(0, width_px)), int(rng.integers(0, height_px)))
        if rng.random() < 0.5:
            cv2.circle(img, p, int(rng.integers(5, 60)), c, -1)
        else:
            q = (p[0] + int(rng.integers(-200, 200)), p[1] + int(rng.integers(-200, 200)))
            cv2.line(img, p, q, c, int(rng.integers(2, 15)))
    return img


def warp_template(
    template_rgb: UInt8Image,
    width_m: float,
    height_m: float,
    K: ArrayLike,
    R_cam_panel: ArrayLike,
    t_cam_panel_m: ArrayLike,
    image_size: tuple[int, int],
    background: UInt8Image | None = None,
    rng: np.random.Generator | None = None,
    blur_sigma_px: float = 0.0,
    noise_sigma: float = 0.0,
    contrast: float = 1.0,
) -> UInt8Image:
    """Image of the target seen by camera ``K`` with the panel at the given pose.

    Parameters
    ----------
    template_rgb : (h, w, 3) uint8 target image (RGB or BGR: channels are passed through).
    width_m, height_m : metric target size [m].
    K : (3, 3) intrinsics.
    R_cam_panel, t_cam_panel_m : panel pose in the optical frame (see
        :func:`panel_pose_in_camera`).
    image_size : (width_px, height_px) of the output.
    background : (H, W, 3) image behind the target; a water-like gradient when ``None``.
    rng : random generator for the background and the noise (seed 0 when ``None``).
    blur_sigma_px : Gaussian blur after warping (optics, water) [px].
    noise_sigma : additive Gaussian pixel noise [grey levels].
    contrast : the target is blended toward the background colour by ``1 - contrast`` (haze).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    w, h = image_size
    if background is None:
        background = water_background(w, h, rng)
    if background.shape[:2] != (h, w):
        raise ValueError(f"background must be {(h, w)}, is {background.shape[:2]}")
    # pre-filter like a mip-map: shrink the template to about twice its size in the image
    H0 = template_to_image_homography(
        K, R_cam_panel, t_cam_panel_m, template_rgb.shape[:2], width_m, height_m
    )
    th, tw = template_rgb.shape[:2]
    corners = np.array([[0, 0], [tw, 0], [tw, th], [0, th]], np.float64).reshape(-1, 1, 2)
    quad = cv2.perspectiveTransform(corners, H0).reshape(-1, 2)
    size_px = max(np.linalg.norm(quad[1] - quad[0]), np.linalg.norm(quad[2] - quad[3]))
    shrink = min(1.0, 2.0 * size_px / tw)
    src = template_rgb
    if shrink < 0.5:
        src = np.asarray(
            cv2.resize(
                template_rgb,
                (max(8, round(tw * shrink)), max(8, round(th * shrink))),
                interpolation=cv2.INTER_AREA,
            ),
            dtype=np.uint8,
        )
    H = template_to_image_homography(
        K, R_cam_panel, t_cam_panel_m, src.shape[:2], width_m, height_m
    )
    warped = cv2.warpPerspective(src, H, (w, h), flags=cv2.INTER_LINEAR)
    mask = cv2.warpPerspective(
        np.full(src.shape[:2], 255, np.uint8), H, (w, h), flags=cv2.INTER_LINEAR
    )
    a = (mask.astype(np.float64) / 255.0)[..., None]
    haze = background.reshape(-1, 3).mean(axis=0)
    target = contrast * warped.astype(np.float64) + (1.0 - contrast) * haze
    out = a * target + (1.0 - a) * background.astype(np.float64)
    if blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma_px)
    if noise_sigma > 0:
        out = out + rng.normal(0.0, noise_sigma, out.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
