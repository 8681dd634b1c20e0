"""Pure EKF-SLAM math of paper §4 (eq. 1-15): functions of arrays, no state.

State (eq. 1): ``x = [x y z u v w l_1 .. l_n]`` with vehicle NED position [m] (indices 0-2),
body-frame velocity [m/s] (3-5) and per landmark ``l_i = [lx ly lz lphi ltheta lpsi]``,
its NED position [m] and ZYX orientation [rad] in the world (``6 + 6 i`` .. ``11 + 6 i``).
The AHRS attitude is an input (the rotation ``R`` body -> NED), not a state.

Every measurement model here is linear in the state for a given attitude, with an
observation matrix that is non-zero in a few columns only. We therefore keep ``H`` as
``(cols, Hc)``: the state indices it touches and the dense ``m x len(cols)`` block, and
do the update in O(n^2 m) instead of forming dense ``n x n`` products.

Why not ``filterpy.kalman.update``: it takes a dense ``H``, forms dense ``(I - K H)``
``n x n`` products (O(n^3) with many landmarks), and its residual ``z - H x`` cannot wrap
the orientation innovation to +-pi, and it offers no way to gate on the innovation before
committing. The update below is the same Joseph form (``P = (I-KH) P (I-KH)' + K R K'``);
the tests check it against ``filterpy.kalman.update`` / ``predict`` on dense matrices.

Cost. The states are small (n = 12 with one landmark) and numpy's per-call overhead (about a
microsecond) dominates, so the functions keep the number of array operations low: the Joseph
form is evaluated as one symmetric rank-2m correction (:func:`joseph_update`), the m x m
innovation covariance is inverted through LAPACK's Cholesky routines (``np.linalg.inv`` costs
ten times a 6 x 6 product in wrapper overhead), and 3 x 3 attitude algebra is built from Python
floats. With many landmarks the n x n correction dominates; :func:`joseph_update_inplace`
applies it to ``P`` in place with caller-owned work buffers, so no n x n temporary is allocated
(fresh large allocations cost page faults that exceed the arithmetic).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from ..geometry.rotations import matrix_to_rpy, rpy_to_matrix, skew

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

VEHICLE_DIM = 6
"""Vehicle part of the state: position (3) + body velocity (3)."""
LANDMARK_DIM = 6
"""Per landmark: world position (3) + world ZYX orientation (3)."""
POS = slice(0, 3)
VEL = slice(3, 6)
_I3 = np.eye(3)
_I6 = np.eye(6)
_Z3 = np.zeros((3, 3))
_TWO_PI = 2.0 * math.pi
_EYE = [np.eye(m) for m in range(10)]
_W_ROW_SCALE = np.array([[0.5], [0.5], [0.5], [1.0], [1.0], [1.0]])

Cols = IntArray | slice
"""State indices where an observation matrix is non-zero (a slice when contiguous: faster)."""
GPS_COLS: Cols = slice(0, 2)
DEPTH_COLS: Cols = slice(2, 3)
USBL_COLS: Cols = slice(0, 3)
DVL_COLS: Cols = slice(3, 6)


def landmark_offset(slot: int) -> int:
    """Index of landmark ``slot``'s first element in the state vector."""
    return VEHICLE_DIM + LANDMARK_DIM * slot


def check_state(x: FloatArray, P: FloatArray) -> None:
    """Raise ``ValueError`` naming the problem if ``x`` (n,) / ``P`` (n, n) are malformed."""
    if x.ndim != 1:
        raise ValueError(f"x must be 1-D, has shape {x.shape}")
    n = x.shape[0]
    if n < VEHICLE_DIM or (n - VEHICLE_DIM) % LANDMARK_DIM:
        raise ValueError(f"x must have 6 + 6 n elements, has {n}")
    if P.shape != (n, n):
        raise ValueError(f"P must be ({n}, {n}), is {P.shape}")


# --------------------------------------------------------------------------- prediction


