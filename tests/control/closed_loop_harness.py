"""Closed-loop harness for controller tests (a module of its own name, imported by the tests:
several test folders have a ``conftest``): MuJoCo Simulator + controller + allocator.

The controller sees the simulator's ground-truth state (``sim.true_state()``), so control is
tested on its own, without the estimator. The loop runs at ``cfg.control.rate_hz``: read the
state, ``controller.step``, allocate, command, advance one control period. Still water (no
current, no perturbation) unless a test asks otherwise.

Use the ``closed_loop`` fixture (``conftest.py``): ``loop = closed_loop("pid")`` (or ``"mpc"``, optionally with
configuration overrides), then ``loop.reset(pose)`` and ``trace = loop.run(request, 10.0)``.
``request`` may be a Request or a callable ``state -> Request`` (guidance in the loop).
``BACKENDS`` is the list of back-end parameters the closed-loop tests run over.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from iauv_toolbox.config import Config
from iauv_toolbox.control.allocation import Allocator
from iauv_toolbox.interfaces.controller import Controller, Request
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState

#: still water: the controller is tested alone, disturbances are applied explicitly
STILL_WATER: dict[str, Any] = {
    "sim": {
        "current": {"constant_ned_m_s": [0.0, 0.0, 0.0], "variation_std_m_s": [0.0, 0.0, 0.0]},
        "perturbation": {"enabled": False},
    }
}

#: back ends of the closed-loop tests
BACKENDS = [pytest.param("pid", id="pid"), pytest.param("mpc", id="mpc")]


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


@dataclass
class Trace:
    """What a closed-loop run recorded, one row per control step."""

    t_s: np.ndarray
    position: np.ndarray
    """(k, 3) NED [m]."""
    rpy: np.ndarray
    """(k, 3) [rad]."""
    twist: np.ndarray
    """(k, 6) body twist."""
    wrench: np.ndarray
    """(k, 6) controller output."""
    thrust_wrench: np.ndarray
    """(k, 6) wrench of the thrusters' produced (lagged) forces, T f."""

    def after(self, t0_s: float) -> np.ndarray:
        """Boolean mask of rows at or after ``t0_s``."""
        return self.t_s >= t0_s - 1e-9


@dataclass
class ClosedLoop:
    """One simulator with one controller and the shared allocator."""

    cfg: Config
    sim: Any
    controller: Controller
    allocator: Allocator
    period_s: float
    steps: int = 0
    _t0: float = field(default=0.0)

    def reset(self, pose: NedPose, twist: BodyTwist | None = None) -> None:
        """Vehicle to ``pose``, clock to 0, controller reset."""
        self.sim.reset(pose, twist)
        self.controller.reset()

    def state(self) -> VehicleState:
        """Ground truth now."""
        return self.sim.true_state()

    def run(
        self,
        request: Request | Callable[[VehicleState], Request],
        duration_s: float,
        stop: Callable[[VehicleState], bool] | None = None,
    ) -> Trace:
        """Run the loop for ``duration_s`` (or until ``stop(state)``); record every step."""
        rows: dict[str, list[np.ndarray]] = {k: [] for k in ("t", "p", "a", "nu", "w", "tw")}
        t_end = self.sim.clock_s() + duration_s
        while self.sim.clock_s() < t_end - 1e-9:
            st = self.sim.true_state()
            if stop is not None and stop(st):
                break
            req = request(st) if callable(request) else request
            wrench = self.controller.step(st, req)
            cmd = self.allocator.allocate(wrench, st.stamp_s)
            self.sim.command(cmd)
            self.sim.advance(st.stamp_s + self.period_s)
            self.steps += 1
            rows["t"].append(np.array(st.stamp_s))
            rows["p"].append(st.pose.position)
            rows["a"].append(st.pose.rpy)
            rows["nu"].append(st.twist.as_array())
            rows["w"].append(wrench.as_array())
            rows["tw"].append(self.allocator.wrench_from_forces(self.sim.thruster_forces_n()))
        return Trace(
            t_s=np.array(rows["t"]),
            position=np.array(rows["p"]).reshape(-1, 3),
            rpy=np.array(rows["a"]).reshape(-1, 3),
            twist=np.array(rows["nu"]).reshape(-1, 6),
            wrench=np.array(rows["w"]).reshape(-1, 6),
            thrust_wrench=np.array(rows["tw"]).reshape(-1, 6),
        )
