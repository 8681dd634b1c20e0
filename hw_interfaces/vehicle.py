"""``MavlinkVehicle``: the core's vehicle contract over a MAVLink link to the vehicle's boards.

It is what ``iauv dock --vehicle mavlink`` hands the runtime loop instead of the simulator.
Readings arrive as MAVLink messages (:mod:`hw_interfaces.codec`) from the boards configured
to send them, are mapped onto the companion's clock (:mod:`hw_interfaces.clock`) and checked
at the edge (a malformed or absurd reading is counted and never reaches the estimator);
camera frames come through OpenCV on a thread of their own (:mod:`hw_interfaces.camera`).
Thrust leaves as RC_CHANNELS_OVERRIDE or SET_ACTUATOR_CONTROL_TARGET for the thruster board.

Timing (``mavlink.timing``):

- ``realtime``: the companion's clock is its own monotonic clock; :meth:`advance` waits for
  it, gathering what arrives, and sends heartbeats and TIMESYNC requests on the way.
- ``lockstep``: the boards' simulated time advances one ``lockstep_step_s`` per actuator
  command. :meth:`advance` sends the command of the coming step, gathers that step's readings
  and returns when the step's closing SYSTEM_TIME has arrived (and every camera frame the
  boards announced for it with CAMERA_IMAGE_CAPTURED has been read from the stream, or has
  been waited for ``camera.lockstep_wait_s``). The companion's clock is then the boards'
  simulated time, so a run does not depend on how fast either side computes. A repeated
  SYSTEM_TIME that did not advance (the boards' idle resend) means the command was lost: it
  is sent again.

Health (:meth:`health`) and the companion's failsafes: a board from which nothing has been
heard for ``board_heartbeat_timeout_s`` (its heartbeat or any of its streams: a board that
sends attitude at 20 Hz is alive, as MAVProxy judges a link; heartbeats alone at 1 Hz over a
link losing 20 % of its datagrams go silent for 5 s far too often to end a mission on), attitude
or depth silent beyond its stale limit, or
the thruster board disarmed (its heartbeat's SAFETY_ARMED flag, or a reboot) each trigger a
latched failsafe; the runtime loop then ends the mission ``LINK_LOST`` with zero thrust. A
mission does not resume when the link comes back: the boards stay neutral (disarmed when
their own companion-heartbeat failsafe fired) until a new mission arms them again.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from iauv_toolbox.config import Config
from iauv_toolbox.geometry.camera import camera_matrix, camera_to_body_rotation
from iauv_toolbox.interfaces.measurements import (
    AhrsMeasurement,
    CameraFrame,
    DepthMeasurement,
    Measurement,
    ThrusterCommand,
)
from iauv_toolbox.interfaces.vehicle import VehicleHealth

from .clock import BoardClock
from .codec import CameraAnnouncement, Codec, RejectedReading, phase_to_custom_mode, usec
from .failsafe import FailsafeSet
from .link import Link, LinkError
from .mavlink import (
    MAV_AUTOPILOT_INVALID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_SEVERITY_INFO,
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_TYPE_ONBOARD_CONTROLLER,
    MAV_TYPE_SUBMARINE,
)
from .signing import read_key

log = logging.getLogger(__name__)


class MavlinkVehicle:
    """The vehicle's boards over MAVLink 2, as a ``VehicleInterface``.

    Parameters
    ----------
    cfg : Config
        ``mavlink`` (link, boards, timing, failsafes), ``vehicle`` (thrusters, camera
        calibration, DVL mount) and ``sensors`` (rates).
    connect : str, optional
        pymavlink connection string; default ``cfg.mavlink.connect``.
    tlog : path, optional
        Telemetry log of the whole link.
    camera : bool, optional
        Read the camera stream; default ``cfg.mavlink.camera.enabled``.

    Call :meth:`connect` before handing it to the loop: it waits for every board, the first
    readings and arming, and raises :class:`~hw_interfaces.link.LinkError` with a one-line
    reason if they do not come.
    """

    def __init__(
        self,
        cfg: Config,
        connect: str | None = None,
        tlog: str | Path | None = None,
        camera: bool | None = None,
    ) -> None:
        self.cfg = cfg
        m = cfg.mavlink
        self.m = m
        self.lockstep = m.timing == "lockstep"
        self.codec = Codec(cfg)
        sg = m.signing
        key = read_key(sg.key_file) if sg.enabled and sg.key_file else None
        self.link = Link(
            connect or m.connect,
            m.companion_system_id,
            m.companion_component_id,
            tlog,
            signing_key=key,
            signing_state=sg.state_file("companion") if key is not None else None,
            signing_link_id=sg.companion_link_id,
        )
        del key
        self._thr = m.thruster_board
        self._boards = {b.component_id: b for b in m.boards}
        self._clocks = {
            b.component_id: BoardClock(m.reboot_jump_s, max_future_s=m.plausible.max_future_s)
            for b in m.boards
        }
        self._source_of = {msg: b.component_id for b in m.boards for msg in b.sends}
        cam_board = m.board_for("CAMERA_IMAGE_CAPTURED")
        self._cam_comp = cam_board.component_id if cam_board is not None else self._thr.component_id
        self._t0 = time.monotonic()
        self._lock_t: float | None = None
        self._last_marker_board_s: float | None = None
        self._setpoints = np.zeros(self.n_thrusters)
        self._last_hb_sent = -math.inf
        self._last_ts_sent: dict[int, float] = {}
        self._ts_pending: dict[int, float] = {}
        self._heard: dict[int, float] = {}  # component -> companion time of its last message
        self._beat: set[int] = set()  # components whose heartbeat has been heard
        self._armed_flag: bool | None = None
        self._ack_armed = False
        self._last_reading: dict[str, float] = {}
        self._phase = ""
        self._announced: list[int] = []
        self._repeat_marker_seen = False
        self.failsafes = FailsafeSet("board_heartbeat_lost", "sensor_stale", "disarmed")
        self.rejected: Counter[str] = Counter()
        self.unexpected_source: Counter[str] = Counter()
        self.frames_dropped_old = 0
        self.frames_dropped_no_stamp = 0
        self.frames_waited_out = 0
        self.command_resends = 0
        self.readings: Counter[str] = Counter()
        self._lost_link = False
        self._closed = False
        cam = cfg.vehicle.camera
        self._K = camera_matrix(cam.hfov_deg, cam.width_px, cam.height_px)
        self._R_bc = camera_to_body_rotation(np.radians(cam.mount_rpy_deg))
        self._t_bc = np.asarray(cam.position_m, dtype=np.float64)
        self.camera: Any = None
        use_camera = m.camera.enabled if camera is None else camera
        if use_camera:
            from .camera import CameraStream

            src: str | int = int(m.camera.source) if m.camera.source.isdigit() else m.camera.source
            self.camera = CameraStream(
                src,
                height_px=cam.height_px,
                stamp_strip=m.camera.stamp == "embedded",
                reconnect_s=m.camera.reconnect_s,
            )

    # ------------------------------------------------------------------ contract
    @property
    def n_thrusters(self) -> int:
        """Number of thrusters (``vehicle.thrusters``)."""
        return len(self.cfg.vehicle.thrusters)

    def clock_s(self) -> float:
        """The companion's clock [s]: its monotonic clock, or the boards' time in lockstep."""
        if self.lockstep:
            return self._lock_t if self._lock_t is not None else 0.0
        return time.monotonic() - self._t0

    def command(self, cmd: ThrusterCommand) -> None:
        """Hold ``cmd``; in real time it is sent at once, in lockstep with the next step."""
        if len(cmd.setpoints) != self.n_thrusters:
            raise ValueError(f"need {self.n_thrusters} setpoints, got {len(cmd.setpoints)}")
        self._setpoints = np.array(cmd.setpoints, dtype=np.float64)
        if not self.lockstep:
            self._send_thrust()

    def neutral(self) -> None:
        """Zero thrust, sent at once; never raises."""
        try:
            self._setpoints = np.zeros(self.n_thrusters)
            self._send_thrust()
        except Exception as err:  # noqa: BLE001 - must never mask the reason for stopping
            log.error("neutral command could not be sent: %s", err)

    def advance(self, until_s: float) -> list[Measurement]:
        """Gather readings until the companion's clock reaches ``until_s``."""
        out: list[Measurement] = []
        if self._closed or self._lost_link:
            return out
        if self.lockstep:
            self._advance_lockstep(until_s, out)
        else:
            self._advance_realtime(until_s, out)
        return out

    def health(self) -> VehicleHealth:
        """Boards alive, attitude and depth fresh, thruster board armed (failsafes latched)."""
        now = self.clock_s()
        m = self.m
        silent = [
            self._boards[c].name
            for c in self._boards
            if self._lost_link or now - self._heard.get(c, -math.inf) > m.board_heartbeat_timeout_s
        ]
        stale = []
        for kind, limit in (
            ("attitude", m.sensor_stale.attitude_s),
            ("depth", m.sensor_stale.depth_s),
        ):
            if now - self._last_reading.get(kind, -math.inf) > limit:
                stale.append(kind)
        armed = self._armed()
        fs = self.failsafes
        fs["board_heartbeat_lost"].update(
            bool(silent), now, f"no heartbeat from {', '.join(silent)}" if silent else "heard"
        )
        fs["sensor_stale"].update(
            bool(stale), now, f"stale: {', '.join(stale)}" if stale else "fresh"
        )
        fs["disarmed"].update(not armed, now, "thruster board disarmed" if not armed else "armed")
        detail = "; ".join(
            x
            for x in (
                f"no heartbeat from board(s) {', '.join(silent)} for over "
                f"{m.board_heartbeat_timeout_s:g} s"
                if silent
                else "",
                f"{' and '.join(stale)} stale" if stale else "",
                "thruster board disarmed" if not armed else "",
            )
            if x
        )
        return VehicleHealth(
            boards_alive=not silent, sensors_fresh=not stale, armed=armed, detail=detail
        )

    def diagnostics(self) -> dict[str, Any]:
        """Link counters, clocks, rejected readings, camera and failsafe records."""
        d: dict[str, Any] = {
            "kind": "mavlink",
            "connect": self.link.url,
            "timing": self.m.timing,
            "link": self.link.counters(),
            "clocks": {self._boards[c].name: clk.state() for c, clk in self._clocks.items()},
            "readings": dict(self.readings),
            "rejected_readings": dict(self.rejected),
            "unexpected_source": dict(self.unexpected_source),
            "command_resends": self.command_resends,
            "failsafes": self.failsafes.report(),
            "camera": {
                "frames_dropped_old": self.frames_dropped_old,
                "frames_dropped_no_stamp": self.frames_dropped_no_stamp,
                "frames_waited_out": self.frames_waited_out,
                **(self.camera.counters() if self.camera is not None else {}),
            },
        }
        return d

    def close(self) -> None:
        """Neutral thrust, disarm, stop the camera thread and close the link; safe twice."""
        if self._closed:
            return
        try:
            self.neutral()
            self._send_arm(False)
        finally:
            self._closed = True
            if self.camera is not None:
                self.camera.close()
            self.link.close()

    # ------------------------------------------------------------------ beyond the contract
    def connect(self) -> None:
        """Wait for every board's heartbeat and the first attitude and depth, then arm.

        Raises
        ------
        LinkError
            Nothing (or not everything) heard within ``mavlink.link_timeout_s`` of wall time,
            or arming not accepted within as long again after that; the message says what was
            missing.
        """
        if self.camera is not None:
            self.camera.start()
        deadline = time.monotonic() + self.m.link_timeout_s
        sink: list[Measurement] = []
        while True:
            self._heartbeat(force=False, wall=True)
            self._ingest(self.link.wait(0.1), sink, now_est=self._lock_t)
            missing = self._missing()
            if not missing:
                break
            if time.monotonic() > deadline:
                raise LinkError(
                    f"{self.link.url}: after {self.m.link_timeout_s:g} s still missing "
                    + ", ".join(missing)
                )
        self._last_reading.clear()  # freshness counts from the start of the mission
        for m in sink:
            self._note_reading(m)
        # arming has a window of its own: shared with the wait above, boards that came up late
        # (a loaded machine) left it a second or two, and over a lossy link (one try a second,
        # each lost one time in three at 20 % loss each way) that sometimes was not enough
        deadline = time.monotonic() + self.m.link_timeout_s
        next_try = 0.0
        while not self._ack_armed:
            if time.monotonic() >= next_try:
                self._send_arm(True)
                next_try = time.monotonic() + 1.0
            self._heartbeat(force=False, wall=True)
            self._ingest(self.link.wait(0.1), sink, now_est=self._lock_t)
            if time.monotonic() > deadline:
                raise LinkError(
                    f"{self.link.url}: the thruster board ({self._thr.name}, component "
                    f"{self._thr.component_id}) did not accept arming within "
                    f"{self.m.link_timeout_s:g} s"
                )

    def set_mission_phase(self, phase: str) -> None:
        """Announce the mission phase (HEARTBEAT ``custom_mode``; an extra beat on a change)."""
        if phase != self._phase:
            self._phase = phase
            self._heartbeat(force=True)

    def announce_outcome(self, outcome: str) -> None:
        """STATUSTEXT ``iauv outcome <OUTCOME>`` to every board (and the emulator's report)."""
        text = f"iauv outcome {outcome}".encode()[:50]
        self.link.send(self.link.conn.mav.statustext_encode(MAV_SEVERITY_INFO, text))

    # ------------------------------------------------------------------ internals
    def _missing(self) -> list[str]:
        missing = [
            f"heartbeat of board {b.name} (component {b.component_id})"
            for b in self.m.boards
            if b.component_id not in self._beat
        ]
        for kind in ("attitude", "depth"):
            if kind not in self._last_reading:
                missing.append(f"{kind} readings")
        if self.lockstep and self._lock_t is None:
            missing.append("the boards' SYSTEM_TIME (lockstep)")
        return missing

    def _armed(self) -> bool:
        if self._lost_link:
            return False
        if self._armed_flag is not None:
            return self._armed_flag
        return self._ack_armed

    def _send_thrust(self) -> None:
        if self._closed:
            return
        msg = self.codec.encode_thrust(
            self._setpoints, self.m.vehicle_system_id, self._thr.component_id, self.clock_s()
        )
        self.link.send(msg)

    def _send_arm(self, arm: bool) -> None:
        msg = self.link.conn.mav.command_long_encode(
            self.m.vehicle_system_id,
            self._thr.component_id,
            MAV_CMD_COMPONENT_ARM_DISARM,
            0,
            1.0 if arm else 0.0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        self.link.send(msg)

    def _heartbeat(self, force: bool, wall: bool = False) -> None:
        now = time.monotonic() if wall or not self.lockstep else self.clock_s()
        if not force and now - self._last_hb_sent < 1.0 / self.m.heartbeat_hz:
            return
        self._last_hb_sent = now
        status = MAV_STATE_CRITICAL if self.failsafes.any_active else MAV_STATE_ACTIVE
        msg = self.link.conn.mav.heartbeat_encode(
            MAV_TYPE_ONBOARD_CONTROLLER,
            MAV_AUTOPILOT_INVALID,
            0,
            phase_to_custom_mode(self._phase) if self._phase else 0,
            status,
        )
        self.link.send(msg)

    def _timesync(self) -> None:
        if self.lockstep or self.m.timesync_hz <= 0:
            return
        now = self.clock_s()
        last = min(self._last_ts_sent.values(), default=-math.inf)
        if now - last < 1.0 / self.m.timesync_hz:
            return
        for c in self._boards:
            self._last_ts_sent[c] = now
            self._ts_pending[c] = now
        self.link.send(self.link.conn.mav.timesync_encode(0, int(now * 1e9)))

    def _note_reading(self, m: Measurement) -> None:
        # freshness is the age of the newest reading's stamp, not of its receipt: readings
        # queued while the companion was stalled arrive at once but are old
        kind = (
            "attitude"
            if isinstance(m, AhrsMeasurement)
            else "depth"
            if isinstance(m, DepthMeasurement)
            else None
        )
        if kind is not None:
            self._last_reading[kind] = max(self._last_reading.get(kind, -math.inf), m.stamp_s)

    def _ingest(self, msgs: list[Any], out: list[Measurement], now_est: float | None) -> bool:
        """Handle received messages; returns True when a lockstep step closed."""
        stepped = False
        for msg in msgs:
            if msg.get_srcSystem() != self.m.vehicle_system_id:
                continue  # another system (a ground station, a router): not our boards
            comp = msg.get_srcComponent()
            if comp not in self._boards:
                continue
            t = msg.get_type()
            now = self.clock_s() if now_est is None else now_est
            clock = self._clocks[comp]
            if comp in self._beat:
                self._heard[comp] = self.clock_s()  # any message shows the board alive
            if t == "HEARTBEAT":
                if msg.type == MAV_TYPE_SUBMARINE or msg.type != MAV_TYPE_ONBOARD_CONTROLLER:
                    if self.m.pin_peer and self.link.pinned is None:
                        # the boards' endpoint: nobody else's readings are taken from now on
                        self.link.pin(getattr(msg, "_link_address", None), msg.get_srcSystem())
                    self._heard[comp] = self.clock_s()
                    self._beat.add(comp)
                    if comp == self._thr.component_id:
                        armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
                        if self._ack_armed or not armed:
                            self._armed_flag = armed if self._ack_armed else None
                continue
            if t == "COMMAND_ACK":
                if msg.command == MAV_CMD_COMPONENT_ARM_DISARM and comp == self._thr.component_id:
                    self._ack_armed = msg.result == MAV_RESULT_ACCEPTED and not self._closed
                continue
            if t == "TIMESYNC":
                if msg.tc1 != 0 and comp in self._ts_pending:
                    sent = self._ts_pending.pop(comp)
                    if abs(msg.ts1 * 1e-9 - sent) < 1e-6:
                        clock.timesync(sent, msg.tc1 * 1e-9, self.clock_s())
                continue
            if t == "SYSTEM_TIME":
                board_s = msg.time_boot_ms * 1e-3
                if self.lockstep and comp == self._thr.component_id:
                    stepped |= self._on_marker(board_s)
                else:
                    clock.observe(board_s, now, t)
                continue
            try:
                reading = self.codec.decode_sensor(msg)
            except RejectedReading as err:
                self.rejected[err.kind] += 1
                continue
            if reading is None:
                continue
            if clock.observe(reading.stamp_s, now, t) == "future":
                self.rejected["future_stamp"] += 1
                continue
            if self._source_of.get(t) != comp:
                self.unexpected_source[t] += 1
                continue
            mapped = clock.to_companion(reading.stamp_s)
            if mapped is None:
                self.rejected["unsynchronised"] += 1
                continue
            if isinstance(reading, CameraAnnouncement):
                self._announced.append(reading.index)
                continue
            if mapped > now + self.m.plausible.max_future_s:
                self.rejected["future_stamp"] += 1
                continue
            m = replace(reading, stamp_s=mapped)
            self.readings[t] += 1
            self._note_reading(m)
            out.append(m)
        return stepped

    def _on_marker(self, board_s: float) -> bool:
        """A lockstep SYSTEM_TIME of the thruster board; True when it closed a new step."""
        clock = self._clocks[self._thr.component_id]
        last = self._last_marker_board_s
        if last is None:
            self._lock_t = board_s
            clock.observe(board_s, board_s, "SYSTEM_TIME")
            self._last_marker_board_s = board_s
            return True
        if abs(board_s - last) < 5e-4:
            self._repeat_marker_seen = True  # the boards' idle resend: no new step yet
            return False
        assert self._lock_t is not None
        if board_s < last - self.m.reboot_jump_s:
            new_t = self._lock_t + self.m.lockstep_step_s  # rebooted: time restarted
        else:
            new_t = self._lock_t + (board_s - last)
        clock.observe(board_s, new_t, "SYSTEM_TIME")
        self._lock_t = new_t
        self._last_marker_board_s = board_s
        return True

    def _advance_realtime(self, until_s: float, out: list[Measurement]) -> None:
        while True:
            self._heartbeat(force=False)
            self._timesync()
            remaining = until_s - self.clock_s()
            msgs = self.link.wait(min(remaining, 0.02)) if remaining > 0 else self.link.poll()
            self._ingest(msgs, out, None)
            self._take_frames(out)
            if self.clock_s() >= until_s:
                return

    def _advance_lockstep(self, until_s: float, out: list[Measurement]) -> None:
        step = self.m.lockstep_step_s
        resend_s = self.m.lockstep_resend_s
        while self.clock_s() < until_s - 1e-6:
            # what is still queued (the boards' idle resends) belongs to the current step, not
            # to the reply of the command about to go out
            self._ingest(self.link.poll(), out, self.clock_s())
            self._heartbeat(force=False)
            self._repeat_marker_seen = False
            self._send_thrust()  # the step trigger
            sent = time.monotonic()
            wall_deadline = sent + self.m.link_timeout_s
            while True:
                msgs = self.link.wait(resend_s)
                if self._ingest(msgs, out, self.clock_s() + step):
                    break
                now = time.monotonic()
                # the boards repeated the closing SYSTEM_TIME of the step before, and no reply
                # came for a whole resend period: the command was lost, send it again (a
                # command is never repeated sooner, so a slow step is never taken twice)
                if self._repeat_marker_seen and now - sent >= resend_s:
                    self.command_resends += 1
                    self._repeat_marker_seen = False
                    self._send_thrust()
                    sent = now
                if now > wall_deadline:
                    log.error("lockstep: no step reply for %.1f s", self.m.link_timeout_s)
                    self._lost_link = True
                    return
            self._wait_announced_frames()
            self._take_frames(out)

    def _wait_announced_frames(self) -> None:
        if self.camera is None or not self._announced:
            self._announced.clear()
            return
        top = max(self._announced)
        self._announced.clear()
        if not self.camera.wait_for_index(top, self.m.camera.lockstep_wait_s):
            self.frames_waited_out += 1

    def _take_frames(self, out: list[Measurement]) -> None:
        if self.camera is None:
            return
        now = self.clock_s()
        clock = self._clocks[self._cam_comp]
        for f in self.camera.take():
            if f.board_stamp_s is not None:
                stamp = clock.to_companion(f.board_stamp_s)
                if stamp is None:
                    self.frames_dropped_no_stamp += 1
                    continue
            elif self.m.camera.stamp == "receipt" and not self.lockstep:
                stamp = (f.received_s - self._t0) - self.m.camera.receipt_latency_s
            else:
                self.frames_dropped_no_stamp += 1
                continue
            if now - stamp > self.m.camera.max_frame_age_s:
                self.frames_dropped_old += 1
                continue
            if stamp > now + self.m.plausible.max_future_s:
                self.rejected["future_stamp"] += 1
                continue
            out.append(CameraFrame(stamp, f.image, self._K, self._R_bc, self._t_bc))


__all__ = ["LinkError", "MavlinkVehicle", "usec"]
