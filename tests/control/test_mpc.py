"""MpcController on its own (no simulator): contract, constraints, fallback, determinism."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.control.allocation import Allocator
from iauv_toolbox.control.cascade import PidCascadeController
from iauv_toolbox.control.mpc import MpcController
from iauv_toolbox.interfaces.controller import (
    Controller,
    ForceRequest,
    VelocityRequest,
    WaypointRequest,
)
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState


def _controller(
    mpc: dict | None = None, latency_s: float | None = None
) -> tuple[MpcController, Allocator]:
    control: dict = {"backend": "mpc", "mpc": mpc or {}}
    if latency_s is not None:
        control["latency_compensation_s"] = latency_s
    cfg = load_config(overrides={"control": control})
    alloc = Allocator(cfg.vehicle, cfg.control.allocation)
    return MpcController(cfg, allocator=alloc), alloc


def _state(t: float = 0.0, yaw: float = 0.0, u: float = 0.0) -> VehicleState:
    return VehicleState(t, NedPose(8.0, 4.0, 2.5, 0.0, 0.0, yaw), BodyTwist(u_m_s=u))


REQUESTS = [
    pytest.param(WaypointRequest(10.0, 3.0, 3.5, 1.0), id="waypoint"),
    pytest.param(VelocityRequest(u_m_s=0.4, hold_depth_m=3.0, hold_yaw_rad=0.2), id="velocity"),
    pytest.param(ForceRequest(x_n=40.0, hold_depth_m=2.6, hold_yaw_rad=0.1), id="force"),
]


def test_mpc_satisfies_the_controller_protocol_as_mpc() -> None:
    """Same contract as the PID back end: a Controller named "mpc"."""
    ctrl, _ = _controller()
    assert isinstance(ctrl, Controller) and ctrl.name == "mpc"


@pytest.mark.parametrize("request_", REQUESTS)
def test_allocator_reproduces_planned_forces_to_1e_6_n(request_) -> None:
    """The returned wrench, through the shared allocator, gives back the plan's first thruster
    forces (|diff| <= 1e-6 N): the plan is feasible, nothing is scaled down."""
    ctrl, alloc = _controller()
    for k in range(5):
        wrench = ctrl.step(_state(0.05 * k), request_)
        assert ctrl.last is not None and not ctrl.last.used_fallback, ctrl.last.reason
        res = alloc.solve(wrench)
        assert not res.saturated
        assert np.max(np.abs(res.forces_n - ctrl.last.forces_n)) <= 1e-6


@pytest.mark.parametrize("request_", REQUESTS)
def test_planned_forces_and_velocities_within_limits_over_whole_horizon(request_) -> None:
    """Every planned thruster force is within [-max_reverse, max_forward] and every predicted
    body velocity within vehicle.velocity_limits (1e-6 tolerance)."""
    ctrl, _ = _controller()
    ctrl.step(_state(), request_)
    sol = ctrl.last.solution
    p = ctrl.params
    assert np.all(sol.forces_n <= p.force_max_n + 1e-6)
    assert np.all(sol.forces_n >= p.force_min_n - 1e-6)
    assert np.all(np.abs(sol.states[1:, 4:8]) <= ctrl.velocity_limit + 1e-6)


def test_force_request_plans_exactly_the_requested_x_force_and_zero_pitch_moment() -> None:
    """ForceRequest(40 N): X of every planned stage is 40 N, Y 0 N and M 0 N m (1e-6)."""
    ctrl, _ = _controller()
    ctrl.step(_state(), ForceRequest(x_n=40.0, hold_depth_m=2.5, hold_yaw_rad=0.0))
    tau = ctrl.params.tam @ ctrl.last.solution.forces_n.T
    assert np.allclose(tau[0], 40.0, atol=1e-6)
    assert np.allclose(tau[1], 0.0, atol=1e-6)
    assert np.allclose(tau[4], 0.0, atol=1e-6)


def test_a_compliant_push_plans_the_fallbacks_damped_yaw_moment() -> None:
    """An engaged push (``compliant_yaw``) turning at 0.02 rad/s: every planned stage's yaw
    moment is the PID fallback's (rate damping only, allocated), 1e-6 N m, so the plan does
    not hold the heading against the funnels; without the flag the plan's N is its own."""
    ctrl, alloc = _controller()
    state = VehicleState(0.0, NedPose(8.0, 4.0, 2.5, 0.0, 0.0, 0.1), BodyTwist(r_rad_s=0.02))
    ctrl.step(state, ForceRequest(40.0, 2.5, 0.1, compliant_yaw=True))
    assert not ctrl.last.used_fallback, ctrl.last.reason
    pid_n = (ctrl.params.tam @ alloc.solve(ctrl.fallback.last.wrench).forces_n)[5]
    assert pid_n < 0.0  # damping the turn
    tau = ctrl.params.tam @ ctrl.last.solution.forces_n.T
    assert np.allclose(tau[5], pid_n, atol=1e-6)
    held, _ = _controller()
    held.step(state, ForceRequest(40.0, 2.5, 0.1))
    tau_held = held.params.tam @ held.last.solution.forces_n.T
    assert not np.allclose(tau_held[5], pid_n, atol=1e-3)


