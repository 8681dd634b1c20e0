"""The pure EKF-SLAM functions (paper eq. 1-15) against filterpy and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import predict as fp_predict
from filterpy.kalman import update as fp_update

from iauv_toolbox.estimation import ekf_math as em
from iauv_toolbox.geometry.rotations import matrix_to_rpy, rpy_to_matrix


def random_state(rng: np.random.Generator, n_lm: int) -> tuple[np.ndarray, np.ndarray]:
    n = 6 + 6 * n_lm
    x = rng.normal(0.0, 2.0, n)
    for i in range(n_lm):
        o = em.landmark_offset(i) + 3
        x[o : o + 3] = rng.uniform(-0.4, 0.4, 3)
    L = rng.normal(0.0, 0.3, (n, n))
    return x, L @ L.T + 0.05 * np.eye(n)


def random_attitude(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    rpy = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-3.0, 3.0)])
    return rpy, rpy_to_matrix(*rpy)


def dense_A(R: np.ndarray, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    A6, W6 = em.cv_jacobians(R, dt)
    A = np.eye(n)
    A[:6, :6] = A6
    W = np.zeros((n, 3))
    W[:6] = W6
    return A, W


@pytest.mark.parametrize("n_lm", [0, 1, 3])
def test_block_prediction_equals_filterpy_dense_predict_to_1e_12(n_lm: int) -> None:
    """eq. (3)-(5) on blocks equals filterpy.kalman.predict with the dense A and W Q W' (1e-12)."""
    rng = np.random.default_rng(n_lm)
    q = np.array([0.01, 0.02, 0.005])
    for _ in range(200):
        x, P = random_state(rng, n_lm)
        _, R = random_attitude(rng)
        dt = float(rng.uniform(0.01, 0.5))
        xa, Pa = em.predict(x, P, R, dt, q)
        A, W = dense_A(R, dt, x.size)
        xb, Pb = fp_predict(x, P, A, W @ em.process_noise(q, dt) @ W.T)
        np.testing.assert_allclose(xa, xb, atol=1e-12)
        np.testing.assert_allclose(Pa, Pb, atol=1e-12)


def test_process_noise_does_not_depend_on_the_prediction_rate_to_1e_12() -> None:
    """With sigma^2 = q / dt, one 1 s step adds the same velocity variance (q) as ten 0.1 s steps."""
    q = np.array([0.01, 0.01, 0.01])
    x = np.zeros(6)
    P = np.eye(6) * 1e-6
    R = np.eye(3)
    _, P1 = em.predict(x, P, R, 1.0, q)
    P10 = P
    for _ in range(10):
        _, P10 = em.predict(x, P10, R, 0.1, q)
    np.testing.assert_allclose(np.diag(P1)[3:], np.diag(P10)[3:], atol=1e-12)


def _fp_update(x, P, z, R, H):  # filterpy's functional update (Joseph form)
    return fp_update(x, P, z, R, H)


