"""World configuration: the water tank and the docking panel with its funnels (paper §3, §7).

Panel frame: origin at the centre of the target's surface; x along the docking direction
(into the panel, away from an approaching vehicle), y to the right of a docked vehicle, z down.
A docked vehicle has the panel's yaw; the panel is upright (roll = pitch = 0), so its
landmark estimate has roll and pitch near zero.
"""

from __future__ import annotations

import math

from pydantic import Field, model_validator

from .base import StrictModel, Vec3


class FixtureConfig(StrictModel):
    """A fixed obstacle standing in the tank, as a vertical cylinder (its plan view)."""

    name: str = Field(min_length=1)
    """What it is (for messages)."""
    north_m: float
    """Centre, north [m]."""
    east_m: float
    """Centre, east [m]."""
    radius_m: float = Field(gt=0.0, le=5.0)
    """Radius that encloses it in plan view [m]."""


class TankConfig(StrictModel):
    """A rectangular tank; NED origin at its north-west-top corner (the water surface)."""

    size_m: Vec3 = (16.0, 8.0, 5.0)
    """Extent along north, east, down [m] (paper §7: 16 x 8 x 5 m)."""
    fixtures: tuple[FixtureConfig, ...] = (
        FixtureConfig(name="perturbation thruster", north_m=13.9, east_m=1.35, radius_m=0.25),
    )
    """Known obstacles in the tank, which the mission keeps its search viewpoints clear of as
    of the walls (``mission.search.wall_margin_m`` from their radius). Default: the
    perturbation thruster beside the space in front of the panel (its 0.3 m duct along east
    and its post, ``sim.perturbation.position_panel_m`` at the default ``panel.pose``); a
    search viewpoint that the wall margin had moved next to it put the vehicle's hull
    against it during the yaw sweep (realistic profile, seed 7050)."""
    water_density_kg_m3: float = Field(1000.0, gt=900, lt=1100)
    """Water density [kg/m^3] (fresh tank water)."""
    atmospheric_pressure_pa: float = Field(101325.0, gt=50000, lt=150000)
    """Pressure at the surface [Pa]."""


class PanelPoseConfig(StrictModel):
    """Where the panel's target centre is in the tank."""

    north_m: float = 14.6
    """Target centre, north [m]."""
    east_m: float = 4.0
    """Target centre, east [m]."""
    down_m: float = 3.0
    """Target centre, depth [m]."""
    yaw_deg: float = Field(0.0, ge=-180.0, le=180.0)
    """Docking heading: the yaw a docked vehicle has [deg]."""


class FunnelConfig(StrictModel):
    """One funnel receptacle, on the same axis as its probe when docked."""

    name: str
    """Name of the funnel: the prefix of the simulator's MuJoCo geoms that make it
    (``<name>_wall_NN``, ``_rim_NN``, ``_bore_NN``, ``_stop``, ``_mount``) and how layout
    messages call it; unique among the funnels. Funnel i receives ``vehicle.probes[i]``."""
    center_yz_m: tuple[float, float]
    """Funnel axis position in the panel frame (y, z) [m]."""


def _default_funnels() -> tuple[FunnelConfig, ...]:
    return (
        FunnelConfig(name="funnel_port", center_yz_m=(-0.50, -0.15)),
        FunnelConfig(name="funnel_starboard", center_yz_m=(0.50, -0.15)),
        FunnelConfig(name="funnel_bottom", center_yz_m=(0.0, 0.50)),
    )


