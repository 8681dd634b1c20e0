"""EKF-SLAM step cost: predict + DVL update + one landmark update, vs filterpy's EKF class.

Prints one JSON object::

    {"landmarks": [1, 5, 20, 50],
     "step_us": [...],               # iauv_toolbox.estimation.ekf_math (block predict, sparse Joseph)
     "class_step_us": [...],         # EkfSlam.process(AHRS, DVL) + process_detection (checks,
                                     # gating, buffer), numba kernels (EkfSlam's default)
     "class_numpy_step_us": [...],   # the same with EkfSlam(..., compiled=False): numpy only
     "filterpy_ekf_step_us": [...],  # filterpy.kalman.ExtendedKalmanFilter, same work, dense
     "kernel_compile_s": ..., "kernel_cached_start_s": ..., "numpy_start_s": ...,
     "numba_import_s": ...}

The filterpy peer does the same math the plain way: its models are ekf_math's numpy reference
functions (``cv_jacobians``, ``process_noise``, ``dvl_measurement``, ``landmark_observation``,
``dense_H``), never the compiled kernels. ``kernel_compile_s``: a fresh process building an
EkfSlam and running its first predict + DVL + landmark step with an empty numba cache (so
compiling every kernel), ``kernel_cached_start_s`` the same with the cache filled by that run, ``numpy_start_s`` the
same with ``compiled=False`` (no numba),
``numba_import_s`` importing numba alone (each a fresh interpreter; includes the imports).

Each figure is the best (min) over repeats of the mean time of one step [us]: on a shared
machine the minimum is the least disturbed estimate (as timeit does). The three variants run
in turn within each repeat (functional, class, filterpy, functional, ...), so a burst of load
from other processes hits all of them alike. The state holds ``n`` landmarks; each step
observes one of them (the panel), as in the docking mission. Run pinned to one core:
``OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/ekf_step.py``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.estimation import EkfSlam
from iauv_toolbox.estimation import ekf_math as em
from iauv_toolbox.geometry.rotations import matrix_to_rpy, rpy_to_matrix
from iauv_toolbox.interfaces import AhrsMeasurement, DvlMeasurement, PanelDetection, UsblMeasurement

LANDMARKS = [1, 5, 20, 50]
STEPS = 300
REPEATS = 7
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


def time_functional(n_lm: int, root: Config, seed: int) -> float:
    """Mean time of one step of the pure functions [us] (one repeat)."""
    cfg = root.estimation
    rng = np.random.default_rng(seed)
    q = np.array(cfg.acceleration_noise_psd)
    qp = np.array(cfg.position_noise_psd)
    Sa = np.diag(np.square(cfg.ahrs_attitude_sigma_rad))
    att, R, rates, lever, v_dvl, rel, rpy_b, C = _readings(rng)
    x, P = _state(n_lm, rng)
    t0 = time.perf_counter()
    for _ in range(STEPS):
        x, P = em.predict(x, P, R, DT, q, qp)  # eq. (3)-(5)
        z, Rv = em.dvl_measurement(v_dvl, rates, lever, 0.01, 0.01)  # eq. (12)
        # eq. (13): H = [0 I 0] is a selection (Hc None), as EkfSlam applies it
        inn = em.innovation(P, z - x[3:6], em.DVL_COLS, None, Rv)
        x, P, _ = em.joseph_update(x, P, inn, em.DVL_COLS, None, Rv)
        ob = em.landmark_observation(x, 0, R, att, rel, rpy_b, C, Sa)  # eq. (14)-(15)
        inn = em.innovation(P, ob.y, ob.cols, ob.Hc, ob.R)
        x, P, _ = em.joseph_update(x, P, inn, ob.cols, ob.Hc, ob.R)
        em.wrap_landmark_angles(x)
    return (time.perf_counter() - t0) / STEPS * 1e6


def time_filterpy(n_lm: int, root: Config, seed: int) -> float:
    """Mean time of one step of filterpy's ExtendedKalmanFilter [us] (one repeat)."""
    cfg = root.estimation
    rng = np.random.default_rng(seed)
    q = np.array(cfg.acceleration_noise_psd)
    qp = np.array(cfg.position_noise_psd)
    Sa = np.diag(np.square(cfg.ahrs_attitude_sigma_rad))
    att, R, rates, lever, v_dvl, rel, rpy_b, C = _readings(rng)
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
    return (time.perf_counter() - t0) / STEPS * 1e6


