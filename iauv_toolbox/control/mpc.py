"""CasADi model-predictive controller: the ``mpc`` back end of the Controller contract.

Optimal-control problem (multiple shooting, built once, parameters for everything that
changes between calls), over the horizon ``k = 0 .. N-1`` with step ``h``:

.. math::

    \\min_{f_0..f_{N-1},\\, x_1..x_N} \\sum_{k=1}^{N} c_k \\left(
        \\lVert e_{pose}(x_k) \\rVert^2_{Q_p} + \\lVert \\nu_k - \\nu^{ref} \\rVert^2_{Q_v} \\right)
      + \\sum_{k=0}^{N-1} r \\lVert f_k \\rVert^2 + r_\\Delta \\lVert f_k - f_{k-1} \\rVert^2

    \\text{s.t.}\\quad x_{k+1} = F(x_k, f_k, \\hat d),\\; x_0 = x(t),\\;
    f_{min} \\le f_k \\le f_{max},\\; \\lvert\\nu_k\\rvert \\le \\nu_{max},\\;
    T_{M} f_k = 0,\\; [T_X; T_Y; T_N] f_k = \\tau_{XYN}^{ref} \\text{ (force request only)}

``F`` is RK4 on the 4-DoF model of :mod:`.mpc_model` (the vehicle configuration the simulator
uses), ``e_pose`` is the pose error in the yaw frame as eq. (17), ``c_N`` the terminal factor,
``f_{-1}`` the last applied forces, and ``\\hat d`` the body-frame disturbance estimated online
from the prediction residual (:func:`disturbance_update`). Thruster forces are the decision
variables, so each thruster's limit is a bound; rows of the allocation matrix that the shared
allocator solves for but the model does not control (pitch M) are constrained to zero, so
the allocator reproduces the planned forces exactly. Under a force request the surge / sway
velocity bounds are dropped: the fixed X / Y force determines those velocities. Docked (a force
request with ``hold_position_ne_m``) the sway force and the yaw moment are the contact hold's
(:mod:`.contact_hold`, computed by the PID fallback that runs every step) and fixed as well, so
the MPC keeps only depth: seated, sway and yaw have millimetres of play or none, which its
model (free water) does not describe.

The solver gets the Gauss-Newton Hessian ``2 J_r^T J_r`` of the least-squares cost plus the
exact curvature of the dynamics constraints, ``sum_i lambda_i nabla^2 g_i``
(``MpcConfig.hessian``): CasADi's ``sqpmethod`` with the ``qrqp`` QP solver then converges in
a few iterations from the shifted previous plan. Plain Gauss-Newton (no constraint curvature)
converges only linearly once the multipliers of the dynamics are large (a large yaw error with
the yaw rate at its limit).
The plan is shifted as the warm start only while the request kind stays the same; after a
change (e.g. waypoint to force) the constraint set and the weights differ, so the solve starts
cold (the model rolled out under the last forces, no multipliers).

Every call checks the solver's ``stats()['success']`` and the output (finite, within the
thruster limits); on failure the step is the PID cascade's, which runs every step with its
velocity integrators tracking the MPC's output so the switch is bumpless. Counts in
``steps``, ``fallback_count``, ``fallback_fraction``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..config.mpc import MpcConfig
from ..config.root import Config
from ..geometry.rotations import wrap_angle
from ..interfaces.controller import (
    ForceRequest,
    Request,
    VelocityRequest,
    WaypointRequest,
    invalid_input,
)
from ..types import BodyWrench, VehicleState
from .allocation import WRENCH_AXES, Allocator
from .contact_hold import ContactHold
from .feedforward import AXES_6DOF
from .mpc_model import (
    CONTROLLED_ROWS,
    N_DIST,
    N_STATE,
    MpcModelParams,
    discrete_dynamics,
    discrete_dynamics_dt,
    model_params,
    step_np,
)

FloatArray = NDArray[np.float64]

log = logging.getLogger(__name__)

N_REF = 4
"""Length of each reference / weight block (surge-or-along, sway-or-across, heave/depth, yaw)."""


# ---------------------------------------------------------------------------------------------
# Requests -> references and weights (pure)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MpcTarget:
    """What a request asks of the optimiser (all (4,) arrays, DoF order surge, sway, heave, yaw).

    Attributes
    ----------
    mode : str
        ``"waypoint"``, ``"velocity"``, ``"force"`` or ``"contact"`` (docked force request).
    pose_ref : [north, east, down, yaw] [m, rad]; yaw unwrapped to within pi of the state's.
    velocity_ref : [u, v, w, r] [m/s, rad/s].
    pose_weight, velocity_weight : weights of the pose and velocity errors.
    force_fixed : (3,) body X, Y force [N] and yaw moment N [N m] the plan must produce, NaN
        where free.
    """

    mode: str
    pose_ref: FloatArray
    velocity_ref: FloatArray
    pose_weight: FloatArray
    velocity_weight: FloatArray
    force_fixed: FloatArray


def request_target(
    request: Request,
    state: VehicleState,
    cfg: MpcConfig,
    velocity_limit: FloatArray,
    contact_xyn: tuple[float, float, float] | None = None,
) -> MpcTarget:
    """Translate a request into references and weights for the optimiser.

    Waypoint: pose error weighted, velocity towards zero. Velocity: velocity error weighted
    (clipped to ``velocity_limit``), heave / yaw replaced by holding ``hold_depth_m`` /
    ``hold_yaw_rad`` when given. Force: body X (and Y) force fixed, sway free, depth and yaw
    held; with ``contact_xyn`` (docked: the push, the contact hold's sway force [N] and yaw
    moment [N m], as the thrusters can produce them together) X, Y and N are fixed to those
    and only depth is held.
    """
    p = state.pose
    qp = np.asarray(cfg.pose_weight, dtype=np.float64)
    qv = np.asarray(cfg.velocity_weight, dtype=np.float64)
    qt = np.asarray(cfg.velocity_tracking_weight, dtype=np.float64)
    zero = np.zeros(N_REF)
    free = np.full(3, np.nan)

    def unwrap(yaw: float) -> float:
        return p.yaw_rad + float(wrap_angle(yaw - p.yaw_rad))

    if isinstance(request, WaypointRequest):
        ref = np.array([request.north_m, request.east_m, request.down_m, unwrap(request.yaw_rad)])
        return MpcTarget("waypoint", ref, zero.copy(), qp.copy(), qv.copy(), free)
    if isinstance(request, VelocityRequest):
        vel = np.clip(
            [request.u_m_s, request.v_m_s, request.w_m_s, request.r_rad_s],
            -velocity_limit,
            velocity_limit,
        )
        ref = np.array([p.north_m, p.east_m, p.down_m, p.yaw_rad])
        wp = zero.copy()
        wv = qt.copy()
        for i, hold in ((2, request.hold_depth_m), (3, request.hold_yaw_rad)):
            if hold is not None:
                ref[i] = hold if i == 2 else unwrap(hold)
                wp[i], wv[i], vel[i] = qp[i], qv[i], 0.0
        return MpcTarget("velocity", ref, vel, wp, wv, free)
    if isinstance(request, ForceRequest):
        ref = np.array([p.north_m, p.east_m, request.hold_depth_m, unwrap(request.hold_yaw_rad)])
        wp = np.array([0.0, 0.0, qp[2], qp[3]])
        wv = np.array([0.0, 0.0, qv[2], qv[3]])
        if contact_xyn is not None:
            # N fixed leaves yaw no freedom; its weights stay (they change nothing but keep
            # the reduced Hessian well conditioned: without them qrqp finds no descent)
            fixed = np.array(contact_xyn, dtype=np.float64)
            return MpcTarget("contact", ref, zero.copy(), wp, wv, fixed)
        fixed = np.array([request.x_n, request.y_n, np.nan])
        return MpcTarget("force", ref, zero.copy(), wp, wv, fixed)
    raise TypeError(f"controller: unknown request type {type(request).__name__}")


# ---------------------------------------------------------------------------------------------
# Disturbance observer (pure function + the controller keeps its state)
# ---------------------------------------------------------------------------------------------


def lagged_mean_force(
    f_start: FloatArray, f_cmd: FloatArray, time_constant_s: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Mean and end value of a first-order lag driven by ``f_cmd`` over ``dt`` [s].

    ``f(t) = f_cmd + (f_start - f_cmd) exp(-t / T)``; returns (mean over [0, dt], f(dt)).
    """
    a = np.exp(-dt / time_constant_s)
    mean = f_cmd + (f_start - f_cmd) * time_constant_s / dt * (1.0 - a)
    return mean, f_cmd + (f_start - f_cmd) * a


