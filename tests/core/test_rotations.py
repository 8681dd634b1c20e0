"""Rotations and poses in the Fossen (NED / ZYX) convention."""

from __future__ import annotations

import numpy as np
import pytest

from iauv_toolbox.geometry import (
    compose_pose,
    matrix_to_rpy,
    relative_pose,
    rpy_to_matrix,
    skew,
    wrap_angle,
)
from iauv_toolbox.geometry.camera import camera_matrix, camera_to_body_rotation, vertical_fov_deg

rng = np.random.default_rng(0)


def test_yaw_90_turns_body_forward_into_east() -> None:
    assert rpy_to_matrix(0, 0, np.pi / 2) @ [1, 0, 0] == pytest.approx([0, 1, 0], abs=1e-12)


def test_positive_pitch_points_the_nose_up() -> None:
    """Nose up = forward axis gets a negative down component."""
    assert (rpy_to_matrix(0, 0.3, 0) @ [1, 0, 0])[2] < 0


def test_rpy_round_trip_over_random_attitudes_to_1e_12() -> None:
    for _ in range(500):
        a = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi])
        assert matrix_to_rpy(rpy_to_matrix(*a)) == pytest.approx(a, abs=1e-12)


def test_rotation_is_orthonormal() -> None:
    R = rpy_to_matrix(0.3, -0.2, 2.0)
    assert R @ R.T == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_wrap_angle_range_and_identity() -> None:
    a = np.linspace(-20, 20, 1001)
    w = wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    assert np.sin(w) == pytest.approx(np.sin(a), abs=1e-9)
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)


def test_compose_then_relative_is_identity() -> None:
    pa, ra = np.array([1.0, 2.0, 3.0]), np.array([0.1, -0.05, 1.2])
    pab, rab = np.array([0.5, -0.3, 0.2]), np.array([0.02, 0.01, -0.4])
    pb, rb = compose_pose(pa, ra, pab, rab)
    p, r = relative_pose(pa, ra, pb, rb)
    assert p == pytest.approx(pab, abs=1e-12)
    assert r == pytest.approx(rab, abs=1e-12)


def test_skew_is_cross_product() -> None:
    v, w = rng.normal(size=3), rng.normal(size=3)
    assert skew(v) @ w == pytest.approx(np.cross(v, w))


def test_camera_matrix_reproduces_the_field_of_view() -> None:
    K = camera_matrix(55.0, 640, 480)
    assert 2 * np.degrees(np.arctan(320 / K[0, 0])) == pytest.approx(55.0)
    assert vertical_fov_deg(55.0, 640, 480) == pytest.approx(
        2 * np.degrees(np.arctan(np.tan(np.radians(27.5)) * 0.75))
    )


def test_forward_camera_optical_axis_is_body_forward() -> None:
    R = camera_to_body_rotation()
    assert R @ [0, 0, 1] == pytest.approx([1, 0, 0])  # optical z -> body x
    assert R @ [1, 0, 0] == pytest.approx([0, 1, 0])  # image right -> starboard
    assert R @ [0, 1, 0] == pytest.approx([0, 0, 1])  # image down -> down
