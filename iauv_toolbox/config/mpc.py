"""MPC back-end configuration (CasADi).

The MPC predicts the 4-DoF (surge, sway, heave, yaw) model of ``vehicle`` over a horizon of
``horizon_steps`` steps of ``step_s`` and optimises the thruster forces directly (bounded per
thruster by the vehicle configuration). Weights multiply squared errors, so each carries
the inverse square of its quantity's unit.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from .base import StrictModel, nonnegative_each, positive_each

#: Four floats, one per controlled degree of freedom: surge/north, sway/east, heave/down, yaw.
Vec4 = tuple[float, float, float, float]

MpcSolver = Literal["sqp_qrqp", "rti_qrqp", "ipopt"]
MpcHessian = Literal["gauss_newton_dynamics", "exact", "gauss_newton"]
MpcRtiHessian = Literal["same", "gauss_newton_dynamics", "exact", "gauss_newton"]


class MpcDisturbanceObserverConfig(StrictModel):
    """Estimate of a constant body-frame disturbance [X, Y, Z, N] from the prediction residual.

    Each control step the observer predicts the body velocity from the last one with the
    model, the (lagged) thruster forces and the current estimate; the residual times the
    inertia over the step is the disturbance the model missed. The estimate follows it with a
    first-order filter of the given time constant, so a steady current or push leaves no
    steady-state error.
    """

    enabled: bool = True
    """Estimate the disturbance; when off the MPC assumes none (and keeps a steady error)."""
    time_constant_s: Vec4 = (2.0, 0.5, 2.0, 2.0)
    """Filter time constant per DoF [s] (surge, sway, heave, yaw); longer = less noise. The
    velocity it compares with the model comes from the EKF's constant-velocity estimate
    (DVL at 5 Hz), so a short one feeds estimate noise back into the pose hold (see
    ``MpcConfig.effort_rate_weight``). Sway is the fast one: it is the axis a lateral load
    (current, perturbation, a tether) pushes, and 1 s there let a 20 N step drive the hold
    5.4 cm off with the smoother thrust; 0.5 s keeps it at 4.4 cm. Known limit: the observer
    takes each command as acting from its measurement's stamp, so a compute latency it does
    not know is read as a disturbance. With the hard profile's 100 ms, 0.5 s in sway closed a
    limit cycle with the plan (hard seed 5000: +-10 cm at 0.2-0.3 m/s at the recovery
    waypoint, the estimate swinging +-30 N in antiphase, TIMEOUT); 1 s docks that seed but
    breaks the 5 cm of the 20 N step."""
    limit: Vec4 = (150.0, 150.0, 150.0, 40.0)
    """Clamp on the estimate's magnitude per DoF [N, N, N, N m]."""
    max_dt_s: float = Field(0.5, gt=0)
    """A control interval longer than this skips the update (a pause, not a disturbance) [s]."""

    _pos = field_validator("time_constant_s", "limit")(positive_each)


