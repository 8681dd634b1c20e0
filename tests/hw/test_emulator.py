"""``iauv boards``, the board emulator, seen from a companion across a real link.

Every test runs ``iauv boards`` as a process and talks to it from here through a plain
pymavlink endpoint (system 255, component 191) on loopback UDP: no mocks. Realtime tests
state their tolerances in wall time (the machine is shared: generous); lockstep tests are
exact (simulated time moves only with our commands).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from hw_interfaces.codec import phase_to_custom_mode
from hw_interfaces.emulator.evaluation import PhaseChange, TruthLog, evaluate, false_docked
from hw_interfaces.link import Link
from hw_interfaces.mavlink import dialect
from iauv_toolbox.config import Config
from iauv_toolbox.geometry.layout import pose_in_front
from iauv_toolbox.types import NedPose

ROOT = Path(__file__).resolve().parents[2]
CFG = Config()
THR, SEN = 1, 158  # the default boards' component ids
STEP_MS = int(round(CFG.mavlink.lockstep_step_s * 1000))
NEUTRAL = CFG.mavlink.pwm.neutral_us
#: shorter failsafe limits for the tests [s]
FAST = {"mavlink": {"emulator": {"command_timeout_s": 0.5, "companion_heartbeat_timeout_s": 1.0}}}


class Boards:
    """One ``iauv boards`` process and the companion endpoint that talks to it."""

    def __init__(self, tmp: Path, args: list[str], overlay: dict[str, Any] | None) -> None:
        tmp.mkdir(parents=True, exist_ok=True)
        self.link = Link("udpin:127.0.0.1:0", 255, 191)
        port = self.link.conn.port.getsockname()[1]
        self.out = tmp / "out"
        cmd = [sys.executable, "-m", "iauv_toolbox.cli", "boards"]
        cmd += ["--connect", f"udpout:127.0.0.1:{port}", "--out", str(self.out)]
        if overlay is not None:
            (tmp / "cfg.yaml").write_text(yaml.safe_dump(overlay))
            cmd += ["--config", str(tmp / "cfg.yaml")]
        env = dict(os.environ, MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            cmd + args,
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.msgs: list[tuple[int, Any]] = []  # (lockstep commands sent before it, message)
        self.walls: list[float] = []  # wall time each message arrived [s]
        self.k = 0
        self._last_hb = -1.0
        self.phase = "init"
        self.stdout = self.stderr = ""
        self.report_data: dict[str, Any] = {}

    # -- sending as the companion ------------------------------------------------------------
    @property
    def mav(self) -> Any:
        return self.link.conn.mav

    def heartbeat(self, phase: str | None = None) -> None:
        self.phase = phase or self.phase
        self.link.send(
            self.mav.heartbeat_encode(
                dialect.MAV_TYPE_ONBOARD_CONTROLLER,
                dialect.MAV_AUTOPILOT_INVALID,
                0,
                phase_to_custom_mode(self.phase),
                dialect.MAV_STATE_ACTIVE,
            )
        )
        self._last_hb = time.monotonic()

    def arm(self, arm: bool = True) -> Any:
        """COMMAND_LONG arm/disarm to the thruster board; returns its COMMAND_ACK."""
        n = len(self.msgs)
        self.link.send(
            self.mav.command_long_encode(
                1, THR, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 0, float(arm), 0, 0, 0, 0, 0, 0
            )
        )
        self.pump(3.0, lambda m: m.get_type() == "COMMAND_ACK", heartbeat=False)
        acks = [m for _, m in self.msgs[n:] if m.get_type() == "COMMAND_ACK"]
        assert acks, "no COMMAND_ACK within 3 s"
        return acks[-1]

    def rc(self, pwm1: int, system_id: int = 255) -> None:
        """RC_CHANNELS_OVERRIDE: channel 1 at ``pwm1``, channels 2-5 neutral."""
        chans = [pwm1] + [NEUTRAL] * 4 + [65535] * 13
        saved = self.mav.srcSystem
        self.mav.srcSystem = system_id
        try:
            self.link.send(self.mav.rc_channels_override_encode(1, THR, *chans))
        finally:
            self.mav.srcSystem = saved

    def step(self, pwm1: int = NEUTRAL, timeout_s: float = 2.0) -> int | None:
        """Lockstep: one command, then the step's closing SYSTEM_TIME (``time_boot_ms``)."""
        n = len(self.msgs)
        self.k += 1
        self.rc(pwm1)
        self.pump(timeout_s, lambda m: _is(m, "SYSTEM_TIME", THR), heartbeat=False)
        st = [m for _, m in self.msgs[n:] if _is(m, "SYSTEM_TIME", THR)]
        return int(st[-1].time_boot_ms) if st else None

    # -- receiving -----------------------------------------------------------------------------
    def pump(
        self,
        seconds: float,
        until: Callable[[Any], bool] | None = None,
        heartbeat: bool = True,
    ) -> None:
        """Collect messages for ``seconds`` (wall) or until one satisfies ``until``; send the
        companion's heartbeat every 0.5 s on the way when ``heartbeat``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if heartbeat and time.monotonic() - self._last_hb > 0.5:
                self.heartbeat()
            for m in self.link.wait(0.02):
                self.msgs.append((self.k, m))
                self.walls.append(time.monotonic())
                if until is not None and until(m):
                    return
            if self.proc.poll() is not None:
                return

    def of(self, kind: str, comp: int | None = None, since: int = 0) -> list[Any]:
        return [m for _, m in self.msgs[since:] if _is(m, kind, comp)]

    def wall_rate(self, kind: str) -> float:
        """Messages of ``kind`` per second of wall time, first to last [Hz]."""
        w = [t for t, (_, m) in zip(self.walls, self.msgs, strict=True) if _is(m, kind)]
        return (len(w) - 1) / (w[-1] - w[0])

    def at(self, kind: str, comp: int | None, k: int) -> list[Any]:
        """Messages of ``kind`` received while lockstep step ``k`` was waited for."""
        return [m for j, m in self.msgs if j == k and _is(m, kind, comp)]

    def wait_boards(self) -> None:
        """Until both default boards have been heard (the emulator knows our address then)."""
        seen: set[int] = set()

        def both(m: Any) -> bool:
            if m.get_type() == "HEARTBEAT":
                seen.add(m.get_srcComponent())
            return {THR, SEN} <= seen

        self.pump(20.0, both)
        assert {THR, SEN} <= seen, f"boards heard: {seen}; stderr: {self.finish(5)[1]}"
        self.heartbeat()  # the first one the boards can hear: we know their address now

    def finish(self, timeout_s: float = 20.0) -> tuple[int, str]:
        """SIGTERM (if still running), wait; returns (exit code, stderr)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.stdout, self.stderr = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.stdout, self.stderr = self.proc.communicate()
        return int(self.proc.returncode), self.stderr

    def report(self) -> dict[str, Any]:
        rc, err = self.finish()
        assert rc == 0, err
        assert "Traceback" not in err, err
        data: dict[str, Any] = json.loads((self.out / "report.json").read_text())
        return data

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()
        self.link.close()


