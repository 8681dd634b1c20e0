"""The board emulator: :class:`sim.Simulator` acting as the vehicle's boards over MAVLink 2.

Every board of ``mavlink.boards`` is a component of the vehicle's system on one socket (as
boards behind a MAVLink router): it sends its heartbeat, the sensor messages it is configured
for (:class:`~hw_interfaces.codec.Codec` encodes them, stamped on the board's own boot clock)
and answers TIMESYNC. The thruster board also takes arming (COMMAND_LONG) and the actuator
messages, keeps the failsafes, and reports its outputs in SERVO_OUTPUT_RAW. Camera frames go
to an :class:`~hw_interfaces.emulator.video_server.MjpegServer` stamped in the image, announced
by CAMERA_IMAGE_CAPTURED.

Timing (``mavlink.timing``)
---------------------------
``realtime``
    Simulated time follows the wall clock since start: the physics advances in chunks of at
    most :data:`REALTIME_CHUNK_S` towards it, and incoming messages are handled between chunks.
``lockstep``
    Simulated time advances by ``mavlink.lockstep_step_s`` for each actuator message addressed
    to the vehicle (accepted or not). Per message: the command is applied (or refused), the
    physics steps, then the boards send the step's sensor messages (in delivery order),
    CAMERA_IMAGE_CAPTURED after its frame is on the stream, failsafe STATUSTEXTs,
    SERVO_OUTPUT_RAW and HEARTBEATs when due, and last the closing SYSTEM_TIME
    (``time_boot_ms`` of the thruster board after the step). With no actuator message for
    ``emulator.lockstep_idle_resend_s`` (wall) the closing SYSTEM_TIME and every live board's
    HEARTBEAT are sent again. At start the t = 0 readings, the heartbeats and SYSTEM_TIME(0)
    are sent; until the first step the idle resend repeats the t = 0 readings too (heartbeats,
    readings, SYSTEM_TIME), so a companion that starts after the boards still sees attitude
    and depth before it arms.

Failsafes (latched, ArduSub-style, REFERENCE §5)
------------------------------------------------
``command_timeout``
    Armed and no accepted actuator command for ``emulator.command_timeout_s`` (simulated
    time; in lockstep also that long of wall time with the simulation frozen) -> thrusters
    neutral; recovers when commands resume.
``companion_heartbeat_lost``
    After the companion's first heartbeat, none for ``emulator.companion_heartbeat_timeout_s``
    (simulated time) -> thrusters neutral and disarmed; the recovery is recorded when the
    heartbeat returns, but the board stays disarmed until re-armed.

Every trigger and recovery is a STATUSTEXT from the thruster board (CRITICAL / INFO); while
one is active every heartbeat's ``system_status`` is CRITICAL.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from iauv_toolbox.config import Config
from iauv_toolbox.config.mavlink import BoardConfig
from iauv_toolbox.interfaces.measurements import (
    AhrsMeasurement,
    CameraFrame,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    Measurement,
    ThrusterCommand,
    UsblMeasurement,
)
from iauv_toolbox.mission.outcomes import Phase
from iauv_toolbox.runtime.provenance import provenance
from iauv_toolbox.runtime.report import jsonable, pose_dict
from iauv_toolbox.types import NedPose
from sim.simulator import Simulator
from sim.trial import rough_panel_fix, sample_start

from ..codec import Codec, custom_mode_to_phase, ms, usec
from ..failsafe import FailsafeSet
from ..link import Link, LinkError
from ..mavlink import dialect
from ..signing import SigningError, read_key
from . import evaluation
from .evaluation import PhaseChange, TruthLog

REALTIME_CHUNK_S = 0.02
"""Realtime: the largest piece of simulated time advanced between two looks at the link [s]."""
SYSTEM_TIME_HZ = 1.0
"""Rate of the thruster board's SYSTEM_TIME in realtime (lockstep closes every step) [Hz]."""
SERVO_OUTPUT_HZ = 10.0
"""Rate of the thruster board's SERVO_OUTPUT_RAW (the PWM it applies) [Hz]."""
TRUTH_LOG_HZ = 20.0
"""Rate of the ground-truth log [Hz]."""
STATUSTEXT_LEN = 50
"""Characters in one STATUSTEXT; longer texts go in chunks (MAVLink 2 ``id`` / ``chunk_seq``)."""
ARDUSUB_MANUAL_MODE = 19
"""ArduSub's MANUAL flight mode number, announced as ``custom_mode`` by the "ardusub" profile."""
OUTCOME_PREFIX = "iauv outcome "
"""The companion's STATUSTEXT announcing its mission's outcome."""
COMPANION_TYPES = (dialect.MAV_TYPE_ONBOARD_CONTROLLER, dialect.MAV_TYPE_GCS)
"""HEARTBEAT types taken as the companion's (from a system other than the vehicle's)."""
ACTUATOR_MESSAGES = ("RC_CHANNELS_OVERRIDE", "SET_ACTUATOR_CONTROL_TARGET")

