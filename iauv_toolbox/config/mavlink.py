"""The vehicle over MAVLink: who is who on the link, which message carries what, timing and
failsafes of the companion (``iauv dock --vehicle mavlink``) and of the board emulator
(``iauv boards``). Conventions follow ArduSub / BlueOS (REFERENCE §5)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from .base import StrictModel

#: Messages a board may be configured to send, by kind of reading.
ATTITUDE_MESSAGES = ("ATTITUDE", "ATTITUDE_QUATERNION")
DEPTH_MESSAGES = ("SCALED_PRESSURE2",)
GPS_MESSAGES = ("GPS_RAW_INT",)
USBL_MESSAGES = ("GPS_INPUT", "GLOBAL_VISION_POSITION_ESTIMATE")
DVL_MESSAGES = ("VISION_POSITION_DELTA", "VISION_SPEED_ESTIMATE")
CAMERA_MESSAGES = ("CAMERA_IMAGE_CAPTURED",)
SENSOR_MESSAGES = (
    ATTITUDE_MESSAGES + DEPTH_MESSAGES + GPS_MESSAGES + USBL_MESSAGES + DVL_MESSAGES
) + CAMERA_MESSAGES


class BoardConfig(StrictModel):
    """One board on the vehicle's link: a MAVLink component of the vehicle's system."""

    name: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")
    """Name used in reports, logs and failsafe messages [-]."""
    component_id: int = Field(ge=1, le=255)
    """Its MAVLink component id (1 = MAV_COMP_ID_AUTOPILOT1) [-]."""
    sends: tuple[str, ...] = ()
    """Sensor messages this board sends; the companion takes each reading only from the
    board configured for it (a message from another component is counted and ignored) [-]."""
    thrusters: bool = False
    """This board drives the thrusters (takes the actuator commands and COMMAND_LONG arming) [-]."""

    @model_validator(mode="after")
    def _known(self) -> BoardConfig:
        bad = [m for m in self.sends if m not in SENSOR_MESSAGES]
        if bad:
            raise ValueError(f"unknown sensor message(s) {bad}; known: {list(SENSOR_MESSAGES)}")
        return self


class PwmConfig(StrictModel):
    """PWM of ArduSub-style pass-through thruster outputs (RC_CHANNELS_OVERRIDE)."""

    neutral_us: int = Field(1500, ge=800, le=2200)
    """Pulse width of zero thrust [µs]."""
    min_us: int = Field(1100, ge=800, le=2200)
    """Pulse width of full reverse (setpoint -1) [µs]; nothing below it is ever sent."""
    max_us: int = Field(1900, ge=800, le=2200)
    """Pulse width of full forward (setpoint +1) [µs]; nothing above it is ever sent."""

    @model_validator(mode="after")
    def _order(self) -> PwmConfig:
        if not self.min_us < self.neutral_us < self.max_us:
            raise ValueError(
                f"need min_us < neutral_us < max_us, have {self.min_us}, "
                f"{self.neutral_us}, {self.max_us}"
            )
        return self


class ChannelConfig(StrictModel):
    """Where one thruster (in ``vehicle.thrusters`` order) is on the board."""

    channel: int = Field(ge=1, le=18)
    """RC channel (RC_CHANNELS_OVERRIDE, 1-18) or control index + 1 (SET_ACTUATOR_CONTROL_TARGET,
    1-8) [-]."""
    reversed: bool = False
    """The thruster is mounted or wired reversed: the sign of its setpoint flips on the wire [-]."""


def _default_boards() -> tuple[BoardConfig, ...]:
    return (
        BoardConfig(
            name="thrusters",
            component_id=1,
            sends=("ATTITUDE", "SCALED_PRESSURE2"),
            thrusters=True,
        ),
        BoardConfig(
            name="sensors",
            component_id=158,
            sends=(
                "VISION_POSITION_DELTA",
                "GPS_RAW_INT",
                "GPS_INPUT",
                "CAMERA_IMAGE_CAPTURED",
            ),
        ),
    )


class SensorStaleConfig(StrictModel):
    """How long a reading may be missing before the companion calls its sensor stale."""

    attitude_s: float = Field(0.5, gt=0)
    """Attitude (AHRS, 20 Hz): the mission cannot fly without it [s]."""
    depth_s: float = Field(1.5, gt=0)
    """Depth (10 Hz) [s]."""


class PlausibilityConfig(StrictModel):
    """Readings outside these bounds are physically absurd: rejected where they enter (counted),
    the estimator never sees them."""

    max_depth_m: float = Field(1000.0, gt=0)
    """Deepest plausible depth (pressure below vacuum or above this is rejected) [m]."""
    min_depth_m: float = Field(-2.0, le=0)
    """Shallowest plausible depth (a sensor in air reads about 0) [m]."""
    max_speed_m_s: float = Field(5.0, gt=0)
    """Fastest plausible DVL speed (the vehicle does 0.5 m/s) [m/s]."""
    max_rate_rad_s: float = Field(5.0, gt=0)
    """Fastest plausible body angular rate [rad/s]."""
    max_future_s: float = Field(0.5, gt=0)
    """A stamp this far ahead of the companion's clock (once mapped) is rejected [s]."""
    max_position_m: float = Field(10000.0, gt=0)
    """Largest plausible distance of a GPS / USBL fix from the tank frame's origin [m]."""


