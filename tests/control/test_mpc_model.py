"""The MPC's prediction model: CasADi form vs numpy twin, configuration consistency, observer."""

from __future__ import annotations

import casadi as ca
import numpy as np

from iauv_toolbox.config import load_config
from iauv_toolbox.control.allocation import thruster_allocation_matrix as allocator_tam
from iauv_toolbox.control.mpc import disturbance_update, lagged_mean_force
from iauv_toolbox.control.mpc.model import (
    discrete_dynamics,
    model_params,
    state_derivative_cs,
    state_derivative_np,
    step_np,
    thruster_allocation_matrix,
)


def _params(overrides: dict | None = None):
    cfg = load_config(overrides=overrides)
    return model_params(cfg.vehicle), cfg


def test_casadi_derivative_matches_fossen_matrix_twin_to_1e_12() -> None:
    """Hand-written 4-DoF lines equal Fossen's C_RB + C_A matrix form (|diff| <= 1e-12), with
    unequal added masses so the Munk moment and Coriolis terms are exercised."""
    p, _ = _params({"vehicle": {"added_mass": [30.0, 70.0, 49.0, 0.0, 0.0, 2.0]}})
    x, f, d = ca.SX.sym("x", 8), ca.SX.sym("f", p.n_thrusters), ca.SX.sym("d", 4)
    fun = ca.Function("xdot", [x, f, d], [state_derivative_cs(x, f, d, p)])
    rng = np.random.default_rng(1)
    for _ in range(50):
        xv = rng.normal(size=8) * [5, 5, 2, 3, 0.5, 0.3, 0.3, 0.3]
        fv = rng.uniform(-100, 95, size=p.n_thrusters)
        dv = rng.normal(size=4) * 20
        cs = np.asarray(fun(xv, fv, dv)).ravel()
        assert np.max(np.abs(cs - state_derivative_np(xv, fv, dv, p))) <= 1e-12


def test_discrete_casadi_step_matches_numpy_twin_over_100_steps_to_1e_9() -> None:
    """RK4 roll-outs of both forms stay within 1e-9 of each other over 100 steps of 0.1 s."""
    p, _ = _params()
    F = discrete_dynamics(p, 0.1, 2)
    rng = np.random.default_rng(2)
    x_cs = x_np = np.array([3.0, 2.0, 1.5, 0.4, 0.1, 0.0, 0.0, 0.0])
    for _ in range(100):
        f = rng.uniform(-60, 60, size=p.n_thrusters)
        d = np.array([5.0, -10.0, 2.0, 1.0])
        x_cs = np.asarray(F(x_cs, f, d)).ravel()
        x_np = step_np(x_np, f, d, p, 0.1, 2)
        assert np.max(np.abs(x_cs - x_np)) <= 1e-9


def test_model_uses_vehicle_configuration_numbers() -> None:
    """Inertia = mass + added mass and damping are read from cfg.vehicle (exact)."""
    p, cfg = _params(
        {"vehicle": {"mass_kg": 140.0, "damping_quadratic": [200, 210, 220, 1, 1, 90]}}
    )
    v = cfg.vehicle
    assert np.array_equal(p.inertia, [140 + 49, 140 + 49, 140 + 49, v.inertia_kg_m2[2] + 0.0])
    assert np.array_equal(p.damping_quadratic, [200, 210, 220, 90])


def test_allocation_matrix_is_the_shared_allocators_exactly() -> None:
    """The MPC's thruster allocation matrix equals the allocator's (bit for bit)."""
    _, cfg = _params()
    assert np.array_equal(thruster_allocation_matrix(cfg.vehicle), allocator_tam(cfg.vehicle))


def test_steady_surge_speed_matches_damping_balance_to_1e_6() -> None:
    """With 100 N of surge, the model settles where d_lin u + d_quad u|u| = 100 N (1e-6 m/s)."""
    p, _ = _params()
    f = np.linalg.lstsq(p.tam4, np.array([100.0, 0, 0, 0]), rcond=None)[0]
    x = np.zeros(8)
    for _ in range(400):
        x = step_np(x, f, np.zeros(4), p, 0.05, 1)
    u = x[4]
    eps = p.abs_eps
    assert abs(p.damping_quadratic[0] * np.sqrt(u * u + eps * eps) * u - 100.0) < 1e-4
    assert abs(x[5]) < 1e-9 and abs(x[7]) < 1e-9


def test_lagged_mean_force_is_exact_mean_of_first_order_response() -> None:
    """Mean of f_cmd + (f0 - f_cmd) exp(-t/T) over dt agrees with a fine quadrature to 1e-6 N."""
    t = np.linspace(0.0, 0.05, 20001)
    f0, fc, tc = np.array([10.0]), np.array([50.0]), np.array([0.2])
    mean, end = lagged_mean_force(f0, fc, tc, 0.05)
    curve = fc + (f0 - fc) * np.exp(-t / tc)
    assert abs(mean[0] - np.trapezoid(curve, t) / 0.05) < 1e-6
    assert abs(end[0] - curve[-1]) < 1e-12


def test_disturbance_observer_converges_to_a_constant_push_within_1_percent() -> None:
    """Plant = model + a constant [15 N, -20 N, 5 N, 3 N m]; after 10 s (10 time constants of
    1 s) the estimate is within 1 % of it."""
    p, _ = _params()
    d_true = np.array([15.0, -20.0, 5.0, 3.0])
    d_hat = np.zeros(4)
    x = np.array([0, 0, 2.0, 0.3, 0.05, 0.0, 0.0, 0.0])
    f = np.zeros(p.n_thrusters)
    for _ in range(200):
        x_next = step_np(x, f, d_true, p, 0.05, 2)
        d_hat = disturbance_update(
            d_hat, x, f, x_next[4:8], 0.05, p, np.ones(4), np.full(4, 200.0), 2
        )
        x = x_next
    assert np.all(np.abs(d_hat - d_true) <= 0.01 * np.abs(d_true))


def test_variable_step_casadi_twin_matches_numpy_step_to_1e_9() -> None:
    """The observer's compiled integrator equals step_np for steps of 0.01-0.2 s (1e-9)."""
    from iauv_toolbox.control.mpc.model import discrete_dynamics_dt

    p, _ = _params()
    F = discrete_dynamics_dt(p, 2)
    rng = np.random.default_rng(3)
    for h in (0.01, 0.05, 0.2):
        x = rng.normal(size=8) * 0.3
        f = rng.uniform(-80, 80, size=p.n_thrusters)
        d = rng.normal(size=4)
        assert np.max(np.abs(np.asarray(F(x, f, d, h)).ravel() - step_np(x, f, d, p, h, 2))) < 1e-9
