"""Closed-loop harness for controller tests: MuJoCo Simulator + controller + allocator.

The controller sees the simulator's ground-truth state (``sim.true_state()``), so control is
tested on its own, without the estimator. The loop runs at ``cfg.control.rate_hz``: read the
state, ``controller.step``, allocate, command, advance one control period. Still water (no
current, no perturbation) unless a test asks otherwise.

Use the ``closed_loop`` fixture: ``loop = closed_loop("pid")`` (or ``"mpc"``, optionally with
configuration overrides), then ``loop.reset(pose)`` and ``trace = loop.run(request, 10.0)``.
``request`` may be a Request or a callable ``state -> Request`` (guidance in the loop).
``BACKENDS`` is the list of back-end parameters the closed-loop tests run over.
"""

from __future__ import annotations

import copy
import importlib.util
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.control.allocation import Allocator
from iauv_toolbox.control.factory import make_allocator, make_controller
from iauv_toolbox.interfaces.controller import Controller, Request
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState

#: still water: the controller is tested alone, disturbances are applied explicitly
STILL_WATER: dict[str, Any] = {
    "sim": {
        "current": {"constant_ned_m_s": [0.0, 0.0, 0.0], "variation_std_m_s": [0.0, 0.0, 0.0]},
        "perturbation": {"enabled": False},
    }
}

_MPC_READY = importlib.util.find_spec("iauv_toolbox.control.mpc") is not None

#: back ends of the closed-loop tests. "mpc" runs as soon as helper E's
#: iauv_toolbox.control.mpc module exists; until then it is reported as an expected failure
#: with the reason (strict, so it turns into an error once the module lands and must be
#: un-marked deliberately rather than passing silently).
BACKENDS = [
    pytest.param("pid", id="pid"),
    pytest.param(
        "mpc",
        id="mpc",
        marks=pytest.mark.xfail(
            not _MPC_READY,
            reason="iauv_toolbox.control.mpc.MpcController (helper E) not written yet",
            run=False,
            strict=True,
        ),
    ),
]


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


@pytest.fixture
def closed_loop() -> Iterator[Callable[..., ClosedLoop]]:
    """Factory ``closed_loop(backend, overrides=None, seed=0) -> ClosedLoop`` (closed after the test)."""
    from sim import Simulator

    made: list[ClosedLoop] = []

    def make(backend: str, overrides: Mapping[str, Any] | None = None, seed: int = 0) -> ClosedLoop:
        over = _merge(STILL_WATER, {"control": {"backend": backend}})
        if overrides:
            over = _merge(over, overrides)
        cfg = load_config(overrides=over)
        allocator = make_allocator(cfg)
        controller = make_controller(cfg, allocator=allocator)
        sim = Simulator(cfg, seed=seed, camera=False, perturbation=False)
        loop = ClosedLoop(cfg, sim, controller, allocator, 1.0 / cfg.control.rate_hz)
        made.append(loop)
        return loop

    yield make
    for loop in made:
        loop.sim.close()
