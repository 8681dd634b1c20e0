"""The simulated plant's deviations from the on-board model, and the profiles that draw them.

``vehicle`` is what the on-board code believes (feed-forward, MPC model, allocator, EKF, the
detector's camera calibration). ``sim.plant`` says how the simulated vehicle differs from it:
every field's default is "no deviation", so a configuration without ``sim.plant`` simulates
the vehicle exactly as the on-board code models it (the ``nominal`` profile).

``sim.profiles`` holds the distributions of the ``realistic`` and ``hard`` profiles; a trial
run with ``--profile P`` draws one concrete ``sim.plant`` (plus a water current and, where the
profile says so, a turbidity) from its seed. Ranges and their grounds (REFERENCE §7 and the
issue that introduced them) are documented per field. Fractions are relative errors: a plant
value is the model's times ``1 + frac``; ``±x`` ranges are uniform in ``[-x, +x]``.
"""

from __future__ import annotations

from pydantic import Field, field_validator, model_validator

from .base import StrictModel, Vec3, Vec6, nonnegative_each


def _frac_each(values: tuple[float, ...]) -> tuple[float, ...]:
    """Relative errors must keep the quantity positive: every element in (-0.9, 5]."""
    if any(not -0.9 < v <= 5.0 for v in values):
        raise ValueError(f"every relative error must lie in (-0.9, 5], got {list(values)}")
    return values


def _range(lo_hi: tuple[float, float], name: str) -> tuple[float, float]:
    if lo_hi[0] > lo_hi[1]:
        raise ValueError(f"{name}: lower bound {lo_hi[0]} exceeds upper bound {lo_hi[1]}")
    return lo_hi


