"""The ``nominal`` plant is bit-identical to the simulator before ``sim.plant`` existed.

``data/plant_nominal_reference.json`` was recorded with the simulator as it was before the plant
deviations were added (same seed, same thrust pattern): ground-truth states, every navigation
reading and the camera frames' calibration. A run with the default configuration and one with
an explicit all-zero ``sim.plant`` section must reproduce it exactly (floats compared for
equality, not to a tolerance); the camera images, whose bytes depend on the OpenGL
implementation, must agree to 0.5 counts in their per-channel means.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.interfaces.measurements import (
    AhrsMeasurement,
    CameraFrame,
    DepthMeasurement,
    DvlMeasurement,
    ThrusterCommand,
)
from iauv_toolbox.types import NedPose
from sim.simulator import Simulator

REFERENCE = Path(__file__).parent / "data" / "plant_nominal_reference.json"
#: Thrust pattern: (start time [s], setpoints of the five thrusters [-]).
PATTERN = (
    (0.0, (0.4, 0.4, 0.0, 0.0, 0.0)),
    (1.5, (0.3, -0.2, 0.3, 0.3, 0.2)),
    (3.0, (-0.3, -0.3, -0.2, 0.1, -0.4)),
    (4.5, (0.0, 0.0, 0.0, 0.0, 0.0)),
)
DURATION_S = 6.0
CONTROL_PERIOD_S = 0.05


def record_run(cfg: Config) -> dict[str, Any]:
    """States every control period and every reading of a seeded run with :data:`PATTERN`."""
    out: dict[str, Any] = {"states": [], "ahrs": [], "dvl": [], "depth": [], "frames": []}
    with Simulator(cfg, seed=11, camera=True, perturbation=True) as sim:
        sim.reset(NedPose(8.0, 4.0, 2.5, 0.0, 0.0, 0.3))
        n = int(round(DURATION_S / CONTROL_PERIOD_S))
        for k in range(1, n + 1):
            t = k * CONTROL_PERIOD_S
            sp = [p for t0, p in PATTERN if t0 <= t - CONTROL_PERIOD_S + 1e-9][-1]
            sim.command(ThrusterCommand(t - CONTROL_PERIOD_S, np.array(sp)))
            for m in sim.advance(t):
                if isinstance(m, AhrsMeasurement):
                    out["ahrs"].append([m.stamp_s, *m.rpy_rad.tolist(), *m.rates_rad_s.tolist()])
                elif isinstance(m, DvlMeasurement):
                    out["dvl"].append([m.stamp_s, *m.velocity_m_s.tolist()])
                elif isinstance(m, DepthMeasurement):
                    out["depth"].append([m.stamp_s, m.depth_m])
                elif isinstance(m, CameraFrame):
                    out["frames"].append(
                        {
                            "stamp_s": m.stamp_s,
                            "K": m.K.tolist(),
                            "R": m.R_body_camera.tolist(),
                            "t": m.t_body_camera_m.tolist(),
                            "mean_rgb": m.image.reshape(-1, 3).mean(axis=0).tolist(),
                        }
                    )
            s = sim.true_state()
            out["states"].append(
                [
                    s.stamp_s,
                    *s.pose.position.tolist(),
                    *s.pose.rpy.tolist(),
                    *s.twist.as_array().tolist(),
                ]
            )
    return out


def _assert_same_run(run: dict[str, Any], ref: dict[str, Any]) -> None:
    for key in ("states", "ahrs", "dvl", "depth"):
        assert run[key] == ref[key], f"{key} differ from the pre-plant reference"
    assert len(run["frames"]) == len(ref["frames"])
    for a, b in zip(run["frames"], ref["frames"], strict=True):
        assert (a["stamp_s"], a["K"], a["R"], a["t"]) == (b["stamp_s"], b["K"], b["R"], b["t"])
        assert np.allclose(a["mean_rgb"], b["mean_rgb"], atol=0.5)


def test_default_plant_reproduces_the_pre_plant_simulator_exactly() -> None:
    _assert_same_run(record_run(load_config(None)), json.loads(REFERENCE.read_text()))


def test_explicit_all_zero_plant_section_reproduces_it_too() -> None:
    zero = {
        "mass_frac": 0.0,
        "inertia_frac": [0.0] * 3,
        "added_mass_frac": [0.0] * 6,
        "damping_linear_frac": [0.0] * 6,
        "damping_quadratic_frac": [0.0] * 6,
        "center_of_buoyancy_offset_m": [0.0] * 3,
        "net_buoyancy_offset_n": 0.0,
        "thrusters": {"gain": [1.0] * 5, "deadband": 0.0, "time_constant_frac": 0.0},
        "camera": {"focal_length_frac": 0.0, "principal_point_offset_px": [0.0, 0.0]},
        "dvl_misalignment_rpy_deg": [0.0] * 3,
        "ahrs_heading_bias_near_panel_deg": 0.0,
        "compute_latency_s": 0.0,
    }
    cfg = load_config(None, overrides={"sim": {"plant": zero}})
    _assert_same_run(record_run(cfg), json.loads(REFERENCE.read_text()))