class CameraStreamConfig(StrictModel):
    """The camera as the companion reads it (OpenCV VideoCapture on a thread of its own)."""

    enabled: bool = True
    """Read camera frames [-]."""
    source: str = "http://127.0.0.1:8554/camera.mjpg"
    """A stream URL OpenCV's FFmpeg back end opens, or a device index ("0") [-]."""
    stamp: Literal["embedded", "receipt"] = "embedded"
    """Where a frame's capture time comes from: "embedded" reads the time-code strip the board
    emulator burns in below each image (board clock); "receipt" takes the time the frame was
    read minus ``receipt_latency_s`` (a real camera) [-]."""
    receipt_latency_s: float = Field(0.05, ge=0, le=2)
    """Exposure-to-read latency assumed with ``stamp: receipt`` [s]."""
    max_frame_age_s: float = Field(0.5, gt=0)
    """A frame older than this when the loop takes it is dropped and counted, not detected [s]."""
    lockstep_wait_s: float = Field(3.0, gt=0)
    """Lockstep only: how long (wall) to wait for an announced frame to arrive on the stream
    before giving up on it (counted) [s]."""
    reconnect_s: float = Field(1.0, gt=0)
    """A stream that fails is re-opened after this [s]."""


class SigningConfig(StrictModel):
    """MAVLink 2 signing. The key itself lives in its own file, never in this configuration."""

    enabled: bool = False
    """Sign every message sent and accept only correctly signed, fresh ones [-]."""
    key_file: str | None = None
    """File holding the 32-byte secret (32 raw bytes or 64 hex characters); make one with
    ``iauv keygen FILE``; ``--key-file`` overrides and switches signing on [-]."""
    companion_state_file: str | None = None
    """Where the companion keeps its signing timestamps between runs; null = the key file's
    name + ``.companion.json`` [-]."""
    boards_state_file: str | None = None
    """Where the board emulator keeps its signing timestamps; null = the key file's name +
    ``.boards.json`` [-]."""
    companion_link_id: int = Field(1, ge=0, le=255)
    """Signing link id of the companion's messages [-]."""
    boards_link_id: int = Field(0, ge=0, le=255)
    """Signing link id of the boards' messages [-]."""

    @model_validator(mode="after")
    def _key(self) -> SigningConfig:
        if self.enabled and not self.key_file:
            raise ValueError("signing is enabled but no key_file is given")
        return self

    def state_file(self, role: Literal["companion", "boards"]) -> str:
        """The state file of one end (``role``)."""
        given = self.companion_state_file if role == "companion" else self.boards_state_file
        if given:
            return given
        if not self.key_file:
            raise ValueError("no signing key_file")
        return f"{self.key_file}.{role}.json"


