"""Vehicle configuration: Girona 500 rigid body, hydrodynamics, thrusters, probes, camera.

Defaults are the public Girona 500 figures of REFERENCE.md §2. Positions are in the body
frame (x forward, y starboard, z down) relative to the body origin, which is the vehicle's
centre (the point the paper measures docking distances from) and its centre of gravity.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from .base import StrictModel, Vec3, Vec6, nonnegative_each, positive_each


class HullConfig(StrictModel):
    """A cylindrical hull along body x."""

    name: str
    """Name of the hull: the simulator's MuJoCo geom and how layout and collision messages
    call it; unique among the vehicle's parts (hulls, frame boxes, probes)."""
    center_m: Vec3
    """Hull centre in the body frame [m]."""
    radius_m: float = Field(gt=0)
    """Hull radius [m]."""
    length_m: float = Field(gt=0)
    """Hull length along body x [m]."""


class FrameBoxConfig(StrictModel):
    """A box of the vehicle's frame (what joins the hulls), for collision and looks."""

    name: str
    """Name of the box: the simulator's MuJoCo geom and how layout and collision messages call
    it; unique among the vehicle's parts (hulls, frame boxes, probes)."""
    center_m: Vec3
    """Box centre in the body frame [m]."""
    half_size_m: Vec3
    """Half extents along body x, y, z [m]."""

    _pos = field_validator("half_size_m")(positive_each)


