"""PID cascade step cost: one ``PidCascadeController.step`` and one ``Allocator.solve``.

Prints one JSON object::

    {"pid_step_us": ...,          # median of PidCascadeController.step (as benchmarks/mpc_solve.py)
     "pid_step_min_us": ...,      # best of the same samples
     "allocator_solve_us": ...,   # median of Allocator.solve on the cascade's wrenches
     "pid_step_inspected_us": ...,  # step, then its intermediates read (last, state, terms)
     "cascade_plus_allocator_us": ...,
     "velocity_request_step_us": ..., "force_request_step_us": ...,
     "reference_matmul_6x6_us": ...}

Scenario: the one of ``benchmarks/mpc_solve.py`` (a closed loop at ``control.rate_hz`` on the
MPC's numpy model as the plant, 1 m behind, 0.5 m to port and 30 deg off a waypoint, a 15 N
body-y push), so ``pid_step_us`` here and there time the same call. The closed loop is run
once to record the states; the timed pass feeds them to a fresh controller (the same inputs,
so the same outputs), keeping the plant out of the timed region. Run pinned to one core:
``OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/pid_step.py``.

Usage: ``python benchmarks/pid_step.py [--steps 2000]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from iauv_toolbox.config import load_config  # noqa: E402
from iauv_toolbox.control.allocation import Allocator  # noqa: E402
from iauv_toolbox.control.cascade import PidCascadeController  # noqa: E402
from iauv_toolbox.control.mpc.model import model_params, step_np  # noqa: E402
from iauv_toolbox.interfaces.controller import (  # noqa: E402
    ForceRequest,
    Request,
    VelocityRequest,
    WaypointRequest,
)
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


def record_states(steps: int, request: Request) -> list[VehicleState]:
    """States of the closed loop (cascade + allocator + plant) for ``request``."""
    cfg = load_config()
    alloc = Allocator(cfg.vehicle, cfg.control.allocation)
    pid = PidCascadeController(cfg, allocator=alloc)
    p = model_params(cfg.vehicle)
    dt = 1.0 / cfg.control.rate_hz
    x = START.copy()
    states = []
    for k in range(steps):
        st = _vehicle_state(k * dt, x)
        states.append(st)
        x = step_np(x, alloc.solve(pid.step(st, request)).forces_n, PUSH, p, dt, 4)
    return states


def run(states: list[VehicleState], request: Request) -> dict[str, float]:
    """Time a fresh cascade and allocator on the recorded ``states`` [us]."""
    cfg = load_config()
    alloc = Allocator(cfg.vehicle, cfg.control.allocation)
    pid = PidCascadeController(cfg, allocator=alloc)
    t_pid, t_alloc = [], []
    for st in states:
        t0 = time.perf_counter()
        w = pid.step(st, request)
        t1 = time.perf_counter()
        alloc.solve(w)
        t2 = time.perf_counter()
        t_pid.append(t1 - t0)
        t_alloc.append(t2 - t1)
    a_pid, a_alloc = np.array(t_pid) * 1e6, np.array(t_alloc) * 1e6
    # the intermediates are built as arrays when read: what a step costs a caller that logs them
    pid = PidCascadeController(cfg, allocator=alloc)
    t_insp = []
    for st in states:
        t0 = time.perf_counter()
        pid.step(st, request)
        _ = (pid.last, pid.pose_pid.state, pid.pose_pid.terms, pid.velocity_pid.state)
        _ = pid.velocity_pid.terms
        t_insp.append(time.perf_counter() - t0)
    return {
        "inspected": float(np.median(t_insp) * 1e6),
        "median": float(np.median(a_pid)),
        "min": float(a_pid.min()),
        "alloc": float(np.median(a_alloc)),
        "both": float(np.median(a_pid + a_alloc)),
    }


def reference_matmul_us() -> float:
    """Time of one 6x6 numpy matmul [us]: a yardstick for how loaded the machine is."""
    a = np.random.default_rng(0).random((6, 6))
    t0 = time.perf_counter()
    for _ in range(20000):
        a @ a
    return (time.perf_counter() - t0) / 20000 * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    requests: list[Request] = [
        TARGET,
        VelocityRequest(u_m_s=0.3, v_m_s=0.0, hold_depth_m=2.5, hold_yaw_rad=0.0),
        ForceRequest(x_n=40.0, hold_depth_m=2.5, hold_yaw_rad=0.0),
    ]
    wp, vel, force = (run(record_states(args.steps, r), r) for r in requests)
    out = {
        "reference_matmul_6x6_us": round(reference_matmul_us(), 2),
        "pid_step_us": round(wp["median"], 1),
        "pid_step_min_us": round(wp["min"], 1),
        "allocator_solve_us": round(wp["alloc"], 1),
        "pid_step_inspected_us": round(wp["inspected"], 1),
        "cascade_plus_allocator_us": round(wp["both"], 1),
        "velocity_request_step_us": round(vel["median"], 1),
        "force_request_step_us": round(force["median"], 1),
        "steps": args.steps,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
