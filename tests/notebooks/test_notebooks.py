"""The notebooks in ``notebooks/`` run top to bottom (nbclient, short settings) and what they
report holds physically.

Each notebook is executed once per session under ``IAUV_NOTEBOOK_SHORT=1`` and hands its key
numbers back as JSON through ``IAUV_NOTEBOOK_RESULT``. The tests of one notebook share an
xdist group so that a parallel run executes each notebook once, not once per worker.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"
#: Inputs a person may set that would change what the short runs do.
USER_INPUTS = (
    "IAUV_INSPECT_RUN",
    "IAUV_INSPECT_TLOG",
    "IAUV_NOTEBOOK_PROFILE",
    "IAUV_NOTEBOOK_TRIALS",
)
#: Per-cell limit [s]; generous, the machine is shared (this is not a speed check).
CELL_TIMEOUT_S = 900


def execute(name: str, tmp: Path) -> dict[str, Any]:
    """Run ``notebooks/<name>.ipynb`` with the short settings; its result JSON."""
    out = tmp / f"{name}.json"
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("IAUV_NOTEBOOK_SHORT", "1")
        mp.setenv("IAUV_NOTEBOOK_RESULT", str(out))
        mp.setenv("MUJOCO_GL", "egl")
        for var in USER_INPUTS:
            mp.delenv(var, raising=False)
        NotebookClient(
            nb,
            timeout=CELL_TIMEOUT_S,
            kernel_name="python3",
            resources={"metadata": {"path": str(ROOT)}},
        ).execute()
    return json.loads(out.read_text())  # type: ignore[no-any-return]


def notebook_fixture(name: str) -> Any:
    @pytest.fixture(scope="module")
    def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
        return execute(name, tmp_path_factory.mktemp(name))

    return run


# ------------------------------------------------------------------------- stripped in git
@pytest.mark.parametrize("path", sorted(NOTEBOOKS.glob("*.ipynb")), ids=lambda p: p.stem)
def test_notebook_is_stored_without_outputs_or_execution_counts(path: Path) -> None:
    """Outputs are stripped before commit (``nbstripout notebooks/*.ipynb``, dev extra)."""
    nb = nbformat.read(path, as_version=4)
    fix = "strip it: nbstripout notebooks/*.ipynb"
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name} cell {i} has outputs; {fix}"
            assert cell.execution_count is None, (
                f"{path.name} cell {i} has an execution count; {fix}"
            )


def test_every_notebook_is_executed_by_this_module() -> None:
    """A notebook added to ``notebooks/`` without a test here would rot unseen."""
    tested = {
        "tune_velocity_pid",
        "tune_pose_pid",
        "mpc_weights",
        "compare_controllers",
        "inspect_run",
    }
    assert {p.stem for p in NOTEBOOKS.glob("*.ipynb")} <= tested


# ------------------------------------------------------------------------- tune_velocity_pid
tune_velocity_pid = notebook_fixture("tune_velocity_pid")


@pytest.mark.xdist_group("notebook_tune_velocity_pid")
def test_tune_velocity_pid_identifies_the_configured_inertia(
    tune_velocity_pid: dict[str, Any],
) -> None:
    """On the nominal plant the step tests recover mass + added mass within 5 % (surge, sway,
    heave) and the yaw inertia within 10 % (its time constant, I / d ~ 0.06 s, hides under the
    0.2 s thruster lag, so it is the least observable), with a fit R^2 >= 0.98."""
    assert tune_velocity_pid["profile"] == "nominal"
    for axis, m in tune_velocity_pid["identified"].items():
        ref = tune_velocity_pid["configured"][axis]
        tol = 0.10 if axis == "yaw" else 0.05
        assert abs(m["mass"] - ref["mass"]) <= tol * ref["mass"], axis
        assert m["r2"] >= 0.98, axis


@pytest.mark.xdist_group("notebook_tune_velocity_pid")
def test_tune_velocity_pid_identified_damping_force_within_10pct_at_the_tested_speed(
    tune_velocity_pid: dict[str, Any],
) -> None:
    """The identified damping force (d_lin + d_quad |v|) v at the largest speed the step tests
    reached is within 10 % of the configured vehicle's (the split between the linear and the
    quadratic term is less well determined than their sum over the tested range)."""
    for axis, m in tune_velocity_pid["identified"].items():
        ref = tune_velocity_pid["configured"][axis]
        v = max(abs(x) for x in m["v_range"])
        f_id = (m["d_lin"] + m["d_quad"] * v) * v
        f_cfg = (ref["d_lin"] + ref["d_quad"] * v) * v
        assert abs(f_id - f_cfg) <= 0.10 * f_cfg, (axis, f_id, f_cfg)


@pytest.mark.xdist_group("notebook_tune_velocity_pid")
def test_tune_velocity_pid_tuned_loops_have_60deg_phase_and_6db_gain_margin(
    tune_velocity_pid: dict[str, Any],
) -> None:
    """Every tuned velocity loop: phase margin >= 60 deg, gain margin >= 6 dB (the design's
    own requirement, with the delay and the latency allowance in the plant)."""
    for axis, t in tune_velocity_pid["tuned"].items():
        assert t["meets"], axis
        assert t["velocity_pm_deg"] >= 60.0 and t["velocity_gm_db"] >= 6.0, axis


@pytest.mark.xdist_group("notebook_tune_velocity_pid")
def test_tune_velocity_pid_shipped_gains_keep_45deg_and_6db_on_both_loops(
    tune_velocity_pid: dict[str, Any],
) -> None:
    """The shipped gains on the configured model: phase margin >= 45 deg and gain margin
    >= 6 dB on the velocity and the pose loop of every axis."""
    for axis, m in tune_velocity_pid["shipped"].items():
        assert m["velocity_pm_deg"] >= 45.0 and m["pose_pm_deg"] >= 45.0, axis
        assert m["velocity_gm_db"] >= 6.0 and m["pose_gm_db"] >= 6.0, axis


@pytest.mark.xdist_group("notebook_tune_velocity_pid")
def test_tune_velocity_pid_mujoco_velocity_step_matches_the_tuned_linear_loop_within_5pct(
    tune_velocity_pid: dict[str, Any],
) -> None:
    """The tuned velocity loop in MuJoCo (surge 0.1 m/s, yaw 0.05 rad/s: below the limits)
    follows its linear prediction on the identified plant: RMS difference <= 5 % of the step."""
    for axis, c in tune_velocity_pid["comparison"].items():
        assert c["rms_difference"] <= 0.05 * c["amplitude"], axis


# ------------------------------------------------------------------------- tune_pose_pid
tune_pose_pid = notebook_fixture("tune_pose_pid")


@pytest.mark.xdist_group("notebook_tune_pose_pid")
def test_tune_pose_pid_tuned_pose_loops_have_60deg_phase_and_6db_gain_margin(
    tune_pose_pid: dict[str, Any],
) -> None:
    """Every tuned pose loop (around the tuned velocity loop): PM >= 60 deg, GM >= 6 dB."""
    for axis, p in tune_pose_pid["pose"].items():
        assert p["meets"], axis
        assert p["tuned_pm_deg"] >= 60.0 and p["tuned_gm_db"] >= 6.0, axis


@pytest.mark.xdist_group("notebook_tune_pose_pid")
def test_tune_pose_pid_mujoco_pose_step_matches_the_linear_model_within_5pct(
    tune_pose_pid: dict[str, Any],
) -> None:
    """Shipped and tuned gains: the MuJoCo closed-loop pose step (surge 0.2 m, yaw 3 deg, true
    state in the loop) follows the linear prediction, RMS difference over 12 s <= 5 % of the
    step (steps small enough that the velocity limits do not saturate)."""
    assert set(tune_pose_pid["comparison"]) == {
        "surge_shipped",
        "surge_tuned",
        "yaw_shipped",
        "yaw_tuned",
    }
    for name, c in tune_pose_pid["comparison"].items():
        assert c["rms_difference"] <= 0.05 * c["amplitude"], name


@pytest.mark.xdist_group("notebook_tune_pose_pid")
def test_tune_pose_pid_ekf_in_the_loop_surge_step_ends_on_the_estimate_and_near_the_truth(
    tune_pose_pid: dict[str, Any],
) -> None:
    """A 1 m surge step with the EKF in the loop, 20 s: the estimate ends within 3 cm of the
    step (it jumps by a centimetre or two at each 1 Hz USBL fix) and the truth within 10 cm
    (twice the USBL's 5 cm minimum noise: the absolute error is the estimator's)."""
    assert tune_pose_pid["usbl_min_noise_std_m"] <= 0.05
    for label, e in tune_pose_pid["ekf_step"].items():
        assert abs(e["final_estimated_m"] - e["step_m"]) <= 0.03, label
        assert abs(e["final_true_m"] - e["step_m"]) <= 0.10, label


@pytest.mark.xdist_group("notebook_tune_pose_pid")
def test_tune_pose_pid_los_with_the_papers_constants_arrives_on_the_line(
    tune_pose_pid: dict[str, Any],
) -> None:
    """LOS with angle_error 0.3 rad, approach_factor 4 m, max_surge 0.6 m/s (eq. 20) from 8 m
    away, 60 deg off: arrives within 60 s, at the depth tolerance, and never strays more than
    10 cm across the line it drives (it turns on the spot before it moves)."""
    c = tune_pose_pid["los_constants"]
    assert (c["angle_error_rad"], c["approach_factor_m"], c["max_surge_m_s"]) == (0.3, 4.0, 0.6)
    r = tune_pose_pid["los"]["paper"]
    assert r["arrived_s"] is not None and r["arrived_s"] <= 60.0
    assert r["final_distance_m"] <= r["arrival_radius_m"]
    assert r["final_depth_error_m"] <= tune_pose_pid["arrival_down_m"]
    assert r["max_cross_track_m"] <= 0.10


@pytest.mark.xdist_group("notebook_tune_pose_pid")
def test_tune_pose_pid_a_longer_approach_distance_arrives_later(
    tune_pose_pid: dict[str, Any],
) -> None:
    """Doubling approach_factor (4 -> 8 m) makes surge ramp down over the whole 8 m transit:
    arrival takes at least 20 % longer."""
    los = tune_pose_pid["los"]
    assert los["approach_factor_m=8"]["arrived_s"] >= 1.2 * los["paper"]["arrived_s"]


# ------------------------------------------------------------------------- mpc_weights
mpc_weights = notebook_fixture("mpc_weights")


def _mpc_variant(result: dict[str, Any], knob: str, value: float) -> dict[str, Any]:
    return next(r for r in result["mpc"] if r["knob"] == knob and r["value"] == value)


@pytest.mark.xdist_group("notebook_mpc_weights")
def test_mpc_weights_every_variant_reaches_the_homing_waypoint_within_1cm_and_half_a_degree(
    mpc_weights: dict[str, Any],
) -> None:
    """After the run (12 s in the short settings) each MPC variant and the PID reference sit on
    the 1.3 m homing waypoint: position error <= 1 cm, yaw error <= 0.5 deg."""
    for r in [mpc_weights["pid"], *mpc_weights["mpc"]]:
        name = r.get("knob", "pid"), r.get("value")
        assert r["final_position_error_m"] <= 0.01, name
        assert r["final_yaw_error_deg"] <= 0.5, name


@pytest.mark.xdist_group("notebook_mpc_weights")
def test_mpc_weights_every_variant_settles_into_the_arrival_tolerances_within_8s(
    mpc_weights: dict[str, Any],
) -> None:
    """The 1.3 m / 0.2 m / 0.2 m / 10 deg step settles into ``control.guidance.arrival``
    (5 cm, 2 deg) within 8 s (a 1.3 m move at the 0.5 m/s surge limit takes 2.6 s alone)."""
    for r in [mpc_weights["pid"], *mpc_weights["mpc"]]:
        assert r["settling_s"] <= 8.0, (r.get("knob", "pid"), r.get("value"))


@pytest.mark.xdist_group("notebook_mpc_weights")
def test_mpc_weights_a_20n_push_moves_the_hold_under_10cm_and_leaves_under_1cm(
    mpc_weights: dict[str, Any],
) -> None:
    """A 20 N sway step while holding (the §7 perturbation's upper end): peak deviation
    <= 10 cm, and the disturbance observer (PID: the integrator) removes it to <= 1 cm."""
    for r in [mpc_weights["pid"], *mpc_weights["mpc"]]:
        name = r.get("knob", "pid"), r.get("value")
        assert r["push_peak_m"] <= 0.10, name
        assert r["push_final_m"] <= 0.01, name


@pytest.mark.xdist_group("notebook_mpc_weights")
def test_mpc_weights_a_heavier_thrust_change_weight_trades_push_rejection_for_effort(
    mpc_weights: dict[str, Any],
) -> None:
    """Ten times the effort-rate weight: at least 10 % less mean thrust on the homing step,
    and at least 20 % more peak deviation under the push (the MPC reacts more slowly)."""
    w = mpc_weights["default"]["effort_rate_weight"]
    base = _mpc_variant(mpc_weights, "effort_rate_weight", w)
    heavy = _mpc_variant(mpc_weights, "effort_rate_weight", 10 * w)
    assert heavy["mean_effort_n"] <= 0.9 * base["mean_effort_n"]
    assert heavy["push_peak_m"] >= 1.2 * base["push_peak_m"]


@pytest.mark.xdist_group("notebook_mpc_weights")
def test_mpc_weights_the_pid_fallback_runs_on_at_most_10pct_of_the_steps(
    mpc_weights: dict[str, Any],
) -> None:
    """The MPC itself drives the step: the PID fallback covers at most 10 % of the steps."""
    for r in mpc_weights["mpc"]:
        assert r["fallback_fraction"] <= 0.10, (r["knob"], r["value"])


# ------------------------------------------------------------------------- compare_controllers
compare_controllers = notebook_fixture("compare_controllers")


@pytest.mark.xdist_group("notebook_compare_controllers")
def test_compare_controllers_both_back_ends_dock_the_short_campaign(
    compare_controllers: dict[str, Any],
) -> None:
    """Every trial of the short campaign docks (probes seated, no false DOCKED) with each
    back end."""
    assert set(compare_controllers["backends"]) == {"pid", "mpc"}
    for b, s in compare_controllers["backends"].items():
        assert s["trials"] >= 1, b
        assert s["docked"] == s["trials"] and s["false_docked"] == 0, (b, s["outcomes"])


@pytest.mark.xdist_group("notebook_compare_controllers")
def test_compare_controllers_reaches_the_predock_waypoint_within_the_arrival_tolerances(
    compare_controllers: dict[str, Any],
) -> None:
    """At the 0.7 m pre-docking waypoint the true pose error is within the arrival
    tolerances (5 cm per axis, 2 deg) in every trial, with each back end."""
    for b, s in compare_controllers["backends"].items():
        for row in s["rows"]:
            e = row["prewaypoint_error"]
            assert e is not None, (b, row["seed"])
            assert max(abs(e["north_m"]), abs(e["east_m"]), abs(e["down_m"])) <= 0.05, b
            assert abs(math.degrees(e["yaw_rad"])) <= 2.0, b


@pytest.mark.xdist_group("notebook_compare_controllers")
def test_compare_controllers_shows_the_papers_numbers_and_names_the_profile(
    compare_controllers: dict[str, Any],
) -> None:
    """The paper's 11 of 12 and sigma (2.07, 3.76, 1.9 cm, 0.76 deg) are beside the results,
    and the simulated plant profile is stated."""
    p = compare_controllers["paper"]
    assert (p["trials"], p["docked"]) == (12, 11)
    assert p["sigma"] == {"north_m": 0.0207, "east_m": 0.0376, "down_m": 0.019, "yaw_deg": 0.76}
    assert compare_controllers["profile"] in ("nominal", "realistic", "hard")


# ------------------------------------------------------------------------- inspect_run
inspect_run = notebook_fixture("inspect_run")


@pytest.mark.xdist_group("notebook_inspect_run")
def test_inspect_run_trajectory_ends_within_2cm_of_the_panels_docked_pose(
    inspect_run: dict[str, Any],
) -> None:
    """The run docked, and the recorded true trajectory ends within 2 cm of the docked pose
    computed from the report's true panel (each probe seats within 1 cm axially and 1 cm
    radially of its throat, so the centre is within about 1.4 cm)."""
    assert inspect_run["outcome"] == "DOCKED" and inspect_run["docked"]
    assert inspect_run["final_truth_to_dock_pose_m"] <= 0.02


@pytest.mark.xdist_group("notebook_inspect_run")
def test_inspect_run_estimate_ends_within_10cm_of_the_truth(inspect_run: dict[str, Any]) -> None:
    """The EKF's last vehicle position is within 10 cm of the truth (the docking needs the
    relative pose, which the panel landmark gives; the absolute error is USBL-limited)."""
    assert inspect_run["final_estimate_to_truth_m"] <= 0.10


@pytest.mark.xdist_group("notebook_inspect_run")
def test_inspect_run_reads_every_channel_of_the_recording(inspect_run: dict[str, Any]) -> None:
    """One command per control tick, and the panel detected in most frames of a run that
    starts 3 m in front of it (>= 80 %)."""
    assert inspect_run["commands"] == inspect_run["ticks"] > 0
    assert inspect_run["detections_found"] >= 0.8 * inspect_run["frames"] > 0


@pytest.mark.xdist_group("notebook_inspect_run")
def test_inspect_run_reads_the_tlog_at_the_boards_rates_and_decodes_depth_within_5cm(
    inspect_run: dict[str, Any],
) -> None:
    """The telemetry log holds ATTITUDE at the AHRS rate over the link run's span (>= 90 %),
    one RC_CHANNELS_OVERRIDE per lockstep command (>= 90 %), and the first depth decoded from
    SCALED_PRESSURE2 is within 5 cm of the emulator's start depth (~1 cm noise)."""
    c = inspect_run["tlog_counts"]
    span = inspect_run["tlog_attitude_span_s"]
    assert span > 0
    assert c["ATTITUDE"] >= 0.9 * inspect_run["ahrs_rate_hz"] * span
    assert c["RC_CHANNELS_OVERRIDE"] >= 0.9 * span / inspect_run["lockstep_step_s"]
    assert abs(inspect_run["tlog_first_depth_m"] - inspect_run["tlog_start_depth_m"]) <= 0.05