def _is(m: Any, kind: str, comp: int | None = None) -> bool:
    return bool(m.get_type() == kind and (comp is None or m.get_srcComponent() == comp))


@pytest.fixture
def boards(tmp_path: Path) -> Iterator[Callable[..., Boards]]:
    made: list[Boards] = []

    def start(*args: str, overlay: dict[str, Any] | None = None) -> Boards:
        b = Boards(tmp_path / f"run{len(made)}", list(args), overlay)
        made.append(b)
        return b

    yield start
    for b in made:
        b.close()


# ---------------------------------------------------------------------------- realtime, passive
@pytest.fixture(scope="module")
def passive(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Boards]:
    """3 s of realtime traffic with the companion only listening, announcing two phases,
    asking TIMESYNC once and telling its outcome; then SIGTERM."""
    b = Boards(
        tmp_path_factory.mktemp("passive"),
        ["--no-camera", "--seed", "3", "--max-sim-s", "30"],
        None,
    )
    try:
        b.wait_boards()
        b.heartbeat("transit")
        b.pump(1.0)
        b.link.send(b.mav.timesync_encode(0, 123456789))
        b.heartbeat("search")
        b.pump(2.5)
        b.link.send(b.mav.statustext_encode(dialect.MAV_SEVERITY_INFO, b"iauv outcome TIMEOUT"))
        b.pump(0.3)
        b.report_data = b.report()
        yield b
    finally:
        b.close()


