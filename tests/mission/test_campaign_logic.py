"""Campaign bookkeeping: the trial plan, the statistics and the paper-style table."""

from __future__ import annotations

import pytest

from iauv_toolbox.commands.campaign import throughput_line
from iauv_toolbox.runtime.campaign import (
    PAPER,
    results_table,
    summarise,
    throughput,
    trial_plan,
    trial_timing,
)


def test_plan_perturbs_the_requested_fraction_with_consecutive_seeds() -> None:
    plan = trial_plan(100, seed=7, perturbed_fraction=0.5)
    assert [s for s, _ in plan] == list(range(7, 107))
    assert sum(p for _, p in plan) == 50


def test_plan_is_deterministic_for_a_seed() -> None:
    assert trial_plan(20, 3, 0.3) == trial_plan(20, 3, 0.3)
    assert trial_plan(20, 3, 0.3) != trial_plan(20, 4, 0.3)


@pytest.mark.parametrize(
    "bad",
    [
        dict(trials=0, seed=0, perturbed_fraction=0.5),
        dict(trials=3, seed=0, perturbed_fraction=1.5),
    ],
)
def test_plan_rejects_bad_arguments(bad: dict) -> None:  # type: ignore[type-arg]
    with pytest.raises(ValueError):
        trial_plan(**bad)


def row(seed: int, outcome: str, docked: bool, err_cm: float, false: bool = False) -> dict:  # type: ignore[type-arg]
    e = err_cm / 100
    return {
        "seed": seed,
        "outcome": outcome,
        "docked": docked,
        "false_docked": false,
        "perturbation": seed % 2 == 0,
        "collisions": 0,
        "time_to_dock_s": 50.0,
        "phase2_time_s": 30.0,
        "mpc_fallback_fraction": 0.0,
        "prewaypoint_error": {
            "north_m": e,
            "east_m": -e,
            "down_m": e / 2,
            "yaw_rad": 0.001 * err_cm,
        },
    }


def test_summary_counts_only_true_dockings_as_success() -> None:
    rows = [
        row(0, "DOCKED", True, 1.0),
        row(1, "DOCKED", False, -1.0, false=True),
        row(2, "ABORTED_RETRIES", False, 0.5),
        row(3, "DOCKED", True, -0.5),
    ]
    s = summarise(rows)
    assert s["trials"] == 4
    assert s["docked"] == 2
    assert s["false_docked"] == 1
    assert s["success_rate"] == pytest.approx(0.5)
    assert s["sigma"]["north_m"] == pytest.approx(
        0.00912870929, rel=1e-6
    )  # sample std of ±1, ±0.5 cm
    assert s["outcomes"] == {"DOCKED": 3, "ABORTED_RETRIES": 1}


def test_table_shows_the_paper_beside_the_campaign() -> None:
    s = summarise([row(0, "DOCKED", True, 1.0), row(1, "DOCKED", True, -1.0)])
    table = results_table(s, "pid")
    assert "11 / 12" in table and "2 / 2" in table
    assert f"{PAPER['sigma']['east_m'] * 100:.2f}" in table


def timed_row(seed: int, sim_s: float | None, wall_s: float | None) -> dict:  # type: ignore[type-arg]
    r = row(seed, "DOCKED", True, 0.0)
    r.update(end_s=sim_s, wall_time_s=wall_s)
    return r


def test_trial_timing_is_simulated_over_wall_time_of_the_row() -> None:
    """realtime_factor = sim_time_s / wall_time_s exactly (to 1e-12 relative); sim_time_s falls
    back to the run's end_s; a row without a wall time (a crashed trial) has no factor."""
    t = trial_timing(timed_row(0, 120.0, 48.0))
    assert t == {"sim_time_s": 120.0, "wall_time_s": 48.0, "realtime_factor": pytest.approx(2.5)}
    own = timed_row(1, 120.0, 40.0) | {"sim_time_s": 100.0, "realtime_factor": 99.0}
    assert trial_timing(own)["realtime_factor"] == pytest.approx(100.0 / 40.0, rel=1e-12)
    assert trial_timing(timed_row(2, 120.0, None))["realtime_factor"] is None
    assert trial_timing({"seed": 3, "outcome": "ERROR"})["realtime_factor"] is None


def test_campaign_throughput_is_total_simulated_over_total_trial_wall_time() -> None:
    """Per worker: sum(sim) / sum(wall) over the timed rows (not the mean of the ratios);
    campaign: simulated time / (campaign wall time x busy workers); untimed rows are skipped."""
    rows = [timed_row(0, 100.0, 50.0), timed_row(1, 300.0, 50.0), timed_row(2, 80.0, None)]
    tp = throughput(rows, workers=2, campaign_wall_s=60.0)
    assert tp["timed_trials"] == 2
    assert tp["sim_time_s"] == pytest.approx(400.0)
    assert tp["trial_wall_time_s"] == pytest.approx(100.0)
    assert tp["realtime_factor_per_worker"] == pytest.approx(4.0, rel=1e-12)
    assert tp["realtime_factor_campaign_per_worker"] == pytest.approx(480.0 / 120.0, rel=1e-12)
    one = throughput(rows[:1], workers=4, campaign_wall_s=60.0)  # one trial keeps one worker busy
    assert one["realtime_factor_campaign_per_worker"] == pytest.approx(100.0 / 60.0, rel=1e-12)
    assert throughput([], workers=2)["realtime_factor_per_worker"] is None
    assert "4.00x real time per worker" in throughput_line(tp)
