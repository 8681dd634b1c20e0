"""Open-loop force step tests on any vehicle, the other axes held by the on-board cascade.

Per axis: a fresh vehicle from the factory, idle until the EKF has initialised, a short
hold of the start pose, then a doublet per amplitude ``a``::

    u(t) = +a for on_s, 0 for off_s, -a for on_s, 0 for off_s      (then the next amplitude)

on the tested axis, the controller's wrench replacing only that axis (the pose and velocity
loops keep holding the others, from the EKF estimate). The holding controller runs without
``control.latency_compensation_s``: its prediction would integrate its own wrench on the
tested axis, which the test replaces (with it, the nominal yaw inertia came out 14 % low). What the vehicle senses (DVL, AHRS)
and what the thrusters were commanded are kept and turned into :class:`StepTestData` by the
same functions as a recording (:mod:`iauv_toolbox.tuning.data`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..control.tuning import AXES
from ..interfaces.controller import WaypointRequest
from ..types import FloatArray, VehicleState
from .data import (
    AXIS_6DOF,
    Segment,
    StepTestData,
    VelocitySource,
    axis_velocity_from_measurements,
    axis_wrench_from_setpoints,
)
from .onboard import OnboardStack, VehicleFactory


@dataclass(frozen=True)
class StepPlan:
    """Force steps of one axis."""

    amplitudes: tuple[float, ...]
    """Step sizes [N] ([N m] for yaw); each is applied with both signs."""
    on_s: float
    """How long each step is held [s]."""
    off_s: float
    """Coasting time (zero force on the axis) after each step [s]."""


#: Default plans: amplitudes within the vehicle's authority (X, Z 210 N, Y 105 N, N 46 N m)
#: and small enough that a doublet stays within a few metres of the start in the 16 x 8 x 5 m tank.
DEFAULT_PLANS: dict[str, StepPlan] = {
    "surge": StepPlan((30.0, 60.0), on_s=5.0, off_s=3.0),
    "sway": StepPlan((20.0, 40.0), on_s=5.0, off_s=3.0),
    "heave": StepPlan((15.0, 30.0), on_s=3.0, off_s=3.0),
    "yaw": StepPlan((8.0, 16.0), on_s=4.0, off_s=3.0),
}


def step_schedule(plan: StepPlan) -> tuple[FloatArray, FloatArray]:
    """(switch times [s] from the test start, force after each switch) of a doublet plan."""
    times, forces = [], []
    t = 0.0
    for a in plan.amplitudes:
        for f, d in ((a, plan.on_s), (0.0, plan.off_s), (-a, plan.on_s), (0.0, plan.off_s)):
            times.append(t)
            forces.append(f)
            t += d
    times.append(t)
    forces.append(0.0)
    return np.array(times), np.array(forces)


def _force_at(times: FloatArray, forces: FloatArray, t: float) -> float:
    i = int(np.searchsorted(times, t, side="right")) - 1
    return float(forces[max(i, 0)])


def run_axis_step_test(
    cfg: Config,
    vehicle_factory: VehicleFactory,
    axis: str,
    plan: StepPlan,
    init_timeout_s: float = 10.0,
    settle_s: float = 2.0,
    velocity_source: VelocitySource = "sensors",
    source: str = "step tests",
) -> StepTestData:
    """Step tests of one axis on a fresh vehicle; see the module docstring.

    Raises
    ------
    RuntimeError
        The EKF did not initialise within ``init_timeout_s`` of vehicle time.
    """
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, is {axis!r}")
    vehicle = vehicle_factory()
    try:
        control = cfg.control.model_copy(update={"latency_compensation_s": 0.0})
        stack = OnboardStack(cfg.model_copy(update={"control": control}), vehicle)
        t_start = stack.t_s
        state: VehicleState | None = None
        while state is None:
            if stack.t_s - t_start > init_timeout_s:
                raise RuntimeError(
                    f"step tests ({axis}): the EKF did not initialise within {init_timeout_s} s"
                )
            stack.tick(None)
            state = stack.state()
        p = state.pose
        hold = WaypointRequest(p.north_m, p.east_m, p.down_m, p.yaw_rad)
        t_settle = stack.t_s + settle_s
        while stack.t_s < t_settle - 1e-9:
            stack.tick(hold)
        times, forces = step_schedule(plan)
        t0 = stack.t_s
        times = times + t0
        j = AXIS_6DOF[axis]

        def override(t: float, tau: FloatArray) -> FloatArray:
            tau = tau.copy()
            tau[j] = _force_at(times, forces, t)
            return tau

        while stack.t_s < times[-1] - 1e-9:
            stack.tick(hold, override)
        tab = stack.log.tables(t0, times[-1])
    finally:
        vehicle.close()
    tau_all = axis_wrench_from_setpoints(stack.allocator, tab["commands"]["setpoints"])
    if velocity_source == "sensors":
        v_t, v = axis_velocity_from_measurements(axis, tab["dvl"], tab["ahrs"])
    else:
        v_t = tab["estimates"]["stamp_s"]
        v = tab["estimates"]["twist"][:, j]
    return StepTestData(
        axis=axis,
        segments=(Segment(tab["commands"]["stamp_s"], tau_all[:, j], v_t, v),),
        source=source,
        actuator_lag_s=max(t.time_constant_s for t in cfg.vehicle.thrusters),
        control_period_s=stack.period_s,
        info={
            "amplitudes": list(plan.amplitudes),
            "on_s": plan.on_s,
            "off_s": plan.off_s,
            "velocity_source": velocity_source,
        },
    )


def run_step_tests(
    cfg: Config,
    vehicle_factory: VehicleFactory | Mapping[str, VehicleFactory],
    axes: Sequence[str] = AXES,
    plans: Mapping[str, StepPlan] | None = None,
    velocity_source: VelocitySource = "sensors",
    source: str = "step tests",
) -> dict[str, StepTestData]:
    """Step tests of each of ``axes``; one fresh vehicle per axis.

    Parameters
    ----------
    cfg : Config
        The on-board configuration (EKF, holding controller, allocator, rate).
    vehicle_factory : callable or mapping axis -> callable
        ``() -> VehicleInterface`` at its start pose, clock at 0; a mapping gives each axis
        its own (e.g. a heading along the tank's long side for surge and sway).
    axes : sequence of str
        Among ``surge``, ``sway``, ``heave``, ``yaw``.
    plans : mapping axis -> StepPlan, optional
        Default :data:`DEFAULT_PLANS`.
    velocity_source : {"sensors", "estimate"}
        Identify from DVL/AHRS (default) or from the EKF's velocity.
    source : str
        Where the data came from, kept in each :class:`StepTestData`.
    """
    plans = dict(DEFAULT_PLANS) | dict(plans or {})
    out: dict[str, StepTestData] = {}
    for axis in axes:
        factory = vehicle_factory[axis] if isinstance(vehicle_factory, Mapping) else vehicle_factory
        out[axis] = run_axis_step_test(
            cfg, factory, axis, plans[axis], velocity_source=velocity_source, source=source
        )
    return out