class ThrusterConfig(StrictModel):
    """One thruster: where it is, which way it pushes, how strong and how fast it is."""

    name: str
    """Name of the thruster: the simulator's MuJoCo actuator (at site ``thruster_<name>``),
    its label in plots and in a profile's drawn weak thruster; unique among the thrusters."""
    position_m: Vec3
    """Thrust point in the body frame [m]."""
    direction: Vec3
    """Unit vector of positive thrust in the body frame [-]."""
    max_forward_n: float = Field(gt=0)
    """Force at setpoint +1 [N]."""
    max_reverse_n: float = Field(gt=0)
    """Magnitude of the force at setpoint -1 [N]."""
    time_constant_s: float = Field(gt=0)
    """First-order lag from commanded to produced force [s]."""

    @field_validator("direction")
    @classmethod
    def _unit(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        n = sum(c * c for c in v) ** 0.5
        if abs(n - 1.0) > 1e-6:
            raise ValueError(f"direction must be a unit vector, has norm {n:.6f}")
        return v


class ThrusterModelConfig(StrictModel):
    """Setpoint -> force curve shared by simulator and allocator.

    ``force = max_forward_n * s**exponent`` for ``s >= 0`` and
    ``-max_reverse_n * abs(s)**exponent`` for ``s < 0``: propeller thrust grows with
    ``n * abs(n)`` of the propeller speed, and setpoints command speed, hence exponent 2.
    """

    exponent: float = Field(2.0, ge=1.0, le=3.0)
    """Exponent of the setpoint -> force curve [-]."""
    deadband: float = Field(0.0, ge=0.0, lt=0.5)
    """Setpoint magnitude below which the thruster produces no force [-]."""


class ProbeConfig(StrictModel):
    """A docking probe: a rod along body x ending in a tip."""

    name: str
    """Name of the probe: the simulator's MuJoCo geom (its tip the site ``<name>_tip``) and how
    layout and seating messages call it; unique among the vehicle's parts. Probe i pairs with
    ``panel.funnels[i]``."""
    base_m: Vec3
    """Where the rod leaves the vehicle, body frame [m]."""
    tip_m: Vec3
    """The probe tip (its foremost point), body frame [m]."""
    radius_m: float = Field(0.015, gt=0)
    """Rod radius [m]."""

    @model_validator(mode="after")
    def _forward(self) -> ProbeConfig:
        if self.tip_m[0] <= self.base_m[0]:
            raise ValueError(f"probe {self.name}: tip_m must be ahead (larger x) of base_m")
        return self


class CameraConfig(StrictModel):
    """Forward-looking camera (the paper's Bumblebee2, one eye of it)."""

    position_m: Vec3 = (0.2, 0.0, 0.0)
    """Optical centre in the body frame [m]."""
    mount_rpy_deg: Vec3 = (0.0, 0.0, 0.0)
    """Extra roll, pitch, yaw of the camera relative to looking straight ahead [deg]."""
    hfov_deg: float = Field(45.0, gt=10.0, lt=150.0)
    """Horizontal field of view [deg]. The Girona's camera has about 55 deg; with the 0.32 m
    target (narrow enough for the hulls to clear its pedestal) 45 deg images it as large as
    55 deg imaged a 0.40 m one: 65 px wide at 4 m, where the detector still finds it (50 deg:
    22 of 24 test views found, 45 deg: 24 of 24)."""
    width_px: int = Field(640, ge=64, le=4096)
    """Image width [px]."""
    height_px: int = Field(480, ge=48, le=4096)
    """Image height [px]."""
    rate_hz: float = Field(10.0, gt=0, le=60)
    """Frame rate [Hz]."""
    latency_s: float = Field(0.05, ge=0, le=2.0)
    """Delay from exposure to the frame being available (processing, links) [s]."""


class VelocityLimitsConfig(StrictModel):
    """Body velocity limits used by the controllers."""

    surge_m_s: float = Field(0.5, gt=0)
    """Max forward speed [m/s]."""
    sway_m_s: float = Field(0.25, gt=0)
    """Max lateral speed [m/s]."""
    heave_m_s: float = Field(0.4, gt=0)
    """Max vertical speed [m/s]."""
    yaw_rate_rad_s: float = Field(0.3, gt=0)
    """Max yaw rate [rad/s]."""


def _default_hulls() -> tuple[HullConfig, ...]:
    return (
        HullConfig(name="port", center_m=(0.0, -0.35, -0.15), radius_m=0.075, length_m=1.5),
        HullConfig(name="starboard", center_m=(0.0, 0.35, -0.15), radius_m=0.075, length_m=1.5),
        HullConfig(name="bottom", center_m=(-0.05, 0.0, 0.33), radius_m=0.085, length_m=1.4),
    )


def _default_frame() -> tuple[FrameBoxConfig, ...]:
    return (
        FrameBoxConfig(
            name="upper_frame", center_m=(-0.25, 0.0, -0.15), half_size_m=(0.35, 0.28, 0.03)
        ),
        FrameBoxConfig(
            name="side_frame_port", center_m=(-0.25, -0.35, 0.1), half_size_m=(0.35, 0.02, 0.2)
        ),
        FrameBoxConfig(
            name="side_frame_starboard", center_m=(-0.25, 0.35, 0.1), half_size_m=(0.35, 0.02, 0.2)
        ),
    )


def _thr(name: str, pos: Vec3, d: Vec3) -> ThrusterConfig:
    return ThrusterConfig(
        name=name,
        position_m=pos,
        direction=d,
        max_forward_n=95.0,
        max_reverse_n=105.0,
        time_constant_s=0.2,
    )


def _default_thrusters() -> tuple[ThrusterConfig, ...]:
    return (
        _thr("surge_port", (-0.330, -0.259, -0.021), (1.0, 0.0, 0.0)),
        _thr("surge_starboard", (-0.330, 0.259, -0.021), (1.0, 0.0, 0.0)),
        _thr("heave_bow", (0.535, 0.0, -0.314), (0.0, 0.0, 1.0)),
        _thr("heave_stern", (-0.583, 0.0, -0.314), (0.0, 0.0, 1.0)),
        _thr("sway", (-0.063, 0.031, -0.021), (0.0, 1.0, 0.0)),
    )


def _default_probes() -> tuple[ProbeConfig, ...]:
    return (
        ProbeConfig(name="probe_port", base_m=(0.70, -0.50, -0.15), tip_m=(0.90, -0.50, -0.15)),
        ProbeConfig(name="probe_starboard", base_m=(0.70, 0.50, -0.15), tip_m=(0.90, 0.50, -0.15)),
        ProbeConfig(name="probe_bottom", base_m=(0.60, 0.0, 0.50), tip_m=(0.90, 0.0, 0.50)),
    )


class VehicleConfig(StrictModel):
    """Girona 500 I-AUV (REFERENCE.md §2)."""

    name: str = "girona500"
    """Name of the vehicle: the simulator's MuJoCo model is ``iauv_<name>``."""
    mass_kg: float = Field(98.0, gt=0)
    """Rigid-body (dry) mass [kg]; gravity and buoyancy act on this mass only."""
    inertia_kg_m2: Vec3 = (8.0, 8.0, 8.0)
    """Principal moments of inertia about the body axes at the centre of gravity [kg m^2]."""
    added_mass: Vec6 = (49.0, 49.0, 49.0, 0.0, 0.0, 0.0)
    """Added mass diagonal [kg, kg, kg, kg m^2, kg m^2, kg m^2]."""
    damping_linear: Vec6 = (0.0, 0.0, 0.0, 130.0, 130.0, 130.0)
    """Linear damping diagonal [N s/m (X,Y,Z), N m s/rad (K,M,N)]."""
    damping_quadratic: Vec6 = (148.0, 148.0, 148.0, 180.0, 180.0, 180.0)
    """Quadratic damping diagonal [N s^2/m^2 (X,Y,Z), N m s^2/rad^2 (K,M,N)]."""
    center_of_buoyancy_m: Vec3 = (0.0, 0.0, -0.05)
    """Centre of buoyancy in the body frame [m]; above the CG (negative z) for passive stability."""
    net_buoyancy_n: float = Field(0.0, ge=-100.0, le=100.0)
    """Buoyancy minus weight [N]; positive floats the vehicle up. 0 = neutrally buoyant."""
    gravity_m_s2: float = Field(9.81, gt=0)
    """Gravitational acceleration [m/s^2]."""
    hulls: tuple[HullConfig, ...] = Field(default_factory=_default_hulls, min_length=1)
    """The hulls (cylinders along body x)."""
    frame: tuple[FrameBoxConfig, ...] = Field(default_factory=_default_frame)
    """Boxes of the frame joining the hulls."""
    thrusters: tuple[ThrusterConfig, ...] = Field(default_factory=_default_thrusters, min_length=4)
    """Thrusters in the order of the setpoint vector."""
    thruster_model: ThrusterModelConfig = ThrusterModelConfig()
    """Setpoint -> force curve."""
    probes: tuple[ProbeConfig, ...] = Field(default_factory=_default_probes, min_length=1)
    """Docking probes, one per funnel, in the same order as the panel's funnels."""
    camera: CameraConfig = CameraConfig()
    """The forward camera."""
    dvl_position_m: Vec3 = (-0.35, 0.0, 0.42)
    """DVL mount (aft, low) in the body frame [m]; it measures the velocity of this point."""
    velocity_limits: VelocityLimitsConfig = VelocityLimitsConfig()
    """Body velocity limits."""

    _pos_inertia = field_validator("inertia_kg_m2")(positive_each)
    _nn = field_validator("added_mass", "damping_linear", "damping_quadratic")(nonnegative_each)

    @model_validator(mode="after")
    def _cb_above_cg(self) -> VehicleConfig:
        if self.center_of_buoyancy_m[2] >= 0:
            raise ValueError(
                "vehicle.center_of_buoyancy_m: z must be negative (buoyancy above the centre of "
                "gravity) or roll and pitch are not passively stable"
            )
        names = [t.name for t in self.thrusters]
        if len(set(names)) != len(names):
            raise ValueError(f"vehicle.thrusters: duplicate names in {names}")
        return self


ControllerBackend = Literal["pid", "mpc"]
