"""The MPC as a stateful controller: the ``mpc`` back end of the Controller contract.

Each step advances the disturbance observer (:mod:`.observer`), turns the request into a
target (:mod:`.targets`), warm-starts and solves the optimal-control problem
(:mod:`.problem`) and returns the body wrench of the plan's first thruster forces.

Every call checks the solver's ``stats()['success']`` and the output (finite, within the
thruster limits); on failure the step is the PID cascade's, which runs every step with its
velocity integrators tracking the MPC's output so the switch is bumpless. Counts in
``steps``, ``fallback_count``, ``fallback_fraction``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...config.root import Config
from ...interfaces.controller import ForceRequest, Request, invalid_input
from ...types import BodyWrench, VehicleState
from ..allocation import WRENCH_AXES, Allocator
from ..contact_hold import ContactHold
from ..feedforward import AXES_6DOF
from ..latency import LatencyPredictor
from .buffers import FunctionBuffers
from .model import CONTROLLED_ROWS, N_DIST, discrete_dynamics_dt, model_params
from .observer import disturbance_update, lagged_mean_force
from .problem import MpcProblem, MpcSolution
from .targets import request_target

FloatArray = NDArray[np.float64]

log = logging.getLogger(__name__)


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
        from ..cascade import PidCascadeController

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
        self._zero_row_is_m = np.array([a == "m" for a in self.zero_row_names], dtype=bool)
        self.problem = MpcProblem(self.params, self.mcfg, self.velocity_limit, self.zero_rows)
        self.fallback = PidCascadeController(
            cfg, allocator=self.allocator, compensate_latency=False
        )
        # control.latency_compensation_s: plan (and observe) from the state the command acts on
        self.latency = LatencyPredictor(cfg)
        dob = self.mcfg.disturbance_observer
        self._dob_tc = np.asarray(dob.time_constant_s, dtype=np.float64)
        self._dob_limit = np.asarray(dob.limit, dtype=np.float64)
        self._thr_tc = np.array([t.time_constant_s for t in cfg.vehicle.thrusters])
        # the observer's model step, evaluated in place (a plain CasADi call converts its
        # arguments and allocates per call: most of the observer's cost in a closed loop)
        self._observer_f = FunctionBuffers(
            discrete_dynamics_dt(self.params, self.mcfg.integrator_substeps)
        )
        # wrench rows the allocator ignores (e.g. roll K: unactuated)
        allocated = {int(r) for r in self.allocator.allocated_rows}
        self._unallocated = [i for i in range(6) if i not in allocated]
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
        self._plan_unconverged = False  # the plan is a cold solve's unconverged iterate
        self._last_x: FloatArray | None = None
        self._last_stamp: float | None = None
        self._f_cmd = np.zeros(n)
        self._f_lagged = np.zeros(n)
        self.last: MpcStepInfo | None = None
        self.fallback.reset()
        self.latency.reset()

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

    def _observer_step(self, x: FloatArray, f: FloatArray, d: FloatArray, h: float) -> FloatArray:
        """The prediction model's state after ``h`` [s] (``discrete_dynamics_dt``)."""
        return self._observer_f.evaluate(x, f, d, h)[0]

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
        self._check(state, request)
        stamp = float(state.stamp_s)
        state = self.latency.predict(state, load=self.disturbance.tolist())
        x = state_vector(state)
        self._observe(x, stamp)
        pid_wrench = self.fallback.step(state, request)  # kept warm every step
        contact = None
        compliant_n = force_y = None
        docked = ContactHold.applies(request)
        if isinstance(request, ForceRequest):
            # the fallback's wrench as the thrusters can produce it (allocated: saturation
            # scales it, never infeasible). Docked: X, Y, N of its push + contact hold.
            # Engaged push: N of its compliant yaw (rate damped, integral held at
            # engagement), so the funnels set the heading (the plan's own yaw hold and its
            # yaw disturbance estimate would hold it)
            # Push: Y of its open-loop sway, which keeps the lateral load learnt before it.
            tau = self.params.tam @ self.allocator.solve(pid_wrench.as_array()).forces_n
            if docked:
                contact = (float(tau[0]), float(tau[1]), float(tau[5]))
            else:
                force_y = float(tau[1])
                compliant_n = float(tau[5]) if request.compliant_yaw else None
        target = request_target(
            request, state, self.mcfg, self.velocity_limit, contact, compliant_n, force_y
        )

        fault = 0 <= self.mcfg.fault_injection_after_steps <= self.steps
        override = np.array([self.mcfg.fault_injection_force_n, np.nan, np.nan]) if fault else None
        w0, lam0 = self._warm_start(x, stamp, target.mode)
        sol: MpcSolution | None
        reason = ""
        try:
            sol = self.problem.solve(
                x,
                target,
                self.disturbance,
                self._f_cmd,
                w0,
                lam0,
                force_fixed_override=override,
                row_values=self._row_values(pid_wrench),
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
            # a finite iterate the SQP ran out of iterations on is the next step's warm start
            # (its commands were not used): the iterations then go on across steps, as the
            # real-time iteration's do. Cold, every step would restart from the same guess and
            # fail again: a cold waypoint 2.5 m away and turned fell back for 2 s on end.
            # A non-finite iterate is forgotten.
            # Only a cold solve's iterate, and only once: if the warm step from it fails too,
            # the plan is dropped and the next step starts cold again (kept, a failed plan
            # could seed failure after failure).
            finite = sol is not None and bool(np.all(np.isfinite(sol.w)))
            if self._plan_unconverged or (sol is not None and not finite):
                self._plan, self._plan_unconverged = None, False
            elif finite and lam0 is None and reason.startswith("solver status"):
                self._plan, self._plan_stamp, self._plan_mode = sol, stamp, target.mode
                self._plan_unconverged = True
        else:
            assert sol is not None
            if self.last is not None and self.last.used_fallback:
                log.info("MPC solves again at t=%.3f s after a PID fallback", stamp)
            forces = np.clip(forces, self.params.force_min_n, self.params.force_max_n)
            wrench = self.params.tam @ forces  # M: the levelling moment, by constraint
            wrench[self._unallocated] = 0.0  # e.g. roll K: unactuated, the allocator ignores it
            self._track_fallback(wrench)
            self._plan, self._plan_stamp, self._plan_mode = sol, stamp, target.mode
            self._plan_unconverged = False
        self._f_cmd = forces.copy()
        self._last_x, self._last_stamp = x, stamp
        self.latency.record(stamp, wrench[[0, 1, 2, 5]].tolist())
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
    def _row_values(self, pid_wrench: BodyWrench) -> FloatArray:
        """The unmodelled allocated rows' wrench for the plan: the pitch levelling moment of
        the fallback's :class:`~iauv_toolbox.control.pitch_hold.PitchHold` (stepped with it
        every step, so its integral carries over a switch) on M, zero on any other row."""
        return np.where(self._zero_row_is_m, pid_wrench.m_nm, 0.0)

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
