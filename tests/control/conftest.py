"""Fixtures of the controller tests; the harness itself is in ``closed_loop_harness.py``."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any

import pytest
from closed_loop_harness import STILL_WATER, ClosedLoop, _merge

from iauv_toolbox.config import load_config
from iauv_toolbox.control.factory import make_allocator, make_controller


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
