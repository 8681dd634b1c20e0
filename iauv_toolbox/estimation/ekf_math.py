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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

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
_Z3 = np.zeros((3, 3))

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
    so the cost is O(n), not O(n^3).
    """
    x = x.copy()
    P = P.copy()
    if dt <= 0.0:
        return x, P
    A, W = cv_jacobians(R_wb, dt)
    # eq. (3): p_k = p_{k-1} + R v_{k-1} t ; v_k = v_{k-1}; l_k = l_{k-1}
    x[POS] += R_wb @ x[VEL] * dt
    # eq. (5): P = A P A' + W Q W'  (block form: landmark block unchanged; Q = diag(q / dt),
    # eq. 4, applied as a column scaling of W)
    Pvv = A @ P[:6, :6] @ A.T + (W * (q_psd / dt)) @ W.T
    if position_psd is not None:
        Pvv[0:3, 0:3] += np.diag(position_psd * dt)
    P[:6, :6] = 0.5 * (Pvv + Pvv.T)
    if P.shape[0] > VEHICLE_DIM:
        Pvl = A @ P[:6, 6:]
        P[:6, 6:] = Pvl
        P[6:, :6] = Pvl.T
    return x, P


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
        PHt = P[:, cols]  # P H' for a selection H
        S = PHt[cols, :] + R
    else:
        PHt = P[:, cols] @ Hc.T  # P H'
        S = Hc @ PHt[cols, :] + R  # S = H P H' + R
    # m <= 6: one small inverse serves both the gate and the gain
    S_inv = cast(FloatArray, np.linalg.inv(S))
    d2 = float(y @ S_inv @ y)
    return Innovation(y=y, S=S, S_inv=S_inv, PHt=PHt, d2=d2)


def joseph_update(
    x: FloatArray,
    P: FloatArray,
    inn: Innovation,
    cols: Cols,
    Hc: FloatArray | None,
    R: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Kalman update eq. (7)-(9) in Joseph form for a column-sparse H.

    Returns
    -------
    x, P, K : posterior state (n,), covariance (n, n) (symmetric) and gain (n, m).
    """
    K = cast(FloatArray, inn.PHt @ inn.S_inv)  # eq. (7): K = P H' (H P H' + R)^-1
    x = x + K @ inn.y  # eq. (8): x = x + K (z - H x)
    M = P - K @ inn.PHt.T  # (I - K H) P
    # eq. (9) in Joseph form: P = (I - K H) P (I - K H)' + K R K'
    #                          = M - (M H' - K R) K'
    MHt = M[:, cols] if Hc is None else M[:, cols] @ Hc.T
    P = M - (MHt - K @ R) @ K.T
    P = 0.5 * (P + P.T)
    return x, P, K


def dense_H(cols: Cols, Hc: FloatArray | None, n: int) -> FloatArray:
    """The full (m, n) observation matrix of a column-sparse ``(cols, Hc)`` (None = identity)."""
    k = len(range(n)[cols]) if isinstance(cols, slice) else len(cols)
    block = np.eye(k) if Hc is None else Hc
    H = np.zeros((block.shape[0], n))
    H[:, cols] = block
    return H


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b for 3-vectors (np.cross is slow for one pair)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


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
    z = v_dvl - _cross(omega, lever_m)
    # [r]x [r]x' = |r|^2 I - r r'
    r2 = float(lever_m @ lever_m)
    R = (sigma_v * sigma_v + sigma_omega * sigma_omega * r2) * _I3 - (
        sigma_omega * sigma_omega
    ) * np.outer(lever_m, lever_m)
    return z, R


# --------------------------------------------------------------------------- attitude algebra


def euler_rate_matrix(rpy: FloatArray) -> FloatArray:
    """E(rpy) (3, 3) with omega_world = E @ d[roll, pitch, yaw] for R = Rz Ry Rx (ZYX).

    Columns: the roll axis R_z R_y e_x, the pitch axis R_z e_y and the yaw axis e_z.
    Singular at pitch = +-pi/2.
    """
    _, th, ps = rpy
    cps, sps = math.cos(ps), math.sin(ps)
    cth, sth = math.cos(th), math.sin(th)
    return np.array([[cps * cth, -sps, 0.0], [sps * cth, cps, 0.0], [-sth, 0.0, 1.0]])


def euler_rate_matrix_inv(rpy: FloatArray) -> FloatArray:
    """E(rpy)^-1 (3, 3) in closed form: d[roll, pitch, yaw] = E^-1 @ omega_world."""
    _, th, ps = rpy
    cps, sps = math.cos(ps), math.sin(ps)
    cth, tth = math.cos(th), math.tan(th)
    return np.array([[cps / cth, sps / cth, 0.0], [-sps, cps, 0.0], [cps * tth, sps * tth, 1.0]])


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
    R_b = rpy_to_matrix(*rpy_body)
    rpy_w = matrix_to_rpy(R_wb @ R_b)
    Ew_inv = euler_rate_matrix_inv(rpy_w)
    J_att = Ew_inv @ (euler_rate_matrix(att_rpy) if E_att is None else E_att)
    J_body = Ew_inv @ R_wb @ euler_rate_matrix(rpy_body)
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
    N = np.empty((6, 6))
    # T C T' with T = blkdiag(I, J_body), block by block
    N[0:3, 0:3] = C_det[0:3, 0:3]
    N[0:3, 3:6] = C_det[0:3, 3:6] @ J_body.T
    N[3:6, 0:3] = N[0:3, 3:6].T
    N[3:6, 3:6] = J_body @ C_det[3:6, 3:6] @ J_body.T
    A = np.vstack((G_att_pos, J_att))  # (6, 3) attitude part
    return N + A @ Sigma_att @ A.T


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
    lp = x[o : o + 3]
    d = lp - x[POS]
    Rt = R_wb.T
    E_att = euler_rate_matrix(att_rpy)
    rpy_w, J_att, J_body, _ = compose_orientation(att_rpy, R_wb, rpy_body, E_att)
    h = np.concatenate((Rt @ d, x[o + 3 : o + 6]))
    z = np.concatenate((position_body, rpy_w))
    y = z - h
    y[3:6] = (y[3:6] + np.pi) % (2.0 * np.pi) - np.pi  # wrap the orientation innovation to +-pi
    cols = _landmark_cols(o)
    Hc = _HC_LANDMARK.copy()  # eq. (15): [[-R', R', 0], [0, 0, I]] on [p, l_p, l_rpy]
    Hc[0:3, 0:3] = -Rt
    Hc[0:3, 3:6] = Rt
    # innovation noise from the attitude: z_pos - R(att)' d  with  d R' d / d att = R' [d]x E(att)
    G = -(Rt @ skew(d) @ E_att)
    R = detection_noise(J_body, C_det, G, J_att, Sigma_att)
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
        ang[...] = (ang + np.pi) % (2.0 * np.pi) - np.pi


def as_matrix(a: ArrayLike, shape: tuple[int, int], name: str) -> FloatArray:
    """``a`` as a finite float64 array of ``shape``; a clear error otherwise."""
    m = np.asarray(a, dtype=np.float64)
    if m.shape != shape:
        raise ValueError(f"{name} must be {shape}, is {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name} must be finite")
    return m
