"""Staying docked for fixed-base manipulation (issue item 2): once seated, 60 s of the 40 N push
with the §7 perturbation jet on and an intervention wrench of 30 N lateral and 10 N m yaw
(ramped in over 5 s, as an arm loads the vehicle), judged from ground truth.

Seated means every probe tip within ``panel.funnel_geometry.seat_axial_tolerance_m`` (1 cm)
of its throat and ``seat_radial_tolerance_m`` of its axis, checked at every control tick.
One run per back end, with opposite signs of the wrench.
"""

from __future__ import annotations

import pytest
from test_mission_sim import near_start

from iauv_toolbox.config import load_config
from iauv_toolbox.types import BodyWrench
from sim.trial import TrialOptions, run_trial

HOLD_S = 60.0


@pytest.mark.parametrize(
    ("backend", "sign", "seed"), [("pid", 1.0, 4), ("mpc", -1.0, 5)], ids=["pid+", "mpc-"]
)
def test_stays_seated_for_60s_under_perturbation_and_intervention_wrench(
    backend: str, sign: float, seed: int
) -> None:
    cfg = load_config(overrides={"mission": {"hold_s": HOLD_S}, "control": {"backend": backend}})
    r = run_trial(
        cfg,
        TrialOptions(
            seed=seed,
            perturbation=True,
            start=near_start(cfg),
            intervention_wrench=BodyWrench(y_n=sign * 30.0, n_nm=sign * 10.0),
        ),
    )
    assert r["outcome"] == "DOCKED", r["phase_changes"]
    docked = next(c["t_s"] for c in r["phase_changes"] if c["phase"] == "docked")
    assert r["end_s"] - docked >= HOLD_S - 0.1
    assert r["seated_fraction_while_holding"] == 1.0
    tol = cfg.panel.funnel_geometry.seat_axial_tolerance_m
    assert r["hold_worst_retraction_m"] < tol, r["hold_worst_retraction_m"]
    assert r["docked"] and not r["false_docked"]
    assert r["collisions"] == 0
    assert r["mpc_fallback_fraction"] <= 0.01