def test_a_push_plans_the_fallbacks_sway_force() -> None:
    """After 2 s holding a waypoint 5 cm to port, a push: every planned stage's sway force is
    the PID fallback's (allocated), which keeps the lateral load it had learnt, 1e-6 N; not
    the request's y_n of 0."""
    ctrl, alloc = _controller()
    for k in range(40):
        ctrl.step(_state(0.05 * k), WaypointRequest(8.0, 3.95, 2.5, 0.0))
    ctrl.step(_state(2.0), ForceRequest(40.0, 2.5, 0.0))
    assert not ctrl.last.used_fallback, ctrl.last.reason
    pid_y = (ctrl.params.tam @ alloc.solve(ctrl.fallback.last.wrench).forces_n)[1]
    assert pid_y < -1.0
    tau = ctrl.params.tam @ ctrl.last.solution.forces_n.T
    assert np.allclose(tau[1], pid_y, atol=1e-6)


def test_iteration_cap_zero_falls_back_to_pid_every_step_and_counts() -> None:
    """max_iterations = 0: every solve fails, the wrench is the PID cascade's (exactly), and
    steps / fallback_count / fallback_fraction say so. Without latency compensation: with it,
    the fallback is given the MPC's predicted state (the MPC's disturbance estimate as its
    load), a lone cascade its own prediction."""
    ctrl, _ = _controller({"max_iterations": 0}, latency_s=0.0)
    pid = PidCascadeController(ctrl.cfg, allocator=ctrl.allocator)
    req = WaypointRequest(9.0, 4.0, 2.5, 0.0)
    for k in range(4):
        st = _state(0.05 * k)
        assert ctrl.step(st, req) == pid.step(st, req)
    assert (ctrl.steps, ctrl.fallback_count, ctrl.fallback_fraction) == (4, 4, 1.0)
    assert ctrl.stats()["fallback_count"] == 4


def test_fault_injection_makes_the_solver_fail_after_the_given_step() -> None:
    """fault_injection_after_steps = 3: steps 0-2 are the MPC's, the rest fall back (an
    infeasible 10 kN X demand), and no output is NaN."""
    ctrl, _ = _controller({"fault_injection_after_steps": 3})
    req = WaypointRequest(9.0, 4.0, 2.5, 0.0)
    used = []
    for k in range(6):
        w = ctrl.step(_state(0.05 * k), req)
        assert np.all(np.isfinite(w.as_array()))
        used.append(ctrl.last.used_fallback)
    assert used == [False, False, False, True, True, True]


def test_non_finite_state_is_rejected_counted_and_survived() -> None:
    """A NaN in the state raises ValueError naming the state; the next good step works."""
    ctrl, _ = _controller()
    bad = VehicleState(0.0, NedPose(float("nan"), 4.0, 2.5))
    with pytest.raises(ValueError, match="state must be finite"):
        ctrl.step(bad, WaypointRequest(9.0, 4.0, 2.5, 0.0))
    assert ctrl.rejected_inputs == 1 and ctrl.steps == 0
    ctrl.step(_state(), WaypointRequest(9.0, 4.0, 2.5, 0.0))
    assert not ctrl.last.used_fallback


def test_same_inputs_give_bit_identical_wrenches() -> None:
    """Determinism (iteration cap, no wall clock): two controllers fed the same states produce
    identical wrench sequences."""
    a, _ = _controller()
    b, _ = _controller()
    req = WaypointRequest(9.0, 5.0, 3.0, 0.5)
    for k in range(10):
        st = _state(0.05 * k, yaw=0.01 * k, u=0.02 * k)
        assert a.step(st, req) == b.step(st, req)


