"""Statistical behaviour of the EKF-SLAM: NEES consistency, drift, re-detection, outliers.

NEES = e' P^-1 e of the vehicle state [x y z u v w]; averaged over N Monte-Carlo runs it is
chi^2(N d)/N distributed for a consistent filter, so its two-sided 95 % bounds are
chi2.ppf([0.025, 0.975], N d) / N.
"""

from __future__ import annotations

import numpy as np
from ekf_scenarios import (
    ModelTrajectory,
    filter_config_matching_model,
    model_measurements,
    monte_carlo_nees,
    panel_pose,
    suite_measurements,
    transit_pose,
    with_usbl,
)
from scipy.stats import chi2

from iauv_toolbox.config import load_config
from iauv_toolbox.estimation import EkfSlam, Outcome

CFG = load_config()
RUNS = 50
DURATION_S = 20.0
TIMES = np.arange(2.0, DURATION_S, 1.0)
Q_TRUTH = 3e-4
"""Acceleration spectral density of the Monte-Carlo trajectories [m^2/s^3] (and the filter's Q)."""
MIN_INSIDE = 0.85
"""Fraction of the 18 (time-correlated) sample times whose run-averaged NEES must lie inside the
95 % bounds: 2 of 18 may fall outside."""


def _bounds(dim: int, runs: int = RUNS) -> tuple[float, float]:
    lo, hi = chi2.ppf([0.025, 0.975], runs * dim) / runs
    return float(lo), float(hi)


def test_nees_on_data_drawn_from_the_filter_model_lies_in_the_95pct_bounds() -> None:
    """50 runs x 20 s, each a random trajectory of the filter's own motion model, white-noise
    readings with the filter's own R (AHRS, DVL, depth, one USBL fix, 0.1 s-late detections):
    run-averaged 6-dof NEES inside [5.08, 7.00] at >= 85 % of the 18 sample times and on
    average (measured: mean 5.72, 17 of 18 inside)."""
    cfg = filter_config_matching_model(CFG, Q_TRUTH)
    res = monte_carlo_nees(
        lambda rng: model_measurements(
            rng, CFG, DURATION_S, truth=ModelTrajectory(rng, Q_TRUTH, DURATION_S)
        ),
        cfg,
        RUNS,
        TIMES,
        seed=1000,
    )
    a = res.average()[:, 0]
    lo, hi = _bounds(6)
    inside = np.mean((a >= lo) & (a <= hi))
    assert inside >= MIN_INSIDE, f"ANEES {np.round(a, 2)} vs [{lo:.2f}, {hi:.2f}]"
    assert lo <= a.mean() <= hi


def test_nees_on_the_simulator_sensor_models_lies_in_the_95pct_bounds() -> None:
    """50 runs x 20 s of sim.sensors.SensorSuite readings (AHRS white noise + Gauss-Markov heading
    bias + gyro bias, DVL scale factor and dropouts, depth offset, 1 Hz USBL 0.5 s late) and
    0.15 s-late detections on random model trajectories, filtered with the DEFAULT R, attitude
    and position noise (inflated to cover those errors) and Q set to the trajectories'
    accelerations: run-averaged 6-dof NEES inside [5.08, 7.00] at >= 85 % of the 18 sample
    times and on average (measured: mean 5.86, 17 of 18 inside)."""
    data_cfg = with_usbl(CFG)
    est = data_cfg.estimation.model_copy(update={"acceleration_noise_psd": (Q_TRUTH,) * 3})
    filt = data_cfg.model_copy(update={"estimation": est})
    res = monte_carlo_nees(
        lambda rng: suite_measurements(
            rng, data_cfg, DURATION_S, truth=ModelTrajectory(rng, Q_TRUTH, DURATION_S)
        ),
        filt,
        RUNS,
        TIMES,
        seed=1000,
    )
    a = res.average()[:, 0]
    lo, hi = _bounds(6)
    inside = np.mean((a >= lo) & (a <= hi))
    assert inside >= MIN_INSIDE, f"ANEES {np.round(a, 2)} vs [{lo:.2f}, {hi:.2f}]"
    assert lo <= a.mean() <= hi


def _track(data, truth, cfg=CFG):
    """Run the filter; per filter stamp: (t, xy error, xy error relative to the mapped panel,
    sqrt(trace P_xy))."""
    panel_p, _ = panel_pose(cfg)
    ekf = EkfSlam.from_config(cfg)
    rows = []
    for d in data:
        ekf.process(d.item)
        if ekf.initialised:
            x, P = ekf.state
            tr = truth(ekf.time_s)
            e = x[:2] - tr.p[:2]
            rel = np.nan
            if x.size > 6:
                rel = float(np.linalg.norm((x[:2] - x[6:8]) - (tr.p[:2] - panel_p[:2])))
            rows.append((ekf.time_s, e[0], e[1], rel, float(np.sqrt(P[0, 0] + P[1, 1]))))
    return np.array(rows), ekf


