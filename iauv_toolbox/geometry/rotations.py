"""Rotations in the marine (Fossen) convention.

``rpy_to_matrix(roll, pitch, yaw)`` is the body-to-world rotation
:math:`R = R_z(\\psi) R_y(\\theta) R_x(\\phi)` (ZYX Euler angles), so a body vector ``v_b``
is ``R @ v_b`` in NED. Poses are ``(position (3,), rpy (3,))`` pairs in NED.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def wrap_angle(angle: ArrayLike) -> FloatArray | float:
    """Wrap an angle (or array of angles) to [-pi, pi) [rad]."""
    a = np.asarray(angle, dtype=np.float64)
    w = (a + np.pi) % (2.0 * np.pi) - np.pi
    return float(w) if w.ndim == 0 else w


def rot_x(a: float) -> FloatArray:
    """Rotation about x by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> FloatArray:
    """Rotation about y by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> FloatArray:
    """Rotation about z by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Body-to-world rotation from ZYX Euler angles [rad]: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_rpy(R: ArrayLike) -> FloatArray:
    """ZYX Euler angles [roll, pitch, yaw] [rad] of a rotation matrix (inverse of rpy_to_matrix)."""
    M = np.asarray(R, dtype=np.float64)
    if M.shape != (3, 3):
        raise ValueError(f"R must be (3, 3), is {M.shape}")
    (m00, _, _), (m10, _, _), (m20, m21, m22) = M.tolist()  # Python floats: cheaper to index
    pitch = -math.asin(max(-1.0, min(1.0, m20)))
    roll = math.atan2(m21, m22)
    yaw = math.atan2(m10, m00)
    return np.array([roll, pitch, yaw])


def skew(v: ArrayLike) -> FloatArray:
    """Skew-symmetric matrix S(v) with S(v) @ w = v x w."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def compose_pose(
    p_a: ArrayLike, rpy_a: ArrayLike, p_ab: ArrayLike, rpy_ab: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Compound pose ``a (+) ab``: pose of frame b in the world given b relative to a.

    p_b = p_a + R_a p_ab,  R_b = R_a R_ab.
    """
    Ra = rpy_to_matrix(*np.asarray(rpy_a, dtype=np.float64))
    Rab = rpy_to_matrix(*np.asarray(rpy_ab, dtype=np.float64))
    p_b = np.asarray(p_a, dtype=np.float64) + Ra @ np.asarray(p_ab, dtype=np.float64)
    return p_b, matrix_to_rpy(Ra @ Rab)


def relative_pose(
    p_a: ArrayLike, rpy_a: ArrayLike, p_b: ArrayLike, rpy_b: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Pose of frame b expressed in frame a: ``(-)a (+) b``."""
    Ra = rpy_to_matrix(*np.asarray(rpy_a, dtype=np.float64))
    Rb = rpy_to_matrix(*np.asarray(rpy_b, dtype=np.float64))
    p = Ra.T @ (np.asarray(p_b, dtype=np.float64) - np.asarray(p_a, dtype=np.float64))
    return p, matrix_to_rpy(Ra.T @ Rb)


def euler_yaw_rate(roll: float, pitch: float, q: float, r: float) -> float:
    """Heading rate from body rates, ``psi_dot = (q sin(phi) + r cos(phi)) / cos(theta)`` [rad/s]."""
    return (q * math.sin(roll) + r * math.cos(roll)) / math.cos(pitch)