def test_yaw_request_across_pi_turns_the_short_way() -> None:
    """At yaw 3.0 rad asked for -3.0 rad (0.28 rad away across pi), the yaw moment is positive."""
    ctrl, _ = _controller()
    w = ctrl.step(_state(yaw=3.0), WaypointRequest(8.0, 4.0, 2.5, -3.0))
    assert w.n_nm > 0.0


def test_wall_clock_budget_when_enabled_stops_the_solver_and_falls_back() -> None:
    """Real-board mode: a 10 us budget cannot hold a solve, so the solver is stopped and the
    step is the PID's (the budget is off by default, so simulation stays deterministic)."""
    assert not load_config().control.mpc.wall_clock_budget_enabled
    ctrl, _ = _controller({"wall_clock_budget_enabled": True, "wall_clock_budget_s": 1e-5})
    ctrl.step(_state(), WaypointRequest(9.0, 4.0, 2.5, 0.0))
    assert ctrl.last.used_fallback and "User_Requested_Stop" in ctrl.last.reason


# A search viewpoint of a docking run (seed 1029): 0.43 m to the side and 1.55 rad of yaw away,
# so the plan turns at the yaw-rate limit and the dynamics' multipliers are large.
TURN_STATE = dict(pose=NedPose(12.07, 3.19, 3.13, 0.0, 0.0, -1.51), u=0.068, r=0.055)
TURN_REQUEST = WaypointRequest(12.12, 2.76, 3.14, 0.039)


def _turn_state(t: float) -> VehicleState:
    return VehicleState(
        t,
        TURN_STATE["pose"],
        BodyTwist(u_m_s=TURN_STATE["u"], r_rad_s=TURN_STATE["r"]),
    )


def test_large_turn_waypoint_solves_within_the_iteration_cap() -> None:
    """With the default Hessian (Gauss-Newton cost + dynamics curvature) every step of the
    large-turn waypoint converges in at most 15 of the 25 iterations, cold start included,
    at the default effort-rate weight and at the ten times lighter one of earlier versions
    (where the problem is worst conditioned). There plain Gauss-Newton converges only
    linearly and runs into the cap; at the default weight it converges, in more iterations
    than the default Hessian."""
    iterations = {}
    for rate in (None, 0.002):
        ctrl, _ = _controller({} if rate is None else {"effort_rate_weight": rate})
        for k in range(10):
            ctrl.step(_turn_state(0.05 * k), TURN_REQUEST)
            assert not ctrl.last.used_fallback, ctrl.last.reason
            assert ctrl.last.solution.iterations <= 15
            if k == 0:
                iterations[rate] = ctrl.last.solution.iterations
    gn, _ = _controller({"hessian": "gauss_newton", "effort_rate_weight": 0.002})
    gn.step(_turn_state(0.0), TURN_REQUEST)
    assert gn.last.used_fallback and "Maximum_Iterations_Exceeded" in gn.last.reason
    gn, _ = _controller({"hessian": "gauss_newton"})
    gn.step(_turn_state(0.0), TURN_REQUEST)
    assert not gn.last.used_fallback, gn.last.reason
    assert gn.last.solution.iterations > iterations[None]


@pytest.mark.parametrize("hessian", ["gauss_newton_dynamics", "gauss_newton"])
def test_force_request_cold_from_rest_after_full_thrust_solves(hessian: str) -> None:
    """A force request started cold from rest with the last forces at about 84 N surge (as
    right after a waypoint): surge is fixed by the X force, so it is not velocity-bounded and
    the solve succeeds (with the surge bound active the QP was singular and SQP stopped)."""
    ctrl, _ = _controller({"hessian": hessian})
    ctrl._f_cmd = np.array([83.7, 83.7, -3.1, 3.2, 0.0])
    ctrl.step(_state(), ForceRequest(x_n=40.0, hold_depth_m=2.5, hold_yaw_rad=0.0))
    assert not ctrl.last.used_fallback, ctrl.last.reason
    tau = ctrl.params.tam @ ctrl.last.solution.forces_n.T
    assert np.allclose(tau[0], 40.0, atol=1e-6)