def disturbance_update(
    d_hat: FloatArray,
    x_prev: FloatArray,
    f_applied: FloatArray,
    nu_meas: FloatArray,
    dt: float,
    params: MpcModelParams,
    time_constant_s: FloatArray,
    limit: FloatArray,
    substeps: int = 1,
    step: Callable[..., Any] | None = None,
) -> FloatArray:
    """One step of the disturbance observer (body frame [X, Y, Z, N]).

    The model predicts the body velocity after ``dt`` from ``x_prev`` with the forces
    ``f_applied`` and the estimate ``d_hat``; what it missed, ``M (nu_meas - nu_pred) / dt``, is
    added to ``d_hat`` through a first-order filter of time constant ``time_constant_s``::

        d <- clip(d + (1 - exp(-dt / T)) M (nu_meas - nu_pred) / dt, -limit, limit)

    ``step(x, f, d, dt)`` integrates the model (default: the numpy twin :func:`step_np`; the
    controller passes the compiled CasADi twin, :func:`discrete_dynamics_dt`, which is faster).
    """
    if step is None:
        x_pred = step_np(x_prev, f_applied, d_hat, params, dt, substeps)
    else:
        x_pred = np.asarray(step(x_prev, f_applied, d_hat, dt), dtype=np.float64).ravel()
    residual = nu_meas - x_pred[4:8]
    implied = params.inertia * residual / dt
    gain = 1.0 - np.exp(-dt / time_constant_s)
    return np.clip(d_hat + gain * implied, -limit, limit)


