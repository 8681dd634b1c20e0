"""The docking mission end to end in the simulator: rendered camera + ORB + EKF-SLAM + controller.

Every test runs the real stack on :class:`sim.Simulator` (MuJoCo physics, rendered frames) and
judges the result against ground truth, which the mission never sees. Holds are shortened
(the staying-docked test, in test_stay_docked_sim.py, holds the full 60 s) to keep the suite
inside its CI share.
"""

from __future__ import annotations

import math

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.types import NedPose
from sim.trial import TrialOptions, run_trial

SHORT = {"mission": {"hold_s": 3.0}}


def cfg_with(**sections: dict) -> Config:  # type: ignore[type-arg]
    over: dict = {"mission": dict(SHORT["mission"])}  # type: ignore[type-arg]
    for k, v in sections.items():
        over.setdefault(k, {}).update(v)
    return load_config(overrides=over)


def near_start(cfg: Config, distance_m: float = 4.0, bearing_deg: float = 15.0) -> NedPose:
    """A start ``distance_m`` from the target, ``bearing_deg`` off its docking axis, 0.5 m
    shallower and turned 0.3 rad away (skips the long phase-1 transit)."""
    yaw_p = math.radians(cfg.panel.pose.yaw_deg)
    h = yaw_p + math.radians(bearing_deg)
    return NedPose(
        cfg.panel.pose.north_m - distance_m * math.cos(h),
        cfg.panel.pose.east_m - distance_m * math.sin(h),
        cfg.panel.pose.down_m - 0.5,
        0.0,
        0.0,
        yaw_p + 0.3,
    )


def test_same_seed_gives_the_same_report() -> None:
    cfg = cfg_with()
    opts = TrialOptions(seed=11, perturbation=True, start=near_start(cfg))
    a, b = run_trial(cfg, opts), run_trial(cfg, opts)
    for k in (
        "outcome",
        "time_to_dock_s",
        "prewaypoint_error",
        "localization_rmse_m",
        "detections",
    ):
        assert a[k] == b[k], k


def test_no_panel_in_sight_aborts_with_no_panel() -> None:
    """The rough fix points 6 m away and backwards: every viewpoint misses the panel."""
    cfg = cfg_with(mission={"search": {"max_waypoints": 2, "dwell_s": 1.0}})
    rough = NedPose(5.0, 2.0, 3.0, 0, 0, math.pi)
    r = run_trial(
        cfg, TrialOptions(seed=3, start=NedPose(7.0, 4.0, 3.0, 0, 0, math.pi), rough_panel=rough)
    )
    assert r["outcome"] == "ABORTED_NO_PANEL"
    assert r["search_waypoints"] == 2
    assert not r["docked"]


def test_turbid_water_hides_the_panel_until_close_and_the_search_comes_closer() -> None:
    """Turbidity 8: the ORB detector finds the target from 2.5 m but not from 3.5 m (the first,
    far viewpoint); the search moves to the near viewpoint, maps the panel and docks."""
    cfg = cfg_with(sim={"optics": {"turbidity": 8.0}})
    p = cfg.panel.pose
    rough = NedPose(p.north_m, p.east_m + 0.4, p.down_m, 0.0, 0.0, math.radians(p.yaw_deg))
    start = NedPose(p.north_m - 6.0, p.east_m + 1.0, p.down_m, 0.0, 0.0, 0.0)
    r = run_trial(cfg, TrialOptions(seed=6, start=start, rough_panel=rough))
    assert r["search_waypoints"] >= 2  # nothing from the far viewpoint
    assert r["outcome"] == "DOCKED" and r["docked"] and not r["false_docked"]


def test_camera_blackout_during_homing_recovers_then_docks() -> None:
    cfg = cfg_with(
        runtime={
            "faults": {
                "camera_blackout": {
                    "enabled": True,
                    "phase": "homing",
                    "after_s": 3.0,
                    "duration_s": 6.0,
                }
            }
        }
    )
    r = run_trial(cfg, TrialOptions(seed=5, start=near_start(cfg)))
    assert r["faults"]["camera_frames_blacked_out"] > 0
    assert r["recoveries"] >= 1
    assert any(c["phase"] == "recovery" for c in r["phase_changes"])
    assert r["outcome"] == "DOCKED" and r["docked"] and not r["false_docked"]


def test_jammed_probe_is_never_declared_docked() -> None:
    """A camera mount miscalibrated by 6 cm sideways brings the probes 6 cm off the funnel axes,
    onto walls fouled to friction 2.0 (above cot of the wall angle, so nothing slides): the push
    stalls short of the seated distance, the mission backs off and retries, and never declares
    DOCKED."""
    cfg = cfg_with(
        panel={"funnel_geometry": {"friction": 2.0}},
        mission={"max_recoveries": 1},
        runtime={"faults": {"camera_extrinsics_error_m": [0.0, 0.06, 0.0]}},
    )
    r = run_trial(cfg, TrialOptions(seed=2, start=near_start(cfg)))
    assert r["outcome"] != "DOCKED"
    assert r["jams"] >= 1
    assert not r["false_docked"]


def test_dvl_dropouts_and_false_detections_do_not_stop_the_docking() -> None:
    cfg = cfg_with(
        runtime={
            "faults": {
                "dvl_dropout": {"enabled": True, "burst_rate_hz": 0.1},
                "false_detections": {"enabled": True, "rate_hz": 0.5},
            }
        }
    )
    r = run_trial(cfg, TrialOptions(seed=9, start=near_start(cfg)))
    assert r["faults"]["dvl_readings_dropped"] > 0
    assert r["faults"]["false_detections_injected"] > 0
    assert r["outcome"] == "DOCKED" and r["docked"]
