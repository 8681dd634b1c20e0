"""How the water looks to the camera: colour attenuation, haze, turbidity, lighting.

The simulated camera applies the usual single-scattering underwater image-formation model
(McGlamery 1980, Jaffe 1990; simplified as in Akkaynak & Treibitz 2018) per colour channel c
to the rendered, lit scene radiance ``J_c`` at range ``r`` along the pixel's ray:

    I_c = J_c exp(-beta_c r) + B_c (1 - exp(-beta_c r)),
    beta_c = absorption_c + turbidity * scattering_c,

so red fades first, distant things sink into a blue-green veiling light ``B`` and a higher
turbidity (more suspended particles) shortens the visible range. MuJoCo's own linear fog is
written into the model too (for the interactive viewer) with the green channel's visibility.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, field_validator

from .base import StrictModel, Vec3, nonnegative_each

OpticsModel = Literal["beer_lambert", "mujoco_fog", "clear"]


class WaterOpticsConfig(StrictModel):
    """Water optics and lighting of the rendered camera."""

    model: OpticsModel = "beer_lambert"
    """Image formation: ``beer_lambert`` (per-channel attenuation + veiling light from the
    depth buffer), ``mujoco_fog`` (MuJoCo's linear single-colour fog only, faster) or
    ``clear`` (no water effect, for debugging) [-]."""
    absorption_rgb_1_m: Vec3 = (0.35, 0.07, 0.05)
    """Absorption coefficient per channel (R, G, B) [1/m]; pure water absorbs red strongly
    (about 0.35 /m at 650 nm, 0.05-0.07 /m at 450-550 nm, Pope & Fry 1997)."""
    scattering_rgb_1_m: Vec3 = (0.10, 0.09, 0.10)
    """Scattering coefficient per channel at turbidity 1 (clean tank water) [1/m]."""
    turbidity: float = Field(1.0, ge=0.0, le=50.0)
    """Multiplier of the scattering coefficient: 1 = clean tank, 5-10 = murky harbour [-]."""
    veiling_light_rgb: Vec3 = (0.03, 0.22, 0.27)
    """Colour of the water itself far away (backscatter / background), linear 0-1 [-]."""
    visibility_contrast: float = Field(0.02, gt=0.0, lt=1.0)
    """Contrast ratio that defines the visible range r_vis = -ln(contrast) / beta (green) [-];
    used for MuJoCo's fog end and for the far clipping distance."""
    far_clip_m: float = Field(30.0, gt=1.0)
    """Far clipping distance of the camera [m]; beyond it only veiling light is seen."""
    near_clip_m: float = Field(0.02, gt=0.0)
    """Near clipping distance of the camera [m]."""
    pixel_noise_std: float = Field(1.5, ge=0.0)
    """Std of additive Gaussian sensor noise per pixel and channel [8-bit counts]."""
    ambient_light: float = Field(0.35, ge=0.0, le=1.0)
    """Ambient light intensity of the scene (daylight diffused through the water) [-]."""
    headlight: float = Field(0.25, ge=0.0, le=1.0)
    """Diffuse intensity of MuJoCo's headlight at the camera (the vehicle's lamps) [-]."""
    overhead_light: float = Field(0.6, ge=0.0, le=1.0)
    """Diffuse intensity of the light from the surface, straight down [-]."""
    shadows: bool = False
    """Render shadows; costs about 4x render time with software OpenGL [-]."""
    tessellation_slices: int = Field(8, ge=6, le=64)
    """Slices of rendered capsules and cylinders (MuJoCo ``quality.numslices``); fewer is
    faster with software OpenGL, funnel capsules are a few pixels wide [-].
    """
    antialias_samples: int = Field(0, ge=0, le=16)
    """Multisample anti-aliasing samples of the offscreen buffer (MuJoCo
    ``quality.offsamples``; MuJoCo's default is 4). 0 = no anti-aliasing: with software
    OpenGL (llvmpipe) 4x MSAA more than doubles the frame time (resolving the multisampled
    buffer on read-back) and changes only edge pixels, which the water model and sensor noise
    soften anyway; it also keeps segmentation labels exact at edges [-]."""
    plane_grid_m: float = Field(0.5, gt=0.0)
    """Spacing of the rendering grid of large visual planes such as the water surface
    (MuJoCo plane ``size[2]``) [m]. MuJoCo lights per vertex, but all lights here are
    directional and the surface has no specular term, so a coarse grid looks the same while a
    fine one costs ~5 ms per frame in vertex work (MuJoCo caps it at 200 x 200 cells)."""

    _nn = field_validator("absorption_rgb_1_m", "scattering_rgb_1_m", "veiling_light_rgb")(
        nonnegative_each
    )

    def attenuation_rgb_1_m(self) -> tuple[float, float, float]:
        """Beam attenuation beta_c = absorption_c + turbidity * scattering_c [1/m]."""
        a, s = self.absorption_rgb_1_m, self.scattering_rgb_1_m
        return (
            a[0] + self.turbidity * s[0],
            a[1] + self.turbidity * s[1],
            a[2] + self.turbidity * s[2],
        )

    def visibility_m(self) -> float:
        """Range at which the contrast of a dark-on-bright target drops to
        ``visibility_contrast`` in the least attenuated channel [m] (capped at far_clip_m)."""
        beta = min(self.attenuation_rgb_1_m())
        if beta <= 0.0:
            return self.far_clip_m
        return min(self.far_clip_m, -math.log(self.visibility_contrast) / beta)