class ThrusterPlantConfig(StrictModel):
    """The real thrusters against the allocator's thruster model."""

    gain: tuple[float, ...] = ()
    """Produced / modelled force per thruster, in ``vehicle.thrusters`` order (empty = all 1;
    a weak thruster is e.g. 0.7, a failed one 0) [-]."""
    deadband: float | None = Field(None, ge=0.0, lt=0.5)
    """Setpoint magnitude below which the real thrusters produce nothing (null = the model's
    ``vehicle.thruster_model.deadband``) [-]."""
    time_constant_frac: float = Field(0.0, gt=-0.9, le=5.0)
    """Relative error of every thruster's first-order time constant [-]."""

    @field_validator("gain")
    @classmethod
    def _gains(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if any(not 0.0 <= g <= 2.0 for g in v):
            raise ValueError(f"every thruster gain must lie in [0, 2], got {list(v)}")
        return v


class CameraPlantConfig(StrictModel):
    """The real camera against the calibration the detector is given (``vehicle.camera``).

    The simulator renders a pinhole image and, when any intrinsic error is set, resamples it
    (OpenCV remap) into the image of the real camera: focal length, principal point and radial
    distortion ``x_d = x (1 + k1 r^2 + k2 r^4)`` on normalised coordinates. The detector still
    gets the undistorted calibrated K, as after an imperfect calibration.
    """

    focal_length_frac: float = Field(0.0, gt=-0.5, lt=0.5)
    """Relative error of the real focal length (both axes) [-]."""
    principal_point_offset_px: tuple[float, float] = (0.0, 0.0)
    """Real principal point minus the calibrated one (u, v) [px]."""
    radial_distortion: tuple[float, float] = (0.0, 0.0)
    """Uncorrected radial distortion (k1, k2) on normalised image coordinates [-]."""
    position_offset_m: Vec3 = (0.0, 0.0, 0.0)
    """Real camera position minus the calibrated one, body axes [m]."""
    rotation_offset_deg: Vec3 = (0.0, 0.0, 0.0)
    """Real mount orientation minus the calibrated one (added to ``vehicle.camera.mount_rpy_deg``)
    [deg]."""

    @field_validator("radial_distortion")
    @classmethod
    def _small(cls, v: tuple[float, float]) -> tuple[float, float]:
        if any(abs(k) > 0.5 for k in v):
            raise ValueError(f"radial distortion coefficients must lie in [-0.5, 0.5], got {v}")
        return v


class PlantConfig(StrictModel):
    """How the simulated vehicle differs from the on-board model (defaults: not at all)."""

    mass_frac: float = Field(0.0, gt=-0.5, le=1.0)
    """Relative error of the dry mass (weight and inertia follow; buoyancy keeps
    ``net_buoyancy``) [-]."""
    inertia_frac: Vec3 = (0.0, 0.0, 0.0)
    """Relative error of the principal moments of inertia [-]."""
    added_mass_frac: Vec6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    """Relative error of the added-mass diagonal per DoF [-]."""
    damping_linear_frac: Vec6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    """Relative error of the linear damping per DoF [-]."""
    damping_quadratic_frac: Vec6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    """Relative error of the quadratic damping per DoF [-]."""
    center_of_buoyancy_offset_m: Vec3 = (0.0, 0.0, 0.0)
    """Real centre of buoyancy minus ``vehicle.center_of_buoyancy_m`` (x, y trim the vehicle
    in pitch and roll) [m]."""
    net_buoyancy_offset_n: float = Field(0.0, ge=-50.0, le=50.0)
    """Real net buoyancy minus ``vehicle.net_buoyancy_n`` (> 0: lighter than modelled) [N]."""
    thrusters: ThrusterPlantConfig = ThrusterPlantConfig()
    """Thruster gains, dead band and lag."""
    camera: CameraPlantConfig = CameraPlantConfig()
    """Camera intrinsics and extrinsics."""
    dvl_misalignment_rpy_deg: Vec3 = (0.0, 0.0, 0.0)
    """Rotation of the DVL's axes from the body axes it is assumed to be aligned with [deg]."""
    ahrs_heading_bias_near_panel_deg: float = Field(0.0, ge=-30.0, le=30.0)
    """Heading bias of the compass with the vehicle centre at the target (steel structure);
    it falls as ``1 / (1 + (d / half_distance)^3)`` with the distance d [deg]."""
    ahrs_heading_bias_half_distance_m: float = Field(1.5, gt=0.0)
    """Distance from the target at which that bias has halved [m]."""
    compute_latency_s: float = Field(0.0, ge=0.0, le=1.0)
    """Time from a tick's measurements to its command reaching the thrusters (detector,
    estimator and controller on a companion computer): the simulator applies each command
    this long after it is given [s]."""

    _frac3 = field_validator("inertia_frac")(_frac_each)
    _frac6 = field_validator("added_mass_frac", "damping_linear_frac", "damping_quadratic_frac")(
        _frac_each
    )

    def is_nominal(self) -> bool:
        """True when the plant is exactly the on-board model."""
        return self == PlantConfig()


class ProfileConfig(StrictModel):
    """Distributions of one plant profile, drawn per trial from its seed.

    ``±x`` fields are half-widths of uniform distributions (independent per axis and per
    thruster); ``(lo, hi)`` fields are uniform ranges; a null range is not drawn.
    """

    mass_frac: float = Field(0.0, ge=0.0, lt=0.5)
    """± relative mass error [-]."""
    inertia_frac: float = Field(0.0, ge=0.0, lt=0.9)
    """± relative error of each principal inertia [-]."""
    added_mass_frac: float = Field(0.0, ge=0.0, lt=0.9)
    """± relative added-mass error per DoF [-]."""
    damping_frac: float = Field(0.0, ge=0.0, lt=0.9)
    """± relative error of each linear and quadratic damping coefficient [-]."""
    net_buoyancy_n: tuple[float, float] = (0.0, 0.0)
    """Range of the net buoyancy offset (> 0 floats) [N]."""
    center_of_buoyancy_m: Vec3 = (0.0, 0.0, 0.0)
    """± offset of the centre of buoyancy per body axis [m]."""
    thruster_gain_frac: float = Field(0.0, ge=0.0, lt=0.9)
    """± relative gain error of each thruster [-]."""
    thruster_deadband: tuple[float, float] = (0.0, 0.0)
    """Range of the real thrusters' dead band (fraction of full setpoint) [-]."""
    thruster_time_constant_frac: float = Field(0.0, ge=0.0, lt=0.9)
    """± relative error of the thrusters' time constant [-]."""
    weak_thruster_gain: tuple[float, float] | None = None
    """Range of the gain of one weak thruster (which one is drawn too); null = none [-]."""
    focal_length_frac: float = Field(0.0, ge=0.0, lt=0.5)
    """± relative focal-length error [-]."""
    principal_point_px: float = Field(0.0, ge=0.0)
    """± principal-point error per image axis [px]."""
    radial_k1: float = Field(0.0, ge=0.0, le=0.5)
    """± uncorrected radial distortion k1 [-]."""
    camera_position_m: float = Field(0.0, ge=0.0)
    """± camera position error per body axis [m]."""
    camera_rotation_deg: float = Field(0.0, ge=0.0)
    """± camera mount rotation error per axis [deg]."""
    dvl_misalignment_deg: float = Field(0.0, ge=0.0)
    """± DVL mounting misalignment per axis [deg]."""
    heading_bias_near_panel_deg: tuple[float, float] = (0.0, 0.0)
    """Range of the magnitude of the compass bias at the panel (random sign) [deg]."""
    compute_latency_s: tuple[float, float] = (0.0, 0.0)
    """Range of the compute latency [s]."""
    current_m_s: float = Field(0.0, ge=0.0, le=1.0)
    """The constant water current is drawn horizontal, speed uniform in [0, this], direction
    uniform [m/s]."""
    turbidity: tuple[float, float] | None = None
    """Range of the water turbidity (``sim.optics.turbidity``); null = as configured [-]."""

    _nn = field_validator("center_of_buoyancy_m")(nonnegative_each)

    @model_validator(mode="after")
    def _ranges(self) -> ProfileConfig:
        _range(self.net_buoyancy_n, "net_buoyancy_n")
        _range(self.thruster_deadband, "thruster_deadband")
        _range(self.heading_bias_near_panel_deg, "heading_bias_near_panel_deg")
        _range(self.compute_latency_s, "compute_latency_s")
        if not 0.0 <= self.thruster_deadband[0] and self.thruster_deadband[1] < 0.5:
            raise ValueError("thruster_deadband must lie in [0, 0.5)")
        if self.compute_latency_s[0] < 0.0 or self.compute_latency_s[1] > 1.0:
            raise ValueError("compute_latency_s must lie in [0, 1] s")
        if self.weak_thruster_gain is not None:
            lo, hi = _range(self.weak_thruster_gain, "weak_thruster_gain")
            if lo < 0.0 or hi > 1.0:
                raise ValueError("weak_thruster_gain must lie in [0, 1]")
        if self.turbidity is not None:
            lo, hi = _range(self.turbidity, "turbidity")
            if lo < 0.0 or hi > 50.0:
                raise ValueError("turbidity must lie in [0, 50]")
        return self


def _realistic() -> ProfileConfig:
    return ProfileConfig(
        # weighed vehicle, payload and cabling changes between dives: about 2 %
        mass_frac=0.02,
        # inertia comes from CAD, never measured: about 10 %
        inertia_frac=0.10,
        # tank-identified added mass carries ~10-20 % (REFERENCE §7: less than damping)
        added_mass_frac=0.15,
        # tank-identified damping carries tens of per cent (REFERENCE §7)
        damping_frac=0.20,
        # trimmed slightly positive so that it surfaces on power loss (REFERENCE §7)
        net_buoyancy_n=(0.0, 2.0),
        # trim: 2 mm of CB in x / y tilts the vehicle ~2.4 deg (961 N x 0.05 m restoring arm);
        # the 5 cm metacentric height itself is known to ~10 %
        center_of_buoyancy_m=(0.002, 0.002, 0.005),
        # thrusters differ from their datasheet curve by several per cent, with a dead band
        thruster_gain_frac=0.07,
        thruster_deadband=(0.03, 0.03),
        # tau = 0.2 s is a public-model figure, not a measurement of these thrusters
        thruster_time_constant_frac=0.20,
        # a calibration leaves sub-per-cent focal error and a few pixels of principal point
        focal_length_frac=0.01,
        principal_point_px=4.0,
        # residual radial distortion after rectification (k1 = 0.01: 0.3 px at the corners)
        radial_k1=0.01,
        # a hand-measured camera mount
        camera_position_m=0.005,
        camera_rotation_deg=0.5,
        # a DVL is mounted to about a degree (REFERENCE §7)
        dvl_misalignment_deg=1.0,
        # a compass near the steel panel frame is disturbed (REFERENCE §7: by degrees)
        heading_bias_near_panel_deg=(0.0, 1.0),
        # tens of milliseconds from frame to command on a companion (REFERENCE §7)
        compute_latency_s=(0.06, 0.06),
        current_m_s=0.05,
    )


def _hard() -> ProfileConfig:
    return ProfileConfig(
        mass_frac=0.05,
        inertia_frac=0.20,
        added_mass_frac=0.30,
        damping_frac=0.35,
        net_buoyancy_n=(0.0, 5.0),
        center_of_buoyancy_m=(0.004, 0.004, 0.01),
        thruster_gain_frac=0.07,
        thruster_deadband=(0.03, 0.05),
        thruster_time_constant_frac=0.30,
        # an aged or fouled thruster
        weak_thruster_gain=(0.6, 0.8),
        focal_length_frac=0.01,
        principal_point_px=4.0,
        radial_k1=0.03,
        camera_position_m=0.01,
        camera_rotation_deg=1.0,
        dvl_misalignment_deg=1.0,
        heading_bias_near_panel_deg=(2.0, 2.0),
        compute_latency_s=(0.1, 0.1),
        current_m_s=0.15,
        turbidity=(3.0, 3.0),
    )


class ProfilesConfig(StrictModel):
    """The plant profiles (``nominal`` = ``sim.plant`` as configured, no draw)."""

    realistic: ProfileConfig = Field(default_factory=_realistic)
    """A vehicle as well identified and calibrated as a lab's: what it should meet every day."""
    hard: ProfileConfig = Field(default_factory=_hard)
    """A poorly known vehicle in worse water: one weak thruster, more buoyancy, more current,
    turbid water, a disturbed compass and a slower companion."""


#: Names accepted by ``--profile``.
PROFILE_NAMES = ("nominal", "realistic", "hard")

__all__ = [
    "PROFILE_NAMES",
    "CameraPlantConfig",
    "PlantConfig",
    "ProfileConfig",
    "ProfilesConfig",
    "ThrusterPlantConfig",
]
