"""EKF-SLAM configuration (paper §4, eq. 1-15).

These are the *filter's* noise assumptions (its Q and R), which a user tunes; the
simulator's true sensor noise lives in ``sensors``. They differ on purpose: a filter that
is to be consistent must cover everything it does not model (AHRS attitude noise and
heading bias, which the paper treats as a noiseless input), so the defaults here are
honestly inflated above the raw sensor noise.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from .base import StrictModel, Vec3, field_validator, nonnegative_each, positive_each


class GateConfig(StrictModel):
    """Chi-square (squared Mahalanobis distance) gates per update type.

    An update whose innovation ``y`` has ``y' S^-1 y`` above the gate is rejected and counted.
    Defaults are those the vehicle's own EKF-SLAM uses (REFERENCE §2): position 30,
    velocity 16, landmark 25. As chi-square quantiles: 30 with 1/2/3 degrees of freedom is
    a false-rejection probability of 4e-8 / 3e-7 / 1.4e-6; 16 with 3 dof is 1.1e-3; 25 with
    6 dof is 3.4e-4. Set a gate to 0 to disable it (accept everything).
    """

    gps: float = Field(30.0, ge=0)
    """GPS (x, y) gate, squared Mahalanobis distance [-] (2 dof)."""
    depth: float = Field(30.0, ge=0)
    """Depth (z) gate, squared Mahalanobis distance [-] (1 dof)."""
    usbl: float = Field(30.0, ge=0)
    """USBL (x, y, z) gate, squared Mahalanobis distance [-] (3 dof)."""
    dvl: float = Field(16.0, ge=0)
    """DVL velocity gate, squared Mahalanobis distance [-] (3 dof)."""
    landmark: float = Field(25.0, ge=0)
    """Landmark (panel) gate, squared Mahalanobis distance [-] (6 dof)."""
    candidate: float = Field(25.0, ge=0)
    """Consistency gate between two sightings of a candidate landmark [-] (6 dof)."""


class ReplayConfig(StrictModel):
    """Bounded buffer of past measurements and filter states for late / out-of-order input."""

    window_s: float = Field(3.0, gt=0, le=60.0)
    """A measurement up to this much older than the newest one is applied at its own stamp
    by restoring an earlier state and replaying; older ones are rejected as too late [s]."""
    snapshot_interval_s: float = Field(0.25, gt=0)
    """Spacing of the stored filter states replay restarts from [s]."""
    max_entries: int = Field(4000, ge=10)
    """Hard cap on buffered measurements (bounds memory whatever the rates) [-]."""


class SanityConfig(StrictModel):
    """Limits beyond which a reading is absurd and rejected before it reaches the state."""

    bounds_margin_m: float = Field(2.0, ge=0)
    """Positions (GPS, USBL, depth) may lie this far outside the tank before being rejected [m]."""
    max_depth_m: float = Field(500.0, gt=0)
    """Depth limit used when no tank is given (TRITON's rating) [m]."""
    gps_max_depth_m: float = Field(0.5, ge=0)
    """A GPS fix while the last depth reading is deeper than this is rejected [m]."""
    dvl_max_speed_m_s: float = Field(2.0, gt=0)
    """DVL readings faster than this are rejected [m/s]."""
    ahrs_max_rate_rad_s: float = Field(3.0, gt=0)
    """AHRS angular rates above this (any axis) are rejected [rad/s]."""
    ahrs_max_tilt_rad: float = Field(1.2, gt=0, le=1.57)
    """AHRS roll or pitch beyond this is rejected (the vehicle is passively stable) [rad]."""
    detection_max_range_m: float = Field(15.0, gt=0)
    """Detections farther than this from the vehicle are rejected [m]."""
    max_time_jump_s: float = Field(60.0, gt=0)
    """A stamp this far ahead of the filter's time is rejected as a clock error [s]."""


class LandmarkConfig(StrictModel):
    """Landmark (panel) mapping."""

    confirm_sightings: int = Field(1, ge=1, le=50)
    """Consistent sightings needed before a new landmark enters the state. 1 = on the first
    sighting, as in the paper; more = candidate validation as the vehicle's own EKF does [-]."""
    candidate_timeout_s: float = Field(5.0, gt=0)
    """A candidate not re-sighted within this time is forgotten [s]."""
    max_landmarks: int = Field(50, ge=1)
    """Landmarks the state may hold [-]."""
    detection_covariance_scale: float = Field(1.0, gt=0)
    """Factor applied to the detector's covariance before use [-]."""


class RecoveryRule(StrictModel):
    """When one update type counts as locked out: its readings have all been gated for a while.

    A streak starts with the first gated reading after an accepted one and ends with the next
    accepted reading. The states the sensor observes are re-initialised from the reading that
    makes the streak reach BOTH ``min_gated`` readings AND ``min_duration_s`` seconds (first
    to last gated stamp): the count alone would fire on a burst from a fast sensor, the time
    alone on a single outlier after a dropout. An isolated outlier (a 0.5 m/s DVL spike, a 1 m
    wrong detection) is therefore gated and never resets anything.
    """

    min_gated: int = Field(3, ge=2)
    """Consecutive gated readings before a reset [-] (>= 2: one reading is never enough)."""
    min_duration_s: float = Field(0.4, ge=0)
    """Time from the first to the latest gated reading of the streak before a reset [s]."""


class RecoveryConfig(StrictModel):
    """Lock-out recovery: re-initialise states a sensor has persistently disagreed with.

    A filter whose estimate has left its own covariance (an unmodelled hard acceleration, a
    forced divergence) gates every reading that would bring it back and coasts on: a lock-out.
    With recovery on, the states a sensor observes are set from its reading with the reading's
    covariance and their cross-covariances zeroed (velocity from the DVL; depth from the
    pressure sensor; x, y from GPS; x, y, z from USBL), counted as ``reset`` in the stats with
    the reason and logged. A landmark whose detections have all been gated is re-mapped from
    the detection (a new landmark by compounding, eq. 14 inverse) only while the vehicle
    estimate is healthy: no DVL / depth / USBL / GPS streak in progress.
    """

    enabled: bool = True
    """Switch recovery on (False = the paper's filter: a gated reading is simply dropped)."""
    dvl: RecoveryRule = RecoveryRule(min_gated=3, min_duration_s=0.35)
    """DVL (5 Hz default): 3 gated readings over >= 0.35 s re-initialise the body velocity."""
    depth: RecoveryRule = RecoveryRule(min_gated=5, min_duration_s=0.4)
    """Pressure depth (10 Hz default): 5 gated readings over >= 0.4 s re-initialise z."""
    usbl: RecoveryRule = RecoveryRule(min_gated=3, min_duration_s=1.5)
    """USBL (1 Hz default): 3 gated fixes over >= 1.5 s re-initialise x, y, z."""
    gps: RecoveryRule = RecoveryRule(min_gated=3, min_duration_s=1.5)
    """GPS (1 Hz default): 3 gated fixes over >= 1.5 s re-initialise x, y."""
    landmark: RecoveryRule = RecoveryRule(min_gated=5, min_duration_s=1.0)
    """Per landmark (5 Hz detections): 5 gated detections over >= 1 s re-map it, if the vehicle
    estimate is healthy."""
    log_length: int = Field(100, ge=1)
    """How many recent reset events ``stats.reset_log`` keeps [-]."""


class EstimationConfig(StrictModel):
    """EKF-SLAM navigation filter (paper §4).

    The noise defaults were calibrated so the filter is consistent (NEES inside its 95 %
    chi-square bounds over 50 Monte-Carlo runs) on the simulator's sensor models with their
    default noise and biases (tests/estimation/test_ekf_consistency.py), and on closed-loop
    flights of the default PID controller in the simulator (NEES in its bounds, no innovation
    overconfident; tests/estimation/test_ekf_recovery.py).
    """

    acceleration_noise_psd: Vec3 = (0.05, 0.05, 0.05)
    """Spectral density q of the white acceleration noise of the constant-velocity model, body
    axes [m^2/s^3]. eq. (4) uses sigma_n^2 = q / dt so the noise added over a time span does not
    depend on how often the filter predicts. 0.05 covers the accelerations of the default PID
    flying 0.5 m depth / 1 m horizontal steps in the simulator (closed-loop DVL NIS max 7.3 of the
    16 gate over 4 seeds; 0.02 already gated and reset once, 0.01 gated ~10 % of the readings):
    tests/estimation/test_ekf_recovery.py. Being white, it is then conservative while holding
    (mean DVL NIS ~0.4 against 3)."""
    position_noise_psd: Vec3 = (2e-4, 2e-4, 2e-4)
    """Extra random walk on the NED position [m^2/s], beyond the paper's model: covers the
    dead-reckoning drift that DVL scale-factor error (0.4 %) and AHRS heading bias (0.5 deg)
    cause at ~0.5 m/s and white velocity noise does not (0 = the paper's eq. 5 alone)."""
    initial_velocity_sigma_m_s: float = Field(0.2, gt=0)
    """Standard deviation of the zero initial velocity, per axis [m/s]."""
    init_depth_max_age_s: float = Field(1.0, gt=0)
    """A GPS fix initialises the filter with a depth reading at most this old [s]."""
    init_from_usbl: bool = True
    """Allow initialisation from a USBL fix (paper: when present and submerged)."""
    gps_sigma_m: float = Field(0.5, gt=0)
    """GPS horizontal noise, per axis [m]."""
    depth_sigma_m: float = Field(0.02, gt=0)
    """Pressure-depth noise [m]."""
    usbl_sigma_m: float = Field(0.05, gt=0)
    """USBL noise floor, per axis [m]."""
    usbl_range_fraction: float = Field(0.01, ge=0)
    """USBL noise growth with slant range (added in quadrature to the floor) [-]."""
    usbl_transceiver_ned_m: Vec3 = (0.5, 4.0, 0.5)
    """Where the USBL head is (for the slant range), NED [m]."""
    dvl_sigma_m_s: float = Field(0.01, gt=0)
    """DVL velocity noise, per axis [m/s]."""
    ahrs_attitude_sigma_rad: Vec3 = (0.003, 0.003, 0.015)
    """Uncertainty of the AHRS roll, pitch, yaw used as input, noise plus heading bias [rad]
    (sensors: 0.1 deg roll/pitch, 0.5 deg heading noise + 0.5 deg heading bias = 0.012 rad).
    Propagated into the landmark updates (the paper takes the attitude as exact)."""
    ahrs_rate_sigma_rad_s: float = Field(0.005, gt=0)
    """AHRS angular-rate noise plus bias (sensors: 0.2 + 0.05 deg/s); enters the DVL lever-arm
    correction [rad/s]."""
    ahrs_timeout_s: float = Field(0.5, gt=0)
    """No attitude for longer than this = stale AHRS: reported, DVL and landmark updates
    that need the attitude are skipped [s]."""
    gates: GateConfig = GateConfig()
    """Chi-square gates."""
    landmarks: LandmarkConfig = LandmarkConfig()
    """Landmark mapping."""
    replay: ReplayConfig = ReplayConfig()
    """Late-measurement replay."""
    sanity: SanityConfig = SanityConfig()
    """Absurd-reading limits."""
    recovery: RecoveryConfig = RecoveryConfig()
    """Lock-out recovery (re-initialisation after persistent gating)."""
    rejection_log_length: int = Field(100, ge=1)
    """How many recent rejection messages ``stats`` keeps [-]."""

    _nn_q = field_validator("acceleration_noise_psd", "position_noise_psd")(nonnegative_each)
    _pos_att = field_validator("ahrs_attitude_sigma_rad")(positive_each)

    @model_validator(mode="after")
    def _window(self) -> EstimationConfig:
        if self.replay.snapshot_interval_s > self.replay.window_s:
            raise ValueError(
                "estimation.replay.snapshot_interval_s must not exceed estimation.replay.window_s"
            )
        return self
