"""Runtime configuration: loop rates and how simulated trials start."""

from __future__ import annotations

from pydantic import Field

from .base import StrictModel


class TrialStartConfig(StrictModel):
    """Where a simulated trial may start (random, seeded)."""

    wall_clearance_m: float = Field(1.0, ge=0)
    """Minimum distance of the vehicle's outline from the tank walls and floor [m]."""
    structure_clearance_m: float = Field(1.0, ge=0)
    """Minimum distance of the vehicle's outline from the docking structure [m]."""
    vehicle_radius_m: float = Field(0.95, gt=0)
    """Radius of a circle around the vehicle centre containing hulls and probes [m]."""
    depth_range_m: tuple[float, float] = (1.5, 3.8)
    """Start depth range [m]."""


class CameraBlackoutConfig(StrictModel):
    """Camera frames go black for a while once the mission reaches a phase."""

    enabled: bool = False
    """Inject the blackout."""
    phase: str = "homing"
    """Mission phase whose first entry starts the blackout clock (a Phase value) [-]."""
    after_s: float = Field(3.0, ge=0)
    """Delay from entering that phase to the start of the blackout [s]."""
    duration_s: float = Field(6.0, gt=0)
    """Length of the blackout [s]."""


class DvlDropoutConfig(StrictModel):
    """DVL readings lost in bursts (bottom lock lost, acoustic interference)."""

    enabled: bool = False
    """Inject the dropouts."""
    burst_rate_hz: float = Field(0.05, ge=0)
    """Mean rate at which bursts start [1/s]."""
    burst_duration_s: float = Field(4.0, gt=0)
    """Length of one burst [s]."""


class FalseDetectionConfig(StrictModel):
    """Wrong panel detections mixed into the detector's output."""

    enabled: bool = False
    """Inject them."""
    rate_hz: float = Field(0.2, ge=0)
    """Mean rate of injected detections [1/s]."""
    position_error_m: float = Field(1.0, gt=0)
    """Size of their position error [m] (a random direction)."""
    yaw_error_deg: float = Field(20.0, ge=0)
    """Size of their yaw error [deg] (random sign)."""


class SoftwareFaultConfig(StrictModel):
    """A bug in the on-board software: the controller raises at a given mission time."""

    controller_raises_after_s: float | None = Field(None, ge=0)
    """The controller raises RuntimeError at its first step this long after the mission
    started (vehicle clock); null = never. Exercises the safe stop: thrusters neutral first [s]."""


class FaultsConfig(StrictModel):
    """Faults injected between the vehicle and the algorithms (seeded)."""

    camera_extrinsics_error_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Miscalibrated camera mount: the algorithms believe the camera sits this far (body x, y,
    z) from where it is [m]. Biases every detection, hence the pre-docking pose."""
    camera_blackout: CameraBlackoutConfig = CameraBlackoutConfig()
    dvl_dropout: DvlDropoutConfig = DvlDropoutConfig()
    false_detections: FalseDetectionConfig = FalseDetectionConfig()
    software: SoftwareFaultConfig = SoftwareFaultConfig()


class RuntimeConfig(StrictModel):
    """The sensors -> EKF -> mission -> controller -> allocator loop (it runs at
    ``control.rate_hz``, the rate the controller gains are designed for)."""

    detector_every_nth_frame: int = Field(1, ge=1)
    """Run the panel detector on every n-th camera frame [-]."""
    trial_start: TrialStartConfig = TrialStartConfig()
    """Random starts of simulated trials."""
    faults: FaultsConfig = FaultsConfig()
    """Fault injection (all off by default)."""
    recording_jpeg_quality: int = Field(90, ge=30, le=100)
    """JPEG quality of the camera frames ``iauv dock --record`` writes; while recording, the
    stack sees the decoded JPEG, so that a replay is exact [-]."""