def test_every_board_heartbeats_like_a_vehicle(passive: Boards) -> None:
    """Each configured board beats as a SUBMARINE from its component id: the thruster board
    as an autopilot (GENERIC for the "plain" profile), the others INVALID; disarmed STANDBY."""
    for comp, autopilot in (
        (THR, dialect.MAV_AUTOPILOT_GENERIC),
        (SEN, dialect.MAV_AUTOPILOT_INVALID),
    ):
        hbs = passive.of("HEARTBEAT", comp)
        assert len(hbs) >= 2, comp
        for h in hbs:
            assert h.get_srcSystem() == CFG.mavlink.vehicle_system_id
            assert h.type == dialect.MAV_TYPE_SUBMARINE and h.autopilot == autopilot
            assert h.system_status == dialect.MAV_STATE_STANDBY
            assert not h.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED


def test_sensor_messages_come_from_their_boards_at_their_rates(passive: Boards) -> None:
    """ATTITUDE 20 Hz and SCALED_PRESSURE2 10 Hz from the thruster board, the DVL 5 Hz and
    the USBL 1 Hz from the sensor board, every reading from the board configured for it: the
    intervals of the board stamps are whole periods within 2 % (a dropout skips one), the
    median one period; SYSTEM_TIME every 1000 ms (± one 20 ms chunk); in wall time the AHRS stream runs at its
    configured rate within 20 %."""
    s = CFG.sensors
    for kind, comp, hz, field in (
        ("ATTITUDE", THR, s.ahrs.rate_hz, "time_boot_ms"),
        ("SCALED_PRESSURE2", THR, s.depth.rate_hz, "time_boot_ms"),
        ("VISION_POSITION_DELTA", SEN, s.dvl.rate_hz, "time_usec"),
        ("GPS_INPUT", SEN, s.usbl.rate_hz, "time_usec"),
    ):
        msgs = passive.of(kind)
        assert len(msgs) >= 2 and all(m.get_srcComponent() == comp for m in msgs), kind
        t = np.array([getattr(m, field) for m in msgs], dtype=float)
        t *= 1e-3 if field == "time_boot_ms" else 1e-6
        periods = np.diff(t) * hz  # intervals in configured periods: whole numbers
        assert np.all(np.abs(periods - np.round(periods)) < 0.02) and periods.min() > 0.98, kind
        if len(t) >= 10:
            assert np.median(periods) == pytest.approx(1.0, abs=0.02), kind
    st = [m.time_boot_ms for m in passive.of("SYSTEM_TIME", THR)]
    assert len(st) >= 3 and np.all(np.abs(np.diff(st) - 1000) <= 25)  # at the next chunk
    wall = passive.wall_rate("ATTITUDE")
    assert wall == pytest.approx(s.ahrs.rate_hz, rel=0.2)


def test_timesync_is_answered_by_every_board(passive: Boards) -> None:
    """A TIMESYNC request (tc1 = 0) is answered once by each board with its own clock in
    tc1 [ns] and our ts1 echoed."""
    ans = [m for m in passive.of("TIMESYNC") if m.ts1 == 123456789]
    assert sorted(m.get_srcComponent() for m in ans) == [THR, SEN]
    assert all(0 < m.tc1 < 30e9 for m in ans)


def test_sigterm_writes_the_report_with_phases_outcome_and_lag(passive: Boards) -> None:
    """SIGTERM ends the run cleanly (exit 0) with report.json: the companion's phase changes
    with their simulated arrival times, its outcome text, the counters, the realtime lag
    (worst under 0.25 s on the shared machine) and the seeded start and rough fix."""
    r = passive.report_data
    assert r["end_reason"] == "sigterm" and r["timing"] == "realtime" and r["seed"] == 3
    phases = [c["phase"] for c in r["phase_changes"]]
    assert phases == ["init", "transit", "search"]
    times = [c["t_s"] for c in r["phase_changes"]]
    assert times == sorted(times) and times[2] - times[1] == pytest.approx(1.0, abs=0.4)
    assert r["outcome"] == "TIMEOUT"
    assert (
        r["counters"]["sent"]["ATTITUDE"] == r["counters"]["sent_by_board"]["thrusters"]["ATTITUDE"]
    )
    assert r["counters"]["received"]["HEARTBEAT"] >= 5
    assert r["realtime_lag_s"]["worst"] < 0.25
    assert r["rough_panel_fix_flag"].startswith("--panel-fix ")
    assert r["docked"] is False and r["false_docked"] is False and r["collisions"] == 0
    assert (passive.out / "ground_truth.json").exists()
    assert "--panel-fix" in passive.stdout.splitlines()[0]


