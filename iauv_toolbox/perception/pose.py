"""Pure geometry of the panel detector: homography checks, planar PnP, frames, covariance.

Frames
------
* optical (camera) frame, OpenCV: x right, y down, z forward;
* panel frame: origin at the target centre, x into the panel (away from a facing camera),
  y right, z down as seen by a docked vehicle; the target surface is the plane x = 0;
* body frame: x forward, y starboard, z down; ``p_body = R_body_camera p_cam + t_body_camera``.

PnP gives ``(R_cam_panel, t_cam_panel)``: ``p_cam = R_cam_panel p_panel + t_cam_panel``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry.camera import camera_to_body_rotation
from ..geometry.rotations import matrix_to_rpy, rpy_to_matrix

FloatArray = NDArray[np.float64]

#: panel axes -> "target" axes in OpenCV convention (x along template u, y along v, z into it)
R_PANEL_TARGET = camera_to_body_rotation()


def _points(a: ArrayLike, n_cols: int, name: str) -> FloatArray:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != n_cols:
        raise ValueError(f"{name} must be (N, {n_cols}), is {p.shape}")
    return p


def quad_is_convex(quad_px: ArrayLike) -> bool:
    """True when the 4-point polygon is strictly convex and not self-intersecting.

    A homography of a real plane seen from its front keeps the target's corners a convex
    quad in the same winding; a twisted or folded quad means a degenerate fit.
    """
    q = _points(quad_px, 2, "quad_px")
    if q.shape[0] != 4 or not np.all(np.isfinite(q)):
        return False
    cross = []
    for i in range(4):
        a, b, c = q[i], q[(i + 1) % 4], q[(i + 2) % 4]
        cross.append((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]))
    cr = np.array(cross)
    return bool(np.all(cr > 0) or np.all(cr < 0))


def quad_area_px(quad_px: ArrayLike) -> float:
    """Area of a polygon (shoelace) [px^2]."""
    q = _points(quad_px, 2, "quad_px")
    x, y = q[:, 0], q[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def homography_condition(H: ArrayLike, image_size: tuple[int, int]) -> float:
    """Condition number of ``H`` after normalising image pixels to about [-1, 1] [-].

    ``H`` maps panel-plane metres to image pixels; the pixel normalisation makes the number
    independent of the resolution, so one limit fits every camera.
    """
    w, h = image_size
    s = 2.0 / max(w, h)
    N = np.array([[s, 0.0, -s * w / 2.0], [0.0, s, -s * h / 2.0], [0.0, 0.0, 1.0]])
    Hn = N @ np.asarray(H, dtype=np.float64)
    Hn = Hn / np.linalg.norm(Hn)
    return float(np.linalg.cond(Hn))


def project(
    K: ArrayLike, rvec: ArrayLike, tvec: ArrayLike, points_panel_m: ArrayLike
) -> FloatArray:
    """Image pixels (N, 2) of panel-frame points (N, 3) for a pose (distortion-free camera)."""
    P = _points(points_panel_m, 3, "points_panel_m")
    uv, _ = cv2.projectPoints(
        P, np.asarray(rvec, np.float64), np.asarray(tvec, np.float64), np.asarray(K), None
    )
    return np.asarray(uv.reshape(-1, 2), dtype=np.float64)


def reprojection_rms_px(
    K: ArrayLike, rvec: ArrayLike, tvec: ArrayLike, points_panel_m: ArrayLike, uv_px: ArrayLike
) -> float:
    """RMS distance between observed and reprojected points [px]."""
    d = project(K, rvec, tvec, points_panel_m) - _points(uv_px, 2, "uv_px")
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def solve_planar_pnp(
    points_panel_m: ArrayLike, uv_px: ArrayLike, K: ArrayLike, refine: bool = True
) -> tuple[FloatArray, FloatArray]:
    """Pose of a planar target from >= 4 correspondences: IPPE, then Levenberg-Marquardt.

    Parameters
    ----------
    points_panel_m : (N, 3) target points in the panel frame (x = 0) [m].
    uv_px : (N, 2) their image positions [px].
    K : (3, 3) intrinsics (undistorted image).
    refine : polish the IPPE solution with ``cv2.solvePnPRefineLM``.

    Returns
    -------
    rvec, tvec : (3,) rotation vector and translation of the panel in the camera frame [rad, m].
    """
    P = _points(points_panel_m, 3, "points_panel_m")
    uv = _points(uv_px, 2, "uv_px")
    if P.shape[0] != uv.shape[0] or P.shape[0] < 4:
        raise ValueError(f"need >= 4 matching points, have {P.shape[0]} and {uv.shape[0]}")
    Km = np.asarray(K, dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(P, uv, Km, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise ValueError("IPPE found no pose")
    if refine:
        rvec, tvec = cv2.solvePnPRefineLM(P, uv, Km, None, rvec, tvec)
    return np.asarray(rvec, np.float64).reshape(3), np.asarray(tvec, np.float64).reshape(3)


def plane_homography(K: ArrayLike, rvec: ArrayLike, tvec: ArrayLike) -> FloatArray:
    """Homography from panel-plane ``(y, z, 1)`` [m] to image pixels for a pose."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
    H = np.asarray(K, np.float64) @ np.column_stack([R[:, 1], R[:, 2], np.asarray(tvec).reshape(3)])
    return np.asarray(H / H[2, 2], dtype=np.float64)


