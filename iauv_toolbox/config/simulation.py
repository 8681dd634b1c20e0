"""Simulator configuration: physics step, water current, perturbation thruster, water optics."""

from __future__ import annotations

from .base import StrictModel


class SimConfig(StrictModel):
    """The MuJoCo simulator."""
