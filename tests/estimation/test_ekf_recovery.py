"""Lock-out recovery (``estimation.recovery``) and closed-loop consistency of the default EKF.

A filter whose estimate has left its covariance gates every reading that would correct it and
coasts on (a lock-out). These tests push the estimate off while the sensors agree with each
other and check each sensor re-initialises what it observes within its rule's time, that
isolated outliers are still only gated, and that the DEFAULT filter flown in the loop of the
default PID controller in the simulator is consistent and keeps the vehicle on its waypoints.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from closed_loop import START, Flight, fly, step_legs
from ekf_scenarios import PANEL_ID, make_detection, panel_pose, truth_at
from scipy.stats import chi2

from iauv_toolbox.config import load_config
from iauv_toolbox.estimation import EkfSlam, Outcome
from iauv_toolbox.estimation import ekf_math as em
from iauv_toolbox.interfaces import (
    AhrsMeasurement,
    DepthMeasurement,
    DvlMeasurement,
    UsblMeasurement,
)

CFG = load_config()
HOLD = np.array([8.0, 4.0, 3.0])
"""Where the synthetic vehicle holds station (at rest, level, yaw 0) [m]."""


def _no_recovery():
    est = CFG.estimation.model_copy(
        update={"recovery": CFG.estimation.recovery.model_copy(update={"enabled": False})}
    )
    return CFG.model_copy(update={"estimation": est})


def _feed_at_rest(
    ekf: EkfSlam,
    t0: float,
    t1: float,
    rng: np.random.Generator,
    dvl_spikes: set[int] | None = None,
    outliers: dict[float, object] | None = None,
    drop: bool = False,
) -> list:
    """Readings of a vehicle at rest at HOLD from t0 to t1 [s], on time and in stamp order:
    AHRS 20 Hz, DVL 5 Hz, depth 10 Hz, USBL 1 Hz with the sensors config's white noise.
    ``dvl_spikes``: indices (k of t = 0.05 k) whose DVL reading is 0.5 m/s off in surge;
    ``outliers``: readings that replace the one of their kind at that stamp; ``drop``: leave
    the spiked / replaced readings out instead (same random draws otherwise)."""
    s = CFG.sensors
    results = []
    for k in range(int(round(t0 / 0.05)) + 1, int(round(t1 / 0.05)) + 1):
        t = 0.05 * k
        ekf.process(AhrsMeasurement(t, np.zeros(3), np.zeros(3)))
        out = (outliers or {}).get(round(t, 2))
        if k % 4 == 0:
            v = rng.normal(0.0, s.dvl.velocity_noise_std_m_s, 3)
            spiked = bool(dvl_spikes and k in dvl_spikes)
            if spiked:
                v = v + np.array([0.5, 0.0, 0.0])
            if not (spiked and drop):
                results.append(ekf.process(DvlMeasurement(t, v)))
        if k % 2 == 0:
            m = DepthMeasurement(t, HOLD[2] + rng.normal(0.0, s.depth.noise_std_m))
            if isinstance(out, DepthMeasurement):
                m = None if drop else out
            if m is not None:
                results.append(ekf.process(m))
        if k % 20 == 0:
            u = UsblMeasurement(t, HOLD + rng.normal(0.0, s.usbl.min_noise_std_m, 3))
            if isinstance(out, UsblMeasurement):
                u = None if drop else out
            if u is not None:
                results.append(ekf.process(u))
    return results


def _tracking(cfg=CFG, seed: int = 0) -> tuple[EkfSlam, np.random.Generator]:
    ekf = EkfSlam.from_config(cfg)
    rng = np.random.default_rng(seed)
    ekf.process(AhrsMeasurement(0.0, np.zeros(3), np.zeros(3)))
    ekf.process(UsblMeasurement(0.0, HOLD.copy()))
    _feed_at_rest(ekf, 0.0, 5.0, rng)
    return ekf, rng


def _push(ekf: EkfSlam, dp: np.ndarray, dv: np.ndarray) -> None:
    """Test hook: move the estimate by dp [m] / dv [m/s] without touching P (a divergence the
    filter does not know about, as an unmodelled manoeuvre or a corrupted state would cause)."""
    x = ekf._s.x.copy()  # noqa: SLF001 - deliberate state corruption
    x[em.POS] += dp
    x[em.VEL] += dv
    ekf._s.x = x  # noqa: SLF001


PUSH_P = np.array([2.0, 0.0, 0.5])
PUSH_V = np.array([0.8, 0.0, 0.0])
"""0.8 m/s: at the default acceleration PSD a 0.5 m/s push is gated once and then accepted by
the grown velocity covariance (no lock-out to recover from); 0.8 m/s is gated 3 times."""


def test_estimate_pushed_2m_and_0_8m_s_off_recovers_within_3s() -> None:
    """Push 2 m north, 0.5 m down and 0.8 m/s surge while every sensor reads the truth: the DVL
    resets the velocity (3 gated readings, <= 0.8 s), depth resets z (5 readings, <= 0.8 s), USBL
    resets x y z (3 fixes, <= 3 s); 3 s after the push |position error| < 0.15 m (2 USBL sigmas)
    and |velocity error| < 0.05 m/s (5 DVL sigmas: the heave transient the USBL's z reset leaves
    is ~0.03 m/s); each reset counted once with its reason in stats.reset_log."""
    ekf, rng = _tracking()
    _push(ekf, PUSH_P, PUSH_V)
    results = _feed_at_rest(ekf, 5.0, 8.0, rng)
    resets = [r for r in results if r.outcome is Outcome.RESET]
    by_kind = {r.kind.value: r.stamp_s - 5.0 for r in resets}
    assert sorted(by_kind) == ["depth", "dvl", "usbl"], [r.reason for r in resets]
    assert by_kind["dvl"] <= 0.8 and by_kind["depth"] <= 0.8 and by_kind["usbl"] <= 3.0, by_kind
    x, _ = ekf.state
    assert np.linalg.norm(x[:3] - HOLD) < 0.15, x[:3]
    assert np.linalg.norm(x[3:6]) < 0.05, x[3:6]
    assert all(ekf.stats[k].reset == 1 for k in ("dvl", "depth", "usbl"))
    log = list(ekf.stats.reset_log)
    assert [e.kind.value for e in log] == [r.kind.value for r in resets]
    assert "velocity re-initialised" in next(e.reason for e in log if e.kind.value == "dvl")
    P = ekf.state[1]
    assert np.array_equal(P, P.T) and np.min(np.linalg.eigvalsh(P)) > 0.0


def test_without_recovery_the_same_push_locks_the_filter_out() -> None:
    """recovery.enabled = False (the paper's filter): after the same push every USBL fix of the
    next 10 s is gated and the horizontal error stays above 1.9 m (the lock-out; depth and
    velocity come back by themselves at the default PSD, x and y never do)."""
    ekf, rng = _tracking(_no_recovery())
    _push(ekf, PUSH_P, PUSH_V)
    results = _feed_at_rest(ekf, 5.0, 15.0, rng)
    usbl = [r for r in results if r.kind.value == "usbl"]
    assert len(usbl) == 10 and all(r.outcome is Outcome.GATED for r in usbl)
    assert np.linalg.norm(ekf.state[0][:2] - HOLD[:2]) > 1.9


def test_isolated_outliers_are_gated_and_never_reset() -> None:
    """Every other DVL reading 0.5 m/s off for 4 s (10 spikes, each followed by a good one), a USBL
    fix 1 m off and a depth reading 0.3 m off: all gated, zero resets, and the final state
    equal (1e-9) to the same run with those readings left out: a gated reading changes nothing."""
    spikes = {k for k in range(101, 181) if k % 8 == 0}
    outl = {
        7.0: UsblMeasurement(7.0, HOLD + np.array([0.0, 1.0, 0.0])),
        8.0: DepthMeasurement(8.0, HOLD[2] + 0.3),
    }
    clean, rng_c = _tracking()
    _feed_at_rest(clean, 5.0, 9.0, rng_c, dvl_spikes=spikes, outliers=outl, drop=True)
    ekf, rng = _tracking()
    results = _feed_at_rest(ekf, 5.0, 9.0, rng, dvl_spikes=spikes, outliers=outl)
    gated = [r for r in results if r.outcome is Outcome.GATED]
    assert len(gated) == len(spikes) + 2, [(r.kind.value, r.stamp_s) for r in gated]
    assert sum(ekf.stats[k].reset for k in ("dvl", "depth", "usbl", "landmark")) == 0
    np.testing.assert_allclose(ekf.state[0], clean.state[0], atol=1e-9)


def test_landmark_gated_for_over_1s_while_the_vehicle_is_healthy_is_remapped() -> None:
    """The mapped panel pushed 1 m east (vehicle estimate untouched and its sensors accepted):
    5 detections are gated (4.0-4.8 s), the 6th makes the streak span 1 s and re-maps the landmark
    from the detection (RESET, counted); then it is tracked again and within 5 cm of the truth."""
    rng = np.random.default_rng(3)
    panel_p, panel_rpy = panel_pose(CFG)
    ekf = EkfSlam.from_config(CFG)
    tr0 = truth_at(0.0, lambda t: (np.array([11.0, 4.0, 3.0]), np.zeros(3)))
    ekf.process(AhrsMeasurement(0.0, np.zeros(3), np.zeros(3)))
    ekf.process(UsblMeasurement(0.0, tr0.p.copy()))
    outcomes = []
    for k in range(1, 41):
        t = 0.2 * k
        tr = truth_at(t, lambda t: (np.array([11.0, 4.0, 3.0]), np.zeros(3)))
        ekf.process(AhrsMeasurement(t, np.zeros(3), np.zeros(3)))
        ekf.process(DvlMeasurement(t, rng.normal(0.0, 0.01, 3)))
        ekf.process(DepthMeasurement(t, 3.0 + rng.normal(0.0, 0.015)))
        if k == 20:
            x = ekf._s.x.copy()  # noqa: SLF001 - deliberate landmark corruption
            x[em.landmark_offset(0) + 1] += 1.0
            ekf._s.x = x  # noqa: SLF001
        outcomes.append(ekf.process_detection(make_detection(rng, tr, panel_p, panel_rpy)).outcome)
    after = outcomes[19:]  # from the detection at 4.0 s, the first after the push
    assert after[:5] == [Outcome.GATED] * 5 and after[5] is Outcome.RESET, after
    assert set(after[6:]) == {Outcome.APPLIED}
    assert ekf.stats["landmark"].reset == 1
    lm = ekf.landmark(PANEL_ID)
    assert lm is not None and np.linalg.norm(lm.pose.position - panel_p) < 0.05


# --------------------------------------------------------------------------- closed loop

SEEDS = (0, 1, 2, 3)
DURATION_S = 26.0


@pytest.fixture(scope="module")
def flights() -> list[Flight]:
    """Default config (estimation and PID), EKF estimate fed back, 4 simulator seeds: hold
    (8, 4, 2.5), 0.5 m depth step at 2 s, 1 m step north at 14 s, until 26 s."""
    return [fly(CFG, START, step_legs(2.0, 14.0), DURATION_S, seed=s) for s in SEEDS]


def test_closed_loop_steps_on_the_ekf_estimate_keep_the_true_error_bounded(flights) -> None:
    """0.5 m depth step and 1 m horizontal step flown on the EKF estimate: true depth error < 5 cm
    over 10-14 s, true horizontal error < 10 cm and depth < 5 cm over 24-26 s, no collision, no
    lock-out reset (4 seeds). The estimate stays within 0.2 m of the true position and 0.4 m/s of
    the true velocity after 3 s: the constant-velocity model holds the velocity between DVL pings
    (0.2 s) while the PID accelerates at up to ~1.4 m/s^2 (0.28 m/s) plus noise."""
    for f in flights:
        assert f.ekf is not None
        a = (f.t >= 10.0) & (f.t < 14.0)
        b = f.t >= 24.0
        assert np.abs(f.track_err[a, 2]).max() < 0.05, np.abs(f.track_err[a]).max(0)
        assert np.hypot(f.track_err[b, 0], f.track_err[b, 1]).max() < 0.10
        assert np.abs(f.track_err[b, 2]).max() < 0.05
        late = f.t > 3.0
        assert np.abs(f.est_err[late, :3]).max() < 0.2 and np.abs(f.est_err[late, 3:]).max() < 0.4
        assert f.collisions == 0
        assert sum(f.ekf.stats[k].reset for k in ("dvl", "depth", "usbl")) == 0


NEES_TIMES = np.arange(4.0, DURATION_S, 1.0)


def _nees_at(f: Flight, t: float) -> float:
    """NEES at the first tick at or after ``t`` whose estimate is stamped at the tick (so the
    truth it is compared with is of the same instant)."""
    i = int(np.searchsorted(f.t, t))
    while not f.fresh[i]:
        i += 1
    return float(f.nees[i])


def test_closed_loop_nees_of_the_default_filter_lies_in_the_95pct_bounds(flights) -> None:
    """Seed-averaged 6-dof NEES at 1 s samples 4-25 s of the closed-loop PID flights: inside the
    95 % chi-square bounds chi2.ppf([0.025, 0.975], 4 x 6) / 4 = [3.11, 10.2] at >= 85 % of
    the 22 sample times and on average."""
    n = np.array([[_nees_at(f, t) for t in NEES_TIMES] for f in flights])
    a = n.mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], len(flights) * 6) / len(flights)
    inside = np.mean((a >= lo) & (a <= hi))
    print(f"closed-loop ANEES mean {a.mean():.2f}, {inside:.0%} inside [{lo:.2f}, {hi:.2f}]")
    assert inside >= 0.85, f"ANEES {np.round(a, 2)} vs [{lo:.2f}, {hi:.2f}]"
    assert lo <= a.mean() <= hi


@pytest.mark.parametrize(("kind", "dof"), [("dvl", 3), ("depth", 1), ("usbl", 3)])
def test_closed_loop_innovations_are_never_overconfident(flights, kind: str, dof: int) -> None:
    """Pooled NIS of every DVL / depth / USBL reading of the 4 closed-loop flights: its mean is
    below the upper 97.5 % chi-square bound of its count (an overconfident filter gates good
    readings and locks out), and no reading is gated. The mean lies BELOW the chi-square mean on
    purpose and is printed: DVL ~0.4 of 3 (the acceleration PSD covers the PID's step
    accelerations), depth ~0.5 of 1 (R covers the sensor's unobservable 1 cm offset), USBL ~2.1
    of 3 (floor and range terms added in quadrature where the sensor takes the larger)."""
    nis = np.concatenate([[v for _, v in f.nis[kind]] for f in flights])
    hi = chi2.ppf(0.975, nis.size * dof) / nis.size
    gate = getattr(CFG.estimation.gates, kind)
    print(
        f"{kind}: {nis.size} readings, mean NIS {nis.mean():.2f} (chi2 mean {dof}), max {nis.max():.1f}"
    )
    assert nis.mean() <= hi, (nis.mean(), hi)
    assert nis.max() <= gate
    assert math.isfinite(nis.mean())
