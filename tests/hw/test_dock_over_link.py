"""The same mission docks the emulator's vehicle across a real MAVLink link (issue 10, item 5).

Two processes over loopback UDP: ``iauv boards`` (the simulator as the vehicle's boards, with
the camera served as MJPEG over HTTP) and ``iauv dock --vehicle mavlink`` (the companion).
In lockstep the boards' time advances one control period per command, so a run is
deterministic; it must end as the in-process run of the same seed does, with a pre-docking
error within 2 cm of it (the wire quantises stamps to 1 ms, PWM to 1 µs and the image to a
JPEG, so the two runs are not bit-identical). The emulator, not the companion, judges the
run against ground truth.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from link_runs import run_over_link, short_start

from iauv_toolbox.config import load_config
from sim.trial import TrialOptions, run_trial

HOLD_S = 2.0
SEEDS = (1, 2, 3, 4, 5)


def _predock(e: dict[str, float]) -> np.ndarray:
    return np.array([e["north_m"], e["east_m"], e["down_m"]])


def _in_process(controller: str, seed: int) -> dict:
    cfg = load_config(overrides={"control": {"backend": controller}, "mission": {"hold_s": HOLD_S}})
    start, rough = short_start(cfg, seed)
    return run_trial(
        cfg, TrialOptions(seed=seed, perturbation=False, start=start, rough_panel=rough), None
    )


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pid", "mpc"])
@pytest.mark.parametrize("seed", SEEDS)
def test_lockstep_run_matches_the_in_process_run(
    tmp_path: Path, controller: str, seed: int
) -> None:
    cfg = load_config()
    start, rough = short_start(cfg, seed)
    overlay = {
        "control": {"backend": controller},
        "mission": {"hold_s": HOLD_S},
        "mavlink": {"timing": "lockstep"},
    }
    run = run_over_link(tmp_path, seed, overlay, start, rough, boards_args=["--no-perturbation"])
    ref = _in_process(controller, seed)
    assert run.dock, f"no companion report; stderr: {run.dock_stderr[-2000:]}"
    assert run.boards, f"no emulator report; stderr: {run.boards_stderr[-2000:]}"
    why = (run.dock.get("phase_changes") or [{}])[-1].get("reason")
    fs = run.dock.get("vehicle", {}).get("failsafes")
    assert run.dock["outcome"] == ref["outcome"] == "DOCKED", (
        run.dock["outcome"], ref["outcome"], why, fs, run.dock.get("loop"),
    )  # fmt: skip
    assert run.dock_rc == 0
    # the companion's report holds only what the vehicle knows
    for key in ("docked", "false_docked", "prewaypoint_error", "localization_rmse_m", "collisions"):
        assert key not in run.dock, key
    b = run.boards
    assert b["docked"] is True and b["false_docked"] is False and b["collisions"] == 0
    d = np.linalg.norm(_predock(b["prewaypoint_error"]) - _predock(ref["prewaypoint_error"]))
    assert d <= 0.02, f"pre-docking error {d * 100:.2f} cm from the in-process run's (limit 2 cm)"
    dyaw = abs(b["prewaypoint_error"]["yaw_rad"] - ref["prewaypoint_error"]["yaw_rad"])
    assert math.degrees(dyaw) < 1.0
    # the link carried what it should, and nothing was lost or rejected on loopback
    veh = run.dock["vehicle"]
    assert veh["rejected_readings"] == {}
    assert veh["link"]["bad_data"] == 0
    assert veh["camera"]["frames_read"] >= 0.9 * run.dock["frames"]
    assert run.dock["frames"] > 0 and run.dock["detections"] > 0.5 * run.dock["frames"]


@pytest.mark.slow
def test_the_other_message_set_docks_too(tmp_path: Path) -> None:
    """ATTITUDE_QUATERNION, GLOBAL_VISION_POSITION_ESTIMATE (USBL), VISION_SPEED_ESTIMATE (DVL)
    and normalised SET_ACTUATOR_CONTROL_TARGET with a remapped, partly reversed channel map,
    on three boards: the same mission docks (lockstep)."""
    cfg = load_config()
    start, rough = short_start(cfg, 6)
    overlay = {
        "mission": {"hold_s": HOLD_S},
        "mavlink": {
            "timing": "lockstep",
            "actuator_message": "SET_ACTUATOR_CONTROL_TARGET",
            "channels": [
                {"channel": 2},
                {"channel": 1, "reversed": True},
                {"channel": 4},
                {"channel": 3},
                {"channel": 8, "reversed": True},
            ],
            "boards": [
                {
                    "name": "thrusters",
                    "component_id": 1,
                    "thrusters": True,
                    "sends": ["SCALED_PRESSURE2"],
                },
                {"name": "ahrs", "component_id": 200, "sends": ["ATTITUDE_QUATERNION"]},
                {
                    "name": "nav",
                    "component_id": 158,
                    "sends": [
                        "VISION_SPEED_ESTIMATE",
                        "GLOBAL_VISION_POSITION_ESTIMATE",
                        "GPS_RAW_INT",
                        "CAMERA_IMAGE_CAPTURED",
                    ],
                },
            ],
        },
    }
    run = run_over_link(tmp_path, 6, overlay, start, rough, boards_args=["--no-perturbation"])
    assert run.dock.get("outcome") == "DOCKED", (run.dock.get("outcome"), run.dock_stderr[-1500:])
    b = run.boards
    assert b["docked"] is True and b["false_docked"] is False and b["collisions"] == 0
    got = run.dock["vehicle"]["readings"]
    for msg in ("ATTITUDE_QUATERNION", "VISION_SPEED_ESTIMATE", "GLOBAL_VISION_POSITION_ESTIMATE"):
        assert got.get(msg, 0) > 0, msg
    assert b["counters"]["received"].get("SET_ACTUATOR_CONTROL_TARGET", 0) > 100
    assert set(run.dock["vehicle"]["clocks"]) == {"thrusters", "ahrs", "nav"}
