"""Typed, time-stamped measurements every vehicle back end delivers.

Stamps are seconds on the vehicle's clock (simulated time in the simulator, the board's
boot clock on the vehicle), never the wall clock of the machine running the algorithms.
Constructors validate shapes and finiteness, so a NaN reading is rejected where it enters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..types import FloatArray, vector


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name}: non-finite value {v}")


@dataclass(frozen=True)
class AhrsMeasurement:
    """Attitude [rad] (roll, pitch, yaw: body to NED, ZYX) and body angular rates [rad/s]."""

    stamp_s: float
    rpy_rad: FloatArray
    rates_rad_s: FloatArray

    def __post_init__(self) -> None:
        _finite("AHRS stamp", self.stamp_s)
        object.__setattr__(self, "rpy_rad", vector(self.rpy_rad, 3, "AHRS rpy_rad"))
        object.__setattr__(self, "rates_rad_s", vector(self.rates_rad_s, 3, "AHRS rates_rad_s"))


@dataclass(frozen=True)
class DvlMeasurement:
    """Velocity of the DVL's mount point in the body frame [m/s]; ``valid`` is bottom lock."""

    stamp_s: float
    velocity_m_s: FloatArray
    valid: bool = True
    mount_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    """Where it was measured, body frame [m] (for the lever-arm correction)."""

    def __post_init__(self) -> None:
        _finite("DVL stamp", self.stamp_s)
        object.__setattr__(self, "velocity_m_s", vector(self.velocity_m_s, 3, "DVL velocity_m_s"))
        object.__setattr__(self, "mount_m", vector(self.mount_m, 3, "DVL mount_m"))


@dataclass(frozen=True)
class DepthMeasurement:
    """Depth of the pressure sensor (taken as the vehicle centre's) [m], positive down."""

    stamp_s: float
    depth_m: float

    def __post_init__(self) -> None:
        _finite("depth", self.stamp_s, self.depth_m)


@dataclass(frozen=True)
class GpsMeasurement:
    """Horizontal position fix [m] in the tank's NED frame; only available at the surface."""

    stamp_s: float
    north_m: float
    east_m: float

    def __post_init__(self) -> None:
        _finite("GPS", self.stamp_s, self.north_m, self.east_m)


@dataclass(frozen=True)
class UsblMeasurement:
    """Acoustic position fix of the vehicle [m] in NED."""

    stamp_s: float
    position_m: FloatArray

    def __post_init__(self) -> None:
        _finite("USBL stamp", self.stamp_s)
        object.__setattr__(self, "position_m", vector(self.position_m, 3, "USBL position_m"))


@dataclass(frozen=True)
class CameraFrame:
    """One image with what is needed to measure in it.

    ``image`` is H x W x 3 uint8 RGB. ``K`` is the 3 x 3 intrinsic matrix (OpenCV optical frame:
    x right, y down, z forward). ``R_body_camera`` / ``t_body_camera_m`` map optical-frame
    points into the body frame: ``p_body = R @ p_cam + t``. ``stamp_s`` is the exposure time;
    the frame may be delivered later (latency).
    """

    stamp_s: float
    image: NDArray[np.uint8]
    K: FloatArray
    R_body_camera: FloatArray
    t_body_camera_m: FloatArray

    def __post_init__(self) -> None:
        _finite("camera stamp", self.stamp_s)
        img = np.asarray(self.image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"camera image must be HxWx3 uint8, is {img.shape} {img.dtype}")
        K = np.asarray(self.K, dtype=np.float64)
        R = np.asarray(self.R_body_camera, dtype=np.float64)
        if K.shape != (3, 3) or R.shape != (3, 3):
            raise ValueError(f"K and R_body_camera must be (3, 3), are {K.shape}, {R.shape}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "R_body_camera", R)
        object.__setattr__(
            self, "t_body_camera_m", vector(self.t_body_camera_m, 3, "t_body_camera_m")
        )


Measurement = (
    AhrsMeasurement
    | DvlMeasurement
    | DepthMeasurement
    | GpsMeasurement
    | UsblMeasurement
    | CameraFrame
)


@dataclass(frozen=True)
class ThrusterCommand:
    """Normalised thruster setpoints in [-1, 1], one per configured thruster, with a stamp."""

    stamp_s: float
    setpoints: FloatArray

    def __post_init__(self) -> None:
        _finite("thruster command stamp", self.stamp_s)
        s = np.asarray(self.setpoints, dtype=np.float64)
        if s.ndim != 1:
            raise ValueError(f"setpoints must be 1-D, is {s.shape}")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"setpoints must be finite, are {s.tolist()}")
        if np.any(np.abs(s) > 1.0 + 1e-9):
            raise ValueError(f"setpoints must be in [-1, 1], are {s.tolist()}")
        object.__setattr__(self, "setpoints", np.clip(s, -1.0, 1.0))
