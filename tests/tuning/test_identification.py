"""Identification recovers the simulated plant (``sim.plant``), from step tests and from a
recording, with the same function.

Compared quantities, with their tolerances:

- ``M`` (mass + added mass) of surge, sway, heave: within 5 % from step tests, 10 % from the
  recording (closed-loop data, fewer and smaller excursions).
- The damping force ``d_lin v + d_quad v^2`` at half the largest measured speed, against the
  plant's: within 5 % (step tests) / 10 % (recording). ``d_lin`` and ``d_quad`` are not
  compared one by one: over the speeds tested they trade against each other.
- Yaw inertia is not compared: with ``M / d`` = 8 / 130 = 0.06 s, the yaw rate follows the
  moment faster than the 0.2 s thruster lag, so the data hardly see the inertia (its fit
  ranges over 0-25 kg m^2 between runs); yaw damping is compared as above.
"""

from __future__ import annotations

import numpy as np
import pytest
from tuning_runs import plant_config, start_pose

from iauv_toolbox.config import Config
from iauv_toolbox.runtime.recording import read_recording
from iauv_toolbox.tuning import AxisModel, StepPlan, identify_axis, step_data_from_recording
from iauv_toolbox.tuning.step_tests import run_step_tests
from sim.plant import plant_vehicle
from sim.trial import make_vehicle

J6 = {"surge": 0, "sway": 1, "heave": 2, "yaw": 5}


def plant_truth(cfg: Config, axis: str) -> tuple[float, float, float]:
    """(M, d_lin, d_quad) of the simulated plant."""
    v = plant_vehicle(cfg.vehicle, cfg.sim.plant)
    j = J6[axis]
    m = v.mass_kg + v.added_mass[j] if j < 3 else v.inertia_kg_m2[2] + v.added_mass[5]
    return m, v.damping_linear[j], v.damping_quadratic[j]


def damping_force(d_lin: float, d_quad: float, v: float) -> float:
    return d_lin * v + d_quad * v * v


def check_damping(m: AxisModel, truth: tuple[float, float, float], rel: float) -> None:
    v_ref = 0.5 * max(abs(m.v_range[0]), abs(m.v_range[1]))
    got = damping_force(m.d_lin, m.d_quad, v_ref)
    want = damping_force(truth[1], truth[2], v_ref)
    assert got == pytest.approx(want, rel=rel), (
        f"{m.axis}: damping force at {v_ref:.3f}: {got:.2f}, plant {want:.2f} "
        f"(d_lin {m.d_lin:.1f}, d_quad {m.d_quad:.1f})"
    )


@pytest.mark.parametrize("axis", ["surge", "sway", "heave"])
def test_step_tests_recover_the_plants_mass_within_5pct(
    models: dict[str, AxisModel], plant_cfg: Config, axis: str
) -> None:
    m = models[axis]
    M = plant_truth(plant_cfg, axis)[0]
    assert m.mass == pytest.approx(M, rel=0.05), f"{axis}: M {m.mass:.1f}, plant {M:.1f}"


@pytest.mark.parametrize("axis", ["surge", "sway", "heave", "yaw"])
def test_step_tests_recover_the_plants_damping_within_5pct(
    models: dict[str, AxisModel], plant_cfg: Config, axis: str
) -> None:
    check_damping(models[axis], plant_truth(plant_cfg, axis), 0.05)


def test_the_plant_not_the_on_board_model_is_what_is_recovered(
    models: dict[str, AxisModel], plant_cfg: Config
) -> None:
    # surge's quadratic damping is 25 % above the on-board model's: the fit must side with
    # the plant (the 5 % test above) and be clearly away from the model
    m = models["surge"]
    v_ref = 0.5 * max(abs(m.v_range[0]), abs(m.v_range[1]))
    model_force = damping_force(
        plant_cfg.vehicle.damping_linear[0], plant_cfg.vehicle.damping_quadratic[0], v_ref
    )
    assert damping_force(m.d_lin, m.d_quad, v_ref) > 1.15 * model_force


def test_step_test_fits_explain_at_least_98pct_of_the_velocity_variance(
    models: dict[str, AxisModel],
) -> None:
    for axis, m in models.items():
        assert m.r2 >= 0.98, f"{axis}: R^2 {m.r2:.4f}"
        assert m.nrmse <= 0.05, f"{axis}: NRMSE {m.nrmse:.4f}"


def test_a_compute_latency_of_100ms_is_found_as_delay_within_40ms() -> None:
    # 40 ms: the DVL samples every 200 ms, and the delay trades against M in the fit
    cfg = plant_config({"sim": {"plant": {"compute_latency_s": 0.1}}})
    data = run_step_tests(
        cfg,
        lambda: make_vehicle(cfg, 0, start_pose("surge")),
        ["surge"],
        {"surge": StepPlan((30.0, 60.0), on_s=5.0, off_s=3.0)},
    )["surge"]
    m = identify_axis(data)
    assert m.delay_s == pytest.approx(0.1, abs=0.04), f"delay {m.delay_s:.3f} s"


@pytest.mark.parametrize("axis", ["surge", "heave", "yaw"])
def test_the_same_function_on_a_recorded_mission_gives_the_plant_within_10pct(
    recorded_run: object, axis: str
) -> None:
    # the mission (LOS towards the panel, then homing) moves surge, heave and yaw; sway stays
    # within a few cm/s and is not identifiable from it (iauv tune refuses such an axis)
    rec = read_recording(recorded_run)  # type: ignore[arg-type]
    cfg = rec.config()
    m = identify_axis(step_data_from_recording(rec, axis))
    truth = plant_truth(cfg, axis)
    if axis != "yaw":
        assert m.mass == pytest.approx(truth[0], rel=0.10), f"{axis}: M {m.mass:.1f}"
    check_damping(m, truth, 0.10)
    assert m.r2 >= 0.95, f"{axis}: R^2 {m.r2:.4f}"
    assert np.isfinite(m.delay_s)