# ---------------------------------------------------------------------------------------------
# The optimal-control problem
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MpcSolution:
    """One solve of the optimal-control problem.

    Attributes
    ----------
    success : bool
        ``stats()['success']`` of the solver.
    status : str
        The solver's return status.
    iterations : int
        NLP iterations used.
    solve_time_s : float
        Wall-clock time of the solve (for reporting only; never used to decide) [s].
    forces_n : (N, n) planned thruster forces [N].
    states : (N + 1, 8) predicted states (row 0 the measured one).
    """

    success: bool
    status: str
    iterations: int
    solve_time_s: float
    forces_n: FloatArray
    states: FloatArray
    w: FloatArray
    lam_g: FloatArray
    lam_x: FloatArray


class _WallClockStop(ca.Callback):  # type: ignore[misc]
    """Iteration callback that stops the solver once the real-time budget is spent."""

    def __init__(self, nx: int, ng: int, np_: int, budget_s: float) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.np_ = nx, ng, np_
        self.budget_s = budget_s
        self.started = time.perf_counter()
        self.construct("wall_clock_stop", {})

    def get_n_in(self) -> int:
        return int(ca.nlpsol_n_out())

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return str(ca.nlpsol_out(i))

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        if n == "lam_p":
            return ca.Sparsity.dense(self.np_)
        return ca.Sparsity(0, 0)

    def eval(self, arg: Any) -> list[int]:
        # nonzero return value asks the solver to stop
        return [1 if time.perf_counter() - self.started > self.budget_s else 0]


