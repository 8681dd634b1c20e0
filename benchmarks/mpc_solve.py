"""MPC solve time per horizon, against do-mpc on the same optimal-control problem; PID step time.

Prints ONE JSON object::

    {"horizons": [10, 20, 40], "median_ms": [...], "p99_ms": [...],
     "do_mpc_horizon": 20, "do_mpc_median_ms": ..., "do_mpc_p99_ms": ..., "speedup_vs_do_mpc": ...,
     "pid_step_us": ..., ...}

Scenario (deterministic): a closed loop at ``control.rate_hz`` on the MPC's own numpy model
as the plant (no MuJoCo, so only the controllers are timed), starting 1 m behind, 0.5 m to
port and 30 deg off a waypoint, with a constant 15 N body-y push. Times are wall-clock of the
solver call (``MpcSolution.solve_time_s``; do-mpc: ``make_step``), measured on one core.

do-mpc (the ``bench`` extra: ``pip install do-mpc``) gets the same model (the same CasADi
expressions), cost (pose / velocity weights, effort, effort rate as its ``rterm``, terminal
factor), bounds (thruster forces, body velocities) and the pitch-moment equality, with its
default set-up (orthogonal collocation, IPOPT), as a user of do-mpc would write it.

``median_ms`` / ``p99_ms`` are the default configuration (CasADi's virtual machine evaluates
the NLP's functions); ``compiled_*`` the same problem at the do-mpc horizon with
``control.mpc.compiled`` (the functions as compiled C, cached under ``~/.cache/iauv_toolbox``;
``compiled_build_s`` includes the compile when the cache is cold). ``cpu_*``: CPU time of the
solver call (it does not grow with other processes' load as the wall-clock time does; do-mpc's as
``do_mpc_cpu_median_ms``, the ratio as ``cpu_speedup_vs_do_mpc``).
``fallback_count``: steps where the PID fallback's wrench was used. ``qp_solves_max``: most
QPs in one (warm) step. With the real-time iteration as ``control.mpc.solver`` the converged
SQP (``sqp_qrqp``) runs as well, at the do-mpc horizon, as ``sqp_*``: the same NLP, solved to
``tolerance`` every step. do-mpc (IPOPT) also converges every step; RTI does one QP per step
and converges over the steps, so ``final_error_m`` / ``sqp_final_error_m`` /
``do_mpc_final_error_m`` show whether the closed loop lost anything by it.

Usage: ``python benchmarks/mpc_solve.py [--steps 200] [--horizons 10 20 40] [--no-compiled]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from typing import Any

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

from iauv_toolbox.config import load_config  # noqa: E402
from iauv_toolbox.control.allocation import Allocator  # noqa: E402
from iauv_toolbox.control.cascade import PidCascadeController  # noqa: E402
from iauv_toolbox.control.mpc import MpcController  # noqa: E402
from iauv_toolbox.control.mpc.model import N_STATE, state_derivative_cs, step_np  # noqa: E402
from iauv_toolbox.interfaces.controller import WaypointRequest  # noqa: E402
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState  # noqa: E402

START = np.array([8.0, 4.5, 2.5, math.radians(-30.0), 0.0, 0.0, 0.0, 0.0])
TARGET = WaypointRequest(9.0, 4.0, 2.5, 0.0)
PUSH = np.array([0.0, 15.0, 0.0, 0.0])


def _vehicle_state(t: float, x: np.ndarray) -> VehicleState:
    return VehicleState(
        t,
        NedPose(float(x[0]), float(x[1]), float(x[2]), 0.0, 0.0, float(x[3])),
        BodyTwist(u_m_s=float(x[4]), v_m_s=float(x[5]), w_m_s=float(x[6]), r_rad_s=float(x[7])),
    )


def _percentiles(t_s: list[float]) -> tuple[float, float]:
    a = np.asarray(t_s) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def run_mpc(
    horizon: int, steps: int, compiled: bool = False, solver: str | None = None
) -> dict[str, Any]:
    mpc: dict[str, Any] = {"horizon_steps": horizon, "compiled": compiled}
    if solver is not None:
        mpc["solver"] = solver
    cfg = load_config(overrides={"control": {"backend": "mpc", "mpc": mpc}})
    alloc = Allocator(cfg.vehicle, cfg.control.allocation)
    t_build = time.perf_counter()
    ctrl = MpcController(cfg, allocator=alloc)
    build_s = time.perf_counter() - t_build
    dt = 1.0 / cfg.control.rate_hz
    x = START.copy()
    solve, step, cpu, qps = [], [], [], []
    for k in range(steps):
        st = _vehicle_state(k * dt, x)
        t0 = time.perf_counter()
        w = ctrl.step(st, TARGET)
        step.append(time.perf_counter() - t0)
        if ctrl.last is not None and ctrl.last.solution is not None:
            solve.append(ctrl.last.solution.solve_time_s)
            cpu.append(ctrl.last.solution.cpu_time_s)
            qps.append(ctrl.last.solution.qp_solves)
        f = alloc.solve(w).forces_n
        x = step_np(x, f, PUSH, ctrl.params, dt, 4)
    med, p99 = _percentiles(solve[1:])  # the first (cold) solve is reported separately
    cpu_med, cpu_p99 = _percentiles(cpu[1:])
    return {
        "median_ms": med,
        "p99_ms": p99,
        "cpu_median_ms": cpu_med,
        "cpu_p99_ms": cpu_p99,
        "cold_ms": solve[0] * 1e3,
        "step_median_ms": _percentiles(step)[0],
        "qp_solves_max": int(max(qps[1:])),
        "fallback_count": ctrl.fallback_count,
        "fallback_fraction": ctrl.fallback_fraction,
        "final_error_m": float(np.linalg.norm(x[:3] - [TARGET.north_m, TARGET.east_m, 2.5])),
        "build_s": build_s,
    }


def run_pid(steps: int) -> float:
    cfg = load_config()
    alloc = Allocator(cfg.vehicle, cfg.control.allocation)
    pid = PidCascadeController(cfg, allocator=alloc)
    from iauv_toolbox.control.mpc.model import model_params

    p = model_params(cfg.vehicle)
    dt = 1.0 / cfg.control.rate_hz
    x = START.copy()
    times = []
    for k in range(steps):
        st = _vehicle_state(k * dt, x)
        t0 = time.perf_counter()
        w = pid.step(st, TARGET)
        times.append(time.perf_counter() - t0)
        x = step_np(x, alloc.solve(w).forces_n, PUSH, p, dt, 4)
    return float(np.median(times) * 1e6)


def run_do_mpc(horizon: int, steps: int) -> dict[str, Any]:
    import casadi as ca
    import do_mpc

    cfg = load_config(overrides={"control": {"backend": "mpc", "mpc": {"horizon_steps": horizon}}})
    mc = cfg.control.mpc
    ctrl = MpcController(cfg)  # for its model numbers, limits and the zero rows
    p = ctrl.params
    n = p.n_thrusters
    model = do_mpc.model.Model("continuous")
    x = model.set_variable("_x", "x", shape=(N_STATE, 1))
    f = model.set_variable("_u", "f", shape=(n, 1))
    model.set_rhs("x", state_derivative_cs(x, f, ca.DM(PUSH), p))
    model.setup()

    qp = np.asarray(mc.pose_weight)
    qv = np.asarray(mc.velocity_weight)
    ref = np.array([TARGET.north_m, TARGET.east_m, TARGET.down_m, TARGET.yaw_rad])
    cy, sy = ca.cos(x[3]), ca.sin(x[3])
    dn, de = ref[0] - x[0], ref[1] - x[1]
    e = ca.vertcat(cy * dn + sy * de, -sy * dn + cy * de, ref[2] - x[2], ref[3] - x[3])
    ev = -x[4:8]
    stage = ca.sum1(qp * e**2) + ca.sum1(qv * ev**2)
    mpc = do_mpc.controller.MPC(model)
    mpc.set_param(n_horizon=horizon, t_step=mc.step_s, store_full_solution=False)
    mpc.settings.supress_ipopt_output()
    mpc.set_objective(
        lterm=stage + mc.effort_weight * ca.sumsqr(f), mterm=mc.terminal_weight_factor * stage
    )
    mpc.set_rterm(f=mc.effort_rate_weight)
    mpc.bounds["lower", "_u", "f"] = p.force_min_n
    mpc.bounds["upper", "_u", "f"] = p.force_max_n
    vl = ctrl.velocity_limit
    lo = np.concatenate([np.full(4, -np.inf), -vl])
    hi = np.concatenate([np.full(4, np.inf), vl])
    mpc.bounds["lower", "_x", "x"] = lo
    mpc.bounds["upper", "_x", "x"] = hi
    if ctrl.zero_rows.size:
        zr = ca.DM(ctrl.zero_rows) @ f
        mpc.set_nl_cons("zero_rows_hi", zr, ub=0.0)
        mpc.set_nl_cons("zero_rows_lo", -zr, ub=0.0)
    mpc.setup()

    alloc = Allocator(cfg.vehicle, cfg.control.allocation)
    dt = 1.0 / cfg.control.rate_hz
    xs = START.copy()
    mpc.x0 = xs.reshape(-1, 1)
    mpc.set_initial_guess()
    times, cpu = [], []
    for _ in range(steps):
        t0, c0 = time.perf_counter(), time.thread_time()
        u = np.asarray(mpc.make_step(xs.reshape(-1, 1))).ravel()
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        w = p.tam @ u
        xs = step_np(xs, alloc.solve(w).forces_n, PUSH, p, dt, 4)
    med, p99 = _percentiles(times[1:])
    return {
        "median_ms": med,
        "p99_ms": p99,
        "cpu_median_ms": _percentiles(cpu[1:])[0],
        "final_error_m": float(np.linalg.norm(xs[:3] - [TARGET.north_m, TARGET.east_m, 2.5])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200, help="control steps per run")
    ap.add_argument("--horizons", type=int, nargs="+", default=[10, 20, 40])
    ap.add_argument("--do-mpc-horizon", type=int, default=20)
    ap.add_argument(
        "--no-compiled",
        action="store_true",
        help="skip the run with control.mpc.compiled (its first build compiles C code)",
    )
    args = ap.parse_args()

    runs = [run_mpc(h, args.steps) for h in args.horizons]
    out: dict[str, Any] = {
        "horizons": args.horizons,
        "median_ms": [r["median_ms"] for r in runs],
        "p99_ms": [r["p99_ms"] for r in runs],
        "cpu_median_ms": [r["cpu_median_ms"] for r in runs],
        "cpu_p99_ms": [r["cpu_p99_ms"] for r in runs],
        "cold_ms": [r["cold_ms"] for r in runs],
        "step_median_ms": [r["step_median_ms"] for r in runs],
        "qp_solves_max": [r["qp_solves_max"] for r in runs],
        "fallback_count": [r["fallback_count"] for r in runs],
        "fallback_fraction": [r["fallback_fraction"] for r in runs],
        "final_error_m": [r["final_error_m"] for r in runs],
        "solver": load_config().control.mpc.solver,
    }
    if out["solver"] != "sqp_qrqp":  # the converged SQP as the peer, same run
        q = run_mpc(args.do_mpc_horizon, args.steps, solver="sqp_qrqp")
        out["sqp_horizon"] = args.do_mpc_horizon
        keys = ("median_ms", "p99_ms", "cpu_median_ms", "cpu_p99_ms", "cold_ms")
        for key in (*keys, "qp_solves_max", "fallback_count", "final_error_m"):
            out[f"sqp_{key}"] = q[key]
    if not args.no_compiled:
        c = run_mpc(args.do_mpc_horizon, args.steps, compiled=True)
        out["compiled_horizon"] = args.do_mpc_horizon
        keys = ("median_ms", "p99_ms", "cpu_median_ms", "cpu_p99_ms", "step_median_ms")
        for key in (*keys, "fallback_count", "build_s"):
            out[f"compiled_{key}"] = c[key]
    try:
        d = run_do_mpc(args.do_mpc_horizon, args.steps)
        out["do_mpc_horizon"] = args.do_mpc_horizon
        out["do_mpc_median_ms"] = d["median_ms"]
        out["do_mpc_p99_ms"] = d["p99_ms"]
        out["do_mpc_cpu_median_ms"] = d["cpu_median_ms"]
        out["do_mpc_final_error_m"] = d["final_error_m"]
        if args.do_mpc_horizon in args.horizons:
            ours = out["median_ms"][args.horizons.index(args.do_mpc_horizon)]
            out["speedup_vs_do_mpc"] = d["median_ms"] / ours
            i = args.horizons.index(args.do_mpc_horizon)  # CPU time: robust to others' load
            out["cpu_speedup_vs_do_mpc"] = d["cpu_median_ms"] / out["cpu_median_ms"][i]
        if "compiled_median_ms" in out:
            out["compiled_speedup_vs_do_mpc"] = d["median_ms"] / out["compiled_median_ms"]
    except ImportError as err:
        out["do_mpc_median_ms"] = None
        out["do_mpc_error"] = f"do-mpc not installed ({err}); pip install 'iauv_toolbox[bench]'"
    out["pid_step_us"] = run_pid(args.steps)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
