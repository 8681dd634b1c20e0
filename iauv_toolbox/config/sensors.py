"""Sensor configuration: rates, noise, bias and dropout of the navigation sensors (REFERENCE §2).

Defaults are no better than the datasheets of the sensors the paper's Girona 500 carried
(§7: Teledyne Explorer DVL, Valeport pressure sensor, Tritech AHRS) or of sensors of the same
class: the estimator must cope with real noise, ideal sensors would make results meaningless.
All noises are 1-sigma, zero-mean Gaussian unless stated; biases are drawn per run (reset).
"""

from __future__ import annotations

from pydantic import Field

from .base import StrictModel, Vec3


class AhrsConfig(StrictModel):
    """Attitude and heading reference system (Tritech-class, FOG/MEMS)."""

    rate_hz: float = Field(20.0, gt=0, le=1000)
    """Output rate [Hz] (REFERENCE §2: 20 Hz)."""
    roll_pitch_noise_std_deg: float = Field(0.1, ge=0)
    """White noise on roll and pitch [deg] (datasheets: 0.1-0.2 deg)."""
    heading_noise_std_deg: float = Field(0.5, ge=0)
    """White noise on heading [deg] (datasheets: 0.5-1 deg)."""
    heading_bias_std_deg: float = Field(0.5, ge=0)
    """Stationary std of the slowly varying heading bias (first-order Gauss-Markov) [deg]."""
    heading_bias_time_constant_s: float = Field(300.0, gt=0)
    """Correlation time of the heading bias [s]."""
    rate_noise_std_deg_s: float = Field(0.2, ge=0)
    """White noise on each body angular rate [deg/s]."""
    rate_bias_std_deg_s: float = Field(0.05, ge=0)
    """Constant gyro bias per axis, drawn per run [deg/s]."""
    dropout_probability: float = Field(0.0, ge=0, lt=1)
    """Probability that a reading is lost [-]."""


class DvlConfig(StrictModel):
    """Doppler velocity log (Teledyne Explorer class), measuring the velocity of its mount."""

    rate_hz: float = Field(5.0, gt=0, le=100)
    """Ping rate [Hz] (REFERENCE §2: 5 Hz)."""
    velocity_noise_std_m_s: float = Field(0.01, ge=0)
    """White noise per body axis [m/s] (single-ping precision at low speed ~1 cm/s)."""
    scale_factor_std: float = Field(0.004, ge=0)
    """Std of the per-run scale-factor error (long-term accuracy ~0.4-0.7 %) [-]."""
    dropout_probability: float = Field(0.03, ge=0, lt=1)
    """Probability that a ping gives no reading (lost bottom lock, bubbles) [-]."""
    min_altitude_m: float = Field(0.5, ge=0)
    """Below this altitude over the floor there is no bottom lock (reading invalid) [m]."""
    max_altitude_m: float = Field(80.0, gt=0)
    """Above this altitude there is no bottom lock [m]."""


class DepthSensorConfig(StrictModel):
    """Pressure sensor (Valeport class), read as depth of the vehicle centre."""

    rate_hz: float = Field(10.0, gt=0, le=200)
    """Output rate [Hz] (REFERENCE §2: 5-10 Hz)."""
    noise_std_m: float = Field(0.015, ge=0)
    """White noise [m] (datasheets ~1-2 cm for a 300 m range sensor)."""
    offset_std_m: float = Field(0.01, ge=0)
    """Std of the per-run offset (zero error, atmospheric pressure) [m]."""
    dropout_probability: float = Field(0.0, ge=0, lt=1)
    """Probability that a reading is lost [-]."""


class GpsConfig(StrictModel):
    """GPS receiver on the vehicle's mast: fixes only at the surface."""

    rate_hz: float = Field(1.0, gt=0, le=20)
    """Fix rate [Hz]."""
    noise_std_m: float = Field(0.5, ge=0)
    """Horizontal white noise per axis [m] (REFERENCE §2: ~0.5 m)."""
    max_depth_m: float = Field(0.2, ge=0)
    """Fixes are produced only while the vehicle centre is shallower than this [m]."""
    dropout_probability: float = Field(0.05, ge=0, lt=1)
    """Probability that a fix is lost while at the surface [-]."""


class UsblConfig(StrictModel):
    """Ultra-short baseline acoustic positioning (transceiver fixed in the tank)."""

    enabled: bool = True
    """Produce USBL fixes [-]. On by default: it is what initialises the EKF of a submerged
    vehicle (paper §4); the paper's tank trials instead started from a teleoperated run."""
    rate_hz: float = Field(1.0, gt=0, le=10)
    """Fix rate [Hz]."""
    transceiver_ned_m: Vec3 = (0.5, 4.0, 0.5)
    """Transceiver position in the tank's NED frame [m]."""
    noise_fraction_of_range: float = Field(0.01, ge=0)
    """Per-axis noise std as a fraction of slant range (REFERENCE §2: ~1 %) [-]."""
    min_noise_std_m: float = Field(0.05, ge=0)
    """Lower bound of the per-axis noise std at short range [m]."""
    latency_s: float = Field(0.5, ge=0, le=5)
    """Delay from the ping (stamp) to the fix being delivered [s]."""
    dropout_probability: float = Field(0.1, ge=0, lt=1)
    """Probability that a fix is lost (multipath, tank walls) [-]."""


class SensorsConfig(StrictModel):
    """All navigation sensors."""

    ahrs: AhrsConfig = AhrsConfig()
    """Attitude and heading reference system."""
    dvl: DvlConfig = DvlConfig()
    """Doppler velocity log (mount position: vehicle.dvl_position_m)."""
    depth: DepthSensorConfig = DepthSensorConfig()
    """Pressure / depth sensor."""
    gps: GpsConfig = GpsConfig()
    """GPS (surface only)."""
    usbl: UsblConfig = UsblConfig()
    """USBL (on by default)."""
