"""Fixtures of the detector tests: configuration, one simulator per module, the detector."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from perception_scenes import Scene

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.perception import PanelDetector


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config()


@pytest.fixture(scope="module")
def scene(cfg: Config) -> Iterator[Scene]:
    sc = Scene(cfg)
    yield sc
    sc.sim.close()


@pytest.fixture(scope="module")
def detector(cfg: Config) -> PanelDetector:
    return PanelDetector.from_config(cfg)
