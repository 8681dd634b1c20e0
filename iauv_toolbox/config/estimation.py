"""EKF-SLAM configuration (paper §4)."""

from __future__ import annotations

from .base import StrictModel


class EstimationConfig(StrictModel):
    """EKF-SLAM navigation filter."""
