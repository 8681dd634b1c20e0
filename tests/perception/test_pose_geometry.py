"""Pure geometry of the detector: quads, planar PnP, frames, covariance (no images)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from iauv_toolbox.geometry.camera import camera_matrix, camera_to_body_rotation
from iauv_toolbox.perception import pose as pz
from iauv_toolbox.perception.synthetic import panel_pose_in_camera

K = camera_matrix(55.0, 640, 480)


def _grid(n: int = 6, w: float = 0.4, h: float = 0.3) -> np.ndarray:
    ys, zs = np.meshgrid(np.linspace(-w / 2, w / 2, n), np.linspace(-h / 2, h / 2, n))
    return np.column_stack([np.zeros(ys.size), ys.ravel(), zs.ravel()])


def _rvec(R: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(R)[0].ravel()


def test_quad_convexity_rejects_bow_tie_and_accepts_rectangle() -> None:
    """A rectangle is convex; the same corners in bow-tie order are not."""
    rect = np.array([[0, 0], [10, 0], [10, 5], [0, 5]], float)
    assert pz.quad_is_convex(rect)
    assert not pz.quad_is_convex(rect[[0, 2, 1, 3]])


def test_planar_pnp_recovers_exact_pose_to_1e_6() -> None:
    """Exact projections of a 6 x 6 grid give back the pose to 1e-6 m and 1e-6 rad."""
    R, t = panel_pose_in_camera(2.0, math.radians(25), 0.1, -0.05, math.radians(5))
    obj = _grid()
    uv = pz.project(K, _rvec(R), t, obj)
    rvec, tvec = pz.solve_planar_pnp(obj, uv, K)
    assert np.allclose(tvec, t, atol=1e-6)
    assert pz.rotation_angle_deg(cv2.Rodrigues(rvec)[0], R) < math.degrees(1e-6)


def test_facing_panel_ahead_is_identity_rotation_in_body_frame() -> None:
    """A panel 1.5 m straight ahead of a forward camera at body (0.2, 0, 0), facing it: body
    position (1.7, 0, 0), relative rpy (0, 0, 0) to 1e-12."""
    R, t = panel_pose_in_camera(1.5)
    p, rpy = pz.panel_in_body(_rvec(R), t, camera_to_body_rotation(), [0.2, 0.0, 0.0])
    assert np.allclose(p, [1.7, 0.0, 0.0], atol=1e-12)
    assert np.allclose(rpy, 0.0, atol=1e-12)


def test_view_angle_is_relative_yaw_and_back_side_exceeds_90deg() -> None:
    """A panel turned 30 deg about its vertical, centred ahead, is seen 30 deg off its normal
    (to 1e-9 rad); turned 180 deg it shows its back (> 90 deg)."""
    R, t = panel_pose_in_camera(2.0, math.radians(30))
    assert abs(pz.view_angle_rad(_rvec(R), t) - math.radians(30)) < 1e-9
    R, t = panel_pose_in_camera(2.0, math.pi)
    assert pz.view_angle_rad(_rvec(R), t) > math.pi / 2


def test_covariance_scales_with_pixel_noise_squared_and_grows_with_range() -> None:
    """Doubling sigma_px quadruples the covariance (to 1e-9 relative); the depth variance at
    4 m is more than 4x that at 2 m (the target spans fewer pixels)."""
    obj = _grid()
    R, t2 = panel_pose_in_camera(2.0)
    c1 = pz.camera_pose_covariance(K, _rvec(R), t2, obj, 0.5)
    c2 = pz.camera_pose_covariance(K, _rvec(R), t2, obj, 1.0)
    assert np.allclose(c2, 4.0 * c1, rtol=1e-9)
    _, t4 = panel_pose_in_camera(4.0)
    c4 = pz.camera_pose_covariance(K, _rvec(R), t4, obj, 0.5)
    assert c4[5, 5] > 4.0 * c1[5, 5]


def test_covariance_matches_monte_carlo_of_pixel_noise_within_20_percent() -> None:
    """The first-order covariance of the depth matches 300 PnP solves on noisy pixels
    (sigma 0.5 px) within 20 %."""
    rng = np.random.default_rng(0)
    obj = _grid(8)
    R, t = panel_pose_in_camera(2.5, math.radians(15))
    uv = pz.project(K, _rvec(R), t, obj)
    z = [pz.solve_planar_pnp(obj, uv + rng.normal(0, 0.5, uv.shape), K)[1][2] for _ in range(300)]
    c = pz.camera_pose_covariance(K, _rvec(R), t, obj, 0.5)
    assert abs(np.var(z) / c[5, 5] - 1.0) < 0.2


def test_body_covariance_of_position_is_rotated_camera_covariance() -> None:
    """Position block of the body covariance = R_bc C_tt R_bc^T + floor^2 I (to 1e-9)."""
    obj = _grid()
    R, t = panel_pose_in_camera(2.0, 0.2)
    rv = _rvec(R)
    C = pz.camera_pose_covariance(K, rv, t, obj, 0.7)
    Rbc = camera_to_body_rotation()
    B = pz.body_covariance(rv, t, Rbc, [0.2, 0, 0], C, 0.002, 0.0)
    expect = Rbc @ C[3:, 3:] @ Rbc.T + 0.002**2 * np.eye(3)
    assert np.allclose(B[:3, :3], expect, rtol=1e-5, atol=1e-12)


def test_homography_condition_is_resolution_independent_within_1_percent() -> None:
    """The same view at 640 x 480 and 1280 x 960 gives the same normalised condition number."""
    R, t = panel_pose_in_camera(2.0, 0.3)
    H1 = pz.plane_homography(camera_matrix(55, 640, 480), _rvec(R), t)
    H2 = pz.plane_homography(camera_matrix(55, 1280, 960), _rvec(R), t)
    c1, c2 = pz.homography_condition(H1, (640, 480)), pz.homography_condition(H2, (1280, 960))
    assert abs(c1 / c2 - 1.0) < 0.01


def test_apparent_size_error_moves_pose_along_line_of_sight_only() -> None:
    """A 0.4 px size error on a 100 px wide target at 2.5 m: variance (2.5 * 0.4 / 100)^2 along
    the line of sight (to 1e-12), none across it, none on rotation."""
    t = np.array([0.3, -0.2, 2.45])
    quad = np.array([[0, 0], [100, 0], [100, 75], [0, 75]], float)
    C = pz.line_of_sight_covariance(t, quad, 0.4)
    u = t / np.linalg.norm(t)
    r = float(np.linalg.norm(t))
    assert abs(u @ C[3:, 3:] @ u - (r * 0.4 / 100) ** 2) < 1e-12
    perp = np.cross(u, [1.0, 0.0, 0.0])
    perp /= np.linalg.norm(perp)
    assert abs(perp @ C[3:, 3:] @ perp) < 1e-15
    assert np.all(C[:3, :] == 0)
