"""Estimation: the paper's EKF-SLAM (§4, eq. 1-15).

- :mod:`.ekf_math`: pure functions (prediction, Joseph-form sparse update, the position,
  DVL and landmark measurement models, landmark initialisation by compounding).
- :mod:`.ekf_slam`: :class:`EkfSlam`, the stateful filter the mission uses (see its docstring).
- :mod:`.gating`: sanity checks, chi-square gates, outcomes and counters.
- :mod:`.replay`: attitude history and the replay buffer for late measurements.
"""

from .ekf_slam import EkfSlam, LandmarkEstimate
from .gating import FilterStats, KindStats, Outcome, ResetEvent, UpdateKind, UpdateResult

__all__ = [
    "EkfSlam",
    "FilterStats",
    "KindStats",
    "LandmarkEstimate",
    "Outcome",
    "ResetEvent",
    "UpdateKind",
    "UpdateResult",
]