class EmulatorConfig(StrictModel):
    """``iauv boards``: the simulator behind the boards' link."""

    connect: str = "udpout:127.0.0.1:14550"
    """pymavlink connection string the boards send from (the port companions listen on) [-]."""
    profile: Literal["plain", "ardusub"] = "plain"
    """"ardusub" accepts RC_CHANNELS_OVERRIDE only from ``mavlink.gcs_system_id`` and only
    when armed, as ArduSub does [-]."""
    command_timeout_s: float = Field(1.0, gt=0, le=1.0)
    """Failsafe: no actuator command for this long -> thrusters neutral (lockstep: simulated
    time) [s]."""
    companion_heartbeat_timeout_s: float = Field(5.0, gt=0)
    """Failsafe: companion heartbeat not heard for this long -> thrusters neutral and disarmed
    (latched until re-armed) (lockstep: simulated time). 5 s is ArduSub's GCS failsafe: five
    missed 1 Hz beats, which a link losing 20 % of its packets misses once in ~3000 windows,
    three (3 s) once in 125 [s]."""
    video_host: str = "127.0.0.1"
    """Address the MJPEG camera stream is served on (loopback) [-]."""
    video_port: int = Field(8554, ge=0, le=65535)
    """Port of the MJPEG camera stream (0 = any free port) [-]."""
    jpeg_quality: int = Field(90, ge=30, le=100)
    """JPEG quality of the served frames [-]."""
    lockstep_idle_resend_s: float = Field(0.3, gt=0)
    """Lockstep: with no command for this long (wall), the boards resend the last step's
    closing SYSTEM_TIME so a lost packet cannot deadlock the two sides [s]."""
    wait_for_companion_s: float = Field(60.0, gt=0)
    """Give up (exit 2) when no companion heartbeat arrives for this long after start (wall) [s]."""
    max_sim_s: float = Field(900.0, gt=0)
    """End the emulation after this much simulated time [s]."""