def time_class(n_lm: int, cfg: Config, seed: int, compiled: bool = True) -> float:
    """Mean time of one step of the EkfSlam class [us] (one repeat)."""
    att = np.array([0.01, -0.01, 0.05])
    R = rpy_to_matrix(*att)
    lever = np.array(cfg.vehicle.dvl_position_m)
    C = np.diag([1e-4] * 3 + [3e-4] * 3)
    ekf = EkfSlam(cfg.estimation, cfg.vehicle, cfg.tank, compiled=compiled)
    ekf.process(AhrsMeasurement(0.0, att, np.zeros(3)))
    ekf.process(UsblMeasurement(0.0, np.array([10.0, 4.0, 3.0])))
    for i in range(n_lm):  # map the landmarks
        p = np.array([13.0 + 0.1 * i, 4.0, 3.0])
        rel = R.T @ (p - np.array([10.0, 4.0, 3.0]))
        ekf.process_detection(PanelDetection(0.0, f"lm{i}", rel, matrix_to_rpy(R.T), C, 100, 0.5))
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
    return (time.perf_counter() - t0) / STEPS * 1e6


def reference_matmul_us() -> float:
    """Time of one 6x6 numpy matmul [us]: a yardstick for how loaded the machine is
    (about 0.7 us on an idle core of this class)."""
    a = np.random.default_rng(0).random((6, 6))
    t0 = time.perf_counter()
    for _ in range(20000):
        a @ a
    return (time.perf_counter() - t0) / 20000 * 1e6


def best_of_interleaved(n_lm: int, cfg: Config) -> tuple[float, float, float, float]:
    """Min over ``REPEATS`` of (functional, class, class numpy-only, filterpy), run in turn [us]."""
    runs = [
        (
            time_functional(n_lm, cfg, k),
            time_class(n_lm, cfg, k),
            time_class(n_lm, cfg, k, compiled=False),
            time_filterpy(n_lm, cfg, k),
        )
        for k in range(REPEATS)
    ]
    f, c, cn, p = zip(*runs, strict=True)
    return min(f), min(c), min(cn), min(p)


_FIRST_STEP = """
import sys
import time
t0 = time.perf_counter()
import numpy as np
from iauv_toolbox.config import load_config
from iauv_toolbox.estimation import EkfSlam
from iauv_toolbox.interfaces import AhrsMeasurement, DvlMeasurement, PanelDetection, UsblMeasurement
cfg = load_config()
e = EkfSlam(cfg.estimation, cfg.vehicle, cfg.tank, compiled=sys.argv[1] == "1")
C = np.diag([1e-4] * 3 + [3e-4] * 3)
for t in (0.0, 0.1, 0.2):
    e.process(AhrsMeasurement(t, np.zeros(3), np.zeros(3)))
    if t == 0.0:
        e.process(UsblMeasurement(t, np.array([10.0, 4.0, 3.0])))
    e.process(DvlMeasurement(t, np.zeros(3), True, np.array(cfg.vehicle.dvl_position_m)))
    e.process_detection(PanelDetection(t, "p", np.array([3.0, 0, 0]), np.zeros(3), C, 100, 0.5))
assert e.compiled == (sys.argv[1] == "1") and e.stats["landmark"].applied == 2
print(time.perf_counter() - t0)
"""


def start_costs() -> dict[str, float]:
    """First-step cost of a fresh process with an empty and with a filled numba cache, and the
    numba import alone [s] (see the module docstring)."""
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for key, flag in (
            ("kernel_compile_s", "1"),
            ("kernel_cached_start_s", "1"),
            ("numpy_start_s", "0"),
        ):
            run = subprocess.run(
                [sys.executable, "-c", _FIRST_STEP, flag],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            out[key] = round(float(run.stdout.split()[-1]), 2)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import numba"], check=True)
    t1 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    out["numba_import_s"] = round((t1 - t0) - (time.perf_counter() - t1), 2)
    return out


def main() -> None:
    cfg = load_config()
    ref = reference_matmul_us()
    best = [best_of_interleaved(n, cfg) for n in LANDMARKS]
    res = {
        "reference_matmul_6x6_us": round(ref, 2),
        "landmarks": LANDMARKS,
        "step_us": [round(b[0], 1) for b in best],
        "class_step_us": [round(b[1], 1) for b in best],
        "class_numpy_step_us": [round(b[2], 1) for b in best],
        "filterpy_ekf_step_us": [round(b[3], 1) for b in best],
        **start_costs(),
        "steps": STEPS,
        "repeats": REPEATS,
        "note": "step = predict + DVL update + 1 landmark update; class_step adds the AHRS "
        "input, sanity checks, gating, replay buffer and snapshots (numba kernels; "
        "class_numpy: the numpy reference path); the filterpy peer uses ekf_math's numpy "
        "reference models",
    }
    print(json.dumps(res))


if __name__ == "__main__":
    main()
