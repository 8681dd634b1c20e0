"""The fast EKF path (block prediction, rank-2m Joseph correction in place, inlined landmark
model) against the plain textbook equations on dense matrices."""

from __future__ import annotations

import math

import numpy as np

from iauv_toolbox.config import load_config
from iauv_toolbox.estimation import EkfSlam, Outcome
from iauv_toolbox.estimation import ekf_math as em
from iauv_toolbox.geometry.rotations import matrix_to_rpy, rpy_to_matrix, skew
from iauv_toolbox.interfaces import (
    AhrsMeasurement,
    DvlMeasurement,
    PanelDetection,
    UsblMeasurement,
)

CFG = load_config()
EST = CFG.estimation
DT = 0.1
LANDMARKS = {  # id -> (world position [m], world rpy [rad], first step it is seen)
    "panel": (np.array([12.0, 4.0, 3.0]), np.array([0.0, 0.0, 0.1]), 1),
    "buoy": (np.array([11.0, 6.0, 2.5]), np.array([0.05, -0.02, 2.0]), 1),
    "rock": (np.array([13.0, 2.5, 3.5]), np.array([-0.03, 0.04, -2.9]), 15),  # added mid-run
}


def _close(a: np.ndarray, b: np.ndarray, rel: float) -> None:
    """max |a - b| <= rel * max |b| (relative to the array's scale)."""
    assert a.shape == b.shape
    err = float(np.max(np.abs(a - b)))
    assert err <= rel * float(np.max(np.abs(b))), f"max error {err:.3e}"


def _scripted_run() -> tuple[list[object], float]:
    """USBL start, then 30 steps of AHRS + DVL + detections of each landmark in sight;
    the vehicle moves and turns, readings carry small noise (all pass the gates)."""
    rng = np.random.default_rng(4)
    p = np.array([10.0, 4.0, 3.0])
    lever = np.array(CFG.vehicle.dvl_position_m)
    C = np.diag([4e-4, 4e-4, 4e-4, 2e-4, 2e-4, 2e-4])
    t0 = 0.0
    msgs: list[object] = [
        AhrsMeasurement(t0, np.array([0.02, -0.01, 0.1]), np.zeros(3)),
        UsblMeasurement(t0, p.copy()),
    ]
    for k in range(1, 31):
        t = k * DT
        rpy = np.array([0.02 * math.sin(0.3 * k), -0.01, 0.1 + 0.02 * k])
        rates = np.array([0.006 * math.cos(0.3 * k), 0.0, 0.2])
        v = np.array([0.2, 0.03, -0.01])
        R = rpy_to_matrix(*rpy)
        p = p + R @ v * DT
        msgs.append(AhrsMeasurement(t, rpy, rates))
        v_dvl = v + np.cross(rates, lever) + rng.normal(0.0, 0.005, 3)
        msgs.append(DvlMeasurement(t, v_dvl, True, lever))
        for lid, (lp, lrpy, first) in LANDMARKS.items():
            if k < first:
                continue
            rel = R.T @ (lp - p) + rng.normal(0.0, 0.01, 3)
            rpy_b = matrix_to_rpy(R.T @ rpy_to_matrix(*lrpy)) + rng.normal(0.0, 0.005, 3)
            msgs.append(PanelDetection(t, lid, rel, rpy_b, C, 100, 0.5))
    return msgs, 30 * DT


