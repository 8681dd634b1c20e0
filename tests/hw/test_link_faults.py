"""The link under faults and under attack (issue 11): real processes, real UDP sockets.

- a seeded proxy drops 20 % of the datagrams both ways, corrupts and truncates some and
  rewrites some sensor messages with absurd values: the vehicle still docks (real time), and
  lockstep does not deadlock on the lost packets;
- the companion is killed (SIGKILL): the boards' thrusters go neutral within the command
  timeout; a new companion reconnects, re-arms and docks;
- with signing on, an unsigned impostor, one with another key, a replay of captured signed
  frames and a second sender with the right key: none moves a thruster, none receives the
  sensor stream, each is counted;
- MAVProxy routes the link and the vehicle still docks; the telemetry logs read back with
  pymavlink's mavlogdump.py.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from link_runs import (
    IAUV,
    fault_proxy,
    free_port,
    mavproxy,
    pose_args,
    run_over_link,
    short_start,
    wait_connected,
    wait_until,
)

from hw_interfaces.link import Link
from hw_interfaces.mavlink import dialect
from iauv_toolbox.config import load_config

pytestmark = pytest.mark.slow
#: real-time runs share the two cores with whatever else runs: one of them at a time
REALTIME = pytest.mark.xdist_group("realtime_link")
HOLD = {"mission": {"hold_s": 2.0}}


def _thrust(tmp: Path) -> np.ndarray:
    truth = json.loads((tmp / "boards" / "ground_truth.json").read_text())
    return np.asarray(truth["thrust_changes"], dtype=np.float64).reshape(-1, 6)


@REALTIME
def test_a_lossy_corrupting_lying_link_still_docks_in_real_time(tmp_path: Path) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, 3)
    faults = {"drop": 0.2, "corrupt": 0.01, "truncate": 0.01, "absurd": 0.02}
    run = run_over_link(
        tmp_path, 3, HOLD, start, rough,
        boards_args=["--no-perturbation"], middle=fault_proxy(tmp_path, 3, **faults),
    )  # fmt: skip
    d, b = run.dock, run.boards
    proxy = json.loads((tmp_path / "proxy.json").read_text())
    assert "internal_errors" not in proxy, proxy.get("first_error")
    assert "foreign_datagrams" not in proxy, proxy  # nobody but the boards sent to it
    assert (tmp_path / "proxy.err").read_text() == "", (tmp_path / "proxy.err").read_text()
    sent = proxy["to_companion_datagrams"]
    assert 0.17 < proxy["to_companion_dropped"] / sent < 0.23  # the seeded 20 %
    assert proxy["to_boards_dropped"] > 0 and proxy["to_companion_absurd"] > 0
    assert d["outcome"] == "DOCKED", (d.get("outcome"), d.get("phase_changes", [])[-3:])
    assert b["docked"] is True and b["false_docked"] is False and b["collisions"] == 0
    # corrupted and truncated frames: counted by the parser and dropped, on both sides
    assert d["vehicle"]["link"]["bad_data"] > 0 and b["counters"]["bad_data"] > 0
    # absurd readings: rejected where they entered, by kind
    rej = d["vehicle"]["rejected_readings"]
    for kind in ("attitude", "depth", "DVL", "future_stamp"):
        assert rej.get(kind, 0) > 0, rej
    assert sum(rej.values()) <= proxy["to_companion_absurd"]  # nothing genuine was rejected
    assert d["vehicle"]["clocks"]["thrusters"]["reboots"] == 0  # no stamp dragged a clock
    # the estimator never saw them: across the docking axis (what decides the capture: the
    # funnel mouths are 8 cm in radius) the vehicle stopped within 2 cm of the true
    # pre-docking pose; along it a stop short only lengthens the push
    e, yaw = b["prewaypoint_error"], b["true_panel"]["yaw_rad"]
    across = -e["north_m"] * np.sin(yaw) + e["east_m"] * np.cos(yaw)
    assert abs(across) < 0.02 and abs(e["down_m"]) < 0.02, e


def test_lockstep_does_not_deadlock_on_lost_packets(tmp_path: Path) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, 4)
    overlay = {
        **HOLD,
        "mavlink": {
            "timing": "lockstep",
            "lockstep_resend_s": 0.06,
            "emulator": {"lockstep_idle_resend_s": 0.08},
        },
    }
    run = run_over_link(
        tmp_path, 4, overlay, start, rough,
        boards_args=["--no-perturbation"], middle=fault_proxy(tmp_path, 4, drop=0.2),
    )  # fmt: skip
    d, b = run.dock, run.boards
    assert d["outcome"] == "DOCKED", (d.get("outcome"), d.get("phase_changes", [])[-3:])
    assert b["docked"] is True and b["false_docked"] is False
    assert d["vehicle"]["command_resends"] > 0  # lost commands were noticed and sent again
    assert b["lockstep_idle_resends"] > 0  # lost step replies were repeated


@REALTIME
def test_killed_companion_leaves_neutral_thrusters_and_a_new_one_docks(tmp_path: Path) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, 5)
    timeout_s = cfg.mavlink.emulator.command_timeout_s
    second: dict[str, object] = {}

    def kill_and_restart(boards: subprocess.Popen, dock: subprocess.Popen) -> None:
        assert wait_connected(tmp_path), "the companion never read its link"
        time.sleep(4.0)  # into the mission (counted from the spawn, start-up under load varies)
        dock.send_signal(signal.SIGKILL)
        dock.wait()
        time.sleep(6.0)  # past the boards' heartbeat failsafe (5 s): they disarm
        cmd = [*IAUV, "dock", "--vehicle", "mavlink", "--config", str(tmp_path / "link.yaml")]
        cmd += ["--connect", dock.args[dock.args.index("--connect") + 1]]  # type: ignore[union-attr]
        cmd += ["--panel-fix", *pose_args(rough), "--out", str(tmp_path / "dock2")]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                           env=dict(os.environ, MUJOCO_GL="egl"))  # fmt: skip
        second["rc"] = r.returncode
        second["stderr"] = r.stderr
        boards.send_signal(signal.SIGTERM)  # done: the boards write their report

    run = run_over_link(
        tmp_path, 5, HOLD, start, rough, boards_args=["--no-perturbation"],
        on_running=kill_and_restart, linger_s=20.0,
    )  # fmt: skip
    b = run.boards
    thrust = _thrust(tmp_path)
    ev = b["failsafes"]["events"]
    trig = [e for e in ev if e["name"] == "command_timeout" and e["event"] == "trigger"]
    assert trig, ev
    t_fs = trig[0]["t_s"]
    before = thrust[thrust[:, 0] < t_fs]
    last_cmd = before[np.any(before[:, 1:] != 0, axis=1)][-1, 0]
    neutral = thrust[(thrust[:, 0] >= last_cmd) & np.all(thrust[:, 1:] == 0, axis=1)][0, 0]
    # the last command arrived at last_cmd; neutral within the timeout (one 20 ms chunk late)
    assert neutral - last_cmd <= timeout_s + 0.03, (last_cmd, neutral)
    assert any(e["name"] == "companion_heartbeat_lost" and e["event"] == "trigger" for e in ev)
    rearmed = [a for a in b["arm_events"] if a["armed"] and a["t_s"] > t_fs]
    assert rearmed, b["arm_events"]  # the new companion armed the boards again
    assert second["rc"] == 0, second["stderr"]
    d2 = json.loads((tmp_path / "dock2" / "report.json").read_text())
    assert d2["outcome"] == "DOCKED"
    assert b["docked"] is True and b["false_docked"] is False


def _impostor(port: int, kind: str, key: bytes | None, inbox: Any, seconds: float,
              out: Any) -> None:  # fmt: skip
    """An impostor process: HEARTBEAT + a distinctive RC override (every thruster at +0.77) at
    20 Hz for ``seconds`` (or the captured signed frames sent again), from when the frames
    arrive in ``inbox`` (it is started early, so its start-up does not compete with the real-time
    run); puts into ``out`` how many messages (bytes for the replay) it received back."""
    frames: list[bytes] = inbox.get(timeout=120)
    got = 0
    end = time.monotonic() + seconds
    if kind == "replay":
        import socket

        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setblocking(False)
        while time.monotonic() < end:
            for f in frames:
                s.sendto(f, ("127.0.0.1", port))
            time.sleep(0.05)
            try:
                while True:
                    got += len(s.recv(65535))
            except BlockingIOError:
                pass
        s.close()
        out.put((kind, got))
        return
    state = f"/tmp/iauv-impostor-{os.getpid()}-{kind}.json"
    link = Link(f"udpout:127.0.0.1:{port}", 255, 191, signing_key=key, signing_state=state)
    mav = dialect.MAVLink(None)
    hb = mav.heartbeat_encode(18, 8, 0, 0, 4)
    rc = mav.rc_channels_override_encode(1, 1, *([1808] * 5), *([65535] * 13))
    while time.monotonic() < end:
        link.send(hb)
        link.send(rc)
        got += len(link.wait(0.05))
    link.close()
    Path(state).unlink(missing_ok=True)
    out.put((kind, got))


def _signed_overrides(tlog: Path) -> list[bytes]:
    """Signed RC_CHANNELS_OVERRIDE frames the companion sent, as captured in its tlog."""
    data = tlog.read_bytes()
    out, i = [], 0
    while i + 8 + 12 <= len(data):
        i += 8  # the tlog's timestamp
        if data[i] != 0xFD:
            break
        n, flags, msgid = data[i + 1], data[i + 2], int.from_bytes(data[i + 7 : i + 10], "little")
        size = 12 + n + (13 if flags & 1 else 0)
        if i + size > len(data):
            break  # the writer's buffer ends mid-frame
        if msgid == 70 and flags & 1:
            out.append(data[i : i + size])
        i += size
    return out[-5:]


@REALTIME
def test_impostors_move_no_thruster_and_hear_nothing(tmp_path: Path) -> None:
    key_file = tmp_path / "link.key"
    assert subprocess.run([*IAUV, "keygen", str(key_file)], capture_output=True).returncode == 0
    key = bytes.fromhex(key_file.read_text().strip())
    cfg = load_config()
    start, rough = short_start(cfg, 6)
    port = free_port()
    got: dict[str, int] = {}

    def attack(boards: subprocess.Popen, dock: subprocess.Popen) -> None:
        tlog = tmp_path / "dock" / "link.tlog"
        # the impostors start now (interpreter start-up and imports: CPU that, paid during the
        # real-time run on a loaded machine, once starved the boards into a stale attitude)
        # and wait for their frames
        ctx = multiprocessing.get_context("spawn")
        q = ctx.Queue()
        inboxes = [ctx.Queue() for _ in range(4)]
        procs = [
            ctx.Process(target=_impostor, args=(port, k, kk, inbox, 4.0, q))
            for (k, kk), inbox in zip((("unsigned", None), ("other_key", os.urandom(32)),
                                       ("replay", None), ("second_sender", key)), inboxes,
                                      strict=True)
        ]  # fmt: skip
        for p in procs:
            p.start()
        # the companion is connected, armed, pinned and commanding once its log holds commands
        assert wait_until(lambda: tlog.exists() and len(_signed_overrides(tlog)) >= 5, 60.0)
        time.sleep(1.0)
        frames = _signed_overrides(tlog)
        for inbox in inboxes:
            inbox.put(frames)
        for _ in procs:
            kind, n = q.get(timeout=60)
            got[kind] = n
        for p in procs:
            p.join(10)
        dock.send_signal(signal.SIGTERM)

    # the boards listen (udpin) where anyone could reach them; the companion connects
    run = run_over_link(
        tmp_path, 6, {}, start, rough,
        boards_args=["--no-perturbation", "--key-file", str(key_file),
                     "--connect", f"udpin:127.0.0.1:{port}"],
        dock_args=["--key-file", str(key_file), "--connect", f"udpout:127.0.0.1:{port}"],
        on_running=attack,
    )  # fmt: skip
    d, b = run.dock, run.boards
    assert d["outcome"] == "STOPPED" and d["stop"]["kind"] == "sigterm", d.get("outcome")
    thrust = _thrust(tmp_path)
    assert len(thrust) > 50  # the companion drove the vehicle all along
    assert not np.any(np.all(np.abs(thrust[:, 1:] - 0.77) < 0.01, axis=1)), "an impostor moved it"
    c = b["counters"]
    sg = c["signing"]["rejected"]
    assert sg.get("unsigned", 0) > 0 and sg.get("bad_signature", 0) > 0, sg
    assert sg.get("replayed", 0) > 0, sg
    assert sum(c["impostor_messages"].values()) > 0  # the second sender, key and all
    assert c["pinned_peer"]["system_id"] == 255
    assert got == {"unsigned": 0, "other_key": 0, "replay": 0, "second_sender": 0}, got
    # the key is nowhere in what the runs wrote
    hexkey = key.hex()
    for p in [tmp_path / "dock" / "report.json", tmp_path / "boards" / "report.json"]:
        assert hexkey not in p.read_text()
    for p in [tmp_path / "dock" / "link.tlog", tmp_path / "boards" / "link.tlog"]:
        assert key not in p.read_bytes()
    assert hexkey not in run.dock_stderr + run.boards_stderr


def _mavlogdump_counts(tlog: Path) -> dict[str, int]:
    exe = Path(sys.executable).with_name("mavlogdump.py")
    r = subprocess.run(
        [sys.executable, str(exe), "--format", "json", str(tlog)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    counts: dict[str, int] = {}
    for line in r.stdout.splitlines():
        if line.startswith("{"):
            t = json.loads(line)["meta"]["type"]
            counts[t] = counts.get(t, 0) + 1
    return counts


def test_mavproxy_routes_the_link_and_the_tlogs_read_back(tmp_path: Path) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, 2)
    overlay = {**HOLD, "mavlink": {"timing": "lockstep"}}
    run = run_over_link(
        tmp_path, 2, overlay, start, rough,
        boards_args=["--no-perturbation"], middle=mavproxy(tmp_path),
    )  # fmt: skip
    d, b = run.dock, run.boards
    assert d["outcome"] == "DOCKED", (d.get("outcome"), run.dock_stderr[-1500:])
    assert b["docked"] is True and b["false_docked"] is False
    # MAVProxy spoke up as system 255 too (its GCS heartbeats); framing, ids and routing held
    assert d["vehicle"]["link"]["bad_data"] == 0 and d["vehicle"]["rejected_readings"] == {}
    # both telemetry logs read back with pymavlink's own tool, message for message
    link = d["vehicle"]["link"]
    counts = _mavlogdump_counts(tmp_path / "dock" / "link.tlog")
    assert counts["ATTITUDE"] == link["received"]["ATTITUDE"]
    assert counts["RC_CHANNELS_OVERRIDE"] == link["sent"]["RC_CHANNELS_OVERRIDE"]
    bl = b["counters"]
    bcounts = _mavlogdump_counts(tmp_path / "boards" / "link.tlog")
    assert bcounts["ATTITUDE"] == bl["sent"]["ATTITUDE"]
    assert bcounts["RC_CHANNELS_OVERRIDE"] == bl["received"]["RC_CHANNELS_OVERRIDE"]
    assert struct.unpack(">Q", (tmp_path / "dock" / "link.tlog").read_bytes()[:8])[0] > 1.6e15
