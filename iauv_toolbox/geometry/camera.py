"""Pinhole camera model shared by the simulator's renderer and the panel detector.

Camera optical frame (OpenCV): x right, y down, z forward. A camera looking straight ahead
has z along body x, x along body y and y along body z.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .rotations import rpy_to_matrix

FloatArray = NDArray[np.float64]

#: Rotation taking optical-frame vectors into the body frame for a forward-looking camera.
_R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def camera_matrix(hfov_deg: float, width_px: int, height_px: int) -> FloatArray:
    """Intrinsic matrix K of an ideal pinhole camera with square pixels.

    fx = fy = (width / 2) / tan(hfov / 2), principal point at the image centre.
    """
    if not 0.0 < hfov_deg < 180.0:
        raise ValueError(f"hfov_deg must be in (0, 180), is {hfov_deg}")
    f = 0.5 * width_px / math.tan(math.radians(hfov_deg) / 2.0)
    return np.array([[f, 0.0, width_px / 2.0], [0.0, f, height_px / 2.0], [0.0, 0.0, 1.0]])


def vertical_fov_deg(hfov_deg: float, width_px: int, height_px: int) -> float:
    """Vertical field of view of the same camera [deg] (MuJoCo's ``fovy``)."""
    f = camera_matrix(hfov_deg, width_px, height_px)[0, 0]
    return math.degrees(2.0 * math.atan(0.5 * height_px / f))


def camera_to_body_rotation(mount_rpy_rad: ArrayLike = (0.0, 0.0, 0.0)) -> FloatArray:
    """Rotation R_bc with v_body = R_bc @ v_optical, for a camera tilted by ``mount_rpy_rad``."""
    r, p, y = np.asarray(mount_rpy_rad, dtype=np.float64)
    return rpy_to_matrix(r, p, y) @ _R_BODY_OPTICAL


def project_points(K: ArrayLike, points_optical: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Project (N, 3) optical-frame points to pixels; returns (uv (N, 2), in_front (N,))."""
    P = np.asarray(points_optical, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points_optical must be (N, 3), is {P.shape}")
    Km = np.asarray(K, dtype=np.float64)
    z = P[:, 2]
    in_front = z > 1e-6
    zs = np.where(in_front, z, 1.0)
    u = Km[0, 0] * P[:, 0] / zs + Km[0, 2]
    v = Km[1, 1] * P[:, 1] / zs + Km[1, 2]
    return np.column_stack([u, v]), in_front
