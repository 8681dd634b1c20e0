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

import dataclasses

import numpy as np
import pytest
from tuning_runs import plant_config, start_pose

from iauv_toolbox.config import Config
from iauv_toolbox.control.allocation import Allocator
from iauv_toolbox.runtime.recording import Recording, read_recording
from iauv_toolbox.tuning import (
    AxisModel,
    StepPlan,
    free_flight_spans,
    identify_axis,
    step_data_from_recording,
)
from iauv_toolbox.tuning.step_tests import run_step_tests
from iauv_toolbox.types import BodyWrench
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


def _held_by_the_panel_after(rec: Recording, t_contact_s: float) -> Recording:
    """``rec`` as if the vehicle had been seated from ``t_contact_s`` on: the ticks from then
    are phase ``docked``, the thrusters push 40 N forward (the mission's push) and the DVL
    measures 0 m/s (the panel's reaction balances the push, as in a docked hold)."""
    phases = dict(rec.phases)
    phases["phase"] = np.where(phases["stamp_s"] >= t_contact_s, "docked", phases["phase"])
    dvl = dict(rec.measurements["dvl"])
    dvl["velocity_m_s"] = np.where(
        (dvl["stamp_s"] >= t_contact_s)[:, None], 0.0, dvl["velocity_m_s"]
    )
    cfg = rec.config()
    push = Allocator(cfg.vehicle, cfg.control.allocation).allocate(
        BodyWrench(40.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0
    )
    cmd = dict(rec.commands)
    cmd["setpoints"] = np.where(
        (cmd["stamp_s"] >= t_contact_s)[:, None], push.setpoints, cmd["setpoints"]
    )
    return dataclasses.replace(
        rec, phases=phases, commands=cmd, measurements={**rec.measurements, "dvl": dvl}
    )


def test_a_recording_is_identified_from_its_free_flight_only_not_while_held_by_the_panel(
    recorded_run: object,
) -> None:
    """The last 8 s of the 30 s recorded mission turned into a docked hold: identification
    leaves those ticks out (one segment ending before the contact) and surge still comes out
    within 10 % of the plant with R^2 >= 0.95; fed the held stretch too (no phase left out),
    the free-vehicle model cannot explain a pushing vehicle at rest and the fit falls below
    the 0.9 R^2 that iauv tune demands."""
    rec = read_recording(recorded_run)  # type: ignore[arg-type]
    t_contact = float(rec.phases["stamp_s"][-1]) - 8.0
    held = _held_by_the_panel_after(rec, t_contact)
    assert free_flight_spans(held)[-1][1] < t_contact
    data = step_data_from_recording(held, "surge")
    assert all(seg.v_t_s[-1] < t_contact for seg in data.segments)
    m = identify_axis(data)
    truth = plant_truth(rec.config(), "surge")
    assert m.mass == pytest.approx(truth[0], rel=0.10), f"M {m.mass:.1f}"
    check_damping(m, truth, 0.10)
    assert m.r2 >= 0.95, f"R^2 {m.r2:.4f}"
    everything = identify_axis(step_data_from_recording(held, "surge", exclude_phases=()))
    assert everything.r2 < 0.9, f"R^2 {everything.r2:.4f} with the held stretch in the fit"


def test_a_recording_that_is_all_contact_is_refused_naming_the_file(
    recorded_run: object,
) -> None:
    rec = read_recording(recorded_run)  # type: ignore[arg-type]
    held = _held_by_the_panel_after(rec, -1.0)
    with pytest.raises(ValueError, match="no stretch of free flight"):
        step_data_from_recording(held, "surge")
