"""Short campaigns under the realistic and hard plant profiles (the full 100-trial campaigns
live in results/): every row carries its own drawn plant, and campaign.json its provenance."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.runtime.campaign import run_campaign


@pytest.mark.parametrize("profile", ["realistic", "hard"])
def test_short_campaign_records_each_trials_plant_and_the_provenance(
    profile: str, tmp_path: Path
) -> None:
    cfg = load_config(None, overrides={"mission": {"hold_s": 5.0}})
    res = run_campaign(
        cfg, trials=2, seed=100, workers=2, out_dir=tmp_path, progress=False, profile=profile
    )
    rows = [json.loads(line) for line in (tmp_path / "trials.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(r["profile"] == profile for r in rows)
    plants = [r["plant"] for r in rows]
    assert plants[0] != plants[1]  # each trial draws its own plant from its seed
    assert all(r["false_docked"] is False for r in rows)  # whatever else, never a false DOCKED
    saved = json.loads((tmp_path / "campaign.json").read_text())
    prov = saved["provenance"]
    assert prov["profile"] == profile and len(prov["config_sha256"]) == 64
    assert prov["machine"]["cores"] >= 1 and "numpy" in prov["libraries"]
    assert saved["wall_time_per_trial_s"]["mean"] > 0
    assert res["profile"] == profile
