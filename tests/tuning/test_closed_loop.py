"""Gains designed from the identified model, written as an overlay and loaded as the
configuration, meet the designed step response in MuJoCo with the EKF in the loop.

The stack is the mission's (EKF-SLAM from the configuration fed with every measurement, the
configured PID cascade and allocator at ``control.rate_hz``, :mod:`iauv_toolbox.tuning.onboard`);
the controller never sees ground truth. Ground truth is only used to score the response. The
plant is the one identified (conftest: not the on-board model), in still water.

Navigation: the USBL is made ten times more precise than the default (1 cm floor, 0.2 % of
range, no dropouts), with the EKF told so. With the default 5 cm USBL the EKF's horizontal
position wanders by up to ~10 cm, which is the estimator's error, not the controller's, and
would hide the step response in a 5 % band; the EKF still sits between the vehicle and the
controller (its 1 Hz position fixes, its velocity from the 5 Hz DVL).

Specs, from the design's own closed-loop prediction (python-control ``step_info`` of the
linear position loop, 5 % settling band):

- overshoot <= predicted + 5 percentage points;
- settling time into +-5 % of the step <= 1.5 x predicted + 1 s (saturation, the EKF's lag
  and the axes' coupling are not in the linear model).

The margins in closed loop: the plant is given the design's latency allowance as compute
latency (``sim.plant.compute_latency_s``: the delay the design assumed, here for real), and
the gain of one loop (velocity PI or pose P) is doubled, which the stated 6 dB gain margin
must absorb: the step still meets the specs above. Beyond the gain margin the design
reports (3 dB more), the pose loop no longer settles within them: the margins computed on
the identified model are the plant's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import control as ct
import numpy as np
import pytest
import yaml
from tuning_runs import PLANT, start_pose

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.config.control import PidGains
from iauv_toolbox.config.root import _deep_merge
from iauv_toolbox.control.tuning import step_metrics_from_samples
from iauv_toolbox.tuning import AxisDesign, overlay_text, run_pose_step
from sim.trial import make_vehicle

PRECISE_USBL: dict[str, Any] = {
    "sensors": {
        "usbl": {
            "noise_fraction_of_range": 0.002,
            "min_noise_std_m": 0.01,
            "dropout_probability": 0.0,
        }
    },
    "estimation": {"usbl_sigma_m": 0.01, "usbl_range_fraction": 0.002},
}

#: step per axis [m, m, m, rad] and how long it is watched [s]
STEPS = {"surge": (2.0, 30.0), "sway": (2.0, 30.0), "heave": (1.0, 30.0), "yaw": (0.35, 15.0)}
BAND = 0.05


@pytest.fixture(scope="module")
def tuned_cfg(designs: dict[str, AxisDesign], plant_cfg: Config) -> Config:
    overlay = yaml.safe_load(overlay_text(designs, plant_cfg, {"data": "test"}))
    return load_config(overrides=_deep_merge(_deep_merge(PLANT, PRECISE_USBL), overlay))


def test_the_overlay_configures_the_designed_gains(
    tuned_cfg: Config, designs: dict[str, AxisDesign]
) -> None:
    for axis, d in designs.items():
        v = getattr(tuned_cfg.control.velocity.gains, axis)
        p = getattr(tuned_cfg.control.pose.gains, axis)
        assert v.kp == pytest.approx(d.velocity_gains.kp, rel=1e-3)
        assert v.ti_s == pytest.approx(d.velocity_gains.ti_s, rel=1e-3)
        assert p.kp == pytest.approx(d.pose_gains.kp, rel=1e-3)
    assert tuned_cfg.control.feedforward.source == "explicit"


@pytest.mark.parametrize("axis", list(STEPS))
def test_a_pose_step_meets_the_designed_overshoot_and_settling_with_the_ekf_in_the_loop(
    tuned_cfg: Config, designs: dict[str, AxisDesign], axis: str
) -> None:
    step, duration = STEPS[axis]
    held: dict[str, Any] = {}

    def factory() -> Any:
        held["sim"] = make_vehicle(tuned_cfg, 0, start_pose(axis))
        return held["sim"]

    tr = run_pose_step(
        tuned_cfg, factory, axis, step, duration, truth=lambda: held["sim"].true_state().pose
    )
    assert tr.true is not None
    pred = ct.step_info(
        designs[axis].loops.position_step,
        T=np.linspace(0.0, 4.0 * duration, 8000),
        SettlingTimeThreshold=BAND,
    )
    got = step_metrics_from_samples(tr.t_s, tr.true, step, BAND * abs(step))
    assert got["overshoot_pct"] <= pred["Overshoot"] + 5.0, (
        f"{axis}: overshoot {got['overshoot_pct']:.1f} %, predicted {pred['Overshoot']:.1f} %"
    )
    limit = 1.5 * pred["SettlingTime"] + 1.0
    assert got["settling_time_s"] <= limit, (
        f"{axis}: settling {got['settling_time_s']:.2f} s, predicted "
        f"{pred['SettlingTime']:.2f} s (limit {limit:.2f} s)"
    )
    assert math.isfinite(float(tr.estimated[-1]))


def _scaled(
    designs: Mapping[str, AxisDesign], axis: str, loop: str, factor: float
) -> dict[str, AxisDesign]:
    """``designs`` with the kp of ``axis``' ``loop`` (``velocity`` or ``pose``) x ``factor``."""
    d = designs[axis]
    g = d.velocity_gains if loop == "velocity" else d.pose_gains
    g = PidGains(kp=g.kp * factor, ti_s=g.ti_s)
    changed = dataclasses.replace(d, **{f"{loop}_gains": g})
    return {**designs, axis: changed}


