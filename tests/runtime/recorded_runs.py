"""Recorded missions for the runtime tests: short simulated runs with the camera on."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.types import NedPose
from sim.trial import TrialOptions, run_trial

os.environ.setdefault("MUJOCO_GL", "egl")

#: Simulated length of the recorded missions [s].
MISSION_S = 4.0


def short_config(controller: str = "pid") -> Config:
    return load_config(
        overrides={
            "mission": {"timeout_s": MISSION_S, "hold_s": 0.0},
            "control": {"backend": controller},
        }
    )


def near_panel(cfg: Config, distance_m: float = 3.0) -> NedPose:
    """On the docking axis ``distance_m`` in front of the target, facing it."""
    p = cfg.panel.pose
    yaw = math.radians(p.yaw_deg)
    return NedPose(
        p.north_m - distance_m * math.cos(yaw),
        p.east_m - distance_m * math.sin(yaw),
        p.down_m,
        0.0,
        0.0,
        yaw,
    )


def record_short(path: Path, controller: str = "pid") -> tuple[Config, dict[str, Any]]:
    cfg = short_config(controller)
    report = run_trial(cfg, TrialOptions(seed=3, start=near_panel(cfg), record=str(path)))
    return cfg, report
