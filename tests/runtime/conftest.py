"""A short simulated mission recorded once per session: camera on, 3 m in front of the panel,
``mission.timeout_s`` 4 s (the mission ends TIMEOUT after mapping the panel and starting its
approach), so every channel carries data within a few seconds of wall time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from recorded_runs import record_short

from iauv_toolbox.config import Config


@pytest.fixture(scope="session")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Config, dict[str, Any]]:
    """(path, configuration, trial report) of the recorded PID mission."""
    path = tmp_path_factory.mktemp("recording") / "short.mcap"
    cfg, report = record_short(path)
    return path, cfg, report
