"""Shared fixtures of the simulator tests: the default configuration and one simulator per
test module (no camera; tests that render build their own)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from iauv_toolbox.config import Config
from sim.simulator import Simulator


@pytest.fixture(scope="module")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="module")
def sim(cfg: Config) -> Iterator[Simulator]:
    s = Simulator(cfg, seed=0, camera=False)
    yield s
    s.close()