def _step_with_latency(
    designs: Mapping[str, AxisDesign], plant_cfg: Config, axis: str
) -> dict[str, float]:
    """Overshoot and settling of the ``axis`` pose step on the plant with the design's latency
    allowance as compute latency, the EKF in the loop."""
    latency = {"sim": {"plant": {"compute_latency_s": designs[axis].spec.latency_s}}}
    overlay = yaml.safe_load(overlay_text(designs, plant_cfg, {"data": "test"}))
    cfg = load_config(
        overrides=_deep_merge(_deep_merge(_deep_merge(PLANT, PRECISE_USBL), latency), overlay)
    )
    step, duration = STEPS[axis]
    held: dict[str, Any] = {}

    def factory() -> Any:
        held["sim"] = make_vehicle(cfg, 0, start_pose(axis))
        return held["sim"]

    tr = run_pose_step(
        cfg, factory, axis, step, duration, truth=lambda: held["sim"].true_state().pose
    )
    assert tr.true is not None
    return step_metrics_from_samples(tr.t_s, tr.true, step, BAND * abs(step))


def _specs(design: AxisDesign) -> tuple[float, float]:
    """(overshoot limit [%], settling limit [s]) of the module docstring."""
    duration = STEPS[design.axis][1]
    pred = ct.step_info(
        design.loops.position_step,
        T=np.linspace(0.0, 4.0 * duration, 8000),
        SettlingTimeThreshold=BAND,
    )
    return pred["Overshoot"] + 5.0, 1.5 * pred["SettlingTime"] + 1.0


@pytest.mark.parametrize("loop", ["velocity", "pose"])
@pytest.mark.parametrize("axis", list(STEPS))
def test_twice_the_gain_of_either_loop_with_the_latency_allowance_still_meets_the_step_specs(
    designs: dict[str, AxisDesign], plant_cfg: Config, axis: str, loop: str
) -> None:
    report = getattr(designs[axis], loop)
    assert report.gain_margin_db >= 6.0  # the design's claim, checked here in MuJoCo
    got = _step_with_latency(_scaled(designs, axis, loop, 2.0), plant_cfg, axis)
    os_limit, settle_limit = _specs(designs[axis])
    assert got["overshoot_pct"] <= os_limit, (
        f"{axis}, {loop} gain x2: overshoot {got['overshoot_pct']:.1f} % > {os_limit:.1f} %"
    )
    assert got["settling_time_s"] <= settle_limit, (
        f"{axis}, {loop} gain x2: settling {got['settling_time_s']:.2f} s > {settle_limit:.2f} s"
    )


@pytest.mark.parametrize("axis", list(STEPS))
def test_a_pose_gain_3db_beyond_the_reported_gain_margin_no_longer_meets_the_settling_spec(
    designs: dict[str, AxisDesign], plant_cfg: Config, axis: str
) -> None:
    factor = 10.0 ** ((designs[axis].pose.gain_margin_db + 3.0) / 20.0)
    got = _step_with_latency(_scaled(designs, axis, "pose", factor), plant_cfg, axis)
    _, settle_limit = _specs(designs[axis])
    assert got["settling_time_s"] > settle_limit, (
        f"{axis}: pose gain x{factor:.1f} settles in {got['settling_time_s']:.2f} s: the "
        "reported gain margin is not the plant's"
    )
