"""The MPC's real-time iteration (``control.mpc.solver = "rti_qrqp"``): bounded work per step,
and the same optimum as the converged SQP."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.config.root import ConfigError
from iauv_toolbox.control.mpc import MpcController, state_vector
from iauv_toolbox.control.mpc.buffers import FunctionBuffers
from iauv_toolbox.control.mpc.targets import request_target
from iauv_toolbox.interfaces.controller import WaypointRequest
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState

STATE = VehicleState(0.0, NedPose(8.0, 4.0, 2.5, 0.0, 0.0, 0.3), BodyTwist(u_m_s=0.1))
REQUEST = WaypointRequest(9.0, 4.5, 3.0, 0.0)


def _controller(solver: str, **mpc: object) -> MpcController:
    cfg = load_config(overrides={"control": {"backend": "mpc", "mpc": {"solver": solver, **mpc}}})
    return MpcController(cfg)


def _state(t: float, x: np.ndarray) -> VehicleState:
    pose = NedPose(float(x[0]), float(x[1]), float(x[2]), 0.0, 0.0, float(x[3]))
    twist = BodyTwist(u_m_s=float(x[4]), v_m_s=float(x[5]), w_m_s=float(x[6]), r_rad_s=float(x[7]))
    return VehicleState(t, pose, twist)


def test_each_warm_step_does_exactly_one_linearisation_and_one_qp() -> None:
    """After the cold first step (solved by the converged SQP), every step of a waypoint
    approach is one linearisation and one QP, and none falls back."""
    ctrl = _controller("rti_qrqp")
    x = state_vector(STATE)
    for k in range(20):
        ctrl.step(_state(0.05 * k, x), REQUEST)
        sol = ctrl.last.solution
        assert not ctrl.last.used_fallback, ctrl.last.reason
        if k == 0:
            assert sol.qp_iterations == -1 and sol.iterations > 1  # the SQP's cold solve
        else:
            assert (sol.iterations, sol.qp_solves) == (1, 1)
        x = sol.states[1]  # the plant follows the prediction


@pytest.mark.parametrize("hessian", ["gauss_newton_dynamics", "gauss_newton"])
def test_repeated_at_a_fixed_state_converges_to_the_sqp_solution(hessian: str) -> None:
    """Repeated at one state, RTI's iterates (each the last one's full QP step, from a cold
    guess) reach the converged SQP's solution (tolerance 1e-6): after 12 iterations every
    planned force and state agrees within 1e-5 (N, m, rad, m/s, rad/s)."""
    sqp, rti = _controller("sqp_qrqp", hessian=hessian), _controller("rti_qrqp", hessian=hessian)
    x = state_vector(STATE)
    target = request_target(REQUEST, STATE, sqp.mcfg, sqp.velocity_limit, None)
    d, f0 = np.zeros(4), np.zeros(sqp.params.n_thrusters)
    ref = sqp.problem.solve(x, target, d, f0, sqp.problem.initial_guess(x, f0, d))
    assert ref.success and ref.iterations > 1
    w = rti.problem.initial_guess(x, f0, d)
    lam = np.zeros(rti.problem.ng + rti.problem.nx)
    for _ in range(12):
        sol = rti.problem.solve(x, target, d, f0, w, lam)
        assert sol.success and sol.iterations == 1, sol.status
        w, lam = sol.w, np.concatenate([sol.lam_g, sol.lam_x])
    assert np.max(np.abs(sol.w - ref.w)) <= 1e-5


def test_a_cold_rti_step_keeps_every_planned_force_within_the_thruster_limits() -> None:
    """One RTI step from a cold guess (a large QP change of active set, where qrqp can report
    convergence with a bound broken) plans every force within its limit (1e-6 N)."""
    ctrl = _controller("rti_qrqp")
    p = ctrl.problem
    x = state_vector(STATE)
    target = request_target(REQUEST, STATE, ctrl.mcfg, ctrl.velocity_limit, None)
    d, f0 = np.zeros(4), np.zeros(ctrl.params.n_thrusters)
    sol = p.solve(x, target, d, f0, p.initial_guess(x, f0, d), np.zeros(p.ng + p.nx))
    assert sol.success and sol.iterations == 1, sol.status
    assert np.all(sol.forces_n <= ctrl.params.force_max_n + 1e-6)
    assert np.all(sol.forces_n >= ctrl.params.force_min_n - 1e-6)


def test_rti_iterations_sets_the_qps_per_step_and_zero_iterations_fall_back() -> None:
    """rti_iterations = 3: a warm step does three QPs; max_iterations = 0 caps it to none, so
    the step fails and the PID fallback's wrench is used."""
    ctrl = _controller("rti_qrqp", rti_iterations=3)
    x = state_vector(STATE)
    ctrl.step(_state(0.0, x), REQUEST)
    ctrl.step(_state(0.05, x), REQUEST)
    assert (ctrl.last.solution.iterations, ctrl.last.solution.qp_solves) == (3, 3)
    capped = _controller("rti_qrqp", max_iterations=0)
    for k in range(3):
        capped.step(_state(0.05 * k, x), REQUEST)
        assert capped.last.used_fallback
    assert capped.fallback_count == 3


def test_rti_iterations_below_one_is_a_configuration_error() -> None:
    """rti_iterations = 0 is rejected by the schema, naming the key."""
    with pytest.raises(ConfigError, match="rti_iterations"):
        _controller("rti_qrqp", rti_iterations=0)


