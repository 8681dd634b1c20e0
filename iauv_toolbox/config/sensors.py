"""Sensor configuration: rates, noise, bias and dropout of the navigation sensors (REFERENCE §2)."""

from __future__ import annotations

from .base import StrictModel


class SensorsConfig(StrictModel):
    """All navigation sensors."""
