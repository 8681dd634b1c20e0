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
"""

from __future__ import annotations

import math
from typing import Any

import control as ct
import numpy as np
import pytest
import yaml
from tuning_runs import PLANT, start_pose

from iauv_toolbox.config import Config, load_config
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
