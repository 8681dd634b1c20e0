"""MPC-specific closed-loop behaviour in MuJoCo (ground-truth state).

The shared step / disturbance / LOS / force-request specifications run for both back ends in
``test_cascade_closed_loop.py``; these cover what only the MPC has: thruster constraints in the
plan, the disturbance estimate, and the bumpless fall-back to the PID cascade.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from closed_loop_harness import ClosedLoop

from iauv_toolbox.interfaces.controller import WaypointRequest
from iauv_toolbox.types import BodyWrench, NedPose

MakeLoop = Callable[..., ClosedLoop]

START = NedPose(8.0, 4.0, 2.5, 0.0, 0.0, 0.0)
HOLD = WaypointRequest(8.0, 4.0, 2.5, 0.0)
MAX_SWITCH_JUMP_N = 2.0
"""Largest change of any thruster's commanded force between two consecutive control steps
allowed at the MPC -> PID switch [N] (the issue allows 20 N; without the integrator tracking
the jump here is about 8 N)."""


def _commanded_forces(loop: ClosedLoop, wrenches: np.ndarray) -> np.ndarray:
    return np.array([loop.allocator.solve(w).forces_n for w in wrenches])


def test_large_combined_step_never_commands_beyond_a_thruster_limit(
    closed_loop: MakeLoop,
) -> None:
    """3 m surge + 2 m sway + 1 m depth + 90 deg yaw at once: every commanded thruster force
    stays within its limit with nothing scaled down by the allocator (1e-6 N), no step falls
    back, and the pose is reached (5 cm / 2 deg after 25 s)."""
    loop = closed_loop("mpc")
    loop.reset(START)
    target = WaypointRequest(11.0, 6.0, 3.5, np.pi / 2)
    trace = loop.run(target, 25.0)
    fmin, fmax = loop.allocator.force_min_n, loop.allocator.force_max_n
    for w in trace.wrench:
        res = loop.allocator.solve(w)
        assert not res.saturated
        assert np.all(res.forces_n <= fmax + 1e-6) and np.all(res.forces_n >= fmin - 1e-6)
    assert np.any(np.abs(trace.wrench[:, 0]) > 100.0)  # the limits were actually approached
    assert loop.controller.fallback_count == 0
    assert np.linalg.norm(trace.position[-1] - [11.0, 6.0, 3.5]) <= 0.05
    assert abs(np.degrees(trace.rpy[-1, 2]) - 90.0) <= 2.0


def test_disturbance_estimate_matches_a_20N_lateral_push_within_1N(closed_loop: MakeLoop) -> None:
    """Holding a waypoint under a constant 20 N body-y push, the observer's sway estimate is
    20 N within 1 N after 12 s and the other axes stay under 1 N / 1 N m."""
    loop = closed_loop("mpc")
    loop.reset(START)
    loop.sim.set_external_wrench(BodyWrench(y_n=20.0))
    loop.run(HOLD, 12.0)
    d = loop.controller.disturbance
    assert abs(d[1] - 20.0) <= 1.0
    assert np.all(np.abs(d[[0, 2, 3]]) <= 1.0)


def test_forced_failure_falls_back_to_pid_without_a_thrust_jump_over_2N(
    closed_loop: MakeLoop,
) -> None:
    """Hold under a 20 N lateral push; from step 160 (8 s) every solve is made infeasible. The
    PID cascade, kept warm with integrators tracking the MPC, takes over: no thruster's
    commanded force changes by more than 2 N between consecutive steps around the switch,
    every later step is counted as a fallback, and the pose stays within 5 mm (a cold PID
    jumps about 8 N and drifts about 1 cm)."""
    switch = 160
    loop = closed_loop("mpc", {"control": {"mpc": {"fault_injection_after_steps": switch}}})
    loop.reset(START)
    loop.sim.set_external_wrench(BodyWrench(y_n=20.0))
    trace = loop.run(HOLD, 12.0)
    ctrl = loop.controller
    n = len(trace.t_s)
    assert ctrl.fallback_count == n - switch and ctrl.steps == n
    f = _commanded_forces(loop, trace.wrench[switch - 5 : switch + 5])
    assert np.max(np.abs(np.diff(f, axis=0))) <= MAX_SWITCH_JUMP_N
    after = trace.after(trace.t_s[switch])
    err = np.linalg.norm(trace.position[after] - [8.0, 4.0, 2.5], axis=1)
    assert np.max(err) <= 0.005