class MpcProblem:
    """The NLP of the module docstring, built once for a model, configuration and limits.

    Parameters
    ----------
    params : MpcModelParams
        Prediction model (from the vehicle configuration).
    cfg : MpcConfig
        Horizon, step, weights, solver and caps.
    velocity_limit : (4,) bounds on |u|, |v|, |w|, |r| [m/s, rad/s].
    zero_rows : (m, n) allocation-matrix rows whose wrench must be zero (e.g. pitch M).
    """

    def __init__(
        self,
        params: MpcModelParams,
        cfg: MpcConfig,
        velocity_limit: FloatArray,
        zero_rows: FloatArray,
    ) -> None:
        self.params, self.cfg = params, cfg
        self.N, self.h = cfg.horizon_steps, cfg.step_s
        self.nu = params.n_thrusters
        self.velocity_limit = np.asarray(velocity_limit, dtype=np.float64)
        N, nu, h = self.N, self.nu, self.h
        F = discrete_dynamics(params, h, cfg.integrator_substeps)
        # parameters: x0, pose ref, velocity ref, sqrt weights (pose, velocity), d, f_prev
        self.np_ = N_STATE + 4 * N_REF + N_DIST + nu
        P = ca.SX.sym("p", self.np_)
        o = 0
        x0 = P[o : o + N_STATE]
        o += N_STATE
        pose_ref, vel_ref = P[o : o + 4], P[o + 4 : o + 8]
        sq_p, sq_v = P[o + 8 : o + 12], P[o + 12 : o + 16]
        o += 16
        d = P[o : o + N_DIST]
        f_prev = P[o + N_DIST : o + N_DIST + nu]

        tam = params.tam
        fixed_rows = ca.DM(tam[[0, 1, 5], :])  # X, Y, N: fixed under force / contact requests
        zr = ca.DM(zero_rows) if zero_rows.size else None
        n_path = 3 + (zero_rows.shape[0] if zero_rows.size else 0)
        sq_r = math.sqrt(cfg.effort_weight)
        sq_dr = math.sqrt(cfg.effort_rate_weight)
        sq_term = math.sqrt(cfg.terminal_weight_factor)

        w: list[ca.SX] = []
        g: list[ca.SX] = []
        res: list[ca.SX] = []
        x_k = x0
        f_last = f_prev
        for k in range(N):
            f_k = ca.SX.sym(f"f{k}", nu)
            x_next = ca.SX.sym(f"x{k + 1}", N_STATE)
            w += [f_k, x_next]
            g.append(F(x_k, f_k, d) - x_next)  # x_{k+1} = F(x_k, f_k, d)
            path = [ca.mtimes(fixed_rows, f_k)]
            if zr is not None:
                path.append(ca.mtimes(zr, f_k))  # unmodelled allocated rows (pitch) = 0
            g.append(ca.vertcat(*path))
            res += [sq_r * f_k, sq_dr * (f_k - f_last)]
            c = sq_term if k == N - 1 else 1.0
            cy, sy = ca.cos(x_next[3]), ca.sin(x_next[3])
            dn, de = pose_ref[0] - x_next[0], pose_ref[1] - x_next[1]
            e_pose = ca.vertcat(  # eq. (17): yaw-frame position error, depth, yaw
                cy * dn + sy * de,
                -sy * dn + cy * de,
                pose_ref[2] - x_next[2],
                pose_ref[3] - x_next[3],
            )
            res += [c * sq_p * e_pose, c * sq_v * (vel_ref - x_next[4:8])]
            x_k, f_last = x_next, f_k
        wv, gv, rv = ca.vertcat(*w), ca.vertcat(*g), ca.vertcat(*res)
        self.nx, self.ng = int(wv.numel()), int(gv.numel())
        self.stage = nu + N_STATE
        self.n_path = n_path
        self._stage_g = N_STATE + n_path
        nlp = {"x": wv, "p": P, "f": ca.dot(rv, rv), "g": gv}
        lam_f = ca.SX.sym("lam_f")
        lam_g = ca.SX.sym("lam_g", self.ng)
        if cfg.hessian == "exact":  # residual and dynamics curvature
            h_lag = ca.hessian(lam_f * ca.dot(rv, rv) + ca.dot(lam_g, gv), wv)[0]
        else:
            # 2 J_r^T J_r: PSD, without the curvature of the residuals and of the dynamics
            jr = ca.jacobian(rv, wv)
            h_lag = 2.0 * lam_f * ca.mtimes(jr.T, jr)
            if cfg.hessian == "gauss_newton_dynamics":
                h_lag = h_lag + ca.hessian(ca.dot(lam_g, gv), wv)[0]
        hess = ca.Function(
            "nlp_hess_l",
            [wv, P, lam_f, lam_g],
            [h_lag if cfg.solver != "ipopt" else ca.triu(h_lag)],  # IPOPT takes the upper half
            ["x", "p", "lam_f", "lam_g"],
            ["hess_gamma_x_x"],
        )
        self.solver = self._make_solver(nlp, hess)

        # constant bounds; per-call parts are filled in solve()
        self.lbx = np.full(self.nx, -np.inf)
        self.ubx = np.full(self.nx, np.inf)
        for k in range(N):
            b = k * self.stage
            self.lbx[b : b + nu] = params.force_min_n
            self.ubx[b : b + nu] = params.force_max_n
        self.lbg = np.zeros(self.ng)
        self.ubg = np.zeros(self.ng)

    def _make_solver(self, nlp: dict[str, ca.SX], hess: ca.Function) -> ca.Function:
        c = self.cfg
        opts: dict[str, Any] = {"hess_lag": hess, "error_on_fail": False}
        self._stop: _WallClockStop | None = None
        if c.wall_clock_budget_enabled:
            self._stop = _WallClockStop(self.nx, self.ng, self.np_, c.wall_clock_budget_s)
            opts["iteration_callback"] = self._stop
        if c.solver == "sqp_qrqp":
            opts.update(
                qpsol="qrqp",
                qpsol_options={
                    "print_iter": False,
                    "print_header": False,
                    "print_info": False,
                    "error_on_fail": False,
                    "max_iter": c.qp_max_iterations,
                },
                max_iter=c.max_iterations,
                tol_pr=c.tolerance,
                tol_du=c.tolerance,
                print_header=False,
                print_iteration=False,
                print_status=False,
                print_time=False,
            )
            return ca.nlpsol("mpc", "sqpmethod", nlp, opts)
        ipopt: dict[str, Any] = {
            "print_level": 0,
            "sb": "yes",
            "max_iter": c.max_iterations,
            "tol": c.tolerance,
            "warm_start_init_point": "yes",
            "mu_init": 1e-3,
        }
        if c.wall_clock_budget_enabled:
            ipopt["max_wall_time"] = c.wall_clock_budget_s
        opts.update(ipopt=ipopt, print_time=False)
        return ca.nlpsol("mpc", "ipopt", nlp, opts)

    # -------------------------------------------------------------------------------
    def force_index(self, k: int) -> slice:
        """Slice of ``w`` holding the forces of stage ``k``."""
        b = k * self.stage
        return slice(b, b + self.nu)

    def state_index(self, k: int) -> slice:
        """Slice of ``w`` holding the predicted state ``k`` (1 .. N)."""
        b = (k - 1) * self.stage + self.nu
        return slice(b, b + N_STATE)

    def unpack(self, w: FloatArray, x0: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(N, n) forces and (N + 1, 8) states of a decision vector."""
        stages = w.reshape(self.N, self.stage)
        forces = stages[:, : self.nu].copy()
        states = np.vstack([x0, stages[:, self.nu :]])
        return forces, states

    def initial_guess(self, x0: FloatArray, f0: FloatArray, d: FloatArray) -> FloatArray:
        """A cold start: hold ``f0`` and roll the numpy model out from ``x0``."""
        w = np.empty(self.nx)
        x = x0
        for k in range(self.N):
            x = step_np(x, f0, d, self.params, self.h, self.cfg.integrator_substeps)
            w[self.force_index(k)] = f0
            w[self.state_index(k + 1)] = x
        return w

    def shifted(
        self, sol: MpcSolution, elapsed_s: float, x0: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Warm start: the previous plan advanced by ``elapsed_s`` (linear interpolation, the
        end held), and its multipliers shifted by the nearest whole number of stages."""
        t_old = np.arange(self.N + 1) * self.h
        t_new = elapsed_s + np.arange(self.N + 1) * self.h
        states = np.column_stack(
            [np.interp(t_new, t_old, sol.states[:, i]) for i in range(N_STATE)]
        )
        tf_old = np.arange(self.N) * self.h
        forces = np.column_stack(
            [np.interp(t_new[:-1], tf_old, sol.forces_n[:, j]) for j in range(self.nu)]
        )
        w = np.hstack([forces, states[1:]]).ravel()
        s = int(min(max(round(elapsed_s / self.h), 0), self.N))
        lg = sol.lam_g.reshape(self.N, self._stage_g)
        lam_g = np.vstack([lg[s:], np.repeat(lg[-1:], s, axis=0)]).ravel()
        lx = sol.lam_x.reshape(self.N, self.stage)
        lam_x = np.vstack([lx[s:], np.repeat(lx[-1:], s, axis=0)]).ravel()
        return w, np.concatenate([lam_g, lam_x])

    def solve(
        self,
        x0: FloatArray,
        target: MpcTarget,
        d_hat: FloatArray,
        f_prev: FloatArray,
        w0: FloatArray,
        lam0: FloatArray | None = None,
        force_fixed_override: FloatArray | None = None,
    ) -> MpcSolution:
        """Solve from state ``x0`` (8,) for ``target`` with disturbance ``d_hat`` (4,).

        ``w0`` is the initial guess (``initial_guess`` or ``shifted``), ``lam0`` the
        multipliers (g then x) to start from. ``force_fixed_override`` replaces the X / Y / N
        equality (NaN = free; used for fault injection).
        """
        p = np.concatenate(
            [
                x0,
                target.pose_ref,
                target.velocity_ref,
                np.sqrt(target.pose_weight),
                np.sqrt(target.velocity_weight),
                d_hat,
                f_prev,
            ]
        )
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        fxy = target.force_fixed if force_fixed_override is None else force_fixed_override
        if self.cfg.use_velocity_limits:
            # relaxed to the current speed when already faster, so the problem stays feasible
            lim = np.maximum(self.velocity_limit, np.abs(x0[4:8]))
            # a fixed body X / Y force leaves surge / sway no freedom: a bound on them could
            # only be infeasible or, when active, a constraint dependent on the fixed force
            # (a singular QP: the SQP stops with a zero step)
            lim[[0, 1, 3]] = np.where(np.isnan(fxy), lim[[0, 1, 3]], np.inf)
            for k in range(1, self.N + 1):
                sl = self.state_index(k)
                lbx[sl.start + 4 : sl.stop] = -lim
                ubx[sl.start + 4 : sl.stop] = lim
        lbg, ubg = self.lbg.copy(), self.ubg.copy()
        for k in range(self.N):
            b = k * self._stage_g + N_STATE
            for i in range(3):
                if np.isnan(fxy[i]):
                    lbg[b + i], ubg[b + i] = -np.inf, np.inf
                else:
                    lbg[b + i] = ubg[b + i] = fxy[i]
        args: dict[str, Any] = {
            "x0": w0,
            "p": p,
            "lbx": lbx,
            "ubx": ubx,
            "lbg": lbg,
            "ubg": ubg,
        }
        if lam0 is not None:
            args["lam_g0"] = lam0[: self.ng]
            args["lam_x0"] = lam0[self.ng :]
        if self._stop is not None:
            self._stop.started = time.perf_counter()
        t0 = time.perf_counter()
        out = self.solver(**args)
        dt = time.perf_counter() - t0
        st = self.solver.stats()
        w = np.asarray(out["x"], dtype=np.float64).ravel()
        forces, states = self.unpack(w, x0)
        return MpcSolution(
            success=bool(st.get("success", False)),
            status=str(st.get("return_status", "unknown")),
            iterations=int(st.get("iter_count", -1)),
            solve_time_s=dt,
            forces_n=forces,
            states=states,
            w=w,
            lam_g=np.asarray(out["lam_g"], dtype=np.float64).ravel(),
            lam_x=np.asarray(out["lam_x"], dtype=np.float64).ravel(),
        )


# ---------------------------------------------------------------------------------------------
# The controller
# ---------------------------------------------------------------------------------------------


def state_vector(state: VehicleState) -> FloatArray:
    """(8,) prediction state [north, east, down, yaw, u, v, w, r] of a VehicleState."""
    p, t = state.pose, state.twist
    return np.array(
        [p.north_m, p.east_m, p.down_m, p.yaw_rad, t.u_m_s, t.v_m_s, t.w_m_s, t.r_rad_s]
    )


@dataclass(frozen=True)
class MpcStepInfo:
    """What happened in one controller step (for logs and tests)."""

    stamp_s: float
    mode: str
    used_fallback: bool
    reason: str
    """Empty on success; otherwise why the PID cascade's wrench was used."""
    solution: MpcSolution | None
    forces_n: FloatArray
    """(n,) thruster forces the returned wrench stands for [N]."""
    disturbance: FloatArray
    """(4,) disturbance estimate used [N, N, N, N m]."""


class MpcController:
    """Model-predictive controller; implements ``Controller`` as ``"mpc"``.

    Parameters
    ----------
    cfg : Config
        ``cfg.control.mpc`` (horizon, weights, solver, observer), ``cfg.vehicle`` (the
        prediction model, thruster limits, velocity limits), ``cfg.control`` (allocation and
        the PID fallback).
    allocator : Allocator, optional
        The shared allocator (its allocated rows decide which unmodelled rows are held at
        zero); built from ``cfg`` if omitted.

    Attributes
    ----------
    steps, fallback_count : int
        Steps taken and steps where the PID cascade's wrench was used.
    last : MpcStepInfo or None
    disturbance : (4,) current disturbance estimate [N, N, N, N m]
    fallback : PidCascadeController
        Runs every step (kept warm; its velocity integrators track the MPC's output).
    """

    name = "mpc"

    def __init__(self, cfg: Config, allocator: Allocator | None = None) -> None:
        from .cascade import PidCascadeController

        self.cfg = cfg
        self.mcfg = cfg.control.mpc
        self.allocator = allocator or Allocator(cfg.vehicle, cfg.control.allocation)
        self.params = model_params(cfg.vehicle, self.mcfg.abs_smoothing_m_s)
        vl = cfg.vehicle.velocity_limits
        self.velocity_limit = np.array(
            [vl.surge_m_s, vl.sway_m_s, vl.heave_m_s, vl.yaw_rate_rad_s], dtype=np.float64
        )
        modelled = set(CONTROLLED_ROWS)
        extra = [int(r) for r in self.allocator.allocated_rows if int(r) not in modelled]
        self.zero_rows = (
            self.params.tam[extra, :] if extra else np.zeros((0, self.params.n_thrusters))
        )
        self.zero_row_names = [WRENCH_AXES[r] for r in extra]
        self.problem = MpcProblem(self.params, self.mcfg, self.velocity_limit, self.zero_rows)
        self.fallback = PidCascadeController(cfg, allocator=self.allocator)
        dob = self.mcfg.disturbance_observer
        self._dob_tc = np.asarray(dob.time_constant_s, dtype=np.float64)
        self._dob_limit = np.asarray(dob.limit, dtype=np.float64)
        self._thr_tc = np.array([t.time_constant_s for t in cfg.vehicle.thrusters])
        self._observer_step = discrete_dynamics_dt(self.params, self.mcfg.integrator_substeps)
        self.steps = 0
        self.fallback_count = 0
        self.rejected_inputs = 0
        self.fallback_reasons: dict[str, int] = {}
        self.reset()

    # ------------------------------------------------------------------ contract
    def reset(self) -> None:
        """Forget the plan, the disturbance estimate and the fallback's integrators."""
        n = self.params.n_thrusters
        self.disturbance = np.zeros(N_DIST)
        self._plan: MpcSolution | None = None
        self._plan_stamp: float | None = None
        self._plan_mode = ""
        self._last_x: FloatArray | None = None
        self._last_stamp: float | None = None
        self._f_cmd = np.zeros(n)
        self._f_lagged = np.zeros(n)
        self.last: MpcStepInfo | None = None
        self.fallback.reset()

    @property
    def fallback_fraction(self) -> float:
        """Fraction of steps that used the PID fallback [-]."""
        return self.fallback_count / self.steps if self.steps else 0.0

    def stats(self) -> dict[str, Any]:
        """Counters: steps, fallback_count, fallback_fraction, fallback_reasons."""
        return {
            "steps": self.steps,
            "fallback_count": self.fallback_count,
            "fallback_fraction": self.fallback_fraction,
            "fallback_reasons": dict(self.fallback_reasons),
        }

    def _check(self, state: VehicleState, request: Request) -> FloatArray:
        err = invalid_input(state, request)
        if err is not None:
            self.rejected_inputs += 1
            raise err
        return state_vector(state)

    def _observe(self, x: FloatArray, stamp: float) -> None:
        """Advance the thruster-lag estimate and the disturbance observer to ``stamp``."""
        if self._last_x is None or self._last_stamp is None:
            return
        dt = stamp - self._last_stamp
        dob = self.mcfg.disturbance_observer
        if dt <= 0.0 or dt > dob.max_dt_s:
            self._f_lagged = self._f_cmd.copy()
            return
        f_mean, f_end = lagged_mean_force(self._f_lagged, self._f_cmd, self._thr_tc, dt)
        if dob.enabled:
            self.disturbance = disturbance_update(
                self.disturbance,
                self._last_x,
                f_mean,
                x[4:8],
                dt,
                self.params,
                self._dob_tc,
                self._dob_limit,
                self.mcfg.integrator_substeps,
                step=self._observer_step,
            )
        self._f_lagged = f_end

    def step(self, state: VehicleState, request: Request) -> BodyWrench:
        """Body wrench for ``request`` at ``state.stamp_s``.

        Raises
        ------
        ValueError, TypeError
            Non-finite state or request, unknown request type (counted in ``rejected_inputs``;
            the controller state is untouched).
        """
        x = self._check(state, request)
        stamp = float(state.stamp_s)
        self._observe(x, stamp)
        pid_wrench = self.fallback.step(state, request)  # kept warm every step
        contact = None
        if ContactHold.applies(request):
            # docked: X, Y, N of the fallback's push + contact hold, as the thrusters can
            # produce them together (allocated: saturation scales them, never infeasible)
            tau = self.params.tam @ self.allocator.solve(pid_wrench.as_array()).forces_n
            contact = (float(tau[0]), float(tau[1]), float(tau[5]))
        target = request_target(request, state, self.mcfg, self.velocity_limit, contact)

        fault = 0 <= self.mcfg.fault_injection_after_steps <= self.steps
        override = np.array([self.mcfg.fault_injection_force_n, np.nan, np.nan]) if fault else None
        w0, lam0 = self._warm_start(x, stamp, target.mode)
        sol: MpcSolution | None
        reason = ""
        try:
            sol = self.problem.solve(
                x, target, self.disturbance, self._f_cmd, w0, lam0, force_fixed_override=override
            )
        except RuntimeError as err:  # CasADi raises on e.g. NaN in evaluation
            sol, reason = None, f"solver error: {err}"
        forces = np.zeros(self.params.n_thrusters)
        if sol is not None:
            forces = sol.forces_n[0]
            tol = 1e-6 * (1.0 + np.abs(self.params.force_max_n))
            if not sol.success:
                reason = f"solver status {sol.status}"
            elif not (np.all(np.isfinite(sol.w)) and np.all(np.isfinite(forces))):
                reason = "non-finite solution"
            elif np.any(forces > self.params.force_max_n + tol) or np.any(
                forces < self.params.force_min_n - tol
            ):
                reason = "forces outside thruster limits"

        self.steps += 1
        if reason:
            self.fallback_count += 1
            key = reason.split(":")[0] if reason.startswith("solver error") else reason
            self.fallback_reasons[key] = self.fallback_reasons.get(key, 0) + 1
            first = self.last is None or not self.last.used_fallback
            (log.warning if first else log.debug)(
                "MPC step at t=%.3f s fell back to PID (%s); %d of %d steps",
                stamp,
                reason,
                self.fallback_count,
                self.steps,
            )
            wrench = pid_wrench.as_array()
            forces = self.allocator.solve(wrench).forces_n
            # keep the plan for the next warm start only if it was a usable one
            if sol is not None and not np.all(np.isfinite(sol.w)):
                self._plan = None
        else:
            assert sol is not None
            if self.last is not None and self.last.used_fallback:
                log.info("MPC solves again at t=%.3f s after a PID fallback", stamp)
            forces = np.clip(forces, self.params.force_min_n, self.params.force_max_n)
            wrench = self.params.tam @ forces  # M is zero by constraint where allocated
            unallocated = [i for i in range(6) if i not in self.allocator.allocated_rows]
            wrench[unallocated] = 0.0  # e.g. roll K: unactuated, the allocator ignores it
            self._track_fallback(wrench)
            self._plan, self._plan_stamp, self._plan_mode = sol, stamp, target.mode
        self._f_cmd = forces.copy()
        self._last_x, self._last_stamp = x, stamp
        self.last = MpcStepInfo(
            stamp_s=stamp,
            mode=target.mode,
            used_fallback=bool(reason),
            reason=reason,
            solution=sol,
            forces_n=forces.copy(),
            disturbance=self.disturbance.copy(),
        )
        return BodyWrench.from_array(wrench)

    # ------------------------------------------------------------------ helpers
    def _warm_start(
        self, x: FloatArray, stamp: float, mode: str
    ) -> tuple[FloatArray, FloatArray | None]:
        """Initial guess and multipliers: the last plan shifted to ``stamp`` if it was made for
        the same request kind ``mode`` and is recent enough, otherwise a cold start.

        A plan for another request kind solved another problem (a waypoint plan does not meet
        a force request's X/Y equality, a force plan has no pose error weighted), and its
        multipliers belong to other active constraints: at the push of a docking run (waypoint
        to force) SQP from the shifted waypoint plan took 8 iterations, or failed without its
        multipliers, where the cold start took 3.
        """
        plan, t_plan = self._plan, self._plan_stamp
        if (
            plan is None
            or t_plan is None
            or mode != self._plan_mode
            or not (0.0 <= stamp - t_plan <= self.problem.N * self.problem.h)
        ):
            return self.problem.initial_guess(x, self._f_cmd, self.disturbance), None
        return self.problem.shifted(plan, stamp - t_plan, x)

    def _track_fallback(self, wrench: FloatArray) -> None:
        """Bumpless transfer: move the fallback's velocity integrators so that its output
        equals the MPC's wrench on the axes it closes the loop on (within integral limits)."""
        last = self.fallback.last
        pid = self.fallback.velocity_pid
        if last is None:
            return
        # axes the cascade closes its velocity loop on (force mode: X, Y are open loop)
        active = np.array([last.mode != "force"] * 2 + [True, True])
        diff = wrench[AXES_6DOF] - last.wrench[AXES_6DOF]
        lim = pid.params.integral_limit
        has_i = pid.params.ti_s > 0.0
        integral = np.where(
            active & has_i, np.clip(pid.state.integral + diff, -lim, lim), pid.state.integral
        )
        pid.state = replace(pid.state, integral=integral)
