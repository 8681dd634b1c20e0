"""How the water looks to the camera: colour attenuation, haze, turbidity."""

from __future__ import annotations

from .base import StrictModel


class WaterOpticsConfig(StrictModel):
    """Water optics of the rendered camera."""
