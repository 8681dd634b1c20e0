"""What the companion and the boards do when software fails or the link goes away (issue 10,
items 1, 2 and 6), with both sides as real processes over loopback UDP.

- a software fault inside the controller: the neutral command reaches the boards first;
- the boards die (SIGKILL): the mission ends LINK_LOST, quickly, with its report written;
- the companion freezes for 1.2 s (SIGSTOP): the boards' command timeout makes thrust neutral
  and recovers when commands resume; the mission goes on; SIGTERM then stops it safely;
- the companion freezes for 6.5 s: the boards' companion-heartbeat failsafe disarms them
  (latched); when the companion comes back it finds them disarmed and ends LINK_LOST;
- a board reboots mid-mission: its clock restarts, nothing later looks old, the vehicle docks
  (in real time, the other timing mode's docking test).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from link_runs import run_over_link, short_start, wait_connected

from iauv_toolbox.config import load_config

pytestmark = pytest.mark.slow
#: real-time runs share the two cores with whatever else runs: one of them at a time
REALTIME = pytest.mark.xdist_group("realtime_link")


def _thrust_changes(tmp: Path) -> np.ndarray:
    truth = json.loads((tmp / "boards" / "ground_truth.json").read_text())
    return np.asarray(truth["thrust_changes"], dtype=np.float64).reshape(-1, 6)


def test_a_controller_exception_sends_neutral_to_the_boards_first(tmp_path: Path) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, 7)
    overlay = {
        "mavlink": {"timing": "lockstep"},
        "runtime": {"faults": {"software": {"controller_raises_after_s": 4.0}}},
    }
    run = run_over_link(tmp_path, 7, overlay, start, rough, boards_args=["--no-perturbation"])
    d, b = run.dock, run.boards
    assert d["outcome"] == "STOPPED", d["outcome"]
    assert d["stop"]["kind"] == "exception" and "injected software fault" in d["stop"]["message"]
    assert run.dock_rc == 1
    assert (
        "Traceback" not in run.dock_stderr
    )  # one line for the user; the traceback is in the report
    assert "Traceback" in d["stop"]["traceback"]
    thrust = _thrust_changes(tmp_path)
    t_stop = d["stop"]["t_s"]
    moving_before = thrust[(thrust[:, 0] < t_stop) & np.any(thrust[:, 1:] != 0, axis=1)]
    assert len(moving_before) > 10, "the thrusters were driven before the fault"
    after = thrust[thrust[:, 0] >= t_stop - 1e-6]
    assert len(after) >= 1 and np.all(after[0, 1:] == 0.0), "first change after the stop: neutral"
    # one control period at most between the fault and neutral thrust on the boards
    assert after[0, 0] - t_stop <= cfg.mavlink.lockstep_step_s + 1e-6
    assert np.all(after[:, 1:] == 0.0), "nothing moved a thruster after the stop"
    assert b["outcome"] == "STOPPED"  # the companion's STATUSTEXT reached the boards


@REALTIME
def test_boards_killed_mid_mission_end_it_link_lost(tmp_path: Path) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, 8)
    killed: list[float] = []

    def kill_boards(boards: subprocess.Popen, dock: subprocess.Popen) -> None:
        assert wait_connected(tmp_path), "the companion never read its link"
        time.sleep(5.0)  # into the mission (counted from the spawn, start-up under load varies)
        assert dock.poll() is None and boards.poll() is None
        boards.send_signal(signal.SIGKILL)
        killed.append(time.monotonic())

    t0 = time.monotonic()
    run = run_over_link(
        tmp_path, 8, {}, start, rough, boards_args=["--no-perturbation"], on_running=kill_boards
    )
    ended = time.monotonic()
    d = run.dock
    assert d["outcome"] == "LINK_LOST", d["outcome"]
    assert (
        "stale" in d["phase_changes"][-1]["reason"]
        or "heartbeat" in d["phase_changes"][-1]["reason"]
    )
    assert run.dock_rc == 1
    # attitude goes stale after 0.5 s; allow for process exit and report writing
    assert ended - killed[0] < 6.0, f"{ended - killed[0]:.1f} s from SIGKILL to the end"
    assert ended - t0 < 30
    fs = d["vehicle"]["failsafes"]["triggers"]
    assert fs["sensor_stale"] + fs["board_heartbeat_lost"] >= 1


@REALTIME
def test_short_outage_neutral_then_recovery_and_sigterm_stops_safely(tmp_path: Path) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, 9)

    def freeze(boards: subprocess.Popen, dock: subprocess.Popen) -> None:
        assert wait_connected(tmp_path), "the companion never read its link"
        time.sleep(5.0)  # into the mission (counted from the spawn, start-up under load varies)
        os.kill(dock.pid, signal.SIGSTOP)
        # > the boards' command timeout (1 s), < the heartbeat timeouts (5 s); kept short
        # enough that the datagrams queued meanwhile fit the OS's default socket receive
        # buffer (a 1.6 s freeze sometimes overflowed it: the companion woke to stale readings)
        time.sleep(1.2)
        os.kill(dock.pid, signal.SIGCONT)
        time.sleep(4.0)
        assert dock.poll() is None, "the mission went on after the outage"
        dock.send_signal(signal.SIGTERM)

    run = run_over_link(
        tmp_path,
        9,
        {},
        start,
        rough,
        boards_args=["--no-perturbation"],
        on_running=freeze,
        linger_s=10.0,
    )
    d, b = run.dock, run.boards
    ev = [(e["name"], e["event"]) for e in b["failsafes"]["events"]]
    assert ("command_timeout", "trigger") in ev and ("command_timeout", "recovery") in ev
    # the heartbeat failsafe fires only once the companion has left for good (5 s after SIGTERM)
    left = b["companion"]["last_heard_sim_s"]
    assert not [
        e
        for e in b["failsafes"]["events"]
        if e["name"] == "companion_heartbeat_lost" and e["t_s"] < left + 4.9
    ]
    assert d["outcome"] == "STOPPED" and d["stop"]["kind"] == "sigterm"
    assert run.dock_rc == 143
    thrust = _thrust_changes(tmp_path)
    trig = next(e["t_s"] for e in b["failsafes"]["events"] if e["event"] == "trigger")
    at = thrust[thrust[:, 0] <= trig + 1e-6]
    assert np.all(at[-1, 1:] == 0.0), "neutral while the command timeout holds"
    rec = next(e["t_s"] for e in b["failsafes"]["events"] if e["event"] == "recovery")
    resumed = thrust[thrust[:, 0] > rec]
    assert np.any(resumed[:, 1:] != 0.0), "commands drive the thrusters again after recovery"
    assert np.all(thrust[-1, 1:] == 0.0), "neutral at the end (SIGTERM, then disarm)"


@REALTIME
def test_long_outage_disarms_the_boards_until_re_armed(tmp_path: Path) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, 10)

    def freeze(boards: subprocess.Popen, dock: subprocess.Popen) -> None:
        assert wait_connected(tmp_path), "the companion never read its link"
        time.sleep(3.0)  # into the mission (counted from the spawn, start-up under load varies)
        os.kill(dock.pid, signal.SIGSTOP)
        time.sleep(6.5)  # > the boards' companion heartbeat timeout (5 s)
        os.kill(dock.pid, signal.SIGCONT)

    run = run_over_link(
        tmp_path,
        10,
        {},
        start,
        rough,
        boards_args=["--no-perturbation"],
        on_running=freeze,
        linger_s=10.0,
    )
    d, b = run.dock, run.boards
    ev = [(e["name"], e["event"]) for e in b["failsafes"]["events"]]
    assert ("companion_heartbeat_lost", "trigger") in ev
    assert ("companion_heartbeat_lost", "recovery") in ev  # heard again ...
    assert d["outcome"] == "LINK_LOST"  # ... but the boards stayed disarmed
    # the companion wakes to what its socket kept from the freeze: the boards' disarmed
    # heartbeat, or (when the OS's receive buffer filled up and dropped the newest datagrams)
    # readings seconds old; either is a lost link
    why = d["phase_changes"][-1]["reason"]
    assert "disarmed" in why or "stale" in why, why
    assert b["counters"]["actuator_commands"]["refused_unarmed"] > 0
    disarms = [a for a in b["arm_events"] if not a["armed"]]
    assert disarms and "failsafe" in disarms[0]["why"].lower() or "heartbeat" in disarms[0]["why"]


@REALTIME
def test_realtime_docks_across_the_link_through_a_sensor_board_reboot(tmp_path: Path) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, 1)
    overlay = {"mission": {"hold_s": 2.0}, "mavlink": {"timing": "realtime"}}
    run = run_over_link(
        tmp_path, 1, overlay, start, rough,
        boards_args=["--no-perturbation", "--reboot", "sensors:12:0.3"],
    )  # fmt: skip
    d, b = run.dock, run.boards
    assert d["outcome"] == "DOCKED", (d.get("outcome"), d.get("phase_changes"))
    assert b["docked"] is True and b["false_docked"] is False and b["collisions"] == 0
    clocks = d["vehicle"]["clocks"]
    assert clocks["sensors"]["reboots"] == 1 and clocks["thrusters"]["reboots"] == 0
    assert d["vehicle"]["rejected_readings"] == {}, "nothing after the reboot looked old or new"
    assert d["vehicle"]["readings"].get("VISION_POSITION_DELTA", 0) > 100  # DVL kept coming
    # the camera's stamps come from the rebooted board: mapped wrongly, every later frame
    # would be dropped as too old
    assert d["vehicle"]["camera"]["frames_dropped_old"] <= 5
    assert d["detections"] > 0.8 * d["frames"]


@REALTIME
def test_frames_older_than_the_limit_are_dropped_and_never_detected(tmp_path: Path) -> None:
    """With a frame age limit below the camera's own 50 ms latency every frame is too old by
    the time the loop takes it: counted, and none reaches the detector."""
    cfg = load_config()
    start, rough = short_start(cfg, 11)

    def stop_after(boards: subprocess.Popen, dock: subprocess.Popen) -> None:
        # 5 s of the stream after the link is up (from the spawn, start-up under load once
        # left only 1.2 s of frames in a fixed 7 s)
        assert wait_connected(tmp_path), "the companion never read its link"
        time.sleep(5.0)
        dock.send_signal(signal.SIGTERM)

    overlay = {"mavlink": {"camera": {"max_frame_age_s": 0.02}}}
    run = run_over_link(tmp_path, 11, overlay, start, rough, on_running=stop_after)
    d = run.dock
    cam = d["vehicle"]["camera"]
    assert cam["frames_read"] > 20, cam  # the stream ran at its 10 Hz
    assert cam["frames_dropped_old"] >= cam["frames_read"] - 2, cam
    assert d["frames"] <= 2 and d["detections"] <= 2
    assert d["outcome"] == "STOPPED" and run.dock_rc == 143