def view_angle_rad(rvec: ArrayLike, tvec: ArrayLike) -> float:
    """Angle between the target normal (towards the camera) and the ray to the camera [rad].

    0 when the target faces the camera squarely; above pi/2 the camera sees its back.
    """
    R, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
    t = np.asarray(tvec, np.float64).reshape(3)
    normal_to_camera = -R[:, 0]  # panel x points into the panel, away from the viewer
    to_camera = -t / max(float(np.linalg.norm(t)), 1e-12)
    return math.acos(max(-1.0, min(1.0, float(normal_to_camera @ to_camera))))


def panel_in_body(
    rvec: ArrayLike, tvec: ArrayLike, R_body_camera: ArrayLike, t_body_camera_m: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Panel pose in the body frame: (target centre position [m], panel rpy (ZYX) [rad])."""
    R_cp, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
    Rbc = np.asarray(R_body_camera, np.float64)
    p = Rbc @ np.asarray(tvec, np.float64).reshape(3) + np.asarray(t_body_camera_m, np.float64)
    return p, matrix_to_rpy(Rbc @ R_cp)


def camera_pose_covariance(
    K: ArrayLike, rvec: ArrayLike, tvec: ArrayLike, points_panel_m: ArrayLike, sigma_px: float
) -> FloatArray:
    """First-order covariance of ``[rvec, tvec]`` from reprojection: sigma^2 (J^T J)^-1.

    Parameters
    ----------
    points_panel_m : (N, 3) the inlier points that carry the pose [m].
    sigma_px : per-coordinate pixel noise [px].

    Returns
    -------
    (6, 6) covariance of ``[rvec (rad), tvec (m)]``.
    """
    P = _points(points_panel_m, 3, "points_panel_m")
    _, J = cv2.projectPoints(
        P, np.asarray(rvec, np.float64), np.asarray(tvec, np.float64), np.asarray(K), None
    )
    J6 = np.asarray(J[:, :6], dtype=np.float64)  # d(u, v) / d(rvec, tvec)
    info = J6.T @ J6
    return np.asarray(sigma_px**2 * np.linalg.pinv(info), dtype=np.float64)


def line_of_sight_covariance(
    tvec: ArrayLike, quad_px: ArrayLike, size_sigma_px: float
) -> FloatArray:
    """(6, 6) covariance of ``[rvec, tvec]`` from an error in the target's apparent size.

    A target that looks ``dw`` px wider than it is seems ``r dw / w`` nearer along the line of
    sight ``u = t / r``: ``Sigma_tt = (r sigma / w)^2 u u^T`` with ``w`` the mean width of the
    projected target ``quad_px`` (4, 2) [px]; rotation is unaffected.
    """
    t = np.asarray(tvec, np.float64).reshape(3)
    q = _points(quad_px, 2, "quad_px")
    w = 0.5 * (float(np.linalg.norm(q[1] - q[0])) + float(np.linalg.norm(q[2] - q[3])))
    r = float(np.linalg.norm(t))
    C = np.zeros((6, 6))
    if w > 0 and r > 0:
        u = t / r
        C[3:, 3:] = (r * size_sigma_px / w) ** 2 * np.outer(u, u)
    return C


def body_pose_jacobian(
    rvec: ArrayLike,
    tvec: ArrayLike,
    R_body_camera: ArrayLike,
    t_body_camera_m: ArrayLike,
    step: float = 1e-6,
) -> FloatArray:
    """(6, 6) Jacobian of ``[p_body, rpy_body]`` with respect to ``[rvec, tvec]`` (numerical)."""
    x0 = np.concatenate([np.asarray(rvec, np.float64), np.asarray(tvec, np.float64)])

    def f(x: FloatArray) -> FloatArray:
        p, rpy = panel_in_body(x[:3], x[3:], R_body_camera, t_body_camera_m)
        return np.concatenate([p, rpy])

    y0 = f(x0)
    J = np.zeros((6, 6))
    for i in range(6):
        dx = np.zeros(6)
        dx[i] = step
        dy = f(x0 + dx) - y0
        dy[3:] = (dy[3:] + np.pi) % (2 * np.pi) - np.pi  # angles may wrap
        J[:, i] = dy / step
    return J


def body_covariance(
    rvec: ArrayLike,
    tvec: ArrayLike,
    R_body_camera: ArrayLike,
    t_body_camera_m: ArrayLike,
    cov_camera: ArrayLike,
    position_floor_m: float,
    angle_floor_rad: float,
) -> FloatArray:
    """Covariance of ``[p_body, rpy_body]``: J Sigma_cam J^T + diag(floor^2)."""
    J = body_pose_jacobian(rvec, tvec, R_body_camera, t_body_camera_m)
    C = J @ np.asarray(cov_camera, np.float64) @ J.T
    C = 0.5 * (C + C.T)
    C += np.diag([position_floor_m**2] * 3 + [angle_floor_rad**2] * 3)
    return np.asarray(C, dtype=np.float64)


def target_rpy_in_camera(rvec: ArrayLike) -> FloatArray:
    """Orientation of the target in the camera frame as ZYX roll, pitch, yaw [rad].

    The target frame has OpenCV axes (x to the right along the template's width, y down its
    height, z into the target), so a target facing the camera squarely and upright gives
    (0, 0, 0). ``R_cam_target = Rz(yaw) Ry(pitch) Rx(roll)`` about the camera's axes: yaw
    turns the target about the optical axis (in-plane), pitch about the image's vertical
    (target turned left/right), roll about the image's horizontal (tilted back/forward).
    """
    R_cp, _ = cv2.Rodrigues(np.asarray(rvec, np.float64))
    return matrix_to_rpy(R_cp @ R_PANEL_TARGET)


def rotation_angle_deg(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Angle of the rotation between two orientations [deg]."""
    d = np.asarray(R_a, np.float64).T @ np.asarray(R_b, np.float64)
    c = max(-1.0, min(1.0, (float(np.trace(d)) - 1.0) / 2.0))
    return math.degrees(math.acos(c))


def rpy_angle_deg(rpy_a: ArrayLike, rpy_b: ArrayLike) -> float:
    """Angle of the rotation between two ZYX orientations [deg]."""
    return rotation_angle_deg(rpy_to_matrix(*np.asarray(rpy_a)), rpy_to_matrix(*np.asarray(rpy_b)))