def test_request_kind_change_starts_cold_and_the_same_kind_warm() -> None:
    """The last plan seeds the next solve (with its multipliers) only for the same request
    kind; after waypoint -> force the solve starts cold, and every step succeeds."""
    ctrl, _ = _controller()
    wp = WaypointRequest(8.3, 4.0, 2.5, 0.0)
    push = ForceRequest(x_n=40.0, hold_depth_m=2.5, hold_yaw_rad=0.0)
    for k in range(3):
        ctrl.step(_state(0.05 * k), wp)
    x = np.array([8.0, 4.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert ctrl._warm_start(x, 0.15, "waypoint")[1] is not None
    assert ctrl._warm_start(x, 0.15, "force")[1] is None
    for k in range(3, 6):
        ctrl.step(_state(0.05 * k), push)
        assert not ctrl.last.used_fallback, ctrl.last.reason


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
def test_compiled_functions_give_bit_identical_wrenches_and_reuse_the_cache(tmp_path) -> None:
    """control.mpc.compiled: the NLP's functions as compiled C give exactly the wrenches and
    iteration counts of CasADi's virtual machine (horizon 3 keeps the compile short), and a
    second controller of the same problem loads the cached library instead of compiling."""
    small = {"horizon_steps": 3, "compile_cache_dir": str(tmp_path)}
    vm, _ = _controller(small)
    cc, _ = _controller({**small, "compiled": True})
    assert cc.problem.library is not None and cc.problem.library.parent == tmp_path
    req = WaypointRequest(9.0, 5.0, 3.0, 0.5)
    for k in range(5):
        st = _state(0.05 * k, yaw=0.01 * k, u=0.02 * k)
        assert vm.step(st, req) == cc.step(st, req)
        assert vm.last.solution.iterations == cc.last.solution.iterations
    built = cc.problem.library.stat().st_mtime_ns
    again, _ = _controller({**small, "compiled": True})
    assert again.problem.library == cc.problem.library
    assert again.problem.library.stat().st_mtime_ns == built
    assert list(tmp_path.glob("*.so")) == [cc.problem.library]


def test_cold_solve_out_of_iterations_warm_starts_the_next_step() -> None:
    """From rest, a cold waypoint 2.1 m away, 0.5 m deeper and 0.3 rad turned (the mission's
    LOS-to-holonomic handover right after a start near the panel) exhausts the SQP's 25
    iterations: that step falls back to the PID and its iterate warm-starts the next, so the
    MPC solves on the next step instead of restarting cold and failing step after step (it
    once fell back for 2 s on end in a docking)."""
    ctrl, _ = _controller()
    h = math.radians(15.0)
    start = NedPose(14.6 - 4.0 * math.cos(h), 4.0 - 4.0 * math.sin(h), 2.5, 0.0, 0.0, 0.3)
    req = WaypointRequest(12.6, 4.0, 3.0, 0.0)
    ctrl.step(VehicleState(0.0, start, BodyTwist()), req)
    assert ctrl.last.used_fallback and "Maximum_Iterations_Exceeded" in ctrl.last.reason
    for k in range(1, 6):
        ctrl.step(VehicleState(0.05 * k, start, BodyTwist()), req)
        assert not ctrl.last.used_fallback, (k, ctrl.last.reason)
    assert ctrl.fallback_count == 1


def test_a_failed_warm_step_from_an_unconverged_iterate_starts_cold_again() -> None:
    """The unconverged iterate seeds one warm step only: if that fails as well, the plan is
    dropped and the next step starts cold (kept, a failed plan could seed failure after
    failure: a realistic-profile docking once fell back on half its steps)."""
    ctrl, _ = _controller({"max_iterations": 1})  # cold SQP fails; warm RTI steps run one QP
    x = np.array([8.0, 4.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    req = WaypointRequest(10.5, 4.0, 3.0, 1.2)
    ctrl.step(_state(0.0), req)
    assert ctrl.last.used_fallback and ctrl._plan_unconverged
    assert ctrl._warm_start(x, 0.05, "waypoint")[1] is not None  # the iterate seeds the next
    ctrl.mcfg = ctrl.mcfg.model_copy(update={"fault_injection_after_steps": 1})
    ctrl.step(_state(0.05), req)  # the warm step fails (fault injection)
    assert ctrl.last.used_fallback
    assert ctrl._plan is None and not ctrl._plan_unconverged
    assert ctrl._warm_start(x, 0.1, "waypoint")[1] is None  # cold again