# ---------------------------------------------------------------------------- realtime, thrust
def test_rc_override_moves_thrust_only_when_armed(boards: Callable[..., Boards]) -> None:
    """Before arming an RC override is refused (SERVO_OUTPUT_RAW stays neutral); arming is
    ACKed ACCEPTED and the heartbeat shows SAFETY_ARMED / ACTIVE; then channel 1 follows the
    override; a PWM out of range is rejected, counted, and the previous output stays."""
    b = boards("--no-camera")
    b.wait_boards()
    for _ in range(5):
        b.rc(1700)
        b.pump(0.1)
    assert all(m.servo1_raw == NEUTRAL for m in b.of("SERVO_OUTPUT_RAW", THR))
    ack = b.arm()
    assert ack.command == dialect.MAV_CMD_COMPONENT_ARM_DISARM
    assert ack.result == dialect.MAV_RESULT_ACCEPTED and ack.get_srcComponent() == THR
    n = len(b.msgs)
    b.pump(1.5, lambda m: _is(m, "HEARTBEAT", THR))
    hb = b.of("HEARTBEAT", THR, n)[-1]
    assert hb.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == dialect.MAV_STATE_ACTIVE
    for _ in range(5):
        b.rc(1700)
        b.pump(0.1)
    assert b.of("SERVO_OUTPUT_RAW", THR)[-1].servo1_raw == 1700
    assert b.of("SERVO_OUTPUT_RAW", THR)[-1].servo2_raw == NEUTRAL
    b.rc(2500)  # outside [1100, 1900] µs
    n = len(b.msgs)
    b.pump(0.3)
    assert all(m.servo1_raw == 1700 for m in b.of("SERVO_OUTPUT_RAW", THR, n))
    r = b.report()
    a = r["counters"]["actuator_commands"]
    assert a["refused_unarmed"] == 5 and a["applied"] == 5 and a["rejected"] == 1
    assert r["arm_events"][0]["armed"] is True


def test_command_timeout_makes_thrust_neutral_until_commands_resume(
    boards: Callable[..., Boards],
) -> None:
    """Armed and no actuator command for command_timeout_s (0.5 s here): thrusters neutral,
    a CRITICAL STATUSTEXT, heartbeats CRITICAL; commands resuming recover it (INFO
    STATUSTEXT) and the output follows them again; both events in the report."""
    b = boards("--no-camera", overlay=FAST)
    b.wait_boards()
    assert b.arm().result == dialect.MAV_RESULT_ACCEPTED
    for _ in range(4):
        b.rc(1650)
        b.pump(0.1)
    n = len(b.msgs)
    b.pump(2.0)  # silence on the actuator side, heartbeats go on
    texts = [m.text for m in b.of("STATUSTEXT", THR, n)]
    crit = [m for m in b.of("STATUSTEXT", THR, n) if m.severity == dialect.MAV_SEVERITY_CRITICAL]
    assert crit and "failsafe command_timeout" in crit[0].text, texts
    assert b.of("SERVO_OUTPUT_RAW", THR)[-1].servo1_raw == NEUTRAL
    assert b.of("HEARTBEAT", THR)[-1].system_status == dialect.MAV_STATE_CRITICAL
    n = len(b.msgs)
    for _ in range(12):
        b.rc(1600)
        b.pump(0.1)
    info = [m for m in b.of("STATUSTEXT", THR, n) if m.severity == dialect.MAV_SEVERITY_INFO]
    assert info and "command_timeout recovered" in info[0].text
    assert b.of("SERVO_OUTPUT_RAW", THR)[-1].servo1_raw == 1600
    assert b.of("HEARTBEAT", THR)[-1].system_status == dialect.MAV_STATE_ACTIVE
    ev = b.report()["failsafes"]["events"]
    assert [(e["name"], e["event"]) for e in ev] == [
        ("command_timeout", "trigger"),
        ("command_timeout", "recovery"),
    ]
    assert ev[1]["t_s"] - ev[0]["t_s"] > 1.0


