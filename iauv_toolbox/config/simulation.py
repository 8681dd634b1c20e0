"""Simulator configuration: physics step, water current, perturbation thruster, water optics."""

from __future__ import annotations

from .base import StrictModel
from .water import WaterOpticsConfig


class SimConfig(StrictModel):
    """The MuJoCo simulator."""

    optics: WaterOpticsConfig = WaterOpticsConfig()
    """Water optics of the rendered camera."""
