"""Compiled fast path of the EKF-SLAM step (numba), with the plain-Python kernels it compiles.

Usage
-----
::

    from iauv_toolbox.estimation import ekf_kernels as ek
    k = ek.load()                    # the numba-compiled kernels, or None without numba
    k.predict(x, P, R_wb, dt, q, qp)                              # in place, as em.predict_inplace
    status, d2 = k.dvl_update(x, P, v, omega, lever, sv, sw, gate)
    status, d2 = k.landmark_update(x, P, o, R_wb, rpy, p_b, rpy_b, C, Sigma_att, gate)

Behaviour
---------
- The same models as :mod:`iauv_toolbox.estimation.ekf_math` (which stays the reference: the
  tests check these kernels against it to 1e-9 relative), fused into one call per update so
  that a step costs a few compiled calls instead of some hundred numpy calls of ~1 us each.
  ``fastmath`` is off: the IEEE arithmetic is kept; only the summation order differs.
- Updates are the Joseph form as ``P + K C' + C K'`` (``C = K S / 2 - P H'``), summed so that
  ``P`` stays exactly symmetric.
- Status: ``1`` applied (``x``, ``P`` updated in place), ``0`` outside the gate, ``-1`` the
  innovation covariance is not positive definite. For ``0`` and ``-1`` nothing was changed and
  the caller takes the reference path (messages, lock-out recovery, the ``inv`` fallback).
- The gate test is :func:`~iauv_toolbox.estimation.gating.passes_gate` (a gate <= 0 disables).
- Compiled on the first :func:`load` in a process (EkfSlam calls it when built; the cost is
  ``kernel_compile_s`` of ``benchmarks/ekf_step.py`` with an empty cache), cached on disk by
  numba (``cache=True``): later processes load them (``kernel_cached_start_s``). numba itself
  is imported only when this module is.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

try:
    import numba as _numba
except ImportError:  # the numpy reference path is used instead
    _numba = None  # type: ignore[assignment]

COMPILED = _numba is not None
"""True if numba is installed: the kernels below are numba dispatchers (``.py_func`` is the
plain-Python function); without numba they are the plain functions and :func:`load` is None."""


def _identity(f: Any) -> Any:
    return f


_jit: Any = _numba.njit(cache=True, fastmath=False, nogil=True) if _numba is not None else _identity

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@_jit
def predict(
    x: FloatArray,
    P: FloatArray,
    R_wb: FloatArray,
    dt: float,
    q_psd: FloatArray,
    position_psd: FloatArray,
) -> None:
    """:func:`~iauv_toolbox.estimation.ekf_math.predict_inplace` (eq. 2-5) in one call."""
    if dt <= 0.0:
        return
    n = x.shape[0]
    Rdt = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Rdt[i, j] = R_wb[i, j] * dt
    # eq. (3): p += R v t
    v0, v1, v2 = x[3], x[4], x[5]
    for i in range(3):
        x[i] += Rdt[i, 0] * v0 + Rdt[i, 1] * v1 + Rdt[i, 2] * v2
    # top = A P[:6, :6], A = [[I, R t], [0, I]]
    T = np.empty((6, 6))
    for i in range(3):
        for j in range(6):
            T[i, j] = P[i, j] + (Rdt[i, 0] * P[3, j] + Rdt[i, 1] * P[4, j] + Rdt[i, 2] * P[5, j])
    for i in range(3, 6):
        for j in range(6):
            T[i, j] = P[i, j]
    # W = [R t^2 / 2; I t], Q = diag(q / t): Pvv = top A' + W Q W'
    W = np.zeros((6, 3))
    for i in range(3):
        for k in range(3):
            W[i, k] = Rdt[i, k] * (0.5 * dt)
        W[3 + i, i] = dt
    Pvv = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            s = T[i, j]
            if j < 3:
                s += T[i, 3] * Rdt[j, 0] + T[i, 4] * Rdt[j, 1] + T[i, 5] * Rdt[j, 2]
            wq = 0.0
            for k in range(3):
                wq += W[i, k] * (q_psd[k] / dt) * W[j, k]
            Pvv[i, j] = s + wq
    for i in range(3):
        Pvv[i, i] += position_psd[i] * dt
    for i in range(6):
        for j in range(6):
            P[i, j] = 0.5 * (Pvv[i, j] + Pvv[j, i])
    # vehicle-landmark blocks: rows 3-5 of A P are P's own; rows 0-2 gain R t P[3:6, :]
    for j in range(6, n):
        p3, p4, p5 = P[3, j], P[4, j], P[5, j]
        for i in range(3):
            v = P[i, j] + (Rdt[i, 0] * p3 + Rdt[i, 1] * p4 + Rdt[i, 2] * p5)
            P[i, j] = v
            P[j, i] = v


@_jit
def _spd_inverse(S: FloatArray, S_inv: FloatArray) -> bool:
    """``S_inv`` = S^-1 by Cholesky (S's lower triangle); False if S is not positive definite."""
    m = S.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        d = S[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0 or not math.isfinite(d):
            return False
        ljj = math.sqrt(d)
        L[j, j] = ljj
        for i in range(j + 1, m):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / ljj
    Li = np.zeros((m, m))  # L^-1, lower triangular
    for j in range(m):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, m):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    for i in range(m):  # S^-1 = L^-T L^-1, exactly symmetric
        for j in range(i, m):
            s = 0.0
            for k in range(j, m):
                s += Li[k, i] * Li[k, j]
            S_inv[i, j] = s
            S_inv[j, i] = s
    return True


@_jit
def _gate_and_update(
    x: FloatArray, P: FloatArray, PHt: FloatArray, S: FloatArray, y: FloatArray, gate: float
) -> tuple[int, float]:
    """Gate ``y`` on ``S`` and, if it passes, apply the Joseph update with gain P H' S^-1."""
    n, m = PHt.shape
    S_inv = np.empty((m, m))
    if not _spd_inverse(S, S_inv):
        return -1, math.nan
    d2 = 0.0
    for i in range(m):
        s = 0.0
        for j in range(m):
            s += y[j] * S_inv[j, i]
        d2 += s * y[i]
    if not (gate <= 0.0 or (math.isfinite(d2) and d2 <= gate)):
        return 0, d2
    # K = P H' S^-1 (eq. 7), C = K S / 2 - P H'; stored transposed (m, n) for the row loops
    KT = np.empty((m, n))
    CT = np.empty((m, n))
    KS = np.empty(m)
    for i in range(n):
        for a in range(m):
            s = 0.0
            for b in range(m):
                s += PHt[i, b] * S_inv[b, a]
            KT[a, i] = s
        dx = 0.0
        for a in range(m):
            s = 0.0
            for b in range(m):
                s += KT[b, i] * S[b, a]
            KS[a] = s
            dx += KT[a, i] * y[a]
        for a in range(m):
            CT[a, i] = KS[a] * 0.5 - PHt[i, a]
        x[i] += dx  # eq. (8)
    # eq. (9), Joseph form: P += K C' + C K', row by row (contiguous, vectorisable). Entry
    # (i, j) sums the terms K_ia C_ja + C_ia K_ja over a in the same order as entry (j, i) sums
    # their mirror images, which are the same two products added the other way round: P stays
    # exactly symmetric (no fused multiply-add: fastmath is off).
    acc = np.empty(n)
    for i in range(n):
        ka = KT[0, i]
        ca = CT[0, i]
        for j in range(n):
            acc[j] = ka * CT[0, j] + ca * KT[0, j]
        for a in range(1, m):
            ka = KT[a, i]
            ca = CT[a, i]
            for j in range(n):
                acc[j] += ka * CT[a, j] + ca * KT[a, j]
        for j in range(n):
            P[i, j] += acc[j]
    return 1, d2


@_jit
def selection_update(
    x: FloatArray, P: FloatArray, c0: int, z: FloatArray, R: FloatArray, gate: float
) -> tuple[int, float]:
    """Update with ``H`` selecting the states ``c0 .. c0 + m`` (GPS, depth, USBL, DVL; eq.
    10-13): ``y = z - x[c0:c0+m]``, ``S = P[c0:, c0:] + R``. Returns ``(status, d2)``."""
    n = x.shape[0]
    m = z.shape[0]
    y = np.empty(m)
    PHt = np.empty((n, m))
    S = np.empty((m, m))
    for a in range(m):
        y[a] = z[a] - x[c0 + a]
    for i in range(n):
        for a in range(m):
            PHt[i, a] = P[i, c0 + a]
    for a in range(m):
        for b in range(m):
            S[a, b] = PHt[c0 + a, b] + R[a, b]
    return _gate_and_update(x, P, PHt, S, y, gate)


@_jit
def dvl_update(
    x: FloatArray,
    P: FloatArray,
    v_dvl: FloatArray,
    omega: FloatArray,
    lever: FloatArray,
    sigma_v: float,
    sigma_omega: float,
    gate: float,
) -> tuple[int, float]:
    """:func:`~iauv_toolbox.estimation.ekf_math.dvl_measurement` (eq. 12) and the selection
    update of the body velocity (eq. 13). Returns ``(status, d2)``."""
    w0, w1, w2 = omega[0], omega[1], omega[2]
    r0, r1, r2 = lever[0], lever[1], lever[2]
    z = np.empty(3)
    z[0] = v_dvl[0] - (w1 * r2 - w2 * r1)
    z[1] = v_dvl[1] - (w2 * r0 - w0 * r2)
    z[2] = v_dvl[2] - (w0 * r1 - w1 * r0)
    sw2 = sigma_omega * sigma_omega
    d = sigma_v * sigma_v + sw2 * (r0 * r0 + r1 * r1 + r2 * r2)
    r = np.empty(3)
    r[0], r[1], r[2] = r0, r1, r2
    R = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            R[a, b] = -(sw2 * (r[a] * r[b]))
        R[a, a] = d - sw2 * (r[a] * r[a])
    return selection_update(x, P, 3, z, R, gate)


@_jit
def _rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    M = np.empty((3, 3))
    M[0, 0], M[0, 1], M[0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    M[1, 0], M[1, 1], M[1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    M[2, 0], M[2, 1], M[2, 2] = -sp, cp * sr, cp * cr
    return M


@_jit
def _euler_rate(pitch: float, yaw: float) -> FloatArray:
    cps, sps = math.cos(yaw), math.sin(yaw)
    cth, sth = math.cos(pitch), math.sin(pitch)
    E = np.zeros((3, 3))
    E[0, 0], E[0, 1] = cps * cth, -sps
    E[1, 0], E[1, 1] = sps * cth, cps
    E[2, 0], E[2, 2] = -sth, 1.0
    return E


@_jit
def _euler_rate_inv(pitch: float, yaw: float) -> FloatArray:
    cps, sps = math.cos(yaw), math.sin(yaw)
    cth, tth = math.cos(pitch), math.tan(pitch)
    E = np.zeros((3, 3))
    E[0, 0], E[0, 1] = cps / cth, sps / cth
    E[1, 0], E[1, 1] = -sps, cps
    E[2, 0], E[2, 1], E[2, 2] = cps * tth, sps * tth, 1.0
    return E


@_jit
def _mat3(A: FloatArray, B: FloatArray) -> FloatArray:
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return C


@_jit
def landmark_update(
    x: FloatArray,
    P: FloatArray,
    o: int,
    R_wb: FloatArray,
    att_rpy: FloatArray,
    position_body: FloatArray,
    rpy_body: FloatArray,
    C_det: FloatArray,
    Sigma_att: FloatArray,
    gate: float,
) -> tuple[int, float]:
    """:func:`~iauv_toolbox.estimation.ekf_math.landmark_observation` (eq. 14-15) of the
    landmark at state offset ``o``, its update, and every landmark's orientation wrapped to
    +-pi afterwards. Returns ``(status, d2)``."""
    n = x.shape[0]
    d = np.empty(3)
    for i in range(3):
        d[i] = x[o + i] - x[i]
    # world orientation of the detection and its Jacobians (compose_orientation)
    Rw = _mat3(R_wb, _rpy_matrix(rpy_body[0], rpy_body[1], rpy_body[2]))
    pitch_w = -math.asin(max(-1.0, min(1.0, Rw[2, 0])))
    roll_w = math.atan2(Rw[2, 1], Rw[2, 2])
    yaw_w = math.atan2(Rw[1, 0], Rw[0, 0])
    E_att = _euler_rate(att_rpy[1], att_rpy[2])
    Ew_inv = _euler_rate_inv(pitch_w, yaw_w)
    J_body = _mat3(_mat3(Ew_inv, R_wb), _euler_rate(rpy_body[1], rpy_body[2]))
    J_att = _mat3(Ew_inv, E_att)
    Rt = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Rt[i, j] = R_wb[j, i]
    msd = np.zeros((3, 3))  # [-d]x
    msd[0, 1], msd[0, 2] = d[2], -d[1]
    msd[1, 0], msd[1, 2] = -d[2], d[0]
    msd[2, 0], msd[2, 1] = d[1], -d[0]
    G = _mat3(_mat3(Rt, msd), E_att)  # d (R' d) / d att
    # noise map U = [[I, 0, G], [0, J_body, J_att]]; R = U blkdiag(C_det, Sigma_att) U'
    U = np.zeros((6, 9))
    for i in range(3):
        U[i, i] = 1.0
        for j in range(3):
            U[i, 6 + j] = G[i, j]
            U[3 + i, 3 + j] = J_body[i, j]
            U[3 + i, 6 + j] = J_att[i, j]
    UN = np.zeros((6, 9))
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += U[i, k] * C_det[k, j]
            UN[i, j] = s
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += U[i, 6 + k] * Sigma_att[k, j]
            UN[i, 6 + j] = s
    S = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(9):
                s += UN[i, k] * U[j, k]
            S[i, j] = s  # R of the detection; H P H' is added below
    # innovation y = z - h(x), h = [R' d, l_rpy]; orientation wrapped to +-pi
    y = np.empty(6)
    for i in range(3):
        y[i] = position_body[i] - (Rt[i, 0] * d[0] + Rt[i, 1] * d[1] + Rt[i, 2] * d[2])
    y[3] = roll_w - x[o + 3]
    y[4] = pitch_w - x[o + 4]
    y[5] = yaw_w - x[o + 5]
    for i in range(3, 6):
        y[i] = (y[i] + _PI) % _TWO_PI - _PI
    # P H' with H = [[-R', R', 0], [0, 0, I]] on [p, l_p, l_rpy] (eq. 15)
    PHt = np.empty((n, 6))
    for i in range(n):
        e0 = P[i, o] - P[i, 0]
        e1 = P[i, o + 1] - P[i, 1]
        e2 = P[i, o + 2] - P[i, 2]
        for a in range(3):
            PHt[i, a] = Rt[a, 0] * e0 + Rt[a, 1] * e1 + Rt[a, 2] * e2
            PHt[i, 3 + a] = P[i, o + 3 + a]
    for b in range(6):
        e0 = PHt[o, b] - PHt[0, b]
        e1 = PHt[o + 1, b] - PHt[1, b]
        e2 = PHt[o + 2, b] - PHt[2, b]
        for a in range(3):
            S[a, b] += Rt[a, 0] * e0 + Rt[a, 1] * e1 + Rt[a, 2] * e2
            S[3 + a, b] += PHt[o + 3 + a, b]
    status, d2 = _gate_and_update(x, P, PHt, S, y, gate)
    if status == 1:
        for k in range(6, n, 6):  # wrap_landmark_angles
            for i in range(k + 3, k + 6):
                x[i] = (x[i] + _PI) % _TWO_PI - _PI
    return status, d2


class Kernels(NamedTuple):
    """The compiled kernels (see the module docstring for their signatures)."""

    predict: Any
    selection_update: Any
    dvl_update: Any
    landmark_update: Any


_warm: list[Kernels] = []


def load() -> Kernels | None:
    """The numba-compiled kernels, or None if numba is not installed (the caller then takes the
    numpy reference path).

    The first call in a process compiles them (or loads them from numba's disk cache) by running
    each once on a small problem, so that the cost is paid here, when a filter is built, and not
    in the first control tick.
    """
    if not COMPILED:
        return None
    if not _warm:
        k = Kernels(predict, selection_update, dvl_update, landmark_update)
        _warm_up(k)
        _warm.append(k)
    return _warm[0]


def _warm_up(k: Kernels) -> None:
    """One call of each kernel with the argument types EkfSlam passes (float64 C arrays, int
    offsets, float scalars): numba compiles one specialisation per type signature."""
    x = np.zeros(12)
    P = np.eye(12)
    I3 = np.eye(3)
    v = np.zeros(3)
    k.predict(x, P, I3, 0.1, np.ones(3), np.ones(3))
    k.selection_update(x, P, 0, np.zeros(2), np.eye(2), 0.0)
    k.dvl_update(x, P, v, v, v, 0.1, 0.1, 0.0)
    k.landmark_update(x, P, 6, I3, v, np.array([1.0, 0.0, 0.0]), v, np.eye(6), I3, 0.0)