# ---------------------------------------------------------------------------- lockstep
def test_lockstep_advances_exactly_one_step_per_command(boards: Callable[..., Boards]) -> None:
    """SYSTEM_TIME(0) at start; idle, the boards resend it (and their heartbeats) every
    lockstep_idle_resend_s without advancing; each actuator command (accepted or not) advances
    the clock by exactly lockstep_step_s, its readings arriving before the closing
    SYSTEM_TIME; with no command the clock stands still."""
    b = boards("--no-camera", "--timing", "lockstep")
    b.wait_boards()
    b.heartbeat()
    b.pump(1.0, heartbeat=False)
    st0 = b.of("SYSTEM_TIME", THR)
    assert len(st0) >= 3 and {m.time_boot_ms for m in st0} == {0}  # resent, not advanced
    assert len(b.of("HEARTBEAT", THR)) >= 3
    assert b.of("ATTITUDE", THR)[0].time_boot_ms == 0
    for k in range(1, 11):
        n = len(b.msgs)
        assert b.step() == k * STEP_MS
        kinds = [m.get_type() for _, m in b.msgs[n:]]
        assert kinds[-1] == "SYSTEM_TIME"
        att = b.of("ATTITUDE", THR, n)  # the AHRS runs at 20 Hz: one reading per 50 ms step
        assert [m.time_boot_ms for m in att] == [k * STEP_MS]
    n = len(b.msgs)
    b.pump(1.0, heartbeat=False)
    idle = b.of("SYSTEM_TIME", THR, n)
    assert len(idle) >= 2 and {m.time_boot_ms for m in idle} == {10 * STEP_MS}
    assert not b.of("ATTITUDE", THR, n)
    r = b.report()
    assert r["lockstep_steps"] == 10 and r["sim_time_s"] == pytest.approx(10 * STEP_MS / 1000)
    assert r["counters"]["actuator_commands"]["refused_unarmed"] == 10


def test_lockstep_camera_frames_are_announced_and_served_stamped(
    boards: Callable[..., Boards],
) -> None:
    """With the camera on, every rendered frame is published on the MJPEG stream, then
    announced by CAMERA_IMAGE_CAPTURED from the sensor board with a running index; the frame
    read from the stream carries the announced capture time in its stamp strip."""
    import cv2

    from hw_interfaces.frame_stamp import read_stamp

    b = boards("--timing", "lockstep", "--video-port", "0")
    b.wait_boards()
    line = b.proc.stdout.readline() if b.proc.stdout else ""
    url = line.split("camera ", 1)[1].split(";", 1)[0]
    assert url.startswith("http://127.0.0.1:") and url.endswith("/camera.mjpg")
    b.heartbeat()
    for _ in range(20):  # 1 s of simulated time: 10 frames at 10 Hz
        b.step()
    cap = b.of("CAMERA_IMAGE_CAPTURED")
    # a running index and a 10 Hz exposure time (a datagram may be lost on a loaded machine's
    # loopback, so the check is on each announcement received, not on their count alone)
    idx = [m.image_index for m in cap]
    assert idx[0] == 0 and idx == sorted(set(idx)) and len(cap) >= 8, idx
    assert all(m.get_srcComponent() == SEN for m in cap)
    assert all(m.time_boot_ms == 100 * m.image_index for m in cap)
    vc = cv2.VideoCapture(url, cv2.CAP_FFMPEG)
    try:
        ok, img = vc.read()
    finally:
        vc.release()
    assert ok
    decoded = read_stamp(np.asarray(img, dtype=np.uint8), CFG.vehicle.camera.height_px)
    assert decoded is not None
    _, stamp_us, index = decoded
    published = b.report()["counters"]["video"]["frames_published"]
    assert published >= len(cap) and published >= idx[-1] + 1
    # a client that connects late gets the latest frame, stamped with its exposure time
    assert index == published - 1 and stamp_us == 100_000 * index


