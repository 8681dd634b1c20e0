"""Replaying a recording: the same code and configuration reproduce the recorded estimates and
commands exactly; a changed gain is reported; unusable files are refused in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from recorded_runs import record_short

from iauv_toolbox.cli import main
from iauv_toolbox.config import Config
from iauv_toolbox.interfaces.measurements import ThrusterCommand
from iauv_toolbox.interfaces.vehicle import VehicleInterface
from iauv_toolbox.runtime.recording import (
    ReplayVehicle,
    compare_replay,
    read_recording,
    replay_recording,
)

Recorded = tuple[Path, Config, dict[str, Any]]
ROOT = Path(__file__).resolve().parents[2]

#: "Exactly": the brief allows float equality within 1e-12; the replay is in fact bit-identical.
EXACT = 1e-12


def _assert_exact(path: Path) -> None:
    rec = read_recording(path)
    rep = replay_recording(rec)
    # every tick: thruster commands and estimates
    got = np.array([c.setpoints for _, c, _ in rep.commands])
    assert got.shape == rec.commands["setpoints"].shape
    assert np.max(np.abs(got - rec.commands["setpoints"])) <= EXACT
    assert [c.stamp_s for _, c, _ in rep.commands] == rec.commands["stamp_s"].tolist()
    a = rep.result.recorder.arrays()
    for mine, theirs in (("est_pose", "pose"), ("est_twist", "twist"), ("est_panel", "panel")):
        np.testing.assert_allclose(a[mine], rec.estimates[theirs], rtol=0.0, atol=EXACT)
    report = compare_replay(rep)
    assert report["phases"]["same"] and report["outcome"]["replayed"] == rec.end["outcome"]
    assert max(report["estimates"]["max_abs_difference"].values()) <= EXACT
    assert report["commands"]["max_abs_difference"] <= EXACT
    assert report["identical"]  # bit for bit


def test_replay_reproduces_the_recorded_commands_and_estimates_exactly(
    recorded: Recorded,
) -> None:
    _assert_exact(recorded[0])


def test_replay_of_an_mpc_run_is_exact_too(tmp_path: Path) -> None:
    path = tmp_path / "mpc.mcap"
    record_short(path, controller="mpc")
    _assert_exact(path)


def test_a_changed_gain_makes_the_replay_report_where_commands_differ(
    recorded: Recorded, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Open loop: the estimates (sensor-driven) stay identical, the commands do not. The surge
    gain is lowered: the recording starts 1 m from its first waypoint, where the default
    gain's surge force is at the allocator's limit, and a higher one would be clipped to the
    same commands."""
    overlay = tmp_path / "gain.yaml"
    overlay.write_text("control:\n  velocity:\n    gains:\n      surge:\n        kp: 100.0\n")
    out = tmp_path / "cmp"
    rc = main(["replay", str(recorded[0]), "--config", str(overlay), "--out", str(out)])
    assert rc == 1
    assert "identical          no" in capsys.readouterr().out
    r = json.loads((out / "replay.json").read_text())
    first = r["commands"]["first_difference"]
    assert first is not None and first["max_abs"] > 1e-3
    assert r["estimates"]["max_abs_difference"]["pose"] == 0.0
    # the same output folder is never overwritten
    rc = main(["replay", str(recorded[0]), "--out", str(out)])
    assert rc == 2 and "already exists" in capsys.readouterr().err


def test_the_replay_command_says_identical_with_the_recorded_configuration(
    recorded: Recorded, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["replay", str(recorded[0]), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["identical"] is True


@pytest.mark.parametrize("damage", ["truncated", "flipped", "not_mcap", "missing"])
def test_a_corrupt_or_truncated_recording_is_one_line_and_exit_2(
    recorded: Recorded, tmp_path: Path, damage: str
) -> None:
    data = recorded[0].read_bytes()
    bad = tmp_path / f"{damage}.mcap"
    if damage == "truncated":
        bad.write_bytes(data[: len(data) // 2])
    elif damage == "flipped":
        b = bytearray(data)
        for i in range(len(b) // 3, len(b) // 3 + 256):
            b[i] ^= 0x5A
        bad.write_bytes(bytes(b))
    elif damage == "not_mcap":
        bad.write_text("recording: no\n")
    proc = subprocess.run(
        [sys.executable, "-m", "iauv_toolbox.cli", "replay", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "Traceback" not in proc.stderr


def test_the_replay_vehicle_plays_back_and_never_acts(recorded: Recorded) -> None:
    rec = read_recording(recorded[0])
    v = ReplayVehicle(rec)
    assert isinstance(v, VehicleInterface)
    assert v.clock_s() == rec.clock_reads_s[0][0]
    got = v.advance(123.0)  # the first recorded tick, whatever is asked for
    assert len(got) == int(rec.ticks["n"][1]) and v.clock_s() == rec.clock_reads_s[1][0]
    assert v.health().ok
    v.command(ThrusterCommand(0.0, np.full(v.n_thrusters, 0.5)))
    v.neutral()
    assert [n for _, _, n in v.commands] == [False, True]


def test_companion_loop_benchmark_prints_one_json_object(recorded: Recorded) -> None:
    proc = subprocess.run(
        [sys.executable, "benchmarks/companion_loop.py", "--recording", str(recorded[0])],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["controller"] == "pid"
    assert set(out["tick_ms"]) == {"mean", "p99", "max"}
    assert set(out["parts_ms"]) == {"ekf", "detector", "mission", "controller", "allocator"}
    for part in out["parts_ms"].values():
        assert {"mean", "p99", "max", "calls"} <= set(part)
    assert out["ticks"] > 0 and out["replay_identical"] is True
