"""The multi-axis PID of eq. 16: terms, derivative on the measurement, anti-windup, resets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.control.pid import Pid, PidParameters, PidState, pid_update


def _pid(**kw: object) -> Pid:
    return Pid(PidParameters.create(**kw))  # type: ignore[arg-type]


def test_proportional_output_is_kp_times_error_to_1e_12() -> None:
    pid = _pid(kp=[2.0, 3.0])
    u = pid.compute(0.0, [1.0, -2.0], [0.5, 0.0])
    np.testing.assert_allclose(u, [1.0, -6.0], atol=1e-12)


def test_integral_of_constant_error_grows_as_kp_over_ti_times_t_to_1e_9() -> None:
    """kp = 2, ti = 4 s, e = 1 for 1 s at 100 Hz: I = kp/ti * 1 s = 0.5 (no saturation)."""
    pid = _pid(kp=2.0, ti_s=4.0, integral_limit=10.0)
    for k in range(101):
        u = pid.compute(0.01 * k, [1.0], [0.0])
    np.testing.assert_allclose(u, 2.0 + 0.5 - 2.0 / 4.0 * 0.01, atol=1e-9)


def test_wrapped_yaw_error_takes_the_short_way_to_1e_12() -> None:
    """Setpoint 179 deg, measurement -179 deg: the error is -2 deg, not +358 deg."""
    pid = _pid(kp=1.0, wrap=True)
    u = pid.compute(0.0, [math.radians(179)], [math.radians(-179)])
    np.testing.assert_allclose(u, [math.radians(-2)], atol=1e-12)


def test_derivative_acts_on_measurement_so_a_setpoint_step_gives_no_kick() -> None:
    """A setpoint jump with a still measurement changes only P (D stays exactly 0)."""
    pid = _pid(kp=1.0, td_s=2.0)
    pid.compute(0.0, [0.0], [0.0])
    pid.compute(0.1, [5.0], [0.0])
    assert pid.terms is not None
    assert pid.terms.d[0] == 0.0
    np.testing.assert_allclose(pid.terms.p, [5.0], atol=1e-12)


def test_derivative_uses_measured_rate_when_given_to_1e_12() -> None:
    """D = -kp td rate: kp 2, td 0.5, rate 0.3 -> -0.3."""
    pid = _pid(kp=2.0, td_s=0.5)
    pid.compute(0.0, [0.0], [0.0], feedback_rate=[0.3])
    assert pid.terms is not None
    np.testing.assert_allclose(pid.terms.d, [-0.3], atol=1e-12)


def test_finite_difference_derivative_converges_to_the_ramp_rate_within_1_percent() -> None:
    """Measurement ramping at 0.2 /s, filter 0.1 s: after 2 s the D term is -kp td 0.2 +- 1 %."""
    pid = _pid(kp=1.0, td_s=1.0, derivative_filter_s=0.1)
    for k in range(201):
        pid.compute(0.01 * k, [0.0], [0.2 * 0.01 * k])
    assert pid.terms is not None
    assert abs(pid.terms.d[0] + 0.2) < 0.002


def test_integral_is_clamped_to_its_limit() -> None:
    """A persistent error cannot push the integral term past integral_limit (1e-12)."""
    pid = _pid(kp=1.0, ti_s=0.1, integral_limit=0.3)
    for k in range(500):
        pid.compute(0.01 * k, [1.0], [0.0])
    assert abs(pid.state.integral[0]) <= 0.3 + 1e-12


def test_back_calculation_unwinds_the_integral_under_saturation() -> None:
    """Output bounded to +-1 with error 10: the integral settles where P + I stays near the
    bound (tracking), far below its 100 limit; without tracking it would hit the limit."""
    pid = _pid(kp=1.0, ti_s=1.0, integral_limit=100.0, tracking_time_s=0.1, out_min=-1, out_max=1)
    for k in range(2000):
        pid.compute(0.01 * k, [10.0], [0.0])
    # steady state of dI/dt = kp/ti e + (u - v)/tt = 10 + (1 - (10 + I)) / 0.1 = 0 -> I = -8
    np.testing.assert_allclose(pid.state.integral, [-8.0], atol=0.05)


def test_time_step_jump_resets_integral_and_counts_it() -> None:
    """dt = 0.5 s > max_dt 0.2 s: the integral restarts from zero and the jump is counted."""
    pid = _pid(kp=1.0, ti_s=1.0, integral_limit=10.0, max_dt_s=0.2)
    for k in range(50):
        pid.compute(0.01 * k, [1.0], [0.0])
    assert pid.state.integral[0] > 0.4
    pid.compute(0.49 + 0.5, [1.0], [0.0])
    assert pid.state.integral[0] == 0.0
    assert pid.dt_resets == 1


def test_time_going_backwards_resets_the_state() -> None:
    pid = _pid(kp=1.0, ti_s=1.0, integral_limit=10.0)
    for k in range(20):
        pid.compute(0.01 * k, [1.0], [0.0])
    pid.compute(0.0, [1.0], [0.0])
    assert pid.state.integral[0] == 0.0 and pid.dt_resets == 1


def test_partial_reset_clears_only_the_masked_axes() -> None:
    pid = _pid(kp=[1.0, 1.0], ti_s=1.0, integral_limit=10.0)
    for k in range(20):
        pid.compute(0.01 * k, [1.0, 1.0], [0.0, 0.0])
    pid.reset([True, False])
    assert pid.state.integral[0] == 0.0 and pid.state.integral[1] > 0.1


def test_set_parameters_changes_gains_and_keeps_state() -> None:
    pid = _pid(kp=1.0, ti_s=1.0, integral_limit=10.0)
    for k in range(20):
        pid.compute(0.01 * k, [1.0], [0.0])
    i0 = pid.state.integral.copy()
    pid.set_parameters(kp=3.0)
    np.testing.assert_array_equal(pid.state.integral, i0)
    assert pid.params.kp[0] == 3.0


def test_set_parameters_rejects_an_unknown_name() -> None:
    with pytest.raises(TypeError, match="kd"):
        _pid(kp=1.0).set_parameters(kd=1.0)


def test_feedforward_is_added_before_saturation() -> None:
    """kp e = 0.5 plus feed-forward 0.8 saturates at the 1.0 bound."""
    pid = _pid(kp=1.0, out_min=-1.0, out_max=1.0)
    u = pid.compute(0.0, [0.5], [0.0], feedforward=[0.8])
    np.testing.assert_allclose(u, [1.0])
    assert pid.terms is not None and bool(pid.terms.saturated[0])


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [({"setpoint": [1.0, 2.0]}, "setpoint"), ({"feedback": [math.nan]}, "feedback")],
)
def test_bad_input_is_rejected_by_name_and_leaves_state_unchanged(
    kwargs: dict[str, list[float]], word: str
) -> None:
    pid = _pid(kp=1.0, ti_s=1.0, integral_limit=1.0)
    pid.compute(0.0, [1.0], [0.0])
    before = pid.state
    args = {"setpoint": [1.0], "feedback": [0.0]} | kwargs
    with pytest.raises(ValueError, match=word):
        pid.compute(0.01, args["setpoint"], args["feedback"])
    assert pid.state is before


def test_class_and_pure_function_agree_over_1000_steps_to_1e_12() -> None:
    """The stateful shell is exactly the pure update (filterpy-style check)."""
    params = PidParameters.create(
        kp=[1.5, 0.7],
        ti_s=[2.0, 0.0],
        td_s=[0.3, 0.1],
        integral_limit=[0.5, 0.5],
        out_min=-1.0,
        out_max=1.0,
        derivative_filter_s=0.05,
    )
    pid = Pid(params)
    state = PidState.zero(2)
    rng = np.random.default_rng(1)
    for k in range(1000):
        sp, fb = rng.normal(size=2), rng.normal(size=2)
        u1 = pid.compute(0.02 * k, sp, fb)
        u2, state, _ = pid_update(params, state, 0.02 * k, sp, fb)
        np.testing.assert_allclose(u1, u2, atol=1e-12)