def test_ardusub_profile_takes_rc_overrides_only_from_the_gcs(
    boards: Callable[..., Boards],
) -> None:
    """Profile "ardusub": the thruster board beats as ARDUPILOTMEGA; RC overrides from a
    system other than mavlink.gcs_system_id (255) and SET_ACTUATOR_CONTROL_TARGET are refused
    (counted, output neutral; each still a lockstep step), the GCS's override is applied.
    Peer pinning is off here: with it on, another system id on the companion's address is an
    impostor and never reaches the profile (tests/hw/test_link_faults.py)."""
    b = boards(
        "--no-camera", "--timing", "lockstep", "--board-profile", "ardusub",
        overlay={"mavlink": {"pin_peer": False}},
    )  # fmt: skip
    b.wait_boards()
    assert b.of("HEARTBEAT", THR)[0].autopilot == dialect.MAV_AUTOPILOT_ARDUPILOTMEGA
    b.heartbeat()
    assert b.arm().result == dialect.MAV_RESULT_ACCEPTED

    def closes(k: int) -> Callable[[Any], bool]:
        return lambda m: _is(m, "SYSTEM_TIME", THR) and m.time_boot_ms == k * STEP_MS

    for k in range(1, 5):
        b.rc(1700, system_id=254)
        b.pump(2.0, closes(k), heartbeat=False)
    b.link.send(b.mav.set_actuator_control_target_encode(0, 0, 1, THR, [0.5] + [0.0] * 7))
    b.pump(2.0, closes(5), heartbeat=False)
    assert max(m.time_boot_ms for m in b.of("SYSTEM_TIME", THR)) == 5 * STEP_MS
    assert all(m.servo1_raw == NEUTRAL for m in b.of("SERVO_OUTPUT_RAW", THR))
    for _ in range(4):
        b.step(1700)
    assert b.of("SERVO_OUTPUT_RAW", THR)[-1].servo1_raw == 1700
    a = b.report()["counters"]["actuator_commands"]
    assert a["refused_sender"] == 4 and a["refused_message"] == 1 and a["applied"] == 4


def test_companion_heartbeat_lost_disarms_until_rearmed(boards: Callable[..., Boards]) -> None:
    """Lockstep (simulated time, exact): the companion silent for 1.0 s -> neutral and
    disarmed, CRITICAL; arming meanwhile is TEMPORARILY_REJECTED; heartbeats back -> the
    recovery is logged but the board stays disarmed (commands refused) until re-armed."""
    b = boards("--no-camera", "--timing", "lockstep", overlay=FAST)
    b.wait_boards()
    b.heartbeat()
    assert b.arm().result == dialect.MAV_RESULT_ACCEPTED
    n0 = len(b.msgs)
    t = [b.step(1700) for _ in range(30)]  # 1.5 s, no heartbeat after the first
    assert t[-1] == 30 * STEP_MS
    b.pump(0.5, heartbeat=False)  # the idle resend: a heartbeat of the present state
    crit = [m for m in b.of("STATUSTEXT", THR, n0) if "companion_heartbeat_lost" in m.text]
    assert crit and crit[0].severity == dialect.MAV_SEVERITY_CRITICAL
    hb = b.of("HEARTBEAT", THR)[-1]
    assert not hb.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == dialect.MAV_STATE_CRITICAL
    assert b.of("SERVO_OUTPUT_RAW", THR)[-1].servo1_raw == NEUTRAL
    assert b.arm().result == dialect.MAV_RESULT_TEMPORARILY_REJECTED
    b.heartbeat()
    b.pump(0.2, heartbeat=False)
    n = len(b.msgs)
    for _ in range(4):
        b.step(1700)
    info = [m for m in b.of("STATUSTEXT", THR, n0) if m.severity == dialect.MAV_SEVERITY_INFO]
    assert info and "companion_heartbeat_lost recovered" in info[0].text
    assert all(m.servo1_raw == NEUTRAL for m in b.of("SERVO_OUTPUT_RAW", THR, n))
    assert not b.of("HEARTBEAT", THR)[-1].base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert b.arm().result == dialect.MAV_RESULT_ACCEPTED
    b.heartbeat()
    for _ in range(4):
        b.step(1700)
    assert b.of("SERVO_OUTPUT_RAW", THR)[-1].servo1_raw == 1700
    r = b.report()
    ev = [(e["name"], e["event"]) for e in r["failsafes"]["events"]]
    assert ev == [("companion_heartbeat_lost", "trigger"), ("companion_heartbeat_lost", "recovery")]
    assert r["failsafes"]["events"][0]["t_s"] == pytest.approx(1.05, abs=1e-6)
    assert r["counters"]["arming"] == {"accepted": 2, "temporarily_rejected": 1}