class FunnelGeometryConfig(StrictModel):
    """Shape shared by all funnels (REFERENCE §3: a cone of capsules closed by a back stop)."""

    mouth_radius_m: float = Field(0.08, gt=0)
    """Inner radius at the mouth [m]."""
    throat_clearance_m: float = Field(0.004, gt=0, le=0.005)
    """Throat inner radius minus probe radius [m] (must be <= 5 mm)."""
    length_m: float = Field(0.10, gt=0)
    """Depth from mouth to throat (the back stop) along the funnel axis [m]."""
    throat_length_m: float = Field(0.025, ge=0)
    """Length of the cylindrical bore (throat radius) ending at the back stop, part of
    ``length_m``; it centres the probe within the clearance once seated [m]."""
    mouth_setback_m: float = Field(0.24, ge=-1.0, le=2.0)
    """Panel-frame x of the mouth plane: how far the mouths sit behind the target surface [m]."""
    wall_segments: int = Field(16, ge=8, le=64)
    """Number of capsules around the cone [-]."""
    wall_thickness_m: float = Field(0.008, gt=0)
    """Capsule radius of the wall [m]."""
    friction: float = Field(0.5, gt=0, le=2.0)
    """Coulomb friction coefficient probe-funnel [-]; seating needs friction < cot(wall angle)."""
    seat_axial_tolerance_m: float = Field(0.01, gt=0)
    """A probe counts as seated when its tip is within this distance of its throat, along the
    funnel axis [m]."""
    seat_radial_tolerance_m: float = Field(0.01, gt=0)
    """... and within this distance of the funnel axis [m]."""

    def half_angle_rad(self, probe_radius_m: float) -> float:
        """Half-angle of the cone wall to the funnel axis [rad]."""
        throat = probe_radius_m + self.throat_clearance_m
        return math.atan2(self.mouth_radius_m - throat, self.length_m - self.throat_length_m)

    @model_validator(mode="after")
    def _bore_inside(self) -> FunnelGeometryConfig:
        if self.throat_length_m >= self.length_m:
            raise ValueError(
                f"panel.funnel_geometry.throat_length_m ({self.throat_length_m}) must be shorter "
                f"than length_m ({self.length_m}): the cone needs some length"
            )
        return self


class TargetConfig(StrictModel):
    """The texture-rich flat target between the funnels (paper §3, §4.1)."""

    width_m: float = Field(0.32, gt=0)
    """Target width (panel y) [m]. 0.32 m leaves the upper hulls (inner edges 0.275 m off the
    centre line) 11.5 cm of lateral clearance, more than 1.25 x the mouth radius, so the
    funnels alone define the capture range (``mission.layout.capture_factor``)."""
    height_m: float = Field(0.24, gt=0)
    """Target height (panel z) [m]; 4:3 like the template image."""
    template_file: str = "panel_target.png"
    """Template image: a file name in the package's data folder or a path [-]."""
    pedestal_depth_m: float = Field(0.40, gt=0)
    """The target stands on a pedestal this deep, from the target surface to the back plate [m]."""


class StructureConfig(StrictModel):
    """The rest of the docking structure."""

    back_plate_thickness_m: float = Field(0.04, gt=0)
    """Thickness of the plate the funnels and pedestal are fixed to [m]."""
    back_plate_half_size_yz_m: tuple[float, float] = (0.75, 0.95)
    """Half extents of the back plate along panel y and z [m]."""
    back_plate_center_z_m: float = 0.30
    """Panel-frame z of the back-plate centre [m]."""
    mockup_panels_z_m: float = 0.95
    """Panel-frame z of the T-valve and hot-stab mock-up panels [m]."""
    legs_to_floor: bool = True
    """Build legs from the back plate to the tank floor."""


class PanelConfig(StrictModel):
    """The I-AUV friendly docking panel."""

    pose: PanelPoseConfig = PanelPoseConfig()
    target: TargetConfig = TargetConfig()
    funnels: tuple[FunnelConfig, ...] = Field(default_factory=_default_funnels, min_length=1)
    funnel_geometry: FunnelGeometryConfig = FunnelGeometryConfig()
    structure: StructureConfig = StructureConfig()

    @model_validator(mode="after")
    def _back_plate_behind(self) -> PanelConfig:
        throat_x = self.funnel_geometry.mouth_setback_m + self.funnel_geometry.length_m
        if self.target.pedestal_depth_m < throat_x:
            raise ValueError(
                f"panel.target.pedestal_depth_m ({self.target.pedestal_depth_m}) must reach past the "
                f"funnel throats at x = {throat_x:.3f} m so the back plate closes them"
            )
        return self
