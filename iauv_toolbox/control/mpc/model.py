"""Prediction model of the MPC: 4-DoF Girona 500 dynamics as CasADi expressions, with a numpy twin.

State ``x = [north, east, down, yaw, u, v, w, r]`` (NED position [m], yaw [rad], body velocity
[m/s, rad/s]); input ``f`` = thruster forces [N] (one per configured thruster); parameter
``d = [X, Y, Z, N]`` a constant body-frame disturbance [N, N m]. Roll and pitch are passive
(held near zero by the metacentric restoring moment) and taken as zero. Fossen's model
restricted to the four controlled DoF with diagonal rigid-body and added mass::

    M nu_dot + C(nu) nu + D(nu) nu = tau + d + g_z,        tau = B f (rows X, Y, Z, N)
    M = diag(m + a_u, m + a_v, m + a_w, I_z + a_r)
    C(nu) nu = [-(m + a_v) v r,  (m + a_u) u r,  0,  (a_v - a_u) u v]       (C_RB + C_A)
    D(nu)    = diag(d_lin + d_quad * |nu|)                                  (|.| smoothed)
    eta_dot  = [u cos(yaw) - v sin(yaw),  u sin(yaw) + v cos(yaw),  w,  r]

``g_z = -net_buoyancy_n`` on heave (buoyancy minus weight; positive floats up).

The CasADi form (:func:`state_derivative_cs`) writes these four lines out by hand; the numpy
twin (:func:`state_derivative_np`) evaluates Fossen's general 6-DoF matrix forms (skew-symmetric
``C_RB``, ``C_A``) at ``p = q = 0`` and keeps the controlled rows, so a test comparing the two
checks the hand derivation. Both integrate with the same RK4.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ...config.vehicle import VehicleConfig

FloatArray = NDArray[np.float64]

N_STATE = 8
"""Length of the prediction state [north, east, down, yaw, u, v, w, r]."""
N_DIST = 4
"""Length of the disturbance vector [X, Y, Z, N]."""
CONTROLLED_ROWS = (0, 1, 2, 5)
"""Rows of the 6-DoF wrench [X, Y, Z, K, M, N] the model uses (surge, sway, heave, yaw)."""


def thruster_allocation_matrix(vehicle: VehicleConfig) -> FloatArray:
    """6 x n thruster allocation matrix: column i = [d_i; r_i x d_i].

    Parameters
    ----------
    vehicle : VehicleConfig
        Thruster positions ``r_i`` [m] and unit directions ``d_i`` in the body frame.

    Returns
    -------
    ndarray, shape (6, n)
        Body wrench [X, Y, Z, K, M, N] per newton of each thruster's force [-, m].
    """
    cols = []
    for t in vehicle.thrusters:
        d = np.asarray(t.direction, dtype=np.float64)
        r = np.asarray(t.position_m, dtype=np.float64)
        cols.append(np.concatenate([d, np.cross(r, d)]))
    return np.column_stack(cols)


@dataclass(frozen=True)
class MpcModelParams:
    """Numbers of the 4-DoF prediction model, all from the vehicle configuration.

    Attributes
    ----------
    mass_kg : float
        Rigid-body mass m [kg].
    inertia_z_kg_m2 : float
        Yaw moment of inertia I_z [kg m^2].
    added_mass : ndarray, shape (4,)
        Added mass (a_u, a_v, a_w) [kg] and a_r [kg m^2].
    damping_linear, damping_quadratic : ndarray, shape (4,)
        Damping of surge, sway, heave [N s/m, N s^2/m^2] and yaw [N m s/rad, N m s^2/rad^2].
    heave_bias_n : float
        Constant heave force weight minus buoyancy [N] (body z down).
    tam : ndarray, shape (6, n)
        Thruster allocation matrix (wrench per thruster force).
    force_min_n, force_max_n : ndarray, shape (n,)
        Per-thruster force bounds [N] (``-max_reverse_n``, ``max_forward_n``).
    abs_eps : float
        Smoothing of ``|v|`` in the quadratic damping [m/s].
    """

    mass_kg: float
    inertia_z_kg_m2: float
    added_mass: FloatArray
    damping_linear: FloatArray
    damping_quadratic: FloatArray
    heave_bias_n: float
    tam: FloatArray
    force_min_n: FloatArray
    force_max_n: FloatArray
    abs_eps: float

    @property
    def n_thrusters(self) -> int:
        """Number of thrusters (length of the input vector)."""
        return int(self.tam.shape[1])

    @property
    def inertia(self) -> FloatArray:
        """Diagonal of M for the four DoF [kg, kg, kg, kg m^2]."""
        return np.array([self.mass_kg, self.mass_kg, self.mass_kg, self.inertia_z_kg_m2]) + (
            self.added_mass
        )

    @property
    def tam4(self) -> FloatArray:
        """Rows X, Y, Z, N of the allocation matrix, shape (4, n)."""
        return self.tam[list(CONTROLLED_ROWS), :]


def model_params(vehicle: VehicleConfig, abs_eps: float = 0.01) -> MpcModelParams:
    """Build :class:`MpcModelParams` from the vehicle configuration (the simulator's numbers)."""
    dof = [0, 1, 2, 5]
    am = np.asarray(vehicle.added_mass, dtype=np.float64)
    dl = np.asarray(vehicle.damping_linear, dtype=np.float64)
    dq = np.asarray(vehicle.damping_quadratic, dtype=np.float64)
    return MpcModelParams(
        mass_kg=float(vehicle.mass_kg),
        inertia_z_kg_m2=float(vehicle.inertia_kg_m2[2]),
        added_mass=am[dof],
        damping_linear=dl[dof],
        damping_quadratic=dq[dof],
        heave_bias_n=-float(vehicle.net_buoyancy_n),
        tam=thruster_allocation_matrix(vehicle),
        force_min_n=-np.array([t.max_reverse_n for t in vehicle.thrusters], dtype=np.float64),
        force_max_n=np.array([t.max_forward_n for t in vehicle.thrusters], dtype=np.float64),
        abs_eps=float(abs_eps),
    )


# ---------------------------------------------------------------------------------------------
# CasADi form (used to build the optimal-control problem)
# ---------------------------------------------------------------------------------------------


def state_derivative_cs(x: ca.SX, f: ca.SX, d: ca.SX, p: MpcModelParams) -> ca.SX:
    """``x_dot`` of the 4-DoF model as a CasADi expression (shapes (8,), (n,), (4,) -> (8,))."""
    _, _, _, yaw, u, v, w, r = (x[i] for i in range(N_STATE))
    tau = ca.mtimes(ca.DM(p.tam4), f)
    m11, m22, m33, m66 = (float(c) for c in p.inertia)
    au, av = float(p.added_mass[0]), float(p.added_mass[1])
    dl, dq, eps = p.damping_linear, p.damping_quadratic, p.abs_eps

    def damp(i: int, s: ca.SX) -> ca.SX:
        return (dl[i] + dq[i] * ca.sqrt(s * s + eps * eps)) * s  # D(nu) nu

    c, s_ = ca.cos(yaw), ca.sin(yaw)
    return ca.vertcat(
        u * c - v * s_,  # eta_dot = J(yaw) nu
        u * s_ + v * c,
        w,
        r,
        (tau[0] + d[0] + m22 * v * r - damp(0, u)) / m11,  # M nu_dot = tau + d - C nu - D nu
        (tau[1] + d[1] - m11 * u * r - damp(1, v)) / m22,
        (tau[2] + d[2] + p.heave_bias_n - damp(2, w)) / m33,
        (tau[3] + d[3] - (av - au) * u * v - damp(3, r)) / m66,
    )


# ---------------------------------------------------------------------------------------------
# numpy twin (Fossen's general matrices; for tests, the observer and warm starts)
# ---------------------------------------------------------------------------------------------


def _skew(a: FloatArray) -> FloatArray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def state_derivative_np(
    x: FloatArray, f: FloatArray, d: FloatArray, p: MpcModelParams
) -> FloatArray:
    """``x_dot`` of the same model from Fossen's 6-DoF matrix forms at p = q = 0.

    Parameters
    ----------
    x : ndarray, shape (8,)
        [north, east, down, yaw, u, v, w, r].
    f : ndarray, shape (n,)
        Thruster forces [N].
    d : ndarray, shape (4,)
        Body disturbance [X, Y, Z, N] [N, N m].
    p : MpcModelParams
        Model numbers.

    Returns
    -------
    ndarray, shape (8,)
    """
    x = np.asarray(x, dtype=np.float64)
    yaw = x[3]
    nu = np.array([x[4], x[5], x[6], 0.0, 0.0, x[7]])  # [u v w p q r], p = q = 0
    m = p.mass_kg
    ma = np.array([*p.added_mass[:3], 0.0, 0.0, p.added_mass[3]])
    a11 = np.diag(ma[:3])
    a22 = np.diag(ma[3:])
    nu1, nu2 = nu[:3], nu[3:]
    # C_RB at the CG (Fossen 2011, eq. 3.57 with r_g = 0); only I_z matters at p = q = 0
    ib = np.diag([1.0, 1.0, p.inertia_z_kg_m2])
    c_rb = np.block([[m * _skew(nu2), np.zeros((3, 3))], [np.zeros((3, 3)), -_skew(ib @ nu2)]])
    # C_A for a diagonal added-mass matrix (Fossen 2011, eq. 6.43)
    s1, s2 = _skew(a11 @ nu1), _skew(a22 @ nu2)
    c_a = np.block([[np.zeros((3, 3)), -s1], [-s1, -s2]])
    dof = list(CONTROLLED_ROWS)
    coriolis = ((c_rb + c_a) @ nu)[dof]
    v4 = nu[dof]
    damping = (p.damping_linear + p.damping_quadratic * np.sqrt(v4 * v4 + p.abs_eps**2)) * v4
    tau = p.tam4 @ np.asarray(f, dtype=np.float64)
    g = np.array([0.0, 0.0, p.heave_bias_n, 0.0])
    nu_dot = (tau + np.asarray(d, dtype=np.float64) + g - coriolis - damping) / p.inertia
    c, s = np.cos(yaw), np.sin(yaw)
    eta_dot = np.array([x[4] * c - x[5] * s, x[4] * s + x[5] * c, x[6], x[7]])
    return np.concatenate([eta_dot, nu_dot])


def rk4(fun: Callable[[Any], Any], x: Any, h: Any, substeps: int = 1) -> Any:
    """Classic Runge-Kutta 4 of ``x_dot = fun(x)`` over ``h`` [s] in ``substeps`` equal steps.

    Works for numpy arrays and CasADi expressions alike (only ``+`` and ``*`` are used).
    """
    dt = h / substeps
    for _ in range(substeps):
        k1 = fun(x)
        k2 = fun(x + (dt / 2) * k1)
        k3 = fun(x + (dt / 2) * k2)
        k4 = fun(x + dt * k3)
        x = x + (dt / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def step_np(
    x: FloatArray, f: FloatArray, d: FloatArray, p: MpcModelParams, h: float, substeps: int = 1
) -> FloatArray:
    """State after ``h`` [s] with forces ``f`` and disturbance ``d`` held (numpy twin, RK4)."""
    return rk4(
        lambda z: state_derivative_np(z, f, d, p), np.asarray(x, dtype=np.float64), h, substeps
    )


def discrete_dynamics(p: MpcModelParams, h: float, substeps: int = 1) -> ca.Function:
    """CasADi ``F(x (8), f (n), d (4)) -> x_next (8)``: RK4 over ``h`` [s] (SX, expandable)."""
    x = ca.SX.sym("x", N_STATE)
    f = ca.SX.sym("f", p.n_thrusters)
    d = ca.SX.sym("d", N_DIST)
    xn = rk4(lambda z: state_derivative_cs(z, f, d, p), x, h, substeps)
    return ca.Function("F", [x, f, d], [xn], ["x", "f", "d"], ["x_next"])


def discrete_dynamics_dt(p: MpcModelParams, substeps: int = 1) -> ca.Function:
    """CasADi ``F(x (8), f (n), d (4), h (1)) -> x_next (8)``: RK4 over a step ``h`` [s] given
    at call time (the observer's control interval varies); the fast twin of :func:`step_np`."""
    x = ca.SX.sym("x", N_STATE)
    f = ca.SX.sym("f", p.n_thrusters)
    d = ca.SX.sym("d", N_DIST)
    h = ca.SX.sym("h")
    xn = rk4(lambda z: state_derivative_cs(z, f, d, p), x, h, substeps)
    return ca.Function("F_dt", [x, f, d, h], [xn], ["x", "f", "d", "h"], ["x_next"])
