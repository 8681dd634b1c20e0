"""The tuning notebook runs (nbclient) and what it stores holds."""

from __future__ import annotations

import json
import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "pid_tuning.ipynb"


@pytest.fixture(scope="module")
def tuning_result(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("nb") / "result.json"
    nb = nbformat.read(NOTEBOOK, as_version=4)
    os.environ["IAUV_NOTEBOOK_RESULT"] = str(out)
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        NotebookClient(
            nb,
            timeout=300,
            kernel_name="python3",
            resources={"metadata": {"path": str(NOTEBOOK.parent.parent)}},
        ).execute()
    finally:
        os.environ.pop("IAUV_NOTEBOOK_RESULT", None)
    return json.loads(out.read_text())


def test_notebook_reports_at_least_45deg_phase_margin_on_every_loop(tuning_result: dict) -> None:
    """Both loops of all four axes: phase margin >= 45 deg and gain margin >= 6 dB."""
    for axis, m in tuning_result["margins"].items():
        assert m["velocity_pm_deg"] >= 45.0 and m["pose_pm_deg"] >= 45.0, axis
        assert m["velocity_gm_db"] >= 6.0 and m["pose_gm_db"] >= 6.0, axis


def test_mujoco_step_matches_the_linear_model_within_5pct_of_the_step_rms(
    tuning_result: dict,
) -> None:
    """The linearised plant the gains were tuned on predicts the MuJoCo closed loop:
    RMS difference over 12 s below 5 % of the step amplitude (surge 0.2 m, yaw 3 deg: steps
    small enough that the rate limits do not saturate, where a linear model can hold)."""
    for axis, c in tuning_result["comparison"].items():
        assert c["rms_difference"] <= 0.05 * c["amplitude"], axis