@pytest.mark.parametrize("kind", ["gps", "depth", "usbl", "dvl"])
def test_sparse_joseph_update_equals_filterpy_update_to_1e_10(kind: str) -> None:
    """Position (eq. 10-11) and velocity (eq. 12-13) updates equal filterpy.kalman.update (1e-10)."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        x, P = random_state(rng, 2)
        if kind == "dvl":
            cols, Hc = em.DVL_COLS, np.eye(3)
        else:
            cols, Hc = em.position_model(kind)
        m = Hc.shape[0]
        z = rng.normal(0.0, 1.0, m)
        L = rng.normal(0.0, 0.2, (m, m))
        R = L @ L.T + 0.01 * np.eye(m)
        inn = em.innovation(P, z - Hc @ x[cols], cols, Hc, R)
        xa, Pa, _ = em.joseph_update(x, P, inn, cols, Hc, R)
        xb, Pb = _fp_update(x, P, z, R, em.dense_H(cols, Hc, x.size))
        np.testing.assert_allclose(xa, xb, atol=1e-10)
        np.testing.assert_allclose(Pa, Pb, atol=1e-10)


def test_landmark_update_equals_filterpy_update_with_eq15_H_to_1e_10() -> None:
    """The landmark update (eq. 14-15, H = [[-R', 0, R', 0], [0, 0, 0, I]]) equals filterpy (1e-10)."""
    rng = np.random.default_rng(11)
    Sa = np.diag([1e-5, 1e-5, 4e-4])
    for _ in range(200):
        x, P = random_state(rng, 3)
        slot = int(rng.integers(0, 3))
        att, R = random_attitude(rng)
        o = em.landmark_offset(slot)
        rel = R.T @ (x[o : o + 3] - x[:3]) + rng.normal(0.0, 0.05, 3)
        rpy_b = matrix_to_rpy(R.T @ rpy_to_matrix(*x[o + 3 : o + 6])) + rng.normal(0.0, 0.02, 3)
        C = np.diag([1e-3] * 3 + [3e-4] * 3)
        ob = em.landmark_observation(x, slot, R, att, rel, rpy_b, C, Sa)
        H = em.dense_H(ob.cols, ob.Hc, x.size)
        np.testing.assert_allclose(H @ x, ob.h, atol=1e-12)  # linear in x for a given attitude
        inn = em.innovation(P, ob.y, ob.cols, ob.Hc, ob.R)
        xa, Pa, _ = em.joseph_update(x, P, inn, ob.cols, ob.Hc, ob.R)
        xb, Pb = _fp_update(x, P, ob.h + ob.y, ob.R, H)
        np.testing.assert_allclose(xa, xb, atol=1e-10)
        np.testing.assert_allclose(Pa, Pb, atol=1e-10)


def test_orientation_innovation_is_wrapped_across_pi_to_1e_9() -> None:
    """A landmark at yaw +179 deg seen at -179 deg gives a +2 deg innovation, not -358 (1e-9 rad)."""
    x = np.zeros(12)
    x[6:9] = [3.0, 0.0, 0.0]
    x[11] = math.radians(179.0)
    att = np.zeros(3)
    ob = em.landmark_observation(
        x,
        0,
        np.eye(3),
        att,
        np.array([3.0, 0.0, 0.0]),
        np.array([0.0, 0.0, math.radians(-179.0)]),
        np.eye(6) * 1e-4,
        np.eye(3) * 1e-6,
    )
    assert ob.y[5] == pytest.approx(math.radians(2.0), abs=1e-9)


def _num_jac(f, a: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(a.size):
        e = np.zeros(a.size)
        e[i] = h
        cols.append((f(a + e) - f(a - e)) / (2 * h))
    return np.stack(cols, axis=1)


def test_orientation_composition_jacobians_match_finite_differences_to_1e_6() -> None:
    """d rpy(R(att) R(rpy_b)) / d att and / d rpy_b match central differences (1e-6)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        att, R = random_attitude(rng)
        rpy_b = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-1, 1)])
        _, J_att, J_body, _ = em.compose_orientation(att, R, rpy_b)

        def f_att(a, rpy_b=rpy_b):
            return matrix_to_rpy(rpy_to_matrix(*a) @ rpy_to_matrix(*rpy_b))

        def f_body(b, R=R):
            return matrix_to_rpy(R @ rpy_to_matrix(*b))

        np.testing.assert_allclose(J_att, _num_jac(f_att, att), atol=1e-6)
        np.testing.assert_allclose(J_body, _num_jac(f_body, rpy_b), atol=1e-6)


def test_landmark_measurement_noise_is_the_linearised_attitude_and_detector_noise_to_1e_6() -> None:
    """R of eq. (14) = J blkdiag(C_det, Sigma_att) J' with J the numerical Jacobian of the
    innovation w.r.t. [detection position, detection rpy, AHRS attitude] (1e-6 relative)."""
    rng = np.random.default_rng(5)
    x, _ = random_state(rng, 1)
    att, R = random_attitude(rng)
    rel = np.array([2.5, 0.3, -0.2])
    rpy_b = np.array([0.05, -0.02, 0.3])
    C = np.diag([4e-4, 5e-4, 6e-4, 3e-4, 2e-4, 1e-4])
    Sa = np.diag([2e-5, 3e-5, 4e-4])

    def innov(e: np.ndarray) -> np.ndarray:
        a = att + e[6:9]
        ob = em.landmark_observation(
            x, 0, rpy_to_matrix(*a), a, rel + e[0:3], rpy_b + e[3:6], C, Sa
        )
        return ob.y

    J = _num_jac(innov, np.zeros(9))
    N = np.zeros((9, 9))
    N[:6, :6] = C
    N[6:, 6:] = Sa
    ob = em.landmark_observation(x, 0, R, att, rel, rpy_b, C, Sa)
    np.testing.assert_allclose(ob.R, J @ N @ J.T, rtol=1e-6, atol=1e-12)