_TIME_EPS_S = 1e-9


class EmulatorStartError(RuntimeError):
    """The emulator cannot start (one line naming the flag or key to change)."""


@dataclass(frozen=True)
class Reboot:
    """At simulated ``at_s`` board ``board`` falls silent for ``down_s``; its clock restarts at
    ``at_s`` (so it reads about ``down_s`` when it is heard again)."""

    board: str
    at_s: float
    down_s: float = 0.5


@dataclass(frozen=True)
class EmulatorOptions:
    """Knobs of one emulation beyond the configuration."""

    seed: int = 0
    """Seed of the start pose, the rough fix, the sensors and the perturbation."""
    camera: bool = True
    """Render camera frames and serve them on the MJPEG stream."""
    perturbation: bool | None = None
    """Perturbation thruster on/off; None = configuration."""
    start: NedPose | None = None
    """Start pose; None = the seeded random start of ``sim.trial.run_trial``."""
    reboots: tuple[Reboot, ...] = ()
    """Board reboots to play."""
    exit_after_companion_lost_s: float | None = None
    """End once the companion, after having been heard, is silent this long (wall) [s]."""
    tlog: str | Path | None = None
    """Telemetry log of every frame sent and received."""


@dataclass
class _Board:
    """One board's clock and liveness."""

    cfg: BoardConfig
    boot_offset_s: float = 0.0
    """``board_time = sim_time - boot_offset_s`` [s]."""
    down_until_s: float | None = None
    """Silent until this simulated time (rebooting) [s]."""
    next_heartbeat_s: float = 0.0
    sent: Counter[str] = field(default_factory=Counter)

    def live(self) -> bool:
        """The board is up (not rebooting)."""
        return self.down_until_s is None

    def time_s(self, sim_s: float) -> float:
        """Simulated time ``sim_s`` on this board's boot clock [s]."""
        return sim_s - self.boot_offset_s


def _measurement_message(codec: Codec, meas: Measurement) -> str | None:
    """The message type that carries ``meas`` under the configuration (None: not sent)."""
    if isinstance(meas, AhrsMeasurement):
        return codec.attitude_msg
    if isinstance(meas, DepthMeasurement):
        return "SCALED_PRESSURE2"
    if isinstance(meas, GpsMeasurement):
        return "GPS_RAW_INT"
    if isinstance(meas, UsblMeasurement):
        return codec.usbl_msg
    if isinstance(meas, DvlMeasurement):
        return codec.dvl_msg
    return None


