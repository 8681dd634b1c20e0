"""Simulator configuration: physics step, water current, perturbation thruster, water optics,
the plant's deviations from the on-board model and the profiles that draw them."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from .base import StrictModel, Vec3, nonnegative_each
from .plant import PlantConfig, ProfilesConfig
from .water import WaterOpticsConfig


class CurrentConfig(StrictModel):
    """Water current: a constant part plus a slow, seeded random variation.

    The variation is an Ornstein-Uhlenbeck process per NED axis (zero mean, standard
    deviation ``variation_std_m_s``, correlation time ``variation_time_constant_s``).
    The current is uniform in space and irrotational.
    """

    constant_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    """Constant current velocity in NED [m/s]."""
    variation_std_m_s: Vec3 = (0.01, 0.01, 0.0)
    """Stationary standard deviation of the random variation per NED axis [m/s]."""
    variation_time_constant_s: float = Field(60.0, gt=0)
    """Correlation time of the random variation [s]."""

    _nn = field_validator("variation_std_m_s")(nonnegative_each)


class PerturbationConfig(StrictModel):
    """The perturbation thruster of paper §7 (a Seaeye MCT 1 next to the panel).

    Its setpoint is redrawn every ``redraw_period_s`` uniformly in
    [``setpoint_min``, ``setpoint_max``] of ``max_thrust_kgf``. The thrust makes a round
    turbulent jet (top-hat core of length ``decay_constant * nozzle_diameter_m``, then a
    centre-line speed falling as 1/distance with a Gaussian radial profile whose half-speed
    radius grows as ``spread_rate * distance``). The jet's RMS velocity over the vehicle adds
    to the water velocity the vehicle's damping sees. Defaults are calibrated so a stationary vehicle at the 0.7 m
    pre-docking point feels 3-20 N (paper §7).
    """

    enabled: bool = False
    """Run the perturbation thruster (the paper ran half of its trials with it)."""
    position_panel_m: Vec3 = (-0.7, -2.5, 0.0)
    """Nozzle position in the panel frame [m] (beside the space in front of the panel)."""
    direction_panel: Vec3 = (0.0, 1.0, 0.0)
    """Direction of the jet in the panel frame (normalised on use) [-]."""
    max_thrust_kgf: float = Field(14.0, gt=0)
    """Maximum forward thrust of the perturbation thruster [kgf] (MCT 1: 14 kgf)."""
    setpoint_min: float = Field(0.3, ge=0, le=1)
    """Lower bound of the random setpoint, fraction of max thrust [-]."""
    setpoint_max: float = Field(0.7, ge=0, le=1)
    """Upper bound of the random setpoint, fraction of max thrust [-]."""
    redraw_period_s: float = Field(20.0, gt=0)
    """Time between setpoint redraws [s]."""
    response_time_s: float = Field(2.0, gt=0)
    """First-order time constant of the jet at the vehicle following a setpoint change
    (propeller spin-up and jet development) [s]."""
    nozzle_diameter_m: float = Field(0.15, gt=0)
    """Diameter of the thruster's duct (jet exit) [m]."""
    decay_constant: float = Field(5.8, gt=0)
    """Round-jet centre-line decay constant B in U_c = B U_0 d / x [-] (about 5.8 measured)."""
    spread_rate: float = Field(0.094, gt=0, lt=1)
    """Half-speed radius per unit distance along the jet [-] (about 0.094 measured)."""
    sample_grid: tuple[int, int, int] = (5, 5, 5)
    """Points per body axis (x, y, z) of the grid over the vehicle's bounding box at which the
    jet is sampled; their RMS speed enters the damping [-]."""

    @model_validator(mode="after")
    def _check(self) -> PerturbationConfig:
        if self.setpoint_min > self.setpoint_max:
            raise ValueError("sim.perturbation.setpoint_min must not exceed setpoint_max")
        if sum(c * c for c in self.direction_panel) < 1e-12:
            raise ValueError("sim.perturbation.direction_panel must not be zero")
        if min(self.sample_grid) < 1:
            raise ValueError("sim.perturbation.sample_grid needs at least one point per axis")
        return self


TextureFilter = Literal["trilinear", "bilinear_mipmap", "bilinear"]


class RenderConfig(StrictModel):
    """Speed options of the camera's OpenGL pass that change the rendered pixels (the
    defaults keep MuJoCo's own rendering)."""

    texture_filter: TextureFilter = "trilinear"
    """Minification filter of 2-D textures (target, tank tiles, floor): ``trilinear`` is
    MuJoCo's (OpenGL ``LINEAR_MIPMAP_LINEAR``); ``bilinear_mipmap`` samples the nearest mipmap
    level only (``LINEAR_MIPMAP_NEAREST``), ``bilinear`` the full-size image (``LINEAR``,
    aliasing far away). Software OpenGL spends much of a frame sampling the target's texture
    when it fills the view: docked, ``bilinear_mipmap`` took ~3 ms off ~11 ms of CPU per
    frame and changed ~80 k pixels by a few counts (PSNR 38-46 dB against ``trilinear``,
    below the sensor noise), but the detector lost 1 of 9 benchmark detections at 1-4 m and
    its worst error grew from 28 to 36 mm, and in closed loop the detector's time grew by
    what the GL pass saved; hence off (``benchmarks/camera_render.py``,
    ``benchmarks/closed_loop_throughput.py --texture-filter``) [-]."""


class SimConfig(StrictModel):
    """The MuJoCo simulator."""

    physics_step_s: float = Field(0.002, gt=0, le=0.02)
    """MuJoCo integration step (``implicitfast``) [s]."""
    hydro_substeps: int = Field(5, ge=1, le=50)
    """Physics steps per control tick. Damping (except the linear rotational part, which
    MuJoCo integrates implicitly), buoyancy, weight, current, perturbation and external
    wrench are recomputed once per tick and held in between; sensors and contacts are
    polled once per tick; thruster lag is integrated by MuJoCo every step [-]."""
    surface_transition_m: float = Field(0.3, gt=0)
    """Buoyancy falls linearly from full to zero as the centre of buoyancy rises from
    this far below the surface to this far above it (a crude surfacing model) [m]."""
    vehicle_friction: float = Field(0.3, gt=0, le=2.0)
    """Coulomb friction of the vehicle's geoms; MuJoCo uses the larger coefficient of a
    contact pair, so keep it at or below the funnels' friction [-]."""
    contact_margin_m: float = Field(0.0, ge=0, le=0.05)
    """MuJoCo contact margin of the vehicle's geoms [m]."""
    current: CurrentConfig = CurrentConfig()
    """Water current."""
    perturbation: PerturbationConfig = PerturbationConfig()
    """The paper's perturbation thruster."""
    optics: WaterOpticsConfig = WaterOpticsConfig()
    """Water optics of the rendered camera."""
    render: RenderConfig = RenderConfig()
    """Speed options of the camera's OpenGL pass that change the image (off by default)."""
    plant: PlantConfig = PlantConfig()
    """How the simulated vehicle differs from the on-board model ``vehicle`` (defaults: not at
    all). ``--profile realistic|hard`` replaces it by a draw from ``profiles``."""
    profiles: ProfilesConfig = ProfilesConfig()
    """Distributions of the ``realistic`` and ``hard`` plant profiles, drawn per trial."""