class MavlinkConfig(StrictModel):
    """The vehicle's boards over MAVLink 2 (dialect ardupilotmega)."""

    connect: str = "udpin:127.0.0.1:14550"
    """pymavlink connection string of the companion (``iauv dock --connect`` overrides) [-]."""
    vehicle_system_id: int = Field(1, ge=1, le=255)
    """System id of the vehicle's boards [-]."""
    companion_system_id: int = Field(255, ge=1, le=255)
    """System id the companion sends as (ArduSub takes RC overrides only from its GCS system id,
    SYSID_MYGCS, 255 by default) [-]."""
    companion_component_id: int = Field(191, ge=1, le=255)
    """Component id of the companion (191 = MAV_COMP_ID_ONBOARD_COMPUTER) [-]."""
    gcs_system_id: int = Field(255, ge=1, le=255)
    """The ground-station system id the "ardusub" board profile accepts RC overrides from [-]."""
    boards: tuple[BoardConfig, ...] = Field(default_factory=_default_boards, min_length=1)
    """The boards and what each sends; exactly one drives the thrusters."""
    actuator_message: Literal["RC_CHANNELS_OVERRIDE", "SET_ACTUATOR_CONTROL_TARGET"] = (
        "RC_CHANNELS_OVERRIDE"
    )
    """How thrust is commanded: PWM on ArduSub-style pass-through outputs, or normalised
    controls (-1..1, PX4-style) [-]."""
    channels: tuple[ChannelConfig, ...] = (
        ChannelConfig(channel=1),
        ChannelConfig(channel=2),
        ChannelConfig(channel=3),
        ChannelConfig(channel=4),
        ChannelConfig(channel=5),
    )
    """One entry per thruster, in ``vehicle.thrusters`` order."""
    pwm: PwmConfig = PwmConfig()
    """PWM range of RC_CHANNELS_OVERRIDE outputs."""
    timing: Literal["realtime", "lockstep"] = "realtime"
    """"realtime": both sides run on their own clocks. "lockstep": the boards' simulated time
    advances one ``lockstep_step_s`` per actuator command, so a run is deterministic and
    independent of machine load (every timeout then counts simulated time) [-]."""
    lockstep_step_s: float = Field(0.05, gt=0, le=1)
    """Simulated time the boards advance per actuator command in lockstep (= the control
    period, 1 / control.rate_hz) [s]."""
    lockstep_resend_s: float = Field(0.25, gt=0)
    """Lockstep: resend the command when the step's closing SYSTEM_TIME has not come back after
    this long (wall) [s]."""
    heartbeat_hz: float = Field(1.0, gt=0, le=10)
    """Rate of the companion's (and the boards') HEARTBEAT [Hz]."""
    board_heartbeat_timeout_s: float = Field(5.0, gt=0)
    """A board from which nothing (its heartbeat or any of its streams) has been heard this
    long is lost: 5 s, the convention of ArduSub's failsafes (REFERENCE §5). Heartbeats alone
    (1 Hz) over a link losing 20 % of its datagrams would go silent this long too often [s]."""
    link_timeout_s: float = Field(10.0, gt=0)
    """Wait this long (wall) for every board's first heartbeat, and as long again after that
    for arming, before giving up [s]."""
    timesync_hz: float = Field(1.0, ge=0, le=10)
    """TIMESYNC exchanges per second per board for the clock offset (0 = off) [Hz]."""
    reboot_jump_s: float = Field(1.0, gt=0)
    """A board clock that steps back by more than this is taken as a reboot [s]."""
    sensor_stale: SensorStaleConfig = SensorStaleConfig()
    """Stale limits of the sensors the mission cannot fly without."""
    water_density_kg_m3: float = Field(997.0, gt=900, lt=1100)
    """Water density for depth from pressure: 997 fresh (the tank), 1025 sea [kg/m^3]."""
    atmospheric_pressure_hpa: float = Field(1013.25, gt=800, lt=1100)
    """Surface pressure subtracted from SCALED_PRESSURE2's absolute pressure [hPa]."""
    origin_lat_deg: float = Field(41.9869, ge=-90, le=90)
    """Latitude of the tank frame's origin (its north-west corner at the surface) for GPS
    and USBL fixes sent as latitude / longitude [deg]."""
    origin_lon_deg: float = Field(2.7906, ge=-180, le=180)
    """Longitude of that origin [deg]."""
    pin_peer: bool = True
    """Pin the peer once it is accepted: the boards hear (and answer) only the first companion
    (its address and system id), the companion only the boards' address; anyone else is
    counted as an impostor and ignored [-]."""
    signing: SigningConfig = SigningConfig()
    """MAVLink 2 signing."""
    plausible: PlausibilityConfig = PlausibilityConfig()
    """Bounds of physically plausible readings."""
    camera: CameraStreamConfig = CameraStreamConfig()
    """The camera stream."""
    emulator: EmulatorConfig = EmulatorConfig()
    """The board emulator (``iauv boards``)."""

    @model_validator(mode="after")
    def _consistent(self) -> MavlinkConfig:
        thr = [b.name for b in self.boards if b.thrusters]
        if len(thr) != 1:
            raise ValueError(f"exactly one board must drive the thrusters, have {thr}")
        ids = [b.component_id for b in self.boards]
        if len(set(ids)) != len(ids):
            raise ValueError(f"board component ids must differ, are {ids}")
        if (
            self.companion_component_id in ids
            and self.companion_system_id == self.vehicle_system_id
        ):
            raise ValueError("the companion's component id collides with a board's")
        sent = [m for b in self.boards for m in b.sends]
        dup = sorted({m for m in sent if sent.count(m) > 1})
        if dup:
            raise ValueError(f"each message may come from one board only: {dup} come from two")
        for kind, group in (("attitude", ATTITUDE_MESSAGES), ("depth", DEPTH_MESSAGES)):
            if not any(m in sent for m in group):
                raise ValueError(f"no board sends {kind} ({' or '.join(group)})")
        chans = [c.channel for c in self.channels]
        if len(set(chans)) != len(chans):
            raise ValueError(f"thruster channels must differ, are {chans}")
        if self.actuator_message == "SET_ACTUATOR_CONTROL_TARGET" and max(chans) > 8:
            raise ValueError("SET_ACTUATOR_CONTROL_TARGET has 8 controls: channels must be 1-8")
        return self

    def board_for(self, message: str) -> BoardConfig | None:
        """The board configured to send ``message`` (None if none does)."""
        for b in self.boards:
            if message in b.sends:
                return b
        return None

    @property
    def thruster_board(self) -> BoardConfig:
        """The board that drives the thrusters."""
        return next(b for b in self.boards if b.thrusters)
