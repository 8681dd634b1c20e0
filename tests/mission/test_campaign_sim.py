"""Campaigns and the main job in the simulator: a short §7 campaign, the Ray engine, `iauv dock`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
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
