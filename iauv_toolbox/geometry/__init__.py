"""Geometry: rotations and frames, the camera model and the docking layout."""

from .camera import camera_matrix, camera_to_body_rotation, project_points
from .rotations import (
    compose_pose,
    matrix_to_rpy,
    relative_pose,
    rot_x,
    rot_y,
    rot_z,
    rpy_to_matrix,
    skew,
    wrap_angle,
)

__all__ = [
    "camera_matrix",
    "camera_to_body_rotation",
    "compose_pose",
    "matrix_to_rpy",
    "project_points",
    "relative_pose",
    "rot_x",
    "rot_y",
    "rot_z",
    "rpy_to_matrix",
    "skew",
    "wrap_angle",
]
