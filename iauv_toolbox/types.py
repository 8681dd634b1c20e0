"""Frame-named value types used at every interface.

World frame NED (north, east, down); body frame x forward, y starboard, z down (Fossen).
Arrays are 1-D float64; constructors check shapes and finiteness and say what was wrong.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def vector(values: ArrayLike, n: int, name: str) -> FloatArray:
    """``values`` as a finite 1-D float64 array of length ``n``; a clear error otherwise."""
    a = np.asarray(values, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), has {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, is {a.tolist()}")
    return a


@dataclass(frozen=True)
class NedPose:
    """Vehicle (or landmark) pose in the world: NED position [m] and roll, pitch, yaw [rad]."""

    north_m: float
    east_m: float
    down_m: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0

    @property
    def position(self) -> FloatArray:
        """[north, east, down] [m]."""
        return np.array([self.north_m, self.east_m, self.down_m])

    @property
    def rpy(self) -> FloatArray:
        """[roll, pitch, yaw] [rad]."""
        return np.array([self.roll_rad, self.pitch_rad, self.yaw_rad])

    @staticmethod
    def from_arrays(position: ArrayLike, rpy: ArrayLike = (0.0, 0.0, 0.0)) -> NedPose:
        p = vector(position, 3, "position")
        a = vector(rpy, 3, "rpy")
        return NedPose(*(float(v) for v in p), *(float(v) for v in a))


@dataclass(frozen=True)
class BodyTwist:
    """Body-frame velocity: u, v, w [m/s] and p, q, r [rad/s]."""

    u_m_s: float = 0.0
    v_m_s: float = 0.0
    w_m_s: float = 0.0
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0

    def as_array(self) -> FloatArray:
        """[u, v, w, p, q, r]."""
        return np.array(
            [self.u_m_s, self.v_m_s, self.w_m_s, self.p_rad_s, self.q_rad_s, self.r_rad_s]
        )

    @staticmethod
    def from_array(nu: ArrayLike) -> BodyTwist:
        return BodyTwist(*(float(v) for v in vector(nu, 6, "body twist")))


@dataclass(frozen=True)
class BodyWrench:
    """Body-frame force [N] and moment [N m]: X, Y, Z, K, M, N."""

    x_n: float = 0.0
    y_n: float = 0.0
    z_n: float = 0.0
    k_nm: float = 0.0
    m_nm: float = 0.0
    n_nm: float = 0.0

    def as_array(self) -> FloatArray:
        """[X, Y, Z, K, M, N]."""
        return np.array([self.x_n, self.y_n, self.z_n, self.k_nm, self.m_nm, self.n_nm])

    @staticmethod
    def from_array(tau: ArrayLike) -> BodyWrench:
        return BodyWrench(*(float(v) for v in vector(tau, 6, "body wrench")))


@dataclass(frozen=True)
class VehicleState:
    """Pose and body twist at a time stamp (what a controller consumes)."""

    stamp_s: float
    pose: NedPose
    twist: BodyTwist = field(default_factory=BodyTwist)
