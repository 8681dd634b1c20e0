"""What the panel detector hands to the estimator."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..types import FloatArray, vector


@dataclass(frozen=True)
class PanelDetection:
    """A panel (landmark) seen in one camera frame, expressed in the vehicle body frame.

    ``position_body_m`` is the target centre in the body frame [m]; ``rpy_body_rad`` the
    panel frame's orientation relative to the body frame (ZYX) [rad]; ``covariance`` the 6 x 6
    covariance of ``[position_body_m, rpy_body_rad]`` [m^2, rad^2]. ``stamp_s`` is the image's
    exposure stamp (the detection may be delivered later; the estimator replays it there).
    """

    stamp_s: float
    landmark_id: str
    position_body_m: FloatArray
    rpy_body_rad: FloatArray
    covariance: FloatArray
    inliers: int
    reprojection_error_px: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.stamp_s):
            raise ValueError(f"detection stamp must be finite, is {self.stamp_s}")
        object.__setattr__(
            self, "position_body_m", vector(self.position_body_m, 3, "position_body_m")
        )
        object.__setattr__(self, "rpy_body_rad", vector(self.rpy_body_rad, 3, "rpy_body_rad"))
        C = np.asarray(self.covariance, dtype=np.float64)
        if C.shape != (6, 6) or not np.all(np.isfinite(C)):
            raise ValueError(f"detection covariance must be a finite (6, 6) array, is {C.shape}")
        object.__setattr__(self, "covariance", C)
