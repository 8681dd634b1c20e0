"""The compiled EKF kernels (numba, ``ekf_kernels``) against the numpy reference (``ekf_math``):
same prediction, gate statistic and Joseph update to 1e-9 of the arrays' scale, P exactly
symmetric; the plain-Python kernels (what numba compiles) checked the same way; EkfSlam on
the compiled path equal to EkfSlam on the numpy path, with no compilation during the run."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from ekf_scenarios import model_measurements
from test_ekf_fast_path import _scripted_run

from iauv_toolbox.config import load_config
from iauv_toolbox.estimation import EkfSlam
from iauv_toolbox.estimation import ekf_kernels as ek
from iauv_toolbox.estimation import ekf_math as em
from iauv_toolbox.geometry.rotations import rpy_to_matrix

REL = 1e-9
"""Agreement of the compiled path and the reference [-, relative to the array's scale]: both
are the same IEEE double arithmetic in another summation order (errors ~1e-15 per step)."""


def _close(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape
    err = float(np.max(np.abs(a - b)))
    assert err <= REL * float(np.max(np.abs(b))), f"max error {err:.3e}"


def _variants() -> list[object]:
    """The plain-Python kernels always; the compiled ones when numba is installed."""
    out: list[object] = [pytest.param(False, id="python")]
    if ek.COMPILED:
        out.append(pytest.param(True, id="numba"))
    return out


def _fn(name: str, compiled: bool) -> Any:
    f = getattr(ek, name)
    return f if compiled or not ek.COMPILED else f.py_func


def _problem(n_lm: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = 6 + 6 * n_lm
    L = rng.normal(0.0, 0.3, (n, n))
    P = L @ L.T + 0.05 * np.eye(n)
    return rng.normal(0.0, 2.0, n), 0.5 * (P + P.T)


Q = np.array([0.05, 0.04, 0.03])
QP = np.array([2e-4, 3e-4, 1e-4])
SA = np.diag([1e-5, 2e-5, 2e-4])


@pytest.mark.parametrize("compiled", _variants())
@pytest.mark.parametrize("n_lm", [0, 1, 4])
def test_predict_kernel_equals_predict_inplace(compiled: bool, n_lm: int) -> None:
    x, P = _problem(n_lm, 1)
    R = rpy_to_matrix(0.1, -0.05, 1.2)
    xa, Pa = em.predict(x, P, R, 0.1, Q, QP)
    xb, Pb = x.copy(), P.copy()
    _fn("predict", compiled)(xb, Pb, R, 0.1, Q, QP)
    _close(xb, xa)
    _close(Pb, Pa)
    assert np.array_equal(Pb, Pb.T)
    xc, Pc = x.copy(), P.copy()
    _fn("predict", compiled)(xc, Pc, R, 0.0, Q, QP)  # dt = 0: unchanged
    assert np.array_equal(xc, x) and np.array_equal(Pc, P)


@pytest.mark.parametrize("compiled", _variants())
@pytest.mark.parametrize("n_lm", [0, 2])
def test_dvl_kernel_equals_dvl_measurement_innovation_and_joseph_update(
    compiled: bool, n_lm: int
) -> None:
    x, P = _problem(n_lm, 2)
    v, w, r = np.array([0.3, -0.1, 0.05]), np.array([0.02, -0.01, 0.2]), np.array([-0.3, 0, 0.4])
    z, Rv = em.dvl_measurement(v, w, r, 0.02, 0.01)
    inn = em.innovation(P, z - x[3:6], em.DVL_COLS, None, Rv)
    xa, Pa, _ = em.joseph_update(x, P, inn, em.DVL_COLS, None, Rv)
    xb, Pb = x.copy(), P.copy()
    status, d2 = _fn("dvl_update", compiled)(xb, Pb, v, w, r, 0.02, 0.01, 0.0)
    assert status == 1
    assert abs(d2 - inn.d2) <= REL * inn.d2
    _close(xb, xa)
    _close(Pb, Pa)
    assert np.array_equal(Pb, Pb.T)
    # a gate below the statistic: rejected, nothing changed
    xc, Pc = x.copy(), P.copy()
    status, d2g = _fn("dvl_update", compiled)(xc, Pc, v, w, r, 0.02, 0.01, 0.5 * inn.d2)
    assert status == 0 and abs(d2g - inn.d2) <= REL * inn.d2
    assert np.array_equal(xc, x) and np.array_equal(Pc, P)


@pytest.mark.parametrize("compiled", _variants())
@pytest.mark.parametrize("slot", [0, 2])
def test_landmark_kernel_equals_landmark_observation_and_joseph_update(
    compiled: bool, slot: int
) -> None:
    x, P = _problem(3, 3 + slot)
    att = np.array([0.1, -0.05, 1.2])
    R = rpy_to_matrix(*att)
    rel, rpy_b = np.array([2.0, 0.1, 0.2]), np.array([0.01, 0.02, 3.1])  # wraps the yaw
    C = np.diag([4e-4, 5e-4, 6e-4, 3e-4, 2e-4, 1e-4])
    ob = em.landmark_observation(x, slot, R, att, rel, rpy_b, C, SA)
    inn = em.innovation(P, ob.y, ob.cols, ob.Hc, ob.R)
    xa, Pa, _ = em.joseph_update(x, P, inn, ob.cols, ob.Hc, ob.R)
    em.wrap_landmark_angles(xa)
    xb, Pb = x.copy(), P.copy()
    o = em.landmark_offset(slot)
    status, d2 = _fn("landmark_update", compiled)(xb, Pb, o, R, att, rel, rpy_b, C, SA, 0.0)
    assert status == 1
    assert abs(d2 - inn.d2) <= REL * inn.d2
    _close(xb, xa)
    _close(Pb, Pa)
    assert np.array_equal(Pb, Pb.T)


@pytest.mark.parametrize("compiled", _variants())
def test_update_kernel_refuses_a_covariance_that_is_not_positive_definite(compiled: bool) -> None:
    x, P = _problem(0, 4)
    R = -10.0 * np.eye(2)  # S = P[0:2, 0:2] + R is indefinite
    xb, Pb = x.copy(), P.copy()
    status, _ = _fn("selection_update", compiled)(xb, Pb, 0, np.zeros(2), R, 0.0)
    assert status == -1
    assert np.array_equal(xb, x) and np.array_equal(Pb, P)


@pytest.mark.skipif(not ek.COMPILED, reason="numba not installed")
def test_ekf_slam_on_the_compiled_path_equals_the_numpy_path() -> None:
    """The scripted run (three landmarks, one added mid-run): the same outcomes, and state and
    covariance equal to 1e-9 of their scale."""
    cfg = load_config()
    msgs, _ = _scripted_run()
    fast = EkfSlam.from_config(cfg)
    ref = EkfSlam(cfg.estimation, cfg.vehicle, cfg.tank, compiled=False)
    assert fast.compiled and not ref.compiled
    kernels = (ek.predict, ek.selection_update, ek.dvl_update, ek.landmark_update)
    n_sig = [len(f.signatures) for f in kernels]
    assert min(n_sig) >= 1  # compiled when the filter was built (ekf_kernels.load)
    for m in msgs:
        a, b = fast.process(m), ref.process(m)
        assert a.outcome is b.outcome
        assert (a.nis is None) == (b.nis is None)
        if a.nis is not None and b.nis is not None:
            assert abs(a.nis - b.nis) <= REL * max(1.0, b.nis)
    xa, Pa = fast.state
    xb, Pb = ref.state
    _close(xa, xb)
    _close(Pa, Pb)
    # the warm-up compiled the signatures the filter uses: nothing compiled during the run
    assert [len(f.signatures) for f in kernels] == n_sig


def test_without_numba_the_filter_takes_the_numpy_path_or_refuses_compiled_true(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(ek, "load", lambda: None)  # as if numba were not installed
    cfg = load_config()
    assert not EkfSlam.from_config(cfg).compiled
    with pytest.raises(RuntimeError, match="numba"):
        EkfSlam(cfg.estimation, cfg.vehicle, cfg.tank, compiled=True)


@pytest.mark.skipif(not ek.COMPILED, reason="numba not installed")
def test_compiled_and_numpy_filters_agree_through_late_detections_outliers_and_dvl_gaps() -> None:
    """30 s of model readings delivered with latency (replays), a detection outlier (gated:
    the compiled path hands it to the reference path), a DVL gap: the same outcome for every
    reading, the same counters, and state and covariance equal to 1e-9 of their scale."""
    cfg = load_config()
    rng = np.random.default_rng(21)
    data, _ = model_measurements(
        rng, cfg, 30.0, latency_s=0.1, outlier_at_s=12.0, dvl_gap_s=(18.0, 20.0)
    )
    fast = EkfSlam.from_config(cfg)
    ref = EkfSlam(cfg.estimation, cfg.vehicle, cfg.tank, compiled=False)
    for d in data:
        a, b = fast.process(d.item), ref.process(d.item)
        assert (a.outcome, a.code, a.late) == (b.outcome, b.code, b.late)
    assert fast.stats.summary() == ref.stats.summary()
    assert ref.stats["landmark"].replayed > 30 and ref.stats["landmark"].gated >= 1
    assert ref.stats["dvl"].skipped > 0
    xa, Pa = fast.state
    xb, Pb = ref.state
    _close(xa, xb)
    _close(Pa, Pb)
