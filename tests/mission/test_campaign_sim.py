"""Campaigns and the main job in the simulator: a short §7 campaign, the Ray engine, `iauv dock`."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.runtime.campaign import run_campaign

HOLD = {"mission": {"hold_s": 3.0}}


def test_short_campaign_every_trial_docks(tmp_path: Path) -> None:
    """Three random starts, two with the perturbation thruster: all dock (ground truth seated),
    none falsely, no collision; campaign.json and the error plot are written."""
    cfg = load_config(overrides=HOLD)
    res = run_campaign(
        cfg,
        trials=3,
        seed=100,
        perturbed_fraction=0.67,
        workers=2,
        out_dir=tmp_path,
        progress=False,
    )
    assert res["trials"] == 3 and res["perturbed_trials"] == 2
    assert res["docked"] == 3, res["outcomes"]
    assert res["false_docked"] == 0 and res["collisions"] == 0
    data = json.loads((tmp_path / "campaign.json").read_text())
    assert len(data["rows"]) == 3 and data["success_rate"] == 1.0
    assert set(data["sigma"]) == {"north_m", "east_m", "down_m", "yaw_deg"}
    assert (tmp_path / "campaign_errors.png").stat().st_size > 10_000
    # throughput: every row's simulated seconds per wall second, and the campaign's over them
    for r in data["rows"]:
        assert r["sim_time_s"] == r["end_s"] > 0
        assert r["realtime_factor"] == pytest.approx(r["sim_time_s"] / r["wall_time_s"], rel=1e-12)
    tp = data["throughput"]
    assert tp["timed_trials"] == 3
    assert tp["realtime_factor_per_worker"] == pytest.approx(
        sum(r["sim_time_s"] for r in data["rows"]) / sum(r["wall_time_s"] for r in data["rows"]),
        rel=1e-12,
    )

    # interrupted after two trials: --resume keeps them and runs only the third, which gives
    # the same report as before (same seed); another seed is refused before anything runs
    jsonl = tmp_path / "trials.jsonl"
    lines = jsonl.read_text().splitlines()
    assert len(lines) == 3
    jsonl.write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])  # last line cut short
    kept = {json.loads(x)["seed"] for x in lines[:2]}
    again = run_campaign(
        cfg, 3, 100, 0.67, workers=1, out_dir=tmp_path, progress=False, resume=True
    )
    rerun = [r for r in again["rows"] if r["seed"] not in kept]
    assert len(rerun) == 1
    before = {r["seed"]: r for r in data["rows"]}
    for r in again["rows"]:
        assert r["outcome"] == before[r["seed"]]["outcome"]
        assert r["prewaypoint_error"] == before[r["seed"]]["prewaypoint_error"]
    assert [r["wall_time_s"] for r in again["rows"] if r["seed"] in kept] == [
        before[s]["wall_time_s"] for s in sorted(kept)
    ]
    with pytest.raises(ValueError, match="differs in seed"):
        run_campaign(cfg, 3, 101, 0.67, workers=1, out_dir=tmp_path, progress=False, resume=True)


def _group_alive(pgid: int) -> list[int]:
    """Processes of process group ``pgid`` that have not ended (zombies count as ended)."""
    alive = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(entry.name))
    return alive


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_stops_a_local_campaign_at_once_with_one_line(tmp_path: Path) -> None:
    """Ctrl-C on a terminal signals the whole process group: once a trial has finished, SIGINT
    to the group of ``iauv campaign`` (spawned workers) ends it within seconds, the running
    trial not waited for, with exit 130 and one line, every process of the group gone, and
    the finished row kept in trials.jsonl. Two trials on two workers: the worker that
    finished first sits idle in the pool's queue, where SIGINT once printed its traceback."""
    out = tmp_path / "c"
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "iauv_toolbox.cli", "campaign", "--trials", "2"]
    # seeds 106 and 107 end 15 s of simulated time apart (34.5 s, 49.4 s): the second is still
    # running when the first row lands (100 and 101 ended within the same 0.2 s poll, and the
    # campaign could finish before the signal)
    cmd += ["--workers", "2", "--hold-s", "1", "--seed", "106", "--out", str(out)]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # its own process group, as a shell's job is
        # SIGINT at its default, as in a terminal's foreground job: a suite started in the
        # background (cmd &) hands its children SIGINT ignored, Python then installs no
        # KeyboardInterrupt handler, and the campaign ran to its end (exit 0)
        preexec_fn=_default_sigint,
    )
    jsonl = out / "trials.jsonl"
    try:
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline and proc.poll() is None:
            if jsonl.exists() and jsonl.read_text().count("\n") >= 1:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the campaign ended before it could be interrupted"
        rows_before = jsonl.read_text().splitlines()
        assert len(rows_before) == 1, rows_before  # the other trial is still running
        t_sent = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
        waited = time.monotonic() - t_sent
        while _group_alive(proc.pid) and time.monotonic() - t_sent < 20.0:
            time.sleep(0.1)
        left = _group_alive(proc.pid)
        gone = time.monotonic() - t_sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for pid in _group_alive(proc.pid):
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 130, stdout + stderr
    assert waited < 20.0 and not left and gone < 20.0, (waited, left, gone)
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    # the stop is one line, the last; lines before it are the progress bar's (stderr is not a
    # terminal here) and the trials' own warnings, each one line
    lines = [ln for ln in stderr.replace("\r", "\n").splitlines() if ln.strip()]
    stop = [ln for ln in lines if ln.startswith("iauv campaign:")]
    assert stop == ["iauv campaign: interrupted"] and lines[-1] == stop[0], stderr
    rows = jsonl.read_text().splitlines()
    assert rows == rows_before and json.loads(rows[0])["seed"] in (106, 107)
    assert not (out / "campaign.json").exists()


def test_ray_engine_runs_the_trials_as_ray_tasks(tmp_path: Path) -> None:
    """`--engine ray` against a local Ray instance the campaign starts (and shuts down)."""
    import ray

    cfg = load_config(overrides=HOLD)
    res = run_campaign(
        cfg,
        trials=2,
        seed=200,
        perturbed_fraction=0.5,
        workers=2,
        engine="ray",
        out_dir=tmp_path,
        progress=False,
    )
    assert not ray.is_initialized()
    assert res["engine"] == "ray" and res["trials"] == 2
    assert sorted(r["seed"] for r in res["rows"]) == [200, 201]
    assert res["docked"] == 2, res["outcomes"]


def test_iauv_dock_writes_report_plot_and_keypoint_frame(tmp_path: Path) -> None:
    """The README's main job as a user runs it, through the console entry point."""
    out = tmp_path / "dock"
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "iauv_toolbox.cli",
            "dock",
            "--seed",
            "3",
            "--hold-s",
            "2",
            "--perturbation",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "outcome              DOCKED" in proc.stdout
    rep = json.loads((out / "report.json").read_text())
    for key in (
        "outcome",
        "docked",
        "time_to_dock_s",
        "phase2_time_s",
        "prewaypoint_error",
        "prewaypoint_error_estimated",
        "localization_rmse_m",
        "controller",
        "mpc_fallback_fraction",
        "seed",
        "perturbation",
        "recoveries",
        "collisions",
    ):
        assert key in rep, key
    assert rep["seed"] == 3 and rep["perturbation"] is True and rep["docked"] is True
    assert set(rep["prewaypoint_error"]) == {"north_m", "east_m", "down_m", "yaw_rad"}
    assert abs(rep["prewaypoint_error"]["east_m"]) < 0.05
    assert (out / "trajectory.png").stat().st_size > 20_000
    assert (out / "camera_keypoints.png").stat().st_size > 20_000
