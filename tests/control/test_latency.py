"""Actuation-delay compensation (``control.latency_compensation_s``, :mod:`iauv_toolbox.control.latency`).

The prediction alone (its physics against closed-form motion, which command acts when), then
a docking trial on the hard profile's seed-5096 plant (100 ms compute delay, 30 % less
damping than the on-board model), where the uncompensated cascade never settled at the 2 m
waypoint and timed out in the 100-trial campaign.
"""

from __future__ import annotations

import math

import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.control.latency import LatencyPredictor, predict_axes
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState


def test_a_constant_force_moves_a_mass_as_in_closed_form() -> None:
    """No damping, no lag: 14.7 N on 147 kg for 0.1 s from rest is 1/2 a t^2 = 0.5 mm and
    a t = 1 cm/s (1e-9), along the heading (30 deg)."""
    disp, nu, tau = predict_axes(
        (0.0, 0.0, 0.0, 0.0),
        (14.7, 0.0, 0.0, 0.0),
        [(0.1, (14.7, 0.0, 0.0, 0.0))],
        (147.0, 147.0, 147.0, 10.0),
        (0.0,) * 4,
        (0.0,) * 4,
        0.0,
        math.radians(30.0),
    )
    assert nu[0] == pytest.approx(0.01, rel=1e-9)
    d = math.hypot(disp[0], disp[1])
    assert d == pytest.approx(0.5e-3, rel=1e-9)
    assert math.degrees(math.atan2(disp[1], disp[0])) == pytest.approx(30.0, abs=1e-6)
    assert tau[0] == 14.7


def test_damping_and_the_thruster_lag_slow_the_prediction() -> None:
    """From 0.5 m/s with no force the surge damping (linear 0, quadratic 148 N s^2/m^2 on
    147 kg) slows the vehicle as 1/u = 1/u0 + q/m t: 0.4756 m/s after 0.1 s (1e-3). A force
    commanded through a 0.2 s lag builds as 1 - exp(-t / 0.2): 39.3 % after 0.1 s (1e-9)."""
    _, nu, _ = predict_axes(
        (0.5, 0.0, 0.0, 0.0),
        (0.0,) * 4,
        [(0.1, (0.0,) * 4)],
        (147.0,) * 4,
        (0.0,) * 4,
        (148.0,) * 4,
        0.0,
        0.0,
    )
    assert nu[0] == pytest.approx(1.0 / (1.0 / 0.5 + 148.0 / 147.0 * 0.1), rel=1e-3)
    _, _, tau = predict_axes(
        (0.0,) * 4,
        (0.0,) * 4,
        [(0.1, (10.0, 0.0, 0.0, 0.0))],
        (147.0,) * 4,
        (0.0,) * 4,
        (0.0,) * 4,
        0.2,
        0.0,
    )
    assert tau[0] == pytest.approx(10.0 * (1.0 - math.exp(-0.5)), rel=1e-9)


def test_a_known_load_balances_the_acting_wrench() -> None:
    """At rest with 20 N of sway acting against a -20 N load: no motion predicted; with the
    load unknown (0) the same wrench accelerates the 147 kg vehicle: 20/147 * 0.1 = 1.4 cm/s
    after 0.1 s (1e-3: the quadratic damping takes 0.04 %)."""
    args = ((147.0,) * 4, (0.0,) * 4, (148.0,) * 4, 0.0, 0.0)
    held = [(0.1, (0.0, 20.0, 0.0, 0.0))]
    disp, nu, _ = predict_axes((0.0,) * 4, (0.0, 20.0, 0.0, 0.0), held, *args, (0, -20.0, 0, 0))
    assert disp == [0.0] * 4 and nu == [0.0] * 4
    _, nu, _ = predict_axes((0.0,) * 4, (0.0, 20.0, 0.0, 0.0), held, *args)
    assert nu[1] == pytest.approx(20.0 / 147.0 * 0.1, rel=1e-3)


def test_the_load_estimate_learns_a_steady_load_and_then_predicts_no_motion() -> None:
    """A vehicle held still while 20 N of sway is commanded every tick (a 20 N lateral load
    the model does not know): after 10 s at 20 Hz (10 time constants of 1 s) the load estimate
    is -20 N within 0.1 % and the predicted state stays within 0.1 mm of where it is."""
    p = _predictor(0.1)
    s = _still(0.0)
    for k in range(201):
        s = _still(0.05 * k)
        pred = p.predict(s)
        p.record(s.stamp_s, (0.0, 20.0, 0.0, 0.0))
    assert p.load[1] == pytest.approx(-20.0, rel=1e-3)
    assert abs(pred.pose.east_m - s.pose.east_m) < 1e-4
    assert abs(pred.twist.v_m_s) < 1e-3