class MpcConfig(StrictModel):
    """CasADi model-predictive controller."""

    horizon_steps: int = Field(20, ge=2, le=200)
    """Prediction horizon in steps [-]."""
    step_s: float = Field(0.1, gt=0.0, le=1.0)
    """Prediction step [s]; the controller may be called at another rate (the plan is shifted
    by the elapsed whole steps)."""
    integrator_substeps: int = Field(2, ge=1, le=10)
    """RK4 sub-steps per prediction step [-]. The yaw axis is stiff (I_z / damping is about
    0.05 s), so one RK4 step of 0.1 s is at its stability limit; 2 keeps it accurate."""
    abs_smoothing_m_s: float = Field(0.01, gt=0.0, le=0.1)
    """``|v|`` in the quadratic damping is ``sqrt(v^2 + eps^2)``, smooth for the solver
    [m/s or rad/s]."""

    pose_weight: Vec4 = (200.0, 200.0, 300.0, 200.0)
    """Weight on the pose error in the yaw frame: along, across [1/m^2], depth [1/m^2],
    yaw [1/rad^2]."""
    velocity_weight: Vec4 = (20.0, 20.0, 20.0, 10.0)
    """Weight on body velocity (towards zero) while holding a pose or an axis
    [s^2/m^2, s^2/m^2, s^2/m^2, s^2/rad^2]."""
    velocity_tracking_weight: Vec4 = (400.0, 400.0, 400.0, 400.0)
    """Weight on the body-velocity error of a velocity request
    [s^2/m^2, s^2/m^2, s^2/m^2, s^2/rad^2]."""
    effort_weight: float = Field(1e-4, ge=0.0)
    """Weight on each thruster's squared force [1/N^2]."""
    effort_rate_weight: float = Field(0.02, ge=0.0)
    """Weight on each thruster's squared force change between steps (the first one against
    the last applied force) [1/N^2]. It sets how hard the MPC chases estimate noise. At 0.002
    with a 1 s disturbance observer, the pose hold on EKF estimates (depth 10 Hz, DVL 5 Hz,
    camera 10 Hz) dithered (heave +-1 cm, +-20 N, period ~1.6 s; mean estimated speed just
    above the 2 cm/s the pre-docking waypoint asks for): it took the 100-trial campaign
    25.6 s on average to settle there (up to 120 s) against 5.8 s for the PID. At 0.02 with
    the observer's 2 s (0.5 s in sway) the six slowest of those seeds settle in 3-13 s."""
    terminal_weight_factor: float = Field(5.0, ge=0.0)
    """The last predicted state's pose and velocity weights are this times the stage ones [-]."""
    use_velocity_limits: bool = True
    """Bound the predicted body velocity by ``vehicle.velocity_limits`` (relaxed to the current
    speed when the vehicle is already faster, so the problem stays feasible). Not surge / sway
    under a force request: the fixed X / Y force leaves them no freedom, and an active bound
    on them made the QP singular (a waypoint-to-force switch from rest failed every time)."""

    solver: MpcSolver = "rti_qrqp"
    """NLP solver: ``"sqp_qrqp"``, CasADi ``sqpmethod`` with the ``qrqp`` QP solver, iterated
    to ``tolerance`` every step; ``"rti_qrqp"``, the real-time iteration (Diehl et al. 2005,
    acados' ``SQP_RTI``): each warm-started step does ``rti_iterations`` linearisations at
    the shifted last plan, each one ``qrqp`` QP with its full step, so the work per step is
    bounded (set-point changes no longer cost several SQP iterations) and the plan converges
    to the NLP's solution over the following steps; a cold start (first step, request-kind
    change) is solved by ``sqpmethod`` as with ``"sqp_qrqp"`` (if it runs out of iterations,
    that step falls back to the PID and its iterate is the next step's warm start). Default ``"rti_qrqp"``: in one
    run of benchmarks/mpc_solve.py (horizon 20, one core, CPU time of the solve) median 2.1
    against 3.9 ms and p99 3.3 against 12.6 ms for ``"sqp_qrqp"``, with the same final error
    (1.36 mm) and no fallback; repeated at a fixed state its iterates reach the SQP's solution
    to 2e-7. ``"ipopt"``: IPOPT. All use the Hessian chosen by ``hessian`` (the real-time
    iteration: ``rti_hessian``)."""
    rti_iterations: int = Field(1, ge=1, le=50)
    """Linearisations (each one QP, full step) per warm-started control step with
    ``solver = "rti_qrqp"`` [-]; 1 is the classic real-time iteration. ``max_iterations``
    caps it too (0: every step fails, as with the other solvers)."""
    rti_hessian: MpcRtiHessian = "gauss_newton"
    """Hessian of the real-time iteration's QPs (``solver = "rti_qrqp"``) [-]: ``"same"`` as
    ``hessian`` (which the cold-start SQP uses), or one of its values. Default
    ``"gauss_newton"`` (acados' usual choice): ``2 J_r^T J_r`` is positive semi-definite, so
    every QP is convex, as ``qrqp`` (a convex QP solver) needs. With the dynamics' curvature
    the QP Hessian was indefinite where the dynamics' multipliers are large (12 failing QPs
    of a realistic-profile run, seed 1015 with pitch levelling: 19-22 negative eigenvalues,
    down to -764 against a largest of 7873); ``qrqp`` then ran to its iteration cap (1000 did
    not help) or returned a step breaking thruster and velocity bounds by up to 0.7, and the
    shifted plan failed step after step: 20 of 351 steps on the PID fallback by 18 s, 2 with
    this Hessian (both cold starts). It also evaluates in half the time (0.38 against
    0.83 ms at horizon 20), and repeated at a fixed state its iterates reach the SQP's
    solution."""
    rti_qp_restarts: int = Field(3, ge=0, le=20)
    """With ``solver = "rti_qrqp"``: times a QP is restarted from its own result when ``qrqp``
    reports convergence with a bound still broken beyond ``tolerance`` [-] (seen from cold
    guesses: 0.56 N beyond a thruster limit); after that the step fails (PID fallback)."""
    rti_rescue_qp: Literal["daqp", "qpoases", "none"] = "daqp"
    """QP solver that takes over a real-time iteration's QP when ``qrqp`` fails on it, from a
    cold start, before the step falls back to the PID [-]. ``qrqp`` fails on some convex QPs
    of this problem (condition number ~2e7): realistic seed 7011 had 12 such QPs in a row
    (at its cap, or bounds broken by up to 20 after its restarts) and 4.9 % of its steps on
    the fallback; DAQP (Arnström et al. 2022, a dual active-set solver for MPC QPs) solved all
    twelve within the bounds, to the optimum qpOASES finds. ``"none"``: the step fails."""
    hessian: MpcHessian = "gauss_newton_dynamics"
    """Hessian of the Lagrangian given to the solver [-]: ``"gauss_newton"`` is ``2 J_r^T J_r``
    of the least-squares cost (PSD); ``"gauss_newton_dynamics"`` adds the exact curvature of
    the dynamics constraints weighted by their multipliers; ``"exact"`` also the curvature of
    the cost residuals. Default ``gauss_newton_dynamics``: plain Gauss-Newton drops the
    dynamics' curvature, which matters when its multipliers are large (a waypoint asking for a
    large turn with the yaw rate at its limit, e.g. search / align just after a request
    change, yaw error 1.2-1.5 rad); SQP then converges only linearly (the dual infeasibility
    falls by a factor 0.6-0.7 per iteration, 30-50 iterations to ``tolerance``) and hit the
    ``max_iterations`` cap on up to 1.9 % of a mission's steps (60-trial MPC campaign, seeds
    1025, 1029). With the dynamics' curvature those solves converge in 4-13 iterations. The
    full ``exact`` Hessian converges faster near the solution but is indefinite far from it
    (a cold 3 m + 90 deg step fails with a zero search direction), while the cost's
    Gauss-Newton part keeps this one well conditioned."""
    max_iterations: int = Field(25, ge=0, le=1000)
    """Iteration cap of the NLP solver [-]; bounds the effort per step deterministically.
    0 forces every solve to fail (fault injection: the PID fallback runs)."""
    qp_max_iterations: int = Field(100, ge=1, le=10000)
    """Iteration cap of the QP sub-solver (``sqp_qrqp``, ``rti_qrqp``) [-]."""
    tolerance: float = Field(1e-6, gt=0.0, le=1e-1)
    """Convergence tolerance of the NLP solver (primal and dual infeasibility) [-]."""
    compiled: bool = False
    """Evaluate the NLP's functions (cost, constraints, their derivatives, the Hessian) from C
    code compiled with ``compiler`` instead of CasADi's virtual machine: the same numbers
    (same iterates) about three times faster. The code is generated at construction (about
    1 s) and compiled once per problem (tens of seconds at horizon 20), then loaded from
    ``compile_cache_dir``, keyed by a hash of the code: a changed weight, horizon or vehicle
    is a new problem. Off by default so that simulation campaigns and tests do not compile;
    on a vehicle, build the controller once before the mission starts."""
    compiler: str = "gcc"
    """C compiler command used when ``compiled``."""
    compile_flags: tuple[str, ...] = ("-O1",)
    """Compiler flags when ``compiled`` (``-shared -fPIC`` are added). With ``-O1`` the
    horizon-20 Hessian evaluated 4.7x faster than in the virtual machine (0.16 against
    0.75 ms, one core); higher levels compile for longer."""
    compile_cache_dir: str = ""
    """Directory of the compiled libraries; empty: ``$XDG_CACHE_HOME/iauv_toolbox/mpc``
    (``~/.cache/iauv_toolbox/mpc``)."""
    wall_clock_budget_enabled: bool = False
    """Stop a solve after ``wall_clock_budget_s`` of real time. Only for real boards: it makes
    results depend on machine load, so it is off in simulation (the iteration cap bounds the
    effort instead)."""
    wall_clock_budget_s: float = Field(0.05, gt=0.0, le=1.0)
    """Real-time budget per solve when enabled [s]."""

    disturbance_observer: MpcDisturbanceObserverConfig = MpcDisturbanceObserverConfig()
    """Online estimate of a constant body-frame disturbance."""

    fault_injection_after_steps: int = Field(-1, ge=-1)
    """Testing aid: from this many control steps on [-], every solve is given an infeasible
    thrust demand (a body X force of ``fault_injection_force_n``), so the solver fails and the
    PID fallback runs. -1 = off."""
    fault_injection_force_n: float = Field(1e4, gt=0.0)
    """The infeasible body X force demanded by fault injection [N]."""

    _nn = field_validator("pose_weight", "velocity_weight", "velocity_tracking_weight")(
        nonnegative_each
    )