def test_reboot_restarts_the_board_clock(boards: Callable[..., Boards]) -> None:
    """--reboot sensors:1.0:0.5 and thrusters:2.0:0.3 (lockstep, 50 ms steps, exact): each
    board is silent from the step at its reboot time until its down time has passed, then
    beats at once with its clock restarted at the reboot; the thruster board comes back
    disarmed and refuses commands until re-armed."""
    b = boards(
        "--no-camera", "--timing", "lockstep",
        "--reboot", "sensors:1.0:0.5", "--reboot", "thrusters:2.0:0.3",
    )  # fmt: skip
    b.wait_boards()
    b.heartbeat()
    assert b.arm().result == dialect.MAV_RESULT_ACCEPTED
    for k in range(1, 61):  # 3 s; no closing SYSTEM_TIME while the thruster board is down
        b.step(1600, timeout_s=0.5 if 40 <= k < 46 else 2.0)
        if k % 10 == 0:
            b.heartbeat()
    down_sen, down_thr = range(20, 30), range(40, 46)  # steps 1.0-1.45 s and 2.0-2.25 s
    assert not any(j in down_sen for j, m in b.msgs if m.get_srcComponent() == SEN)
    assert not any(j in down_thr for j, m in b.msgs if m.get_srcComponent() == THR)
    assert b.at("HEARTBEAT", SEN, 30) and b.at("HEARTBEAT", THR, 46)
    dvl = [(j, m.time_usec) for j, m in b.msgs if _is(m, "VISION_POSITION_DELTA", SEN)]
    before = [us for j, us in dvl if j < 20]
    after = [us for j, us in dvl if j >= 30]
    assert before[-1] == 800_000  # the DVL reading of 0.8 s, the last before the reboot
    assert after[0] == 600_000  # the one of 1.6 s on a clock restarted at 1.0 s
    assert [m.time_boot_ms for m in b.at("SYSTEM_TIME", THR, 39)] == [1950]
    assert [m.time_boot_ms for m in b.at("SYSTEM_TIME", THR, 46)] == [300]
    hb = b.at("HEARTBEAT", THR, 46)[0]
    assert not hb.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    assert all(m.servo1_raw == NEUTRAL for j, m in b.msgs if j >= 46 and _is(m, "SERVO_OUTPUT_RAW"))
    r = b.report()
    ev = r["reboots"]["events"]
    assert [(e["board"], e["event"]) for e in ev] == [
        ("sensors", "down"),
        ("sensors", "up"),
        ("thrusters", "down"),
        ("thrusters", "up"),
    ]
    assert [e["t_s"] for e in ev] == pytest.approx([1.0, 1.5, 2.0, 2.3], abs=1e-9)
    a = r["counters"]["actuator_commands"]
    # commands are handled before their step: those of steps 41-46 found the board down
    assert a["ignored_board_down"] == 6 and a["refused_unarmed"] == 14
    assert r["armed_at_end"] is False