def _predictor(delay_s: float) -> LatencyPredictor:
    return LatencyPredictor(load_config(overrides={"control": {"latency_compensation_s": delay_s}}))


def _still(t: float) -> VehicleState:
    return VehicleState(t, NedPose(5.0, 4.0, 2.0, 0.0, 0.0, 0.0), BodyTwist())


def test_a_load_given_by_the_caller_replaces_the_estimate() -> None:
    """The MPC gives its disturbance estimate as the load: the same held-still scenario with
    the load given as -20 N predicts no motion (0.1 mm) once the commanded 20 N acts (after
    0.75 s: the 0.2 s thruster lag has built 98 % of it), and the predictor's own estimate is
    never updated (it stays the given value at every tick)."""
    p = _predictor(0.1)
    for k in range(21):
        s = _still(0.05 * k)
        pred = p.predict(s, load=(0.0, -20.0, 0.0, 0.0))
        p.record(s.stamp_s, (0.0, 20.0, 0.0, 0.0))
        assert p.load == [0.0, -20.0, 0.0, 0.0]
        if k >= 15:
            assert abs(pred.pose.east_m - s.pose.east_m) < 1e-4


def test_a_command_acts_only_from_its_stamp_plus_the_delay() -> None:
    """L = 0.1 s, 20 Hz. A vehicle at rest with a 100 N surge command given at t = 0: at
    t = 0 (in flight for the whole prediction, it acts from 0.1 s) and at 0.05 s (acts for
    the last 0.05 s) the predicted state moves ahead, ever more; a 0-s delay returns the
    state itself; time going back forgets the commands in flight."""
    p = _predictor(0.1)
    assert p.predict(_still(0.0)) == _still(0.0)  # nothing in flight: at rest stays at rest
    p.record(0.0, (100.0, 0.0, 0.0, 0.0))
    p2 = _predictor(0.1)
    p2.predict(_still(0.0))
    p2.record(0.0, (100.0, 0.0, 0.0, 0.0))
    s = p2.predict(_still(0.05))
    assert s.twist.u_m_s > 0.0 and s.pose.north_m > 5.0
    assert s.twist.v_m_s == 0.0 and s.pose.east_m == 4.0
    assert s.stamp_s == 0.05
    s2 = p2.predict(_still(0.10))
    assert s2.twist.u_m_s > s.twist.u_m_s  # acts over the whole second prediction
    back = p2.predict(_still(0.0))
    assert back == _still(0.0)  # time went back: nothing known in flight
    off = _predictor(0.0)
    off.record(0.0, (100.0, 0.0, 0.0, 0.0))
    assert off.predict(_still(0.05)) == _still(0.05)


@pytest.mark.parametrize("compensation_s", [0.0, 0.06])
def test_hard_seed_5096_aligns_only_with_the_delay_compensated(compensation_s: float) -> None:
    """Hard profile, seed 5096 (damping 25-30 % below the model in surge and sway, thrusters
    27 % slower, a 4.8 % dead band, 100 ms from measurement to thrust), PID cascade, EKF and
    rendered camera in the loop. Uncompensated the vehicle limit-cycles at the 2 m waypoint
    (+-8 cm at up to 0.25 m/s against the align phase's 0.1 m/s) and is still aligning when
    the mission's time runs out at 90 s (in the 100-trial campaign: TIMEOUT at 400 s);
    with the default 60 ms compensated it aligns within 30 s and docks, every probe seated."""
    from sim.trial import TrialOptions, run_trial

    over = {
        "mission": {"hold_s": 3.0, "timeout_s": 90.0},
        "control": {"latency_compensation_s": compensation_s},
    }
    r = run_trial(
        load_config(overrides=over), TrialOptions(seed=5096, perturbation=False, profile="hard")
    )
    homing = [c["t_s"] for c in r["phase_changes"] if c["phase"] == "homing"]
    if compensation_s == 0.0:
        assert r["outcome"] == "TIMEOUT" and not homing
        assert r["phase_changes"][-2]["phase"] == "align"
    else:
        assert homing and homing[0] <= 30.0, r["phase_changes"]
        assert r["outcome"] == "DOCKED" and r["seated_at_declare"] is True