def _at(rows: np.ndarray, t: float) -> np.ndarray:
    return rows[np.searchsorted(rows[:, 0], t)]


def test_dvl_only_dead_reckoning_drifts_while_landmark_updates_bound_the_error() -> None:
    """Transit of 9 m across the tank with a 1 deg heading bias and a 1 % DVL scale error,
    3 seeds. DVL-only: the horizontal error grows >= 0.12 m from 5 s to 50 s (measured 0.17-0.20)
    and sqrt(tr P_xy) keeps growing (x1.3 from 35 s to 70 s). With the panel in view (from ~26 s):
    error relative to the mapped panel <= 0.12 m over 35-70 s (measured max 0.08-0.11, mostly heading
    bias x range: 1 deg x 3-7 m = 5-12 cm), absolute error changes < 0.05 m from 35 s to 70 s,
    sqrt(tr P_xy) bounded."""
    bias = np.radians(1.0)
    for seed in range(3):
        kw = dict(path=transit_pose, heading_bias_rad=bias, dvl_scale_error=0.01)
        data, truth = model_measurements(
            np.random.default_rng(seed), CFG, 70.0, detections=False, **kw
        )
        dr, _ = _track(data, truth)
        data, truth = model_measurements(np.random.default_rng(seed), CFG, 70.0, **kw)
        lm, ekf = _track(data, truth)
        assert ekf.landmark("panel") is not None

        drift = np.hypot(*(_at(dr, 50.0)[1:3] - _at(dr, 5.0)[1:3]))
        print(
            f"seed {seed}: DVL-only drift 5->50 s {drift:.3f} m; with panel: max relative "
            f"{np.nanmax(lm[lm[:, 0] >= 35.0][:, 3]):.3f} m"
        )
        assert drift >= 0.12, drift
        assert _at(dr, 69.9)[4] > 1.3 * _at(dr, 35.0)[4]

        window = lm[(lm[:, 0] >= 35.0) & (lm[:, 0] <= 70.0)]
        assert np.nanmax(window[:, 3]) <= 0.12
        assert np.hypot(*(_at(lm, 69.9)[1:3] - _at(lm, 35.0)[1:3])) < 0.05
        assert _at(lm, 69.9)[4] <= 1.01 * _at(lm, 35.0)[4]


def test_redetection_after_a_gap_pulls_the_estimate_back_and_a_1m_outlier_is_gated() -> None:
    """Paper Fig. 5, second 35: detections stop 15-35 s and the DVL loses bottom lock 20-27 s
    (dead reckoning on the constant-velocity model). Before the re-detection the error relative
    to the panel exceeds 0.2 m; 1 s after it, it is below 0.12 m (the 1 deg heading bias x 4-5 m
    range floor) and under 40 % of the pre-jump error; the jump is not gated. A detection 1 m off injected at 12 s (while tracking) is gated
    (d2 > 25). 3 seeds (measured: 0.37-0.49 m before, 0.07-0.11 m after)."""
    for seed in range(3):
        data, truth = model_measurements(
            np.random.default_rng(seed),
            CFG,
            40.0,
            heading_bias_rad=np.radians(1.0),
            dvl_scale_error=0.01,
            detection_gap_s=(15.0, 35.0),
            dvl_gap_s=(20.0, 27.0),
            outlier_at_s=12.0,
        )
        panel_p, _ = panel_pose(CFG)
        ekf = EkfSlam.from_config(CFG)
        gated = []
        rel: dict[float, float] = {}
        for d in data:
            r = ekf.process(d.item)
            if r.kind.value == "landmark" and r.outcome is Outcome.GATED:
                gated.append((r.stamp_s, r.nis))
            if ekf.landmark_ids:
                x, _ = ekf.state
                tr = truth(ekf.time_s)
                rel[ekf.time_s] = float(np.linalg.norm((x[:3] - x[6:9]) - (tr.p - panel_p)))
        ts = np.array(sorted(rel))
        before = rel[ts[np.searchsorted(ts, 34.9)]]
        after = rel[ts[np.searchsorted(ts, 36.0)]]
        assert before > 0.2, before
        print(f"seed {seed}: relative error {before:.3f} m before, {after:.3f} m after")
        assert after < 0.12 and after < 0.4 * before, (before, after)
        assert len(gated) == 1 and abs(gated[0][0] - 12.0) < 1e-9 and gated[0][1] > 25.0