# ---------------------------------------------------------------------------- errors
def test_no_companion_gives_up_with_one_line(boards: Callable[..., Boards]) -> None:
    """No companion heartbeat within --wait-for-companion-s: exit 2, one line on stderr."""
    b = boards("--no-camera", "--wait-for-companion-s", "1")
    _, err = b.proc.communicate(timeout=30)
    rc = b.proc.returncode
    assert rc == 2
    assert err.strip().count("\n") == 0 and "wait_for_companion_s" in err
    assert json.loads((b.out / "report.json").read_text())["end_reason"] == "no_companion"


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--out", "/proc/no_such_dir/boards"], "--out"),
        (["--reboot", "gripper:1.0"], "--reboot"),
        (["--reboot", "sensors:x"], "--reboot"),
        (["--start", "1", "2", "nan", "0"], "--start"),
    ],
)
def test_bad_flags_are_one_line_errors(tmp_path: Path, args: list[str], names: str) -> None:
    """A bad flag is one line on stderr naming it, exit 2, before anything starts."""
    cmd = [sys.executable, "-m", "iauv_toolbox.cli", "boards", "--out", str(tmp_path / "o")]
    p = subprocess.run(cmd + args, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and names in p.stderr, p.stderr


@pytest.mark.parametrize("name", ["report.json", "ground_truth.json", "link.tlog"])
def test_out_holding_an_earlier_run_is_refused_before_anything_starts(
    tmp_path: Path, name: str
) -> None:
    """An --out folder holding one of the run's outputs is refused without --force: one line
    naming --out and the folder, exit 2, the simulator never started, the file untouched."""
    out = tmp_path / "o"
    out.mkdir()
    (out / name).write_bytes(b"earlier run")
    cmd = [sys.executable, "-m", "iauv_toolbox.cli", "boards", "--out", str(out)]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0, p.stderr
    assert "--out" in p.stderr and str(out) in p.stderr and name in p.stderr, p.stderr
    assert "--force" in p.stderr and p.stdout == ""  # no start line: nothing ran
    assert (out / name).read_bytes() == b"earlier run"
    assert sorted(x.name for x in out.iterdir()) == [name]


def test_existing_tlog_is_refused_before_anything_starts(tmp_path: Path) -> None:
    """--tlog naming an existing file (however unrelated) is refused without --force, before
    the simulator starts: one line naming --tlog and the file, exit 2, the file untouched; a
    folder given as --tlog is refused too."""
    tlog = tmp_path / "notes.bin"
    tlog.write_bytes(b"unrelated")
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "iauv_toolbox.cli", "boards", "--out", str(out)]
    p = subprocess.run(
        cmd + ["--tlog", str(tlog)], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0, p.stderr
    assert "--tlog" in p.stderr and str(tlog) in p.stderr and "--force" in p.stderr, p.stderr
    assert p.stdout == ""
    assert tlog.read_bytes() == b"unrelated"
    assert not (out / "report.json").exists()
    p = subprocess.run(
        cmd + ["--tlog", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 2 and p.stderr.strip().count("\n") == 0, p.stderr
    assert "--tlog" in p.stderr and "is a folder" in p.stderr, p.stderr


def test_force_replaces_the_earlier_run_and_its_tlog(
    tmp_path: Path, boards: Callable[..., Boards]
) -> None:
    """With --force the earlier report is replaced and the telemetry log is written anew
    (not appended to): it starts with this run's first frame, a time stamp of this run."""
    out = tmp_path / "run0" / "out"  # the folder the fixture's first run writes to
    out.mkdir(parents=True)
    (out / "report.json").write_text('{"earlier": true}')
    (out / "link.tlog").write_bytes(b"earlier run's frames")
    t0 = time.time()
    b = boards("--no-camera", "--wait-for-companion-s", "1", "--force")
    assert b.out == out
    _, err = b.proc.communicate(timeout=60)
    assert b.proc.returncode == 2 and "wait_for_companion_s" in err, err  # no companion here
    assert json.loads((out / "report.json").read_text())["end_reason"] == "no_companion"
    data = (out / "link.tlog").read_bytes()
    assert b"earlier run" not in data and len(data) > 8
    stamp_s = int.from_bytes(data[:8], "big") / 1e6
    assert t0 - 1.0 <= stamp_s <= time.time() + 1.0
    assert data[8] == 0xFD  # a MAVLink 2 frame follows the stamp


def test_boards_help_works() -> None:
    """`iauv boards --help` lists the flags."""
    p = subprocess.run(
        [sys.executable, "-m", "iauv_toolbox.cli", "boards", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0 and "--timing" in p.stdout and "--reboot" in p.stdout


# ---------------------------------------------------------------------------- evaluation
def test_prewaypoint_error_and_false_docked_follow_the_trial_definitions() -> None:
    """The vehicle held 2 cm north of the true pre-docking pose in the second before the push
    gives an error of +2 cm north; a DOCKED declaration unseated is false."""
    cfg = CFG
    p, yaw = pose_in_front(cfg.panel, cfg.mission.predock_distance_m)
    log = TruthLog()
    for k in range(0, 60):
        t = 0.05 * k
        log.append(t, NedPose(p[0] + 0.02, p[1], p[2], 0.0, 0.0, yaw), False, True)
    panel = NedPose(
        cfg.panel.pose.north_m, cfg.panel.pose.east_m, cfg.panel.pose.down_m, 0, 0,
        np.radians(cfg.panel.pose.yaw_deg),
    )  # fmt: skip
    changes = [PhaseChange(0.0, "predock", 0.0), PhaseChange(2.5, "push", 0.0)]
    r = evaluate(
        cfg, log, changes, outcome=None, seated_now=False, seated_at_declare=None,
        collisions=0, worst_retraction_m=None, true_panel=panel,
    )  # fmt: skip
    e = r["prewaypoint_error"]
    assert e["north_m"] == pytest.approx(0.02, abs=1e-9) and abs(e["east_m"]) < 1e-9
    assert r["false_docked"] is False
    assert false_docked(True, False, None, True) is True
    assert false_docked(True, True, "DOCKED", False) is True
    assert false_docked(True, True, "DOCKED", True) is False