def _textbook(msgs: list[object]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Dense EKF: x = F x, P = F P F' + G Q G'; Joseph (I-KH) P (I-KH)' + K R K' with the
    full H and inv(S); new landmark by the dense Jacobian of x -> [x, g(x, z)]."""
    q = np.array(EST.acceleration_noise_psd)
    qp = np.array(EST.position_noise_psd)
    Sa = np.diag(np.square(EST.ahrs_attitude_sigma_rad))
    x = P = None
    t_f = 0.0
    ids: list[str] = []
    att: tuple[np.ndarray, np.ndarray] | None = None
    for m in msgs:
        if isinstance(m, AhrsMeasurement):
            att = (m.rpy_rad, m.rates_rad_s)
            continue
        assert att is not None
        rpy, rates = att
        R = rpy_to_matrix(*rpy)
        if isinstance(m, UsblMeasurement):
            rng_m = np.linalg.norm(m.position_m - np.array(EST.usbl_transceiver_ned_m))
            var = EST.usbl_sigma_m**2 + (EST.usbl_range_fraction * rng_m) ** 2
            x = np.concatenate((m.position_m, np.zeros(3)))
            P = np.diag([var] * 3 + [EST.initial_velocity_sigma_m_s**2] * 3)
            t_f = m.stamp_s
            continue
        assert x is not None and P is not None
        n = x.size
        dt = m.stamp_s - t_f
        if dt > 0.0:  # eq. (3)-(5) on dense matrices
            F = np.eye(n)
            F[0:3, 3:6] = R * dt
            G = np.zeros((n, 3))
            G[0:3] = R * (0.5 * dt * dt)
            G[3:6] = np.eye(3) * dt
            Q = G @ np.diag(q / dt) @ G.T
            Q[0:3, 0:3] += np.diag(qp * dt)
            x = F @ x
            P = F @ P @ F.T + Q
            t_f = m.stamp_s
        if isinstance(m, DvlMeasurement):  # eq. (12)-(13)
            r = m.mount_m
            z = m.velocity_m_s - np.cross(rates, r)
            Rm = EST.dvl_sigma_m_s**2 * np.eye(3) + EST.ahrs_rate_sigma_rad_s**2 * (
                skew(r) @ skew(r).T
            )
            H = np.zeros((3, n))
            H[:, 3:6] = np.eye(3)
            y = z - H @ x
        else:
            assert isinstance(m, PanelDetection)
            if m.landmark_id not in ids:  # first sighting: compound pose and detection
                l, G_p, N, _ = em.landmark_from_detection(
                    x, R, rpy, m.position_body_m, m.rpy_body_rad, m.covariance, Sa
                )
                J = np.zeros((n + 6, n))
                J[:n] = np.eye(n)
                J[n:, 0:3] = G_p[:, 0:3]
                Nfull = np.zeros((n + 6, n + 6))
                Nfull[n:, n:] = N
                x = np.concatenate((x, l))
                P = J @ P @ J.T + Nfull
                ids.append(m.landmark_id)
                continue
            o = em.landmark_offset(ids.index(m.landmark_id))
            ob = em.landmark_observation(
                x,
                ids.index(m.landmark_id),
                R,
                rpy,
                m.position_body_m,
                m.rpy_body_rad,
                m.covariance,
                Sa,
            )
            H = np.zeros((6, n))  # eq. (15)
            H[0:3, 0:3] = -R.T
            H[0:3, o : o + 3] = R.T
            H[3:6, o + 3 : o + 6] = np.eye(3)
            np.testing.assert_allclose(H @ x, ob.h, atol=1e-12)
            y, Rm = ob.y, ob.R
        S = H @ P @ H.T + Rm
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ y
        IKH = np.eye(n) - K @ H
        P = IKH @ P @ IKH.T + K @ Rm @ K.T
        if isinstance(m, PanelDetection):
            em.wrap_landmark_angles(x)
    assert x is not None and P is not None
    return x, P, ids


def test_ekf_slam_equals_the_dense_textbook_ekf_with_new_and_reobserved_landmarks_to_1e_9() -> None:
    """30 steps, three landmarks (one first seen at step 15), every one re-observed: EkfSlam's
    state and covariance equal the dense textbook EKF to 1e-9 of their scale."""
    msgs, _ = _scripted_run()
    ekf = EkfSlam.from_config(CFG)
    outcomes = [ekf.process(m).outcome for m in msgs]
    assert outcomes.count(Outcome.LANDMARK_CREATED) == 3
    assert set(outcomes) <= {Outcome.APPLIED, Outcome.INITIALISED, Outcome.LANDMARK_CREATED}
    xb, Pb, ids = _textbook(msgs)
    assert ekf.landmark_ids == ids == ["panel", "buoy", "rock"]
    xa, Pa = ekf.state
    _close(xa, xb, 1e-9)
    _close(Pa, Pb, 1e-9)
    assert np.array_equal(Pa, Pa.T)


def test_in_place_prediction_and_update_equal_the_pure_functions_bit_for_bit() -> None:
    """predict_inplace / joseph_update_inplace give exactly predict / joseph_update."""
    rng = np.random.default_rng(12)
    n = 6 + 6 * 3
    L = rng.normal(0.0, 0.3, (n, n))
    P = L @ L.T + 0.05 * np.eye(n)
    x = rng.normal(0.0, 2.0, n)
    R = rpy_to_matrix(0.1, -0.05, 1.2)
    q, qp = np.array([0.05, 0.05, 0.05]), np.array([2e-4, 2e-4, 2e-4])
    xa, Pa = em.predict(x, P, R, 0.1, q, qp)
    xb, Pb = x.copy(), P.copy()
    em.predict_inplace(xb, Pb, R, 0.1, q, qp)
    assert np.array_equal(xa, xb) and np.array_equal(Pa, Pb)
    Sa = np.diag([1e-5, 1e-5, 2e-4])
    ob = em.landmark_observation(
        xa,
        2,
        R,
        np.array([0.1, -0.05, 1.2]),
        np.array([2.0, 0.1, 0.2]),
        np.array([0.01, 0.02, 0.3]),
        np.eye(6) * 1e-3,
        Sa,
    )
    inn = em.innovation(Pa, ob.y, ob.cols, ob.Hc, ob.R)
    xc, Pc, Kc = em.joseph_update(xa, Pa, inn, ob.cols, ob.Hc, ob.R)
    work = em.JosephWork()
    Kd = em.joseph_update_inplace(xb, Pb, inn, work)
    assert np.array_equal(xc, xb) and np.array_equal(Pc, Pb) and np.array_equal(Kc, Kd)


def test_inlined_landmark_noise_equals_compose_orientation_and_detection_noise_to_1e_12() -> None:
    """landmark_observation's R equals detection_noise of compose_orientation's Jacobians."""
    rng = np.random.default_rng(13)
    Sa = np.diag([2e-5, 3e-5, 4e-4])
    C = np.diag([4e-4, 5e-4, 6e-4, 3e-4, 2e-4, 1e-4])
    for _ in range(50):
        x = rng.normal(0.0, 2.0, 12)
        att = rng.uniform(-0.3, 0.3, 3)
        R = rpy_to_matrix(*att)
        rel, rpy_b = rng.normal(0.0, 2.0, 3), rng.uniform(-0.5, 0.5, 3)
        ob = em.landmark_observation(x, 0, R, att, rel, rpy_b, C, Sa)
        rpy_w, J_att, J_body, _ = em.compose_orientation(att, R, rpy_b)
        d = x[6:9] - x[0:3]
        G = -(R.T @ skew(d) @ em.euler_rate_matrix(att))
        N = em.detection_noise(J_body, C, G, J_att, Sa)
        _close(ob.R, N, 1e-12)
        np.testing.assert_allclose(ob.z[3:], rpy_w, atol=1e-15)
