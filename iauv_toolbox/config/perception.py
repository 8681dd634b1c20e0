"""Panel detector configuration (paper §4.1)."""

from __future__ import annotations

from .base import StrictModel


class PerceptionConfig(StrictModel):
    """ORB panel detector."""
