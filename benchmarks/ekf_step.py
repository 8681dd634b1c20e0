"""EKF-SLAM step cost: predict + DVL update + one landmark update, vs filterpy's EKF class.

Prints one JSON object::

    {"landmarks": [1, 5, 20, 50],
     "step_us": [...],               # iauv_toolbox.estimation.ekf_math (block predict, sparse Joseph)
     "class_step_us": [...],         # EkfSlam.process(DVL) + process_detection (checks, gating, buffer)
     "filterpy_ekf_step_us": [...]}  # filterpy.kalman.ExtendedKalmanFilter, same work, dense matrices

Each figure is the best (min) over repeats of the mean time of one step [us]: on a shared
machine the minimum is the least disturbed estimate (as timeit does). The state holds
``n`` landmarks; each step observes one of them (the panel), as in the docking mission.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from iauv_toolbox.config import load_config
from iauv_toolbox.estimation import EkfSlam
from iauv_toolbox.estimation import ekf_math as em
from iauv_toolbox.geometry.rotations import matrix_to_rpy, rpy_to_matrix
from iauv_toolbox.interfaces import AhrsMeasurement, DvlMeasurement, PanelDetection, UsblMeasurement

LANDMARKS = [1, 5, 20, 50]
STEPS = 300
REPEATS = 5
DT = 0.1


def _state(n_lm: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = 6 + 6 * n_lm
    x = np.zeros(n)
    x[:3] = [10.0, 4.0, 3.0]
    for i in range(n_lm):
        o = em.landmark_offset(i)
        x[o : o + 3] = [13.0 + 0.1 * i, 4.0, 3.0]
    L = rng.normal(0.0, 0.01, (n, n))
    return x, L @ L.T + 1e-3 * np.eye(n)


def _readings(rng: np.random.Generator):
    att = np.array([0.01, -0.01, 0.05])
    R = rpy_to_matrix(*att)
    rates = np.array([0.0, 0.0, 0.02])
    lever = np.array([-0.35, 0.0, 0.42])
    v_dvl = np.array([0.2, 0.0, 0.0]) + rng.normal(0, 0.01, 3)
    rel = R.T @ (np.array([13.0, 4.0, 3.0]) - np.array([10.0, 4.0, 3.0]))
    rpy_b = matrix_to_rpy(R.T)
    C = np.diag([1e-4] * 3 + [3e-4] * 3)
    return att, R, rates, lever, v_dvl, rel, rpy_b, C


def time_functional(n_lm: int) -> float:
    cfg = load_config().estimation
    rng = np.random.default_rng(0)
    q = np.array(cfg.acceleration_noise_psd)
    qp = np.array(cfg.position_noise_psd)
    Sa = np.diag(np.square(cfg.ahrs_attitude_sigma_rad))
    att, R, rates, lever, v_dvl, rel, rpy_b, C = _readings(rng)
    out = []
    for _ in range(REPEATS):
        x, P = _state(n_lm, rng)
        t0 = time.perf_counter()
        for _ in range(STEPS):
            x, P = em.predict(x, P, R, DT, q, qp)  # eq. (3)-(5)
            z, Rv = em.dvl_measurement(v_dvl, rates, lever, 0.01, 0.01)  # eq. (12)
            inn = em.innovation(P, z - x[3:6], em.DVL_COLS, np.eye(3), Rv)
            x, P, _ = em.joseph_update(x, P, inn, em.DVL_COLS, np.eye(3), Rv)
            ob = em.landmark_observation(x, 0, R, att, rel, rpy_b, C, Sa)  # eq. (14)-(15)
            inn = em.innovation(P, ob.y, ob.cols, ob.Hc, ob.R)
            x, P, _ = em.joseph_update(x, P, inn, ob.cols, ob.Hc, ob.R)
            em.wrap_landmark_angles(x)
        out.append((time.perf_counter() - t0) / STEPS * 1e6)
    return min(out)


def time_filterpy(n_lm: int) -> float:
    cfg = load_config().estimation
    rng = np.random.default_rng(0)
    q = np.array(cfg.acceleration_noise_psd)
    qp = np.array(cfg.position_noise_psd)
    Sa = np.diag(np.square(cfg.ahrs_attitude_sigma_rad))
    att, R, rates, lever, v_dvl, rel, rpy_b, C = _readings(rng)
    out = []
    for _ in range(REPEATS):
        x, P = _state(n_lm, rng)
        n = x.size
        ekf = ExtendedKalmanFilter(dim_x=n, dim_z=6)
        ekf.x = x.reshape(n, 1).copy()
        ekf.P = P.copy()
        H_dvl = np.zeros((3, n))
        H_dvl[:, 3:6] = np.eye(3)

        def wrap_residual(a, b):
            y = a - b
            y[3:6] = (y[3:6] + math.pi) % (2 * math.pi) - math.pi
            return y

        t0 = time.perf_counter()
        for _ in range(STEPS):
            A6, W6 = em.cv_jacobians(R, DT)  # the same model, as dense n x n matrices
            F = np.eye(n)
            F[:6, :6] = A6
            W = np.zeros((n, 3))
            W[:6] = W6
            Q = W @ em.process_noise(q, DT) @ W.T
            Q[:3, :3] += np.diag(qp * DT)
            ekf.F, ekf.Q = F, Q
            ekf.predict()
            z, Rv = em.dvl_measurement(v_dvl, rates, lever, 0.01, 0.01)
            ekf.update(z.reshape(3, 1), lambda _x, H=H_dvl: H, lambda xx: xx[3:6], R=Rv)
            xf = ekf.x.ravel()
            ob = em.landmark_observation(xf, 0, R, att, rel, rpy_b, C, Sa)
            H = em.dense_H(ob.cols, ob.Hc, n)
            ekf.update(
                ob.z.reshape(6, 1),
                lambda _x, H=H: H,
                lambda xx, H=H: H @ xx,
                R=ob.R,
                residual=wrap_residual,
            )
        out.append((time.perf_counter() - t0) / STEPS * 1e6)
    return min(out)


def time_class(n_lm: int) -> float:
    cfg = load_config()
    out = []
    att = np.array([0.01, -0.01, 0.05])
    R = rpy_to_matrix(*att)
    lever = np.array(cfg.vehicle.dvl_position_m)
    C = np.diag([1e-4] * 3 + [3e-4] * 3)
    for _ in range(REPEATS):
        ekf = EkfSlam.from_config(cfg)
        ekf.process(AhrsMeasurement(0.0, att, np.zeros(3)))
        ekf.process(UsblMeasurement(0.0, np.array([10.0, 4.0, 3.0])))
        for i in range(n_lm):  # map the landmarks
            p = np.array([13.0 + 0.1 * i, 4.0, 3.0])
            rel = R.T @ (p - np.array([10.0, 4.0, 3.0]))
            ekf.process_detection(
                PanelDetection(0.0, f"lm{i}", rel, matrix_to_rpy(R.T), C, 100, 0.5)
            )
        rel = R.T @ (np.array([13.0, 4.0, 3.0]) - np.array([10.0, 4.0, 3.0]))
        rpy_b = matrix_to_rpy(R.T)
        msgs = []  # built outside the timed loop: their constructors' validation is not the EKF's
        for k in range(1, STEPS + 1):
            t_s = k * DT
            msgs.append(
                (
                    AhrsMeasurement(t_s, att, np.zeros(3)),
                    DvlMeasurement(t_s, np.zeros(3), True, lever),
                    PanelDetection(t_s, "lm0", rel, rpy_b, C, 100, 0.5),
                )
            )
        t0 = time.perf_counter()
        for a_m, d_m, det in msgs:
            ekf.process(a_m)
            ekf.process(d_m)
            ekf.process_detection(det)
        out.append((time.perf_counter() - t0) / STEPS * 1e6)
    return min(out)


def reference_matmul_us() -> float:
    """Time of one 6x6 numpy matmul [us]: a yardstick for how loaded the machine is
    (about 0.7 us on an idle core of this class)."""
    a = np.random.default_rng(0).random((6, 6))
    t0 = time.perf_counter()
    for _ in range(20000):
        a @ a
    return (time.perf_counter() - t0) / 20000 * 1e6


def main() -> None:
    res = {
        "reference_matmul_6x6_us": round(reference_matmul_us(), 2),
        "landmarks": LANDMARKS,
        "step_us": [round(time_functional(n), 1) for n in LANDMARKS],
        "class_step_us": [round(time_class(n), 1) for n in LANDMARKS],
        "filterpy_ekf_step_us": [round(time_filterpy(n), 1) for n in LANDMARKS],
        "steps": STEPS,
        "repeats": REPEATS,
        "note": "step = predict + DVL update + 1 landmark update; class_step adds the AHRS "
        "input, sanity checks, gating, replay buffer and snapshots",
    }
    print(json.dumps(res))


if __name__ == "__main__":
    main()
