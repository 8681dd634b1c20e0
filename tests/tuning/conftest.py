"""Shared, once-per-session tuning runs: step tests on a simulated plant that differs from the
on-board model (``tuning_runs.PLANT``), their identification and design, and a short recorded
docking mission."""

from __future__ import annotations

from pathlib import Path

import pytest
from tuning_runs import AXES, SHORT_MISSION_YAML, factories, plant_config

from iauv_toolbox.config import Config
from iauv_toolbox.tuning import AxisDesign, AxisModel, StepTestData, design, identify
from iauv_toolbox.tuning.step_tests import run_step_tests


@pytest.fixture(scope="session")
def plant_cfg() -> Config:
    return plant_config()


@pytest.fixture(scope="session")
def step_data(plant_cfg: Config) -> dict[str, StepTestData]:
    return run_step_tests(plant_cfg, factories(plant_cfg), AXES, source="sim step tests, seed 0")


@pytest.fixture(scope="session")
def models(step_data: dict[str, StepTestData]) -> dict[str, AxisModel]:
    return identify(step_data)


@pytest.fixture(scope="session")
def designs(models: dict[str, AxisModel], plant_cfg: Config) -> dict[str, AxisDesign]:
    return design(models, 1.0 / plant_cfg.control.rate_hz)


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recording made by ``iauv dock --record`` of a short mission (nominal plant)."""
    from iauv_toolbox.cli import main

    d = tmp_path_factory.mktemp("recorded")
    cfg = d / "short.yaml"
    cfg.write_text(SHORT_MISSION_YAML)
    path = d / "run.mcap"
    rc = main(
        [
            "dock",
            "--config",
            str(cfg),
            "--record",
            str(path),
            "--out",
            str(d / "out"),
            "--quiet",
            "--seed",
            "1",
        ]
    )
    assert path.is_file(), f"iauv dock --record wrote no recording (exit {rc})"
    return path