def cv_jacobians(R_wb: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Vehicle blocks of the Jacobians A (6x6) and W (6x3) of eq. (3) w.r.t. state and noise.

    Parameters
    ----------
    R_wb : (3, 3) body -> NED rotation from the AHRS (the input u of eq. 3).
    dt : prediction period t [s].

    Returns
    -------
    A : (6, 6) d f / d [p, v];  W : (6, 3) d f / d n.  Landmark rows/columns are identity / zero.
    """
    A = np.eye(VEHICLE_DIM)
    A[0:3, 3:6] = R_wb * dt  # d p / d v = R t
    W = np.empty((VEHICLE_DIM, 3))
    W[0:3] = R_wb * (0.5 * dt * dt)  # d p / d n = R t^2 / 2
    W[3:6] = _I3 * dt  # d v / d n = I t
    return A, W


def process_noise(q_psd: FloatArray, dt: float) -> FloatArray:
    """Q of eq. (4) for a period ``dt`` [s]: diag(sigma_n^2) with sigma_n^2 = q / dt [m^2/s^4].

    With this scaling ``W Q W'`` adds velocity variance ``q dt`` whatever the prediction rate.
    """
    return np.diag(np.asarray(q_psd, dtype=np.float64) / dt)


def predict(
    x: FloatArray,
    P: FloatArray,
    R_wb: FloatArray,
    dt: float,
    q_psd: FloatArray,
    position_psd: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Constant-velocity prediction, eq. (2)-(5); landmarks static.

    Parameters
    ----------
    x : (n,) state; P : (n, n) covariance.
    R_wb : (3, 3) body -> NED rotation (AHRS attitude at the predicted time, eq. 3's R(phi theta psi)).
    dt : period [s], >= 0 (0 returns copies).
    q_psd : (3,) acceleration noise spectral density per body axis [m^2/s^3].
    position_psd : (3,) optional extra NED position random walk [m^2/s] added as
        ``diag(position_psd) dt`` (not in the paper: it covers dead-reckoning drift from DVL
        scale-factor and heading-bias errors that white velocity noise does not). None = 0.

    Returns
    -------
    x, P : predicted state and covariance (new arrays). Only the vehicle rows/columns change,
    so the arithmetic is O(n), not O(n^3) (the copies are O(n^2)).
    """
    x = x.copy()
    P = P.copy()
    predict_inplace(x, P, R_wb, dt, q_psd, position_psd)
    return x, P


def predict_inplace(
    x: FloatArray,
    P: FloatArray,
    R_wb: FloatArray,
    dt: float,
    q_psd: FloatArray,
    position_psd: FloatArray | None = None,
) -> None:
    """:func:`predict` applied to ``x`` (n,) and ``P`` (n, n) in place (same arithmetic, so the
    same result bit for bit); ``dt <= 0`` leaves them unchanged."""
    if dt <= 0.0:
        return
    A = _I6.copy()
    Rdt = A[0:3, 3:6]
    np.multiply(R_wb, dt, out=Rdt)  # A = [[I, R t], [0, I]] on [p, v]; landmarks: identity
    # eq. (3): p_k = p_{k-1} + R v_{k-1} t ; v_k = v_{k-1}; l_k = l_{k-1}
    x[POS] += Rdt @ x[VEL]
    # eq. (5): P = A P A' + W Q W'. Only the vehicle rows/columns change: the top rows
    # A P[:6, :] serve both the vehicle block (times A') and the vehicle-landmark block.
    top = A @ P[:6]
    # W = [R t^2/2; I t] = rows of A[:, 3:6] scaled by [t/2, t/2, t/2, t, t, t];
    # Q = diag(q / dt) (eq. 4), applied as a column scaling of W
    W = A[:, 3:6] * (_W_ROW_SCALE * dt)
    Pvv = top[:, :6] @ A.T + (W * (q_psd / dt)) @ W.T
    if position_psd is not None:
        Pvv.reshape(-1)[0:15:7] += position_psd * dt  # diag(position_psd) t on the p block
    P[:6, :6] = 0.5 * (Pvv + Pvv.T)
    if P.shape[0] > VEHICLE_DIM:
        Pvl = top[:, 6:]
        P[:6, 6:] = Pvl
        P[6:, :6] = Pvl.T


# --------------------------------------------------------------------------- update core


@dataclass(frozen=True)
class Innovation:
    """Innovation of one update: ``y`` (m,), ``S`` (m, m) and its inverse, ``PHt`` = P H' (n, m),
    and the squared Mahalanobis distance ``d2`` = y' S^-1 y."""

    y: FloatArray
    S: FloatArray
    S_inv: FloatArray
    PHt: FloatArray
    d2: float


def spd_inverse(S: FloatArray) -> FloatArray:
    """Inverse of a small symmetric positive-definite matrix (m, m) by Cholesky (LAPACK
    ``dpotrf`` / ``dpotrs``); falls back to ``np.linalg.inv`` if ``S`` is not positive definite."""
    c, info = lapack.dpotrf(S)
    if info == 0:
        m = S.shape[0]
        inv, info = lapack.dpotrs(c, _EYE[m] if m < len(_EYE) else np.eye(m))
        if info == 0:
            return cast(FloatArray, inv)
    return cast(FloatArray, np.linalg.inv(S))


def innovation(
    P: FloatArray, y: FloatArray, cols: Cols, Hc: FloatArray | None, R: FloatArray
) -> Innovation:
    """S = H P H' + R and the squared Mahalanobis distance y' S^-1 y.

    Parameters
    ----------
    P : (n, n); y : (m,) innovation z - h(x); cols : (k,) state indices where H is non-zero;
    Hc : (m, k) those columns of H, or None for a selection (H[:, cols] = I);
    R : (m, m) measurement noise.
    """
    if Hc is None:
        PHt = P[:, cols]  # P H' for a selection H (a view when cols is a slice)
        S = PHt[cols, :] + R
    else:
        PHt = P[:, cols] @ Hc.T  # P H'
        S = Hc @ PHt[cols, :] + R  # S = H P H' + R
    # m <= 6: one small inverse serves both the gate and the gain
    S_inv = spd_inverse(S)
    d2 = float(y @ S_inv @ y)
    return Innovation(y=y, S=S, S_inv=S_inv, PHt=PHt, d2=d2)


def _gain_and_correction(inn: Innovation) -> tuple[FloatArray, FloatArray]:
    """Gain K = P H' S^-1 (eq. 7) and C = K S / 2 - P H' of the Joseph correction K C' + C K'."""
    K = cast(FloatArray, inn.PHt @ inn.S_inv)  # eq. (7): K = P H' (H P H' + R)^-1
    C = cast(FloatArray, (K @ inn.S) * 0.5 - inn.PHt)
    return K, C


def joseph_update(
    x: FloatArray,
    P: FloatArray,
    inn: Innovation,
    cols: Cols,
    Hc: FloatArray | None,
    R: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Kalman update eq. (7)-(9) in Joseph form for a column-sparse H.

    The Joseph form ``(I - K H) P (I - K H)' + K R K'`` expands, for any gain K, to
    ``P - K (P H')' - (P H') K' + K S K'`` (``S = H P H' + R``), which is ``P + K C' + C K'``
    with ``C = K S / 2 - P H'``: one rank-2m correction, O(n^2 m), exactly symmetric when P is,
    and, like the product form, exact for the gain actually used (an error in K changes P only
    at second order). ``cols``, ``Hc`` and ``R`` are carried in ``inn`` (P H', S); they stay in
    the signature to name the model being applied.

    Returns
    -------
    x, P, K : posterior state (n,), covariance (n, n) (symmetric) and gain (n, m).
    """
    K, C = _gain_and_correction(inn)
    x = x + K @ inn.y  # eq. (8): x = x + K (z - H x)
    G = K @ C.T
    # eq. (9) in Joseph form: P = P + K C' + C K' (two n x n arrays allocated, not three)
    P_new = G + G.T  # exactly symmetric
    P_new += P
    return x, P_new, K


class JosephWork:
    """Work buffers of :func:`joseph_update_inplace` for a state of size ``n`` (grown on demand)."""

    def __init__(self) -> None:
        self._n = -1
        self._G = np.empty((0, 0))
        self._S = np.empty((0, 0))

    def buffers(self, n: int) -> tuple[FloatArray, FloatArray]:
        """Two (n, n) scratch arrays."""
        if n != self._n:
            self._G = np.empty((n, n))
            self._S = np.empty((n, n))
            self._n = n
        return self._G, self._S


def joseph_update_inplace(
    x: FloatArray, P: FloatArray, inn: Innovation, work: JosephWork | None = None
) -> FloatArray:
    """:func:`joseph_update` applied to ``x`` (n,) and ``P`` (n, n) in place; returns K (n, m).

    The same arithmetic, so the result equals :func:`joseph_update`'s bit for bit. ``work``
    holds the two n x n scratch arrays between calls (none allocated per call).
    """
    K, C = _gain_and_correction(inn)
    x += K @ inn.y  # eq. (8)
    n = P.shape[0]
    G, Sym = (work or JosephWork()).buffers(n)
    np.matmul(K, C.T, out=G)
    np.add(G, G.T, out=Sym)  # exactly symmetric
    P += Sym  # eq. (9), Joseph form as P + K C' + C K'
    return K


def dense_H(cols: Cols, Hc: FloatArray | None, n: int) -> FloatArray:
    """The full (m, n) observation matrix of a column-sparse ``(cols, Hc)`` (None = identity)."""
    k = len(range(n)[cols]) if isinstance(cols, slice) else len(cols)
    block = np.eye(k) if Hc is None else Hc
    H = np.zeros((block.shape[0], n))
    H[:, cols] = block
    return H


def _floats(a: ArrayLike) -> list[float]:
    """The elements of a 1-D array as Python floats (cheap to index and do scalar math on)."""
    return cast(list[float], np.asarray(a, dtype=np.float64).tolist())


# --------------------------------------------------------------------------- position, velocity


def position_model(kind: str) -> tuple[Cols, FloatArray]:
    """eq. (10)-(11) arranged per sensor: ``(cols, Hc)`` for "gps" (x, y), "depth" (z), "usbl"."""
    if kind == "gps":
        return GPS_COLS, np.eye(2)
    if kind == "depth":
        return DEPTH_COLS, np.eye(1)
    if kind == "usbl":
        return USBL_COLS, np.eye(3)
    raise ValueError(f"unknown position sensor {kind!r}; expected 'gps', 'depth' or 'usbl'")


def dvl_measurement(
    v_dvl: FloatArray,
    omega: FloatArray,
    lever_m: FloatArray,
    sigma_v: float,
    sigma_omega: float,
) -> tuple[FloatArray, FloatArray]:
    """DVL reading moved to the vehicle centre and its covariance (eq. 12 input).

    The DVL at body position ``r`` measures ``v + omega x r``, so the centre's velocity is
    ``v = v_dvl - omega x r`` with ``omega`` the AHRS rates; the rate noise enters through
    ``r x omega``.

    Returns
    -------
    z : (3,) body velocity of the centre [m/s];  R : (3, 3) its covariance [m^2/s^2].
    """
    w0, w1, w2 = _floats(omega)
    r0, r1, r2 = _floats(lever_m)
    z = v_dvl - np.array([w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0])  # omega x r
    # sigma_v^2 I + sigma_w^2 [r]x [r]x'  with  [r]x [r]x' = |r|^2 I - r r'
    sw2 = sigma_omega * sigma_omega
    d = sigma_v * sigma_v + sw2 * (r0 * r0 + r1 * r1 + r2 * r2)
    a01, a02, a12 = -(sw2 * (r0 * r1)), -(sw2 * (r0 * r2)), -(sw2 * (r1 * r2))
    R = np.array(
        [
            [d - sw2 * (r0 * r0), a01, a02],
            [a01, d - sw2 * (r1 * r1), a12],
            [a02, a12, d - sw2 * (r2 * r2)],
        ]
    )
    return z, R


# --------------------------------------------------------------------------- attitude algebra


def _euler_rate_rows(rpy: list[float]) -> list[list[float]]:
    _, th, ps = rpy
    cps, sps = math.cos(ps), math.sin(ps)
    cth, sth = math.cos(th), math.sin(th)
    return [[cps * cth, -sps, 0.0], [sps * cth, cps, 0.0], [-sth, 0.0, 1.0]]


def _euler_rate_inv_rows(rpy: ArrayLike) -> list[list[float]]:
    _, th, ps = _floats(rpy)
    cps, sps = math.cos(ps), math.sin(ps)
    cth, tth = math.cos(th), math.tan(th)
    return [[cps / cth, sps / cth, 0.0], [-sps, cps, 0.0], [cps * tth, sps * tth, 1.0]]


def euler_rate_matrix(rpy: ArrayLike) -> FloatArray:
    """E(rpy) (3, 3) with omega_world = E @ d[roll, pitch, yaw] for R = Rz Ry Rx (ZYX).

    Columns: the roll axis R_z R_y e_x, the pitch axis R_z e_y and the yaw axis e_z.
    Singular at pitch = +-pi/2.
    """
    return np.array(_euler_rate_rows(_floats(rpy)))


def euler_rate_matrix_inv(rpy: ArrayLike) -> FloatArray:
    """E(rpy)^-1 (3, 3) in closed form: d[roll, pitch, yaw] = E^-1 @ omega_world."""
    return np.array(_euler_rate_inv_rows(rpy))


def compose_orientation(
    att_rpy: FloatArray,
    R_wb: FloatArray,
    rpy_body: FloatArray,
    E_att: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """World orientation of a body-frame detection, with its Jacobians.

    ``R_w = R_wb R_b``. Returns ``rpy_w`` (3,), ``J_att`` = d rpy_w / d att_rpy (3, 3),
    ``J_body`` = d rpy_w / d rpy_body (3, 3) and ``R_b`` (3, 3). ``E_att`` may pass
    ``euler_rate_matrix(att_rpy)`` if the caller has it.
    """
    rb = _floats(rpy_body)
    R_b = rpy_to_matrix(*rb)
    rpy_w = matrix_to_rpy(R_wb @ R_b)
    Ew_inv = euler_rate_matrix_inv(rpy_w)
    J_att = Ew_inv @ (euler_rate_matrix(att_rpy) if E_att is None else E_att)
    J_body = Ew_inv @ R_wb @ euler_rate_matrix(rb)
    return rpy_w, J_att, J_body, R_b


# --------------------------------------------------------------------------- landmarks


@dataclass(frozen=True)
class LandmarkObservation:
    """A landmark update ready for :func:`innovation`: z (6,), h(x) (6,), y (6,) wrapped,
    ``cols`` (9,), ``Hc`` (6, 9) of eq. (15), R (6, 6)."""

    z: FloatArray
    h: FloatArray
    y: FloatArray
    cols: Cols
    Hc: FloatArray
    R: FloatArray


def detection_noise(
    J_body: FloatArray,
    C_det: FloatArray,
    G_att_pos: FloatArray,
    J_att: FloatArray,
    Sigma_att: FloatArray,
) -> FloatArray:
    """Covariance (6, 6) of ``[position_body, rpy_world]`` noise given the detector's
    covariance ``C_det`` of ``[position_body, rpy_body]`` and the AHRS attitude covariance.

    Noise map ``U = [[I, 0, G_att_pos], [0, J_body, J_att]]`` on
    ``[d position_body, d rpy_body, d att]`` with covariance blkdiag(C_det, Sigma_att).
    """
    U = _U_TEMPLATE.copy()  # [[I, 0, .], [0, ., .]]
    U[0:3, 6:9] = G_att_pos
    U[3:6, 3:6] = J_body
    U[3:6, 6:9] = J_att
    N = _N_TEMPLATE.copy()
    N[0:6, 0:6] = C_det
    N[6:9, 6:9] = Sigma_att
    # U blkdiag(C_det, Sigma_att) U'
    return cast(FloatArray, U @ N @ U.T)


_U_TEMPLATE = np.zeros((6, 9))
_U_TEMPLATE[0:3, 0:3] = np.eye(3)
_N_TEMPLATE = np.zeros((9, 9))


def landmark_observation(
    x: FloatArray,
    slot: int,
    R_wb: FloatArray,
    att_rpy: FloatArray,
    position_body: FloatArray,
    rpy_body: FloatArray,
    C_det: FloatArray,
    Sigma_att: FloatArray,
) -> LandmarkObservation:
    """Landmark measurement of eq. (14)-(15).

    ``z = [L_x L_y L_z L_phi L_theta L_psi]``: the landmark position in the vehicle frame
    (the detection's ``position_body``) and its orientation in the world (the detection's
    body-frame rpy composed with the AHRS attitude). ``h(x) = [R' (l_p - p), l_rpy]`` is linear
    in x for a given R, with ``H = [[-R', 0, R', 0], [0, 0, 0, I]]`` (eq. 15). The orientation
    innovation is wrapped to +-pi. The AHRS attitude uncertainty enters R through both
    ``R' (l_p - p)`` and the composition.
    """
    o = landmark_offset(slot)
    d = x[o : o + 3] - x[POS]
    Rt = R_wb.T
    # compose_orientation (R_w = R_wb R_b and the Jacobians of its rpy), written out so that
    # the Jacobians land in the noise map U directly
    rb = _floats(rpy_body)
    rpy_w = matrix_to_rpy(R_wb @ rpy_to_matrix(*rb))
    E_att = np.array(_euler_rate_rows(_floats(att_rpy)))
    E_body = np.array(_euler_rate_rows(rb))
    Ew_inv = np.array(_euler_rate_inv_rows(rpy_w))
    # noise map U = [[I, 0, G], [0, J_body, J_att]] on [d position_body, d rpy_body, d att]
    U = _U_TEMPLATE.copy()
    np.matmul(Ew_inv @ R_wb, E_body, out=U[3:6, 3:6])  # J_body = E(rpy_w)^-1 R_wb E(rpy_b)
    np.matmul(Ew_inv, E_att, out=U[3:6, 6:9])  # J_att = E(rpy_w)^-1 E(att)
    # innovation noise from the attitude: z_pos - R(att)' d  with  d R' d / d att = R' [d]x E(att)
    d0, d1, d2 = d.tolist()
    minus_skew_d = np.array([[0.0, d2, -d1], [-d2, 0.0, d0], [d1, -d0, 0.0]])  # [-d]x
    np.matmul(Rt @ minus_skew_d, E_att, out=U[0:3, 6:9])  # G = -R' [d]x E(att)
    Nb = _N_TEMPLATE.copy()  # blkdiag(C_det, Sigma_att)
    Nb[0:6, 0:6] = C_det
    Nb[6:9, 6:9] = Sigma_att
    R = U @ Nb @ U.T  # detection_noise(J_body, C_det, G, J_att, Sigma_att)
    h = np.concatenate((Rt @ d, x[o + 3 : o + 6]))
    z = np.concatenate((position_body, rpy_w))
    y = z - h
    ya = y[3:6]
    ya += math.pi  # wrap the orientation innovation to +-pi
    ya %= _TWO_PI
    ya -= math.pi
    cols = _landmark_cols(o)
    Hc = _HC_LANDMARK.copy()  # eq. (15): [[-R', R', 0], [0, 0, I]] on [p, l_p, l_rpy]
    Hc[0:3, 3:6] = Rt
    np.negative(Rt, out=Hc[0:3, 0:3])
    return LandmarkObservation(z=z, h=h, y=y, cols=cols, Hc=Hc, R=R)


_HC_LANDMARK = np.zeros((6, 9))
_HC_LANDMARK[3:6, 6:9] = np.eye(3)


@lru_cache(maxsize=256)
def _landmark_cols(o: int) -> IntArray:
    c = np.r_[0:3, o : o + 6].astype(np.intp)
    c.flags.writeable = False
    return c


def landmark_from_detection(
    x: FloatArray,
    R_wb: FloatArray,
    att_rpy: FloatArray,
    position_body: FloatArray,
    rpy_body: FloatArray,
    C_det: FloatArray,
    Sigma_att: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Compound the vehicle pose with a detection: the landmark's world pose and its noise.

    ``l_p = p + R position_body``, ``l_rpy = rpy(R R_body)``.

    Returns
    -------
    l : (6,) landmark pose; G_p : (6, 3) d l / d p (vehicle position; velocity does not enter);
    N : (6, 6) covariance from the detection and attitude noise; rpy_w (3,) = l[3:].
    """
    rpy_w, J_att, J_body, _ = compose_orientation(att_rpy, R_wb, rpy_body)
    rel = R_wb @ position_body
    l = np.concatenate((x[POS] + rel, rpy_w))
    G_p = np.vstack((_I3, _Z3))
    T = np.zeros((6, 6))
    T[0:3, 0:3] = R_wb
    T[3:6, 3:6] = J_body
    A = np.vstack((-(skew(rel) @ euler_rate_matrix(att_rpy)), J_att))
    N = T @ C_det @ T.T + A @ Sigma_att @ A.T
    return l, G_p, N, rpy_w


def augment(
    x: FloatArray, P: FloatArray, l: FloatArray, G_p: FloatArray, N: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Append a landmark ``l`` (6,) = g(p, z) to the state with the correct cross-covariance.

    ``P_ll = G_p P_pp G_p' + N``, ``P_lx = G_p P[p, :]`` (it is correlated with the vehicle
    position and, through it, with every other landmark).
    """
    n = x.shape[0]
    x2 = np.concatenate((x, l))
    P2 = np.zeros((n + 6, n + 6))
    P2[:n, :n] = P
    Plx = G_p @ P[POS, :]
    P2[n:, :n] = Plx
    P2[:n, n:] = Plx.T
    Pll = G_p @ P[POS, POS] @ G_p.T + N
    P2[n:, n:] = 0.5 * (Pll + Pll.T)
    return x2, P2


def reinitialise(
    x: FloatArray, P: FloatArray, cols: Cols, z: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Re-initialise the states ``cols`` from a direct measurement ``z`` (lock-out recovery).

    ``x[cols] = z``; ``P[cols, cols] = R``; the rows and columns of ``cols`` elsewhere are zeroed
    (what was known about their correlation with the rest is discarded with the old value).
    The result stays symmetric positive (semi-)definite: it is block diagonal in ``cols`` and
    the rest, whose block is unchanged.

    Parameters
    ----------
    x : (n,) state; P : (n, n) covariance.
    cols : (m,) the state indices observed directly (a slice or index array).
    z : (m,) measurement of those states; R : (m, m) its covariance.

    Returns
    -------
    x, P : new arrays.
    """
    x = x.copy()
    P = P.copy()
    x[cols] = z
    P[cols, :] = 0.0
    P[:, cols] = 0.0
    idx = np.arange(x.shape[0])[cols]
    P[np.ix_(idx, idx)] = R
    return x, P


def reinitialise_landmark(
    x: FloatArray, P: FloatArray, slot: int, l: FloatArray, G_p: FloatArray, N: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Re-map landmark ``slot`` as if first seen now: pose ``l`` (6,) = g(p, z) with
    ``P_ll = G_p P_pp G_p' + N``, ``P_lx = G_p P[p, :]`` (as :func:`augment`), its old
    correlations discarded. Returns new ``x``, ``P``."""
    o = landmark_offset(slot)
    s = slice(o, o + LANDMARK_DIM)
    x = x.copy()
    P = P.copy()
    x[s] = l
    P[s, :] = 0.0
    P[:, s] = 0.0
    Plx = G_p @ P[POS, :]  # the landmark's own columns are zero here
    P[s, :] = Plx
    P[:, s] = Plx.T
    Pll = G_p @ P[POS, POS] @ G_p.T + N
    P[s, s] = 0.5 * (Pll + Pll.T)
    return x, P


def wrap_landmark_angles(x: FloatArray) -> None:
    """Wrap every landmark's orientation into [-pi, pi) in place."""
    if x.shape[0] > VEHICLE_DIM:
        ang = x[VEHICLE_DIM:].reshape(-1, LANDMARK_DIM)[:, 3:]  # a view into x
        ang += math.pi
        ang %= _TWO_PI
        ang -= math.pi


def as_matrix(a: ArrayLike, shape: tuple[int, int], name: str) -> FloatArray:
    """``a`` as a finite float64 array of ``shape``; a clear error otherwise."""
    m = np.asarray(a, dtype=np.float64)
    if m.shape != shape:
        raise ValueError(f"{name} must be {shape}, is {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name} must be finite")
    return m
