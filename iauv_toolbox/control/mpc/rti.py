"""Real-time iteration (RTI) for the MPC's NLP: a fixed number of full-step SQP iterations.

The converged SQP of :mod:`.problem` iterates until the KKT conditions hold, so its work per
control step grows with how far the warm start is from the solution (a set-point change
takes several iterations). The real-time iteration of Diehl, Bock and Schloeder (2005), as
acados' ``SQP_RTI``, bounds it instead: each control step linearises the NLP once at the
shifted previous plan and solves one QP, and takes its full step. The solution is
refined over the following steps while the system moves (the plan tracks the moving optimum;
repeated at a fixed state the iterates converge to the NLP's solution, as SQP's do).

One iteration, with ``w`` the decision vector, ``p`` the parameters and ``lambda`` the
multipliers of the constraints ``g`` (CasADi's sign convention, ``L = f + lambda^T g``):

.. math::

    \\min_{\\Delta}\\; \\tfrac12 \\Delta^T H(w, \\lambda) \\Delta + \\nabla f(w)^T \\Delta
    \\quad\\text{s.t.}\\quad
    g_{lo} - g(w) \\le J_g(w) \\Delta \\le g_{hi} - g(w),\\;
    w_{lo} - w \\le \\Delta \\le w_{hi} - w

then ``w <- w + Delta`` and ``lambda <- lambda_QP`` (no line search). ``H`` is the Hessian
chosen by ``MpcConfig.hessian``. The QP data (``H``, ``grad f``, ``g``, ``J_g``) come from one
CasADi function evaluation per iteration; the QP is CasADi's ``qrqp``, warm-started with the
shifted multipliers.

Both are evaluated in place (:class:`.buffers.FunctionBuffers`): numpy arrays allocated once,
bound to the functions' inputs and outputs, and one work memory per function. The values are
those of an ordinary call (same functions, same inputs); a call with numpy or ``DM``
arguments instead converts every argument, allocates the function's work vectors and converts
the outputs back, which took about 0.3 ms of the QP data evaluation and 0.4 ms of the QP per
iteration at horizon 20 (measured on one core).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from .buffers import FunctionBuffers

FloatArray = NDArray[np.float64]

MAX_ITER_STATUS = "Maximum_Iterations_Exceeded"
"""Status of a step given no iteration (``MpcConfig.max_iterations = 0``), as sqpmethod's."""
STOPPED_STATUS = "User_Requested_Stop"
"""Status of a step stopped by the wall-clock budget, as sqpmethod's under its callback."""


@dataclass(frozen=True)
class RtiResult:
    """The iterate after a real-time-iteration step.

    Attributes
    ----------
    success : bool
        Every QP solved (``stats()['success']`` of ``qrqp``) within the budget.
    status : str
        ``"Solve_Succeeded"``, the failing QP's status, or one of the module's statuses.
    iterations : int
        Linearisations (= QPs) done.
    qp_iterations : int
        Active-set iterations over all QPs.
    qp_restarts : int
        Restarts of a QP whose reported solution broke a bound (see ``_solve_qp``).
    qp_rescues : int
        QPs ``qrqp`` failed that the rescue solver solved (see ``_solve_qp``).
    w : (nx,) decision vector after the last full step.
    lam_g : (ng,) constraint multipliers (the last QP's).
    lam_x : (nx,) bound multipliers (the last QP's).
    """

    success: bool
    status: str
    iterations: int
    qp_iterations: int
    qp_restarts: int
    w: FloatArray
    lam_g: FloatArray
    lam_x: FloatArray
    qp_rescues: int = 0