def test_new_landmark_covariance_is_the_linearised_compounding_to_1e_6() -> None:
    """Augmented P = J [P 0; 0 N] J' with J the numerical Jacobian of x -> [x, g(x, z)]
    (cross-covariance to vehicle and landmarks included), 1e-6."""
    rng = np.random.default_rng(9)
    x, P = random_state(rng, 1)
    att, R = random_attitude(rng)
    rel = np.array([3.0, -0.4, 0.3])
    rpy_b = np.array([0.02, 0.01, -0.2])
    C = np.diag([4e-4, 5e-4, 6e-4, 3e-4, 2e-4, 1e-4])
    Sa = np.diag([2e-5, 3e-5, 4e-4])
    l, G_p, N, _ = em.landmark_from_detection(x, R, att, rel, rpy_b, C, Sa)
    x2, P2 = em.augment(x, P, l, G_p, N)

    def g_state(xx: np.ndarray) -> np.ndarray:
        return em.landmark_from_detection(xx, R, att, rel, rpy_b, C, Sa)[0]

    def g_noise(e: np.ndarray) -> np.ndarray:
        a = att + e[6:9]
        return em.landmark_from_detection(
            x, rpy_to_matrix(*a), a, rel + e[0:3], rpy_b + e[3:6], C, Sa
        )[0]

    Jx = _num_jac(g_state, x)
    Jn = _num_jac(g_noise, np.zeros(9))
    Nn = np.zeros((9, 9))
    Nn[:6, :6] = C
    Nn[6:, 6:] = Sa
    np.testing.assert_allclose(x2[-6:], l)
    np.testing.assert_allclose(P2[-6:, :-6], Jx @ P, atol=1e-6)
    np.testing.assert_allclose(P2[-6:, -6:], Jx @ P @ Jx.T + Jn @ Nn @ Jn.T, atol=1e-6)


def test_covariance_stays_symmetric_positive_definite_over_5000_steps() -> None:
    """Random predict/update sequences keep P exactly symmetric with min eigenvalue > 0."""
    rng = np.random.default_rng(2)
    x, P = random_state(rng, 1)
    q = np.array([0.01, 0.01, 0.01])
    Sa = np.diag([1e-5, 1e-5, 4e-4])
    for k in range(5000):
        att, R = random_attitude(rng)
        x, P = em.predict(x, P, R, 0.05, q)
        if k % 3 == 0:
            z, Rv = em.dvl_measurement(
                rng.normal(0, 0.3, 3), rng.normal(0, 0.1, 3), np.array([-0.35, 0, 0.42]), 0.01, 0.01
            )
            inn = em.innovation(P, z - x[3:6], em.DVL_COLS, np.eye(3), Rv)
            x, P, _ = em.joseph_update(x, P, inn, em.DVL_COLS, np.eye(3), Rv)
        if k % 5 == 0:
            rel = R.T @ (x[6:9] - x[:3]) + rng.normal(0, 0.01, 3)
            rpy_b = matrix_to_rpy(R.T @ rpy_to_matrix(*x[9:12]))
            ob = em.landmark_observation(x, 0, R, att, rel, rpy_b, np.eye(6) * 1e-6, Sa)
            inn = em.innovation(P, ob.y, ob.cols, ob.Hc, ob.R)
            x, P, _ = em.joseph_update(x, P, inn, ob.cols, ob.Hc, ob.R)
            em.wrap_landmark_angles(x)
        assert np.array_equal(P, P.T)
    assert np.min(np.linalg.eigvalsh(P)) > 0.0


def test_dvl_lever_arm_correction_recovers_the_centre_velocity_to_1e_12() -> None:
    """v_centre = v_dvl - omega x r undoes the mount's rotational velocity (1e-12 m/s)."""
    v = np.array([0.3, -0.1, 0.05])
    w = np.array([0.02, -0.03, 0.25])
    r = np.array([-0.35, 0.0, 0.42])
    z, R = em.dvl_measurement(v + np.cross(w, r), w, r, 0.01, 0.01)
    np.testing.assert_allclose(z, v, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(R) >= 1e-4 - 1e-12)
