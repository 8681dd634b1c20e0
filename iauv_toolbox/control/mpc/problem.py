"""The MPC's optimal-control problem: CasADi NLP, built once, solved per control step.

Optimal-control problem (multiple shooting, built once, parameters for everything that
changes between calls), over the horizon ``k = 0 .. N-1`` with step ``h``:

.. math::

    \\min_{f_0..f_{N-1},\\, x_1..x_N} \\sum_{k=1}^{N} c_k \\left(
        \\lVert e_{pose}(x_k) \\rVert^2_{Q_p} + \\lVert \\nu_k - \\nu^{ref} \\rVert^2_{Q_v} \\right)
      + \\sum_{k=0}^{N-1} r \\lVert f_k \\rVert^2 + r_\\Delta \\lVert f_k - f_{k-1} \\rVert^2

    \\text{s.t.}\\quad x_{k+1} = F(x_k, f_k, \\hat d),\\; x_0 = x(t),\\;
    f_{min} \\le f_k \\le f_{max},\\; \\lvert\\nu_k\\rvert \\le \\nu_{max},\\;
    T_{M} f_k = 0,\\; [T_X; T_Y; T_N] f_k = \\tau_{XYN}^{ref} \\text{ (force request only)}

``F`` is RK4 on the 4-DoF model of :mod:`.model` (the vehicle configuration the simulator
uses), ``e_pose`` is the pose error in the yaw frame as eq. (17), ``c_N`` the terminal factor,
``f_{-1}`` the last applied forces, and ``\\hat d`` the body-frame disturbance estimated online
from the prediction residual (:func:`.observer.disturbance_update`). Thruster forces are the
decision variables, so each thruster's limit is a bound; rows of the allocation matrix that
the shared allocator solves for but the model does not control (pitch M) are constrained to
zero, so the allocator reproduces the planned forces exactly. Under a force request the surge / sway
velocity bounds are dropped: the fixed X / Y force determines those velocities. Docked (a force
request with ``hold_position_ne_m``) the sway force and the yaw moment are the contact hold's
(:mod:`..contact_hold`, computed by the PID fallback that runs every step) and fixed as well, so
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

With ``MpcConfig.solver = "rti_qrqp"`` a warm-started step is the real-time iteration of
:mod:`.rti` instead: one linearisation at the shifted plan and one QP, its full step taken,
so the effort per step no longer depends on how far the optimum moved; cold starts are
still solved by ``sqpmethod`` to convergence. The NLP is the same.

Most of a solve is the evaluation of the NLP's functions (at horizon 20 the Hessian alone is
139 k virtual-machine instructions) and the QP; with ``MpcConfig.compiled`` the functions are
evaluated from compiled C (:mod:`.codegen`), with the same iterates.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ...config.mpc import MpcConfig
from .codegen import compiled_library, default_cache_dir
from .model import N_DIST, N_STATE, MpcModelParams, discrete_dynamics
from .rti import RealTimeIteration
from .targets import N_REF, MpcTarget

FloatArray = NDArray[np.float64]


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
    cpu_time_s : float
        CPU time of the calling thread during the solve (for reporting only; unlike the
        wall-clock time it does not grow with other processes' load) [s].
    forces_n : (N, n) planned thruster forces [N].
    states : (N + 1, 8) predicted states (row 0 the measured one).
    """

    success: bool
    status: str
    iterations: int
    solve_time_s: float
    cpu_time_s: float
    forces_n: FloatArray
    states: FloatArray
    w: FloatArray
    lam_g: FloatArray
    lam_x: FloatArray
    qp_solves: int = -1
    """QPs solved (``sqp_qrqp``: one per SQP iteration; ``rti_qrqp``: ``rti_iterations``;
    -1 for IPOPT)."""
    qp_iterations: int = -1
    """Active-set iterations over those QPs (``rti_qrqp`` only; -1 otherwise)."""
    qp_restarts: int = 0
    """Restarts of a QP whose reported solution broke a bound (``rti_qrqp`` only)."""
    qp_rescues: int = 0
    """QPs ``qrqp`` failed that ``rti_rescue_qp`` solved (``rti_qrqp`` only)."""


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
    zero_rows : (m, n) allocation-matrix rows the model leaves out, whose wrench is held at a
        given value, zero unless :meth:`solve` is told otherwise (e.g. pitch M).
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
        self._rollout = F.mapaccum("rollout", N)  # x_1 .. x_N under given forces, one call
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
                path.append(ca.mtimes(zr, f_k))  # unmodelled allocated rows (pitch M) = given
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

        def lagrangian_hessian(kind: str) -> ca.SX:
            if kind == "exact":  # residual and dynamics curvature
                return ca.hessian(lam_f * ca.dot(rv, rv) + ca.dot(lam_g, gv), wv)[0]
            # 2 J_r^T J_r: PSD, without the curvature of the residuals and of the dynamics
            jr = ca.jacobian(rv, wv)
            h = 2.0 * lam_f * ca.mtimes(jr.T, jr)
            if kind == "gauss_newton_dynamics":
                h = h + ca.hessian(ca.dot(lam_g, gv), wv)[0]
            return h

        h_lag = lagrangian_hessian(cfg.hessian)
        hess = ca.Function(
            "nlp_hess_l",
            [wv, P, lam_f, lam_g],
            [h_lag if cfg.solver != "ipopt" else ca.triu(h_lag)],  # IPOPT takes the upper half
            ["x", "p", "lam_f", "lam_g"],
            ["hess_gamma_x_x"],
        )
        self.library: Path | None = None
        """The compiled library the solver's functions come from (``MpcConfig.compiled``)."""
        self.rti: RealTimeIteration | None = None
        """The real-time iteration (``solver = "rti_qrqp"``) for warm starts."""
        if cfg.solver == "rti_qrqp":
            rti_hess = hess
            if cfg.rti_hessian not in ("same", cfg.hessian):
                rti_h = lagrangian_hessian(cfg.rti_hessian)
                rti_hess = ca.Function("rti_hess_l", [wv, P, lam_f, lam_g], [rti_h])
            self.rti = self._make_rti(nlp, rti_hess)
        self.solver = self._make_solver(nlp, hess)  # rti_qrqp: for cold starts

        # constant bounds; per-call parts are filled in solve()
        self.lbx = np.full(self.nx, -np.inf)
        self.ubx = np.full(self.nx, np.inf)
        for k in range(N):
            b = k * self.stage
            self.lbx[b : b + nu] = params.force_min_n
            self.ubx[b : b + nu] = params.force_max_n
        self.lbg = np.zeros(self.ng)
        self.ubg = np.zeros(self.ng)
        # (N, 4) indices of the predicted body velocities in w, (N, 3) of the X / Y / N rows in g
        stages = np.arange(N)[:, None]
        self._velocity_index = stages * self.stage + nu + 4 + np.arange(4)
        self._fixed_index = stages * self._stage_g + N_STATE + np.arange(3)
        # (N, m) indices of the unmodelled allocated rows (pitch M) in g
        self._row_index = stages * self._stage_g + N_STATE + 3 + np.arange(n_path - 3)

    def _make_solver(self, nlp: dict[str, ca.SX], hess: ca.Function) -> ca.Function:
        c = self.cfg
        opts: dict[str, Any] = {"hess_lag": hess, "error_on_fail": False}
        self._stop: _WallClockStop | None = None
        if c.wall_clock_budget_enabled:
            self._stop = _WallClockStop(self.nx, self.ng, self.np_, c.wall_clock_budget_s)
            opts["iteration_callback"] = self._stop
        if c.solver in ("sqp_qrqp", "rti_qrqp"):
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
            return self._build(nlp, "sqpmethod", opts)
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
        return self._build(nlp, "ipopt", opts)

    def _make_rti(self, nlp: dict[str, ca.SX], hess: ca.Function) -> RealTimeIteration:
        """The real-time iteration (its QP data function is compiled with the solver's)."""
        c = self.cfg
        return RealTimeIteration(
            nlp["x"],
            nlp["p"],
            nlp["f"],
            nlp["g"],
            hess,
            c.qp_max_iterations,
            c.tolerance,
            c.rti_qp_restarts,
            rescue_solver=None if c.rti_rescue_qp == "none" else c.rti_rescue_qp,
        )

    def _build(self, nlp: dict[str, ca.SX], plugin: str, opts: dict[str, Any]) -> ca.Function:
        """The solver; with ``MpcConfig.compiled`` its functions come from compiled C code."""
        solver = ca.nlpsol("mpc", plugin, nlp, opts)
        c = self.cfg
        if not c.compiled:
            return solver
        # the same functions the interpreted solver evaluates, generated as C (cached)
        funcs = [solver.oracle()] + [solver.get_function(n) for n in solver.get_function()]
        if self.rti is not None:
            funcs.append(self.rti.data_function)
        cache = Path(c.compile_cache_dir) if c.compile_cache_dir else default_cache_dir()
        lib = compiled_library(funcs, cache, c.compiler, c.compile_flags)
        self.library = lib
        if self.rti is not None:
            self.rti.data = ca.external(self.rti.data_function.name(), str(lib))
        opts = {**opts, "hess_lag": ca.external("nlp_hess_l", str(lib))}
        return ca.nlpsol("mpc", plugin, str(lib), opts)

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
        """A cold start: hold ``f0`` and roll the model out from ``x0`` (the CasADi form, one
        call for the horizon: the numpy twin took tens of milliseconds)."""
        forces = np.tile(np.asarray(f0, dtype=np.float64)[:, None], (1, self.N))
        dist = np.tile(np.asarray(d, dtype=np.float64)[:, None], (1, self.N))
        states = np.asarray(self._rollout(x0, forces, dist), dtype=np.float64)
        return np.vstack([forces, states]).T.ravel()  # stage k: [f_k, x_{k+1}]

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
        row_values: FloatArray | None = None,
    ) -> MpcSolution:
        """Solve from state ``x0`` (8,) for ``target`` with disturbance ``d_hat`` (4,).

        ``w0`` is the initial guess (``initial_guess`` or ``shifted``), ``lam0`` the
        multipliers (g then x) to start from. ``force_fixed_override`` replaces the X / Y / N
        equality (NaN = free; used for fault injection). ``row_values`` (m,) sets the wrench
        of the unmodelled allocated rows (``zero_rows``, e.g. the pitch levelling moment M) at
        every stage [N m]; zero when omitted.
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
            lbx[self._velocity_index] = -lim  # every predicted state 1 .. N
            ubx[self._velocity_index] = lim
        lbg, ubg = self.lbg.copy(), self.ubg.copy()
        free = np.isnan(fxy)  # X / Y / N rows: fixed to the request's value, or unbounded
        lbg[self._fixed_index] = np.where(free, -np.inf, fxy)
        ubg[self._fixed_index] = np.where(free, np.inf, fxy)
        if row_values is not None and self._row_index.size:
            lbg[self._row_index] = ubg[self._row_index] = row_values
        args: dict[str, Any] = {
            "x0": w0,
            "p": p,
            "lbx": lbx,
            "ubx": ubx,
            "lbg": lbg,
            "ubg": ubg,
        }
        if self.rti is not None and lam0 is not None:
            return self._solve_rti(x0, args, lam0)
        if lam0 is not None:
            args["lam_g0"] = lam0[: self.ng]
            args["lam_x0"] = lam0[self.ng :]
        if self._stop is not None:
            self._stop.started = time.perf_counter()
        t0, c0 = time.perf_counter(), time.thread_time()
        out = self.solver(**args)
        dt, cpu = time.perf_counter() - t0, time.thread_time() - c0
        st = self.solver.stats()
        w = np.asarray(out["x"], dtype=np.float64).ravel()
        forces, states = self.unpack(w, x0)
        return MpcSolution(
            success=bool(st.get("success", False)),
            status=str(st.get("return_status", "unknown")),
            iterations=int(st.get("iter_count", -1)),
            solve_time_s=dt,
            cpu_time_s=cpu,
            forces_n=forces,
            states=states,
            w=w,
            lam_g=np.asarray(out["lam_g"], dtype=np.float64).ravel(),
            lam_x=np.asarray(out["lam_x"], dtype=np.float64).ravel(),
            qp_solves=int(st.get("n_call_QP", -1)) if self.cfg.solver != "ipopt" else -1,
        )

    def _solve_rti(self, x0: FloatArray, args: dict[str, Any], lam0: FloatArray) -> MpcSolution:
        """``solve`` by the real-time iteration: ``min(rti_iterations, max_iterations)``
        linearisations and QPs from the warm start, each step taken in full."""
        assert self.rti is not None
        c = self.cfg
        t0, c0 = time.perf_counter(), time.thread_time()
        r = self.rti.step(
            args["x0"],
            args["p"],
            (args["lbx"], args["ubx"], args["lbg"], args["ubg"]),
            lam0[: self.ng],
            lam0[self.ng :],
            iterations=min(c.rti_iterations, c.max_iterations),
            budget_s=c.wall_clock_budget_s if c.wall_clock_budget_enabled else None,
        )
        dt, cpu = time.perf_counter() - t0, time.thread_time() - c0
        forces, states = self.unpack(r.w, x0)
        return MpcSolution(
            success=r.success,
            status=r.status,
            iterations=r.iterations,
            solve_time_s=dt,
            cpu_time_s=cpu,
            forces_n=forces,
            states=states,
            w=r.w,
            lam_g=r.lam_g,
            lam_x=r.lam_x,
            qp_solves=r.iterations,
            qp_iterations=r.qp_iterations,
            qp_restarts=r.qp_restarts,
            qp_rescues=r.qp_rescues,
        )
