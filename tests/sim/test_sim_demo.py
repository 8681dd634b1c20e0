"""``iauv sim-demo``: the README's simulator job runs and writes its outputs."""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2

from iauv_toolbox.cli import main


def test_sim_demo_writes_plot_camera_frames_and_summary(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    assert main(["sim-demo", "--seconds", "4", "--out", str(out)]) == 0
    for name in ("trajectory.png", "camera_approach.png", "camera_last.png", "summary.json"):
        assert (out / name).is_file(), name
    img = cv2.imread(str(out / "camera_approach.png"))
    assert img is not None and img.shape == (480, 640, 3)
    s = json.loads((out / "summary.json").read_text())
    assert s["simulated_s"] == 4.0
    assert s["distance_travelled_m"] > 0.3  # it moved under the surge pattern
    assert s["measurements"]["AhrsMeasurement"] > 0


def test_sim_demo_rejects_a_bad_duration(tmp_path: Path) -> None:
    assert main(["sim-demo", "--seconds", "-1", "--out", str(tmp_path)]) == 2