class RealTimeIteration:
    """QP data function and QP solver of an NLP, stepped a fixed number of times per call.

    Parameters
    ----------
    w, p : casadi.SX
        Decision vector and parameter symbols of the NLP.
    f, g : casadi.SX
        Cost (scalar) and constraints of the NLP.
    hessian : casadi.Function
        ``(w, p, lam_f, lam_g) -> H``, the full symmetric Hessian approximation.
    qp_max_iterations : int
        Iteration cap of the QP solver.
    feasibility_tolerance : float
        A QP result breaking a simple bound by more than this (times 1 + abs(bound)) is not
        taken (``MpcConfig.tolerance``).
    qp_restarts : int
        Restarts of such a QP from its own result before it counts as failed
        (``MpcConfig.rti_qp_restarts``).
    data : casadi.Function, optional
        A replacement for the QP data function with the same signature
        (e.g. compiled, :meth:`data_function`).
    rescue_solver : str, optional
        CasADi conic plugin that solves a QP ``qrqp`` failed on (``MpcConfig.rti_rescue_qp``).
    """

    def __init__(
        self,
        w: ca.SX,
        p: ca.SX,
        f: ca.SX,
        g: ca.SX,
        hessian: ca.Function,
        qp_max_iterations: int,
        feasibility_tolerance: float,
        qp_restarts: int,
        data: ca.Function | None = None,
        rescue_solver: str | None = None,
    ) -> None:
        self.nx, self.ng = int(w.numel()), int(g.numel())
        lam_g = ca.SX.sym("lam_g", self.ng)
        h = hessian(w, p, 1.0, lam_g)
        jac = ca.jacobian(g, w)
        self.data_function = ca.Function(
            "rti_qp_data",
            [w, p, lam_g],
            [h, ca.gradient(f, w), g, jac],
            ["x", "p", "lam_g"],
            ["h", "grad_f", "g", "jac_g"],
        )
        """``(w, p, lam_g) -> (H, grad f, g, J_g)``: the QP of one iteration."""
        self.data = data if data is not None else self.data_function
        self.qp: ca.Function = ca.conic(
            "rti_qp",
            "qrqp",
            {"h": h.sparsity(), "a": jac.sparsity()},
            {
                "print_iter": False,
                "print_header": False,
                "print_info": False,
                "error_on_fail": False,
                "max_iter": qp_max_iterations,
            },
        )
        self.feasibility_tolerance = feasibility_tolerance
        self.qp_restarts = qp_restarts
        # q and p are empty: left unbound; x0 is bound (zero, or the result on a restart)
        self._qp = FunctionBuffers(self.qp, unbound=("q", "p"))
        self._h_sparsity, self._a_sparsity = h.sparsity(), jac.sparsity()
        self.rescue: ca.Function | None = None
        """Second QP solver for a QP ``qrqp`` failed on (None: the step fails)."""
        if rescue_solver is not None:
            self.rescue = ca.conic(
                "rti_qp_rescue",
                rescue_solver,
                {"h": self._h_sparsity, "a": self._a_sparsity},
                {"error_on_fail": False},
            )

    @property
    def data(self) -> ca.Function:
        """The QP data function in use (:attr:`data_function` or a replacement)."""
        return self._data.function

    @data.setter
    def data(self, function: ca.Function) -> None:
        self._data = FunctionBuffers(function)

    def step(
        self,
        w0: FloatArray,
        p: FloatArray,
        bounds: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
        lam_g0: FloatArray | None = None,
        lam_x0: FloatArray | None = None,
        iterations: int = 1,
        budget_s: float | None = None,
    ) -> RtiResult:
        """``iterations`` full-step SQP iterations from ``w0`` (stops at a failed QP).

        Parameters
        ----------
        w0 : (nx,) linearisation point (the shifted previous plan, or a cold guess).
        p : (np,) parameters.
        bounds : (lbx, ubx, lbg, ubg) of the NLP.
        lam_g0, lam_x0 : multipliers to linearise with and warm-start the QP (zero if None).
        iterations : int
            Linearisations (= QPs) to do; 0 returns ``w0`` as a failure.
        budget_s : float, optional
            Wall-clock budget: exceeded after an iteration, the step fails as stopped.
        """
        lbx, ubx, lbg, ubg = bounds
        w = np.asarray(w0, dtype=np.float64).copy()
        lam_g = np.zeros(self.ng) if lam_g0 is None else np.asarray(lam_g0, dtype=np.float64)
        lam_x = np.zeros(self.nx) if lam_x0 is None else np.asarray(lam_x0, dtype=np.float64)
        started = time.perf_counter()
        status, success, qp_iter, done, restarts = MAX_ITER_STATUS, False, 0, 0, 0
        rescues = 0
        data, qp = self._data, self._qp
        d_in, d_out, q_in, q_out = data.inputs, data.outputs, qp.inputs, qp.outputs
        d_in["p"][:] = p
        for _ in range(iterations):
            d_in["x"][:] = w
            d_in["lam_g"][:] = lam_g
            data()  # H, grad f, g, J_g at (w, p, lam_g)
            g = d_out["g"]
            q_in["h"][:] = d_out["h"]
            q_in["g"][:] = d_out["grad_f"]
            q_in["a"][:] = d_out["jac_g"]
            np.subtract(lbg, g, out=q_in["lba"])
            np.subtract(ubg, g, out=q_in["uba"])
            np.subtract(lbx, w, out=q_in["lbx"])
            np.subtract(ubx, w, out=q_in["ubx"])
            q_in["x0"][:] = 0.0
            q_in["lam_a0"][:] = lam_g
            q_in["lam_x0"][:] = lam_x
            success, status, n_iter, n_restart = self._solve_qp()
            if not success and self.rescue is not None:
                success, rescue_status = self._rescue_qp()
                if success:
                    rescues += 1
                    status = rescue_status
                else:
                    status = f"{status}; rescue: {rescue_status}"
            done += 1
            qp_iter += n_iter
            restarts += n_restart
            if not success:
                break
            w = w + q_out["x"]  # full step, no line search
            lam_g = q_out["lam_a"].copy()
            lam_x = q_out["lam_x"].copy()
            if budget_s is not None and time.perf_counter() - started > budget_s:
                status, success = STOPPED_STATUS, False
                break
        return RtiResult(success, status, done, qp_iter, restarts, w, lam_g, lam_x, rescues)

    def _solve_qp(self) -> tuple[bool, str, int, int]:
        """The QP on the bound inputs: ``(success, status, active-set iterations, restarts)``,
        its solution in the QP buffer's outputs.

        ``qrqp`` can report convergence with simple bounds still violated (seen on cold
        starts: 0.56 N beyond a thruster limit after 48 iterations, with the linear
        constraints met to 1e-13). Such a result is not taken: the same QP is restarted from
        it (its point and active set), up to ``qp_restarts`` times, until the bounds hold to
        ``feasibility_tolerance`` (relative to 1 + |bound|); otherwise the QP has failed.
        """
        qp = self._qp
        q_in, q_out = qp.inputs, qp.outputs
        n_iter = 0
        for restart in range(self.qp_restarts + 1):
            qp()
            st = qp.stats()
            n_iter += int(st.get("iter_count", 0))
            if not st.get("success", False):
                return False, str(st.get("return_status", "QP failed")), n_iter, restart
            x = q_out["x"]
            if self._within_bounds(x):
                return True, "Solve_Succeeded", n_iter, restart
            q_in["x0"][:] = x  # restart from the result: its point and active set
            q_in["lam_x0"][:] = q_out["lam_x"]
            q_in["lam_a0"][:] = q_out["lam_a"]
        return False, "QP_Bounds_Violated", n_iter, self.qp_restarts

    def _within_bounds(self, x: FloatArray) -> bool:
        """``x`` finite and within the QP's simple bounds to ``feasibility_tolerance``
        (relative to 1 + |bound|)."""
        lbx, ubx = self._qp.inputs["lbx"], self._qp.inputs["ubx"]
        tol = self.feasibility_tolerance
        with np.errstate(invalid="ignore"):  # inf - inf on unbounded entries
            return bool(
                np.all(np.isfinite(x))
                and np.all(x >= lbx - tol * (1.0 + np.abs(lbx)))
                and np.all(x <= ubx + tol * (1.0 + np.abs(ubx)))
            )

    def _rescue_qp(self) -> tuple[bool, str]:
        """The QP on the bound inputs by the rescue solver, from a cold start: ``(success,
        status)``; a solution within the bounds (as ``_solve_qp`` checks) is written to the QP
        buffer's outputs.

        ``qrqp`` also fails on convex QPs of this problem (condition number ~2e7): at its
        iteration cap, or reporting a step that breaks a thruster or velocity bound by up to
        20 units after its restarts (12 QPs of realistic seed 7011, 4.9 % of that trial's
        steps on the PID fallback). DAQP, a dual active-set solver for MPC QPs, solved all 12
        within the bounds to 5e-12 with the optimum qpOASES finds.
        """
        assert self.rescue is not None
        q_in, q_out = self._qp.inputs, self._qp.outputs
        out = self.rescue(
            h=ca.DM(self._h_sparsity, q_in["h"]),
            g=q_in["g"],
            a=ca.DM(self._a_sparsity, q_in["a"]),
            lba=q_in["lba"],
            uba=q_in["uba"],
            lbx=q_in["lbx"],
            ubx=q_in["ubx"],
        )
        st = self.rescue.stats()
        status = str(st.get("return_status", "rescue QP failed"))
        if not st.get("success", False):
            return False, status
        x = np.asarray(out["x"], dtype=np.float64).ravel()
        if not self._within_bounds(x):
            return False, "rescue broke a bound"
        q_out["x"][:] = x
        q_out["lam_a"][:] = np.asarray(out["lam_a"], dtype=np.float64).ravel()
        q_out["lam_x"][:] = np.asarray(out["lam_x"], dtype=np.float64).ravel()
        return True, "Solve_Succeeded"