class BoardEmulator:
    """The simulator behind the vehicle's boards on one MAVLink link.

    Parameters
    ----------
    cfg : Config
        The whole configuration; ``mavlink`` says who the boards are, what each sends, the
        timing and the failsafe limits (``mavlink.emulator``).
    opts : EmulatorOptions
        Seed, camera, perturbation, start pose, reboots, exit rule, telemetry log.

    Raises
    ------
    EmulatorStartError
        The connection string cannot be opened, the telemetry log cannot be written or the
        camera stream's port cannot be bound (one line naming the flag).
    """

    def __init__(self, cfg: Config, opts: EmulatorOptions) -> None:
        self.cfg = cfg
        self.opts = opts
        m = cfg.mavlink
        self.m = m
        self.e = m.emulator
        self.timing = m.timing
        self.profile = self.e.profile
        self.vehicle_id = m.vehicle_system_id
        # the start pose and rough fix exactly as sim.trial.run_trial draws them
        rng = np.random.default_rng(opts.seed)
        self.start = opts.start if opts.start is not None else sample_start(cfg, rng)
        self.link: Link | None = None
        self.video: Any = None
        self._closed = False
        self._report: dict[str, Any] | None = None
        self.sim = Simulator(
            cfg, seed=opts.seed, camera=opts.camera, perturbation=opts.perturbation
        )
        try:
            self.sim.reset(self.start)
            self.true_panel = self.sim.true_panel_pose()
            self.panel_fix = rough_panel_fix(cfg, self.true_panel, rng)
            self.codec = Codec(cfg)
            self._mav = dialect.MAVLink(None)  # a message factory: encodes, never sends
            self.boards = {b.name: _Board(b) for b in m.boards}
            self.by_id = {b.cfg.component_id: b for b in self.boards.values()}
            self.thr = self.boards[m.thruster_board.name]
            cam = m.board_for("CAMERA_IMAGE_CAPTURED")
            self.cam_board = self.boards[cam.name] if cam is not None else self.thr
            try:
                sg = m.signing
                key = read_key(sg.key_file) if sg.enabled and sg.key_file else None
                self.link = Link(
                    self.e.connect,
                    self.vehicle_id,
                    self.thr.cfg.component_id,
                    tlog=opts.tlog,
                    signing_key=key,
                    signing_state=sg.state_file("boards") if key is not None else None,
                    signing_link_id=sg.boards_link_id,
                )
                del key
            except SigningError as err:
                raise EmulatorStartError(f"mavlink.signing.key_file: {err}") from None
            except LinkError as err:
                raise EmulatorStartError(f"--connect (mavlink.emulator.connect): {err}") from None
            except OSError as err:
                raise EmulatorStartError(
                    f"--tlog {str(opts.tlog)!r}: {err.strerror or err}"
                ) from None
            if opts.camera:
                from .video_server import MjpegServer

                self.video = MjpegServer(self.e.video_host, self.e.video_port, self.e.jpeg_quality)
                try:
                    self.video.start()
                except OSError as err:
                    raise EmulatorStartError(
                        f"--video-port (mavlink.emulator.video_port) {self.e.video_port}: cannot "
                        f"serve the camera stream on {self.e.video_host}: {err.strerror or err}"
                    ) from None
        except BaseException:
            self.close()
            raise
        n = self.sim.n_thrusters
        self.n = n
        self.failsafes = FailsafeSet("command_timeout", "companion_heartbeat_lost")
        self.reboots = sorted(opts.reboots, key=lambda r: r.at_s)
        self._reboot_due = list(self.reboots)
        self._rebooting: dict[str, Reboot] = {}
        self.reboot_events: list[dict[str, Any]] = []
        # thruster board state
        self.armed = False
        self.setpoints = np.zeros(n)  # the companion's last accepted setpoints
        self.applied = np.zeros(n)  # what the thrusters are set to now
        self.thrust_log: list[list[float]] = []  # [t_s, setpoints...] at every change
        self.last_cmd_sim_s = 0.0
        self.last_cmd_wall_s = 0.0
        self.last_actuator_wall_s = 0.0
        self.actuator: Counter[str] = Counter()
        self.arming: Counter[str] = Counter()
        self.arm_events: list[dict[str, Any]] = []
        # the companion as heard
        self.companion_heard = False
        self.companion_first_wall_s: float | None = None
        self.companion_last_sim_s = 0.0
        self.companion_last_wall_s = 0.0
        self.companion_ids: set[tuple[int, int]] = set()
        self.phase: str | None = None
        self.phase_changes: list[PhaseChange] = []
        self.outcome: str | None = None
        self.outcome_t_s: float | None = None
        self.statustexts_received: list[dict[str, Any]] = []
        self.seated_at_declare: bool | None = None
        self.worst_retraction_m: float | None = None
        # bookkeeping
        self.dropped: Counter[str] = Counter()
        self.frame_index = 0
        self.timesync_answers = 0
        self.steps = 0
        self.idle_resends = 0
        self.max_lag_s = 0.0
        self._lag_sum = 0.0
        self._lag_n = 0
        self.truth = TruthLog(period_s=1.0 / TRUTH_LOG_HZ)
        self._next_system_time_s = 0.0
        self._next_servo_s = 0.0
        self._last_closing_ms: int | None = None
        self._initial: list[tuple[_Board, Any]] = []  # lockstep: the t = 0 readings
        self._statustext_id = 0
        self._wall0 = time.monotonic()
        self.stop_reason: str | None = None
        self.end_reason: str | None = None
        self.error: dict[str, str] | None = None

    # ------------------------------------------------------------------ small helpers
    @property
    def t(self) -> float:
        """Simulated time now [s]."""
        return self.sim.clock_s()

    def _wall(self) -> float:
        return time.monotonic() - self._wall0

    def _send(self, board: _Board, msg: Any) -> None:
        assert self.link is not None
        self.link.send(msg, component_id=board.cfg.component_id)
        board.sent[msg.get_type()] += 1

    def request_stop(self, reason: str) -> None:
        """Ask the run to end at the next look at the link (safe from a signal handler)."""
        if self.stop_reason is None:
            self.stop_reason = reason

    def note_error(self, message: str, trace: str) -> None:
        """Record an error that ended the run (reported in ``report.json``)."""
        self.error = {"message": message, "traceback": trace}
        self.end_reason = self.end_reason or "error"

    def start_line(self) -> str:
        """The one line printed on start: where it sends, the stream, timing, profile and the
        rough panel fix to give a companion."""
        ids = ", ".join(f"{b.cfg.name}={b.cfg.component_id}" for b in self.boards.values())
        cam = self.video.url if self.video is not None else "off"
        timing = (
            f"lockstep ({self.m.lockstep_step_s:g} s per actuator command)"
            if self.timing == "lockstep"
            else "realtime"
        )
        return (
            f"iauv boards: sending on {self.e.connect} as system {self.vehicle_id} ({ids}); "
            f"camera {cam}; timing {timing}; profile {self.profile}; seed {self.opts.seed}; "
            f"rough fix for the companion: {self.panel_fix_flag()}"
        )

    def panel_fix_flag(self) -> str:
        """The seeded rough panel fix as ``iauv dock``'s ``--panel-fix N E D YAW_DEG``."""
        f = self.panel_fix
        return (
            f"--panel-fix {f.north_m:.3f} {f.east_m:.3f} {f.down_m:.3f} "
            f"{math.degrees(f.yaw_rad):.2f}"
        )

    # ------------------------------------------------------------------ thrust
    def _apply(self) -> None:
        """Put the thrusters where the state says: the companion's setpoints when armed, the
        board is up and no failsafe holds them, else neutral."""
        want = (
            self.setpoints
            if self.armed and self.thr.live() and not self.failsafes.any_active
            else np.zeros(self.n)
        )
        if np.array_equal(want, self.applied):
            return
        if np.any(want != 0.0):
            self.sim.command(ThrusterCommand(self.t, want.copy()))
        else:
            self.sim.neutral()
        self.applied = np.array(want, dtype=np.float64, copy=True)
        self.thrust_log.append([self.t, *(float(v) for v in self.applied)])

    def _set_armed(self, armed: bool, why: str) -> None:
        if armed == self.armed:
            return
        self.armed = armed
        self.setpoints = np.zeros(self.n)
        if armed:
            self.last_cmd_sim_s = self.t
            self.last_cmd_wall_s = self._wall()
        self.arm_events.append({"t_s": self.t, "armed": armed, "why": why})
        self._apply()

    # ------------------------------------------------------------------ failsafes
    def _statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT from the thruster board; over 50 characters it goes in chunks."""
        if not self.thr.live():
            return
        raw = text.encode("ascii", "replace")
        if len(raw) <= STATUSTEXT_LEN:
            self._send(self.thr, self._mav.statustext_encode(severity, raw))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [raw[i : i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
        for k, c in enumerate(chunks):
            self._send(self.thr, self._mav.statustext_encode(severity, c, self._statustext_id, k))

    def _failsafe(self, name: str, condition: bool, detail: str, short: str) -> str | None:
        """Feed one failsafe; on a trigger or recovery tell it in a STATUSTEXT (``short`` keeps
        the text within one 50-character message; ``detail`` goes to the report)."""
        ev = self.failsafes[name].update(condition, self.t, detail)
        if ev == "trigger":
            self._statustext(dialect.MAV_SEVERITY_CRITICAL, f"failsafe {name}: {short}")
        elif ev == "recovery":
            self._statustext(dialect.MAV_SEVERITY_INFO, f"failsafe {name} recovered")
        return ev

    def _check_failsafes(self) -> None:
        """Feed both failsafes at the current simulated time, act on a change."""
        t, now = self.t, self._wall()
        e = self.e
        if self.armed:
            stale = t - self.last_cmd_sim_s > e.command_timeout_s + _TIME_EPS_S
            frozen = self.timing == "lockstep" and now - self.last_cmd_wall_s > e.command_timeout_s
            to = e.command_timeout_s
            if stale:
                detail = f"no actuator command for {to:.1f} s: thrusters neutral"
                short = f"no command for {to:.1f} s"
            elif frozen:
                detail = (
                    f"no actuator command for {to:.1f} s of wall time with the simulation "
                    "frozen (lockstep): thrusters neutral"
                )
                short = f"no command, {to:.1f} s wall"
            else:
                detail = short = "actuator commands resumed"
            self._failsafe("command_timeout", stale or frozen, detail, short)
        else:
            self._failsafe("command_timeout", False, "disarmed", "disarmed")
        if self.companion_heard:
            to = e.companion_heartbeat_timeout_s
            lost = t - self.companion_last_sim_s > to + _TIME_EPS_S
            if lost:
                detail = f"no companion heartbeat for {to:.1f} s: thrusters neutral, disarmed"
            else:
                detail = "companion heartbeat back; stays disarmed until re-armed"
            short = f"none for {to:.1f} s"
            if self._failsafe("companion_heartbeat_lost", lost, detail, short) == "trigger":
                self._set_armed(False, "failsafe companion_heartbeat_lost")
        self._apply()

    # ------------------------------------------------------------------ boards: reboots
    def _update_boards(self) -> None:
        t = self.t
        while self._reboot_due and self._reboot_due[0].at_s <= t + _TIME_EPS_S:
            r = self._reboot_due.pop(0)
            b = self.boards[r.board]
            if not b.live():
                continue  # already rebooting: the later plan is absorbed
            b.down_until_s = r.at_s + r.down_s
            self._rebooting[r.board] = r
            self.reboot_events.append({"board": r.board, "event": "down", "t_s": t})
            if b is self.thr:
                self._set_armed(False, "thruster board reboot")
                self._apply()
        for name, r in list(self._rebooting.items()):
            b = self.boards[name]
            if b.down_until_s is not None and t + _TIME_EPS_S >= b.down_until_s:
                b.down_until_s = None
                b.boot_offset_s = r.at_s  # its boot clock restarted at the reboot
                b.next_heartbeat_s = t
                del self._rebooting[name]
                self.reboot_events.append(
                    {"board": name, "event": "up", "t_s": t, "time_boot_s": b.time_s(t)}
                )

    # ------------------------------------------------------------------ boards: outputs
    def _heartbeat(self, b: _Board) -> Any:
        if self.failsafes.any_active:
            status = dialect.MAV_STATE_CRITICAL
        elif self.armed:
            status = dialect.MAV_STATE_ACTIVE
        else:
            status = dialect.MAV_STATE_STANDBY
        if b is self.thr:
            autopilot = (
                dialect.MAV_AUTOPILOT_ARDUPILOTMEGA
                if self.profile == "ardusub"
                else dialect.MAV_AUTOPILOT_GENERIC
            )
            base = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self.armed:
                base |= dialect.MAV_MODE_FLAG_SAFETY_ARMED
            custom = ARDUSUB_MANUAL_MODE if self.profile == "ardusub" else 0
        else:
            autopilot, base, custom = dialect.MAV_AUTOPILOT_INVALID, 0, 0
        return self._mav.heartbeat_encode(
            dialect.MAV_TYPE_SUBMARINE, autopilot, base, custom, status
        )

    def _send_heartbeats(self, force: bool = False) -> None:
        t = self.t
        period = 1.0 / self.m.heartbeat_hz
        for b in self.boards.values():
            if not b.live():
                continue
            if force or t + _TIME_EPS_S >= b.next_heartbeat_s:
                self._send(b, self._heartbeat(b))
                while b.next_heartbeat_s <= t + _TIME_EPS_S:
                    b.next_heartbeat_s += period

    def _system_time(self) -> None:
        """SYSTEM_TIME of the thruster board (``time_unix_usec`` 0: no wall clock here)."""
        if self.thr.live():
            tb = ms(self.thr.time_s(self.t))
            self._send(self.thr, self._mav.system_time_encode(0, tb))
            self._last_closing_ms = tb

    def _servo_output(self) -> None:
        """SERVO_OUTPUT_RAW of the thruster board: the PWM applied on each thruster channel."""
        if not self.thr.live():
            return
        raw = [0] * 16
        for v, ch in zip(self.applied, self.m.channels, strict=True):
            if ch.channel <= 16:
                raw[ch.channel - 1] = self.codec.setpoint_to_pwm(-v if ch.reversed else v)
        stamp = usec(self.thr.time_s(self.t)) & 0xFFFFFFFF
        self._send(self.thr, self._mav.servo_output_raw_encode(stamp, 0, *raw))

    def _send_measurements(self, measurements: Iterable[Measurement]) -> None:
        for meas in measurements:
            if isinstance(meas, CameraFrame):
                self._send_frame(meas)
                continue
            kind = _measurement_message(self.codec, meas)
            bc = self.m.board_for(kind) if kind is not None else None
            if isinstance(meas, AhrsMeasurement):
                self.codec.note_attitude(meas.rpy_rad)
            if bc is None:
                self.dropped[f"{type(meas).__name__}:no_board"] += 1
                continue
            b = self.boards[bc.name]
            board_s = b.time_s(meas.stamp_s)
            if not b.live() or board_s < 0.0:
                self.dropped[f"{kind}:board_down"] += 1
                continue
            for msg in self.codec.encode_measurement(meas, board_s):
                self._send(b, msg)
                if self.timing == "lockstep" and self.steps == 0:
                    self._initial.append((b, msg))

    def _send_frame(self, frame: CameraFrame) -> None:
        b = self.cam_board
        board_s = b.time_s(frame.stamp_s)
        if self.video is None or not b.live() or board_s < 0.0:
            self.dropped["CAMERA_IMAGE_CAPTURED:board_down"] += 1
            return
        self.video.publish(frame.image, usec(board_s), self.frame_index)
        self._send(b, self.codec.encode_camera_captured(board_s, self.frame_index))
        self.frame_index += 1

    def _log_truth(self) -> None:
        t = self.t
        docked = self.phase == Phase.DOCKED.value
        if not (self.truth.due(t) or docked):
            return
        rep = self.sim.contact_report()
        if docked:
            worst = max((-p.axial_offset_m for p in rep.probes), default=0.0)
            if self.worst_retraction_m is None or worst > self.worst_retraction_m:
                self.worst_retraction_m = float(worst)
        if self.truth.due(t):
            self.truth.append(t, self.sim.true_state().pose, rep.all_seated, self.armed)

    def _after_advance(self, measurements: list[Measurement]) -> None:
        """Everything the boards do once the physics has moved: reboots, failsafes, sensor
        messages, servo outputs, heartbeats, the ground-truth log."""
        self._update_boards()
        self._send_measurements(measurements)
        self._check_failsafes()
        t = self.t
        if t + _TIME_EPS_S >= self._next_servo_s:
            self._servo_output()
            while self._next_servo_s <= t + _TIME_EPS_S:
                self._next_servo_s += 1.0 / SERVO_OUTPUT_HZ
        self._send_heartbeats()
        if self.timing == "realtime" and t + _TIME_EPS_S >= self._next_system_time_s:
            self._system_time()
            while self._next_system_time_s <= t + _TIME_EPS_S:
                self._next_system_time_s += 1.0 / SYSTEM_TIME_HZ
        self._log_truth()

    # ------------------------------------------------------------------ receiving
    def _handle(self, msg: Any) -> bool:
        """Act on one received message; True when it is an actuator message addressed to the
        vehicle (in lockstep: one step)."""
        t = msg.get_type()
        src_sys = msg.get_srcSystem()
        if src_sys == self.vehicle_id and msg.get_srcComponent() in self.by_id:
            return False  # one of our own (a router echoing)
        if self.companion_heard:
            # anything from the companion shows it is still there (for --exit-after-companion-
            # lost-s, a wall-clock rule): in a slow lockstep run its 1 Hz heartbeats of
            # simulated time can be seconds of wall time apart while its commands keep coming
            self.companion_last_wall_s = self._wall()
        if t in ACTUATOR_MESSAGES:
            return self._actuator(msg)
        if t == "HEARTBEAT":
            self._heartbeat_in(msg)
        elif t == "TIMESYNC":
            self._timesync(msg)
        elif t == "COMMAND_LONG":
            self._command_long(msg)
        elif t == "STATUSTEXT":
            self._statustext_in(msg)
        return False

    def _heartbeat_in(self, msg: Any) -> None:
        if msg.type not in COMPANION_TYPES or msg.get_srcSystem() == self.vehicle_id:
            return
        now = self._wall()
        if self.m.pin_peer and self.link is not None and self.link.pinned is None:
            # the first companion heard is the one: nobody else is heard (or moves a thruster)
            self.link.pin(getattr(msg, "_link_address", None), msg.get_srcSystem())
        if not self.companion_heard:
            self.companion_heard = True
            self.companion_first_wall_s = now
        self.companion_last_sim_s = self.t
        self.companion_last_wall_s = now
        self.companion_ids.add((msg.get_srcSystem(), msg.get_srcComponent()))
        if msg.type == dialect.MAV_TYPE_ONBOARD_CONTROLLER:
            phase = custom_mode_to_phase(int(msg.custom_mode))
            if phase is not None and phase != self.phase:
                self.phase = phase
                self.phase_changes.append(PhaseChange(self.t, phase, now))
                if phase == Phase.DOCKED.value and self.seated_at_declare is None:
                    self.seated_at_declare = bool(self.sim.contact_report().all_seated)
        self._check_failsafes()

    def _timesync(self, msg: Any) -> None:
        if msg.tc1 != 0:
            return  # an answer to someone's request, not a request
        for b in self.boards.values():
            if b.live():
                tc1 = int(round(b.time_s(self.t) * 1e9))
                self._send(b, self._mav.timesync_encode(tc1, int(msg.ts1)))
                self.timesync_answers += 1

    def _statustext_in(self, msg: Any) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
        text = text.rstrip("\x00").strip()
        self.statustexts_received.append(
            {"t_s": self.t, "severity": int(msg.severity), "text": text}
        )
        if text.startswith(OUTCOME_PREFIX):
            self.outcome = text[len(OUTCOME_PREFIX) :].strip() or None
            self.outcome_t_s = self.t

    def _addressed(self, target_system: int, target_component: int) -> bool:
        return target_system in (0, self.vehicle_id) and target_component in (
            0,
            self.thr.cfg.component_id,
        )

    def _actuator(self, msg: Any) -> bool:
        if not self._addressed(int(msg.target_system), int(msg.target_component)):
            self.actuator["other_target"] += 1
            return False
        self.actuator["received"] += 1
        self.last_actuator_wall_s = self._wall()
        t = msg.get_type()
        if not self.thr.live():
            self.actuator["ignored_board_down"] += 1
        elif self.profile == "ardusub" and t != "RC_CHANNELS_OVERRIDE":
            self.actuator["refused_message"] += 1
        elif self.profile == "ardusub" and msg.get_srcSystem() != self.m.gcs_system_id:
            self.actuator["refused_sender"] += 1
        elif not self.armed:
            self.actuator["refused_unarmed"] += 1
        else:
            try:
                sp = self.codec.decode_thrust(msg, self.setpoints)
            except ValueError:
                self.actuator["rejected"] += 1
            else:
                self.actuator["applied"] += 1
                self.setpoints = sp
                self.last_cmd_sim_s = self.t
                self.last_cmd_wall_s = self._wall()
        self._check_failsafes()
        return True

    def _command_long(self, msg: Any) -> None:
        if int(msg.target_system) not in (0, self.vehicle_id):
            return
        tc = int(msg.target_component)
        if tc != 0 and tc not in self.by_id:
            return
        board = self.by_id.get(tc, self.thr) if tc != 0 else self.thr
        if not board.live():
            return  # a rebooting board answers nothing
        cmd = int(msg.command)
        if cmd != dialect.MAV_CMD_COMPONENT_ARM_DISARM:
            result = dialect.MAV_RESULT_UNSUPPORTED
        elif board is not self.thr:
            result = dialect.MAV_RESULT_DENIED  # a sensor board has nothing to arm
        elif msg.param1 == 1.0:
            if self.failsafes["companion_heartbeat_lost"].active:
                result = dialect.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                self._set_armed(True, "COMMAND_LONG")
                result = dialect.MAV_RESULT_ACCEPTED
        elif msg.param1 == 0.0:
            self._set_armed(False, "COMMAND_LONG")
            result = dialect.MAV_RESULT_ACCEPTED
        else:
            result = dialect.MAV_RESULT_DENIED
        if cmd == dialect.MAV_CMD_COMPONENT_ARM_DISARM:
            self.arming[_RESULT_NAMES.get(result, str(result))] += 1
        self._send(
            board,
            self._mav.command_ack_encode(
                cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
        )
        self._check_failsafes()

    # ------------------------------------------------------------------ the run
    def _end_check(self) -> str | None:
        if self.stop_reason is not None:
            return self.stop_reason
        if self.t + _TIME_EPS_S >= self.e.max_sim_s:
            return "max_sim_s"
        now = self._wall()
        if not self.companion_heard and now > self.e.wait_for_companion_s:
            return "no_companion"
        lim = self.opts.exit_after_companion_lost_s
        if lim is not None and self.companion_heard and now - self.companion_last_wall_s > lim:
            return "companion_lost"
        return None

    def run(self) -> str:
        """Run until the end condition; returns why it ended (``max_sim_s``, ``sigint``,
        ``sigterm``, ``companion_lost``, ``no_companion``).

        The report is built before returning (:meth:`report`).
        """
        self._wall0 = time.monotonic()
        self.last_cmd_wall_s = self.last_actuator_wall_s = 0.0
        if self.timing == "lockstep":
            reason = self._run_lockstep()
        else:
            reason = self._run_realtime()
        self.end_reason = reason
        self.sim.neutral()
        self._report = self.report()
        return reason

    def _run_realtime(self) -> str:
        assert self.link is not None
        # the physics tick: readings are produced on it, so waking more often gains nothing
        tick = float(self.sim.model.opt.timestep) * self.cfg.sim.hydro_substeps
        self._after_advance(self.sim.advance(0.0))
        while True:
            now = self._wall()
            if now - self.t >= tick - _TIME_EPS_S:
                target = min(now, self.t + REALTIME_CHUNK_S)
                self._after_advance(self.sim.advance(target))
                lag = self._wall() - self.t
                self.max_lag_s = max(self.max_lag_s, lag)
                self._lag_sum += lag
                self._lag_n += 1
            reason = self._end_check()
            if reason is not None:
                return reason
            wait = max(0.0, self.t + tick - self._wall())
            for msg in self.link.wait(wait):
                self._handle(msg)

    def _lockstep_step(self) -> None:
        self.steps += 1
        # a whole count of steps from t = 0: the clock carries no rounding drift
        self._after_advance(self.sim.advance(self.steps * self.m.lockstep_step_s))
        self._system_time()

    def _run_lockstep(self) -> str:
        assert self.link is not None
        idle = self.e.lockstep_idle_resend_s
        self._after_advance(self.sim.advance(0.0))  # the t = 0 readings and heartbeats
        self._system_time()
        last_out = self._wall()
        while True:
            reason = self._end_check()
            if reason is not None:
                return reason
            wait = max(0.0, min(idle, last_out + idle - self._wall()))
            for msg in self.link.wait(wait):
                if self._handle(msg):
                    self._lockstep_step()
                    last_out = self._wall()
                    if self._end_check() is not None:
                        break
            now = self._wall()
            self._check_failsafes()  # the wall-clock rule of a frozen simulation
            if now - last_out >= idle:
                self.idle_resends += 1
                self._send_heartbeats(force=True)
                if self.steps == 0:
                    # before the first step a companion that started late has missed the
                    # t = 0 readings; it waits for attitude and depth before it arms
                    for b, msg in self._initial:
                        if b.live():
                            self._send(b, msg)
                if self.thr.live() and self._last_closing_ms is not None:
                    self._send(self.thr, self._mav.system_time_encode(0, self._last_closing_ms))
                last_out = now

    # ------------------------------------------------------------------ report
    def report(self) -> dict[str, Any]:
        """Everything the run measured, JSON-able (non-finite numbers as null)."""
        rep = self.sim.contact_report()
        gt = evaluation.evaluate(
            self.cfg,
            self.truth,
            self.phase_changes,
            outcome=self.outcome,
            seated_now=bool(rep.all_seated),
            seated_at_declare=self.seated_at_declare,
            collisions=int(rep.collision_events),
            worst_retraction_m=self.worst_retraction_m,
            true_panel=self.true_panel,
        )
        counters: dict[str, Any] = self.link.counters() if self.link is not None else {}
        counters["sent_by_board"] = {n: dict(b.sent) for n, b in self.boards.items()}
        counters["actuator_commands"] = {
            k: int(self.actuator.get(k, 0))
            for k in (
                "received",
                "applied",
                "rejected",
                "refused_unarmed",
                "refused_sender",
                "refused_message",
                "ignored_board_down",
                "other_target",
            )
        }
        counters["arming"] = dict(self.arming)
        counters["dropped_readings"] = dict(self.dropped)
        counters["timesync_answers"] = self.timesync_answers
        counters["video"] = (
            {
                "url": self.video.url,
                "frames_published": int(self.video.frames_published),
                "clients_connected": int(self.video.clients_connected),
                "frames_dropped_slow_client": int(self.video.frames_dropped_slow_client),
            }
            if self.video is not None
            else None
        )
        out: dict[str, Any] = {
            "provenance": provenance(self.cfg),
            "timing": self.timing,
            "profile": self.profile,
            "seed": self.opts.seed,
            "camera": self.opts.camera,
            "perturbation": bool(self.sim.perturbation_enabled),
            "end_reason": self.end_reason,
            "outcome": self.outcome,
            "outcome_t_s": self.outcome_t_s,
            **gt,
            "start_pose": pose_dict(self.start),
            "true_panel": pose_dict(self.true_panel),
            "rough_panel_fix": pose_dict(self.panel_fix),
            "rough_panel_fix_flag": self.panel_fix_flag(),
            "failsafes": self.failsafes.report(),
            "armed_at_end": self.armed,
            "arm_events": self.arm_events,
            "companion": {
                "heard": self.companion_heard,
                "ids": sorted(self.companion_ids),
                "first_heard_wall_s": self.companion_first_wall_s,
                "last_heard_sim_s": self.companion_last_sim_s if self.companion_heard else None,
                "statustexts": self.statustexts_received[-50:],
            },
            "reboots": {
                "planned": [
                    {"board": r.board, "at_s": r.at_s, "down_s": r.down_s} for r in self.reboots
                ],
                "events": self.reboot_events,
            },
            "counters": counters,
            "sim_time_s": self.t,
            "lockstep_steps": self.steps if self.timing == "lockstep" else None,
            "lockstep_idle_resends": self.idle_resends if self.timing == "lockstep" else None,
            "realtime_lag_s": (
                {
                    "worst": self.max_lag_s,
                    "mean": self._lag_sum / self._lag_n if self._lag_n else None,
                }
                if self.timing == "realtime"
                else None
            ),
            "wall_time_s": self._wall(),
            "boards": {
                n: {
                    "component_id": b.cfg.component_id,
                    "boot_offset_s": b.boot_offset_s,
                    "live_at_end": b.live(),
                }
                for n, b in self.boards.items()
            },
            "error": self.error,
        }
        result: dict[str, Any] = jsonable(out)
        return result

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write ``report.json`` and ``ground_truth.json`` (the truth log) to ``out_dir``."""
        import json

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        rep = self._report if self._report is not None else self.report()
        if self.error is not None:
            rep = dict(rep, error=self.error, end_reason=self.end_reason)
        paths = [out / "report.json", out / "ground_truth.json"]
        paths[0].write_text(json.dumps(rep, indent=2))
        truth = dict(self.truth.as_dict(), thrust_changes=self.thrust_log)
        paths[1].write_text(json.dumps(jsonable(truth)))
        return paths

    def close(self) -> None:
        """Stop the stream, close the link and the simulator; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        if self.video is not None:
            self.video.close()
        if self.link is not None:
            self.link.close()
        sim = getattr(self, "sim", None)
        if sim is not None:
            sim.close()


_RESULT_NAMES = {
    dialect.MAV_RESULT_ACCEPTED: "accepted",
    dialect.MAV_RESULT_DENIED: "denied",
    dialect.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily_rejected",
    dialect.MAV_RESULT_UNSUPPORTED: "unsupported",
}


__all__ = ["BoardEmulator", "EmulatorOptions", "EmulatorStartError", "Reboot"]