def test_in_place_evaluation_gives_the_values_of_ordinary_casadi_calls() -> None:
    """The QP data function and the QP evaluated in place on bound numpy arrays
    (``FunctionBuffers``, as each real-time iteration does) give exactly the values of ordinary
    CasADi calls on the same inputs (tolerance 0: same functions, same inputs)."""
    ctrl = _controller("rti_qrqp")
    prob = ctrl.problem
    rti = prob.rti
    assert rti is not None
    x = state_vector(STATE)
    target = request_target(REQUEST, STATE, ctrl.mcfg, ctrl.velocity_limit, None)
    d, f0 = np.array([1.0, -2.0, 0.5, 0.1]), np.full(ctrl.params.n_thrusters, 3.0)
    p = np.concatenate(
        [
            x,
            target.pose_ref,
            target.velocity_ref,
            np.sqrt(target.pose_weight),
            np.sqrt(target.velocity_weight),
            d,
            f0,
        ]
    )
    w = prob.initial_guess(x, f0, d)
    lam_g = np.linspace(-2.0, 2.0, rti.ng)
    data = FunctionBuffers(rti.data_function)
    h, grad, g, jac = data.evaluate(w, p, lam_g)
    ref = rti.data_function(w, p, lam_g)
    for got, want in zip((h, grad, g, jac), ref, strict=True):
        assert np.array_equal(got, np.asarray(want.nonzeros()))

    qp_args = {
        "h": h,
        "g": grad,
        "a": jac,
        "lba": prob.lbg - g,
        "uba": prob.ubg - g,
        "lbx": prob.lbx - w,
        "ubx": prob.ubx - w,
        "x0": np.zeros(rti.nx),
        "lam_x0": np.zeros(rti.nx),
        "lam_a0": lam_g,
    }
    qp = FunctionBuffers(rti.qp, unbound=("q", "p"))
    for name, value in qp_args.items():
        qp.inputs[name][:] = value
    qp()
    sparse = {"h": ca.DM(rti.qp.sparsity_in("h"), h), "a": ca.DM(rti.qp.sparsity_in("a"), jac)}
    want_qp = rti.qp(**{**qp_args, **sparse})
    assert qp.stats()["success"] and qp.stats()["iter_count"] > 0
    for name in ("x", "lam_a", "lam_x", "cost"):
        assert np.array_equal(qp.outputs[name], np.asarray(want_qp[name]).ravel()), name


@pytest.mark.parametrize("rti_hessian", ["gauss_newton", "same"])
def test_the_real_time_iterations_qp_is_convex_only_with_the_gauss_newton_hessian(
    rti_hessian: str,
) -> None:
    """The QP of an RTI step from the converged plan of a waypoint 1.5 rad around, with its
    multipliers: with the default ``rti_hessian`` (Gauss-Newton) its Hessian is positive
    semi-definite (smallest eigenvalue >= -1e-9 of the largest), as ``qrqp``, a convex QP
    solver, needs; with the SQP's (``"same"``: the dynamics' curvature times the multipliers)
    it is indefinite, which made ``qrqp`` run to its cap or break bounds in closed loop."""
    ctrl = _controller("rti_qrqp", rti_hessian=rti_hessian)
    p = ctrl.problem
    state = VehicleState(
        0.0, NedPose(8.0, 4.0, 2.5, 0.0, 0.0, 0.3), BodyTwist(u_m_s=0.3, r_rad_s=0.2)
    )
    x = state_vector(state)
    turn = WaypointRequest(10.5, 3.0, 3.0, 0.3 + 1.5)
    target = request_target(turn, state, ctrl.mcfg, ctrl.velocity_limit, None)
    d, f0 = np.zeros(4), np.zeros(ctrl.params.n_thrusters)
    ref = p.solve(x, target, d, f0, p.initial_guess(x, f0, d))  # cold: the converged SQP
    assert ref.success, ref.status
    sol = p.solve(x, target, d, f0, ref.w, np.concatenate([ref.lam_g, ref.lam_x]))
    assert sol.success and sol.iterations == 1, sol.status
    assert p.rti is not None
    h = ca.DM(p.rti.qp.sparsity_in("h"), p.rti._qp.inputs["h"]).full()  # the QP just solved
    eig = np.linalg.eigvalsh(0.5 * (h + h.T))
    if rti_hessian == "gauss_newton":
        assert eig.min() >= -1e-9 * eig.max()
    else:
        assert eig.min() < -0.01 * eig.max()


@pytest.mark.parametrize("rescue", ["daqp", "none"])
def test_a_qp_qrqp_fails_on_is_solved_by_the_rescue_solver(rescue: str) -> None:
    """qrqp capped at one active-set iteration fails a cold RTI step's QP (many active-set
    changes): with the default rescue (DAQP) the step succeeds, counts one rescue and plans
    what an uncapped qrqp plans (1e-5 N, m, rad), every force within its limit; without one
    the step fails."""
    ref = _controller("rti_qrqp")
    capped = _controller("rti_qrqp", qp_max_iterations=1, rti_rescue_qp=rescue)
    x = state_vector(STATE)
    target = request_target(REQUEST, STATE, ref.mcfg, ref.velocity_limit, None)
    d, f0 = np.zeros(4), np.zeros(ref.params.n_thrusters)
    w0 = ref.problem.initial_guess(x, f0, d)
    lam = np.zeros(ref.problem.ng + ref.problem.nx)
    want = ref.problem.solve(x, target, d, f0, w0, lam)
    assert want.success and want.qp_rescues == 0 and want.qp_iterations > 1
    got = capped.problem.solve(x, target, d, f0, w0, lam)
    if rescue == "none":
        assert not got.success and "iterations" in got.status
        return
    assert got.success and got.qp_rescues == 1, got.status
    assert np.max(np.abs(got.w - want.w)) <= 1e-5
    assert np.all(got.forces_n <= ref.params.force_max_n + 1e-6)
    assert np.all(got.forces_n >= ref.params.force_min_n - 1e-6)
