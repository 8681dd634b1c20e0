"""Helpers of the tuning tests (a unique module name: several test folders have a conftest.py):
the simulated plant, start poses, vehicle factories and the short recorded mission.

The plant (``sim.plant``) is the on-board ``vehicle`` with +10 % dry mass, quadratic damping
+25 % surge, -20 % sway, +15 % heave, +20 % yaw: identification must recover the *plant*,
not the model the on-board code was configured with. Still water, no perturbation thruster.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.config.root import _deep_merge
from iauv_toolbox.types import NedPose
from sim.trial import make_vehicle

os.environ.setdefault("MUJOCO_GL", "egl")

AXES = ("surge", "sway", "heave", "yaw")

#: still water, and a simulated plant unlike the on-board model
PLANT: dict[str, Any] = {
    "sim": {
        "current": {"constant_ned_m_s": [0.0, 0.0, 0.0], "variation_std_m_s": [0.0, 0.0, 0.0]},
        "perturbation": {"enabled": False},
        "plant": {
            "mass_frac": 0.1,
            "damping_quadratic_frac": [0.25, -0.2, 0.15, 0.0, 0.0, 0.2],
        },
    }
}


def start_pose(axis: str) -> NedPose:
    """Mid-tank, 1.5 m from the centre away from the panel; sway heads east so that it moves
    along the tank's 16 m side."""
    return NedPose(6.5, 4.0, 2.5, 0.0, 0.0, math.pi / 2 if axis == "sway" else 0.0)


def factories(cfg: Config, seed: int = 0) -> dict[str, Callable[[], Any]]:
    return {a: (lambda a=a: make_vehicle(cfg, seed, start_pose(a))) for a in AXES}


def plant_config(extra: dict[str, Any] | None = None) -> Config:
    return load_config(overrides=_deep_merge(PLANT, extra or {}))


#: the recorded mission: 30 s of simulated time from seed 1's random start (LOS towards the
#: panel: surge, heave and yaw move; the camera at 2 Hz only to keep the test short)
SHORT_MISSION_YAML = """\
mission:
  timeout_s: 30.0
  hold_s: 0.0
  # LOS all the way down eq. 20's ramp (the handover of earlier versions): surge then sweeps
  # its whole speed range, which telling linear from quadratic damping needs; with the
  # default 2.5 m handover the pose loop holds the surge limit and then stops, and the fitted
  # damping split drifts (38 % off at half the top speed)
  los_handover_m: 0.45
vehicle:
  camera:
    rate_hz: 2.0
sim:
  perturbation:
    enabled: false
  current:
    variation_std_m_s: [0.0, 0.0, 0.0]
"""
