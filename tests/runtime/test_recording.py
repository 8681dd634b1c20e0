"""Recording a run: every channel at its rate, Foxglove's schemas, stamps as log times, the
configuration and the rough fix kept, and an existing file never overwritten."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from iauv_toolbox.cli import main
from iauv_toolbox.config import Config
from iauv_toolbox.runtime.recording import (
    TOPICS,
    RecordingError,
    check_record_path,
    decode_jpeg,
    read_recording,
)

Recorded = tuple[Path, Config, dict[str, Any]]


def test_every_sensor_is_recorded_at_its_rate(recorded: Recorded) -> None:
    """AHRS 20 Hz, depth and camera 10 Hz over the recorded time within +-1 message (no
    dropout configured for them); DVL (3 % dropout) and USBL (10 %, a 1 Hz ping) never above."""
    path, cfg, _ = recorded
    rec = read_recording(path)
    span = rec.duration_s
    assert span > 3.5
    s, m = cfg.sensors, rec.measurements
    for sensor, rate in (
        ("ahrs", s.ahrs.rate_hz),
        ("depth", s.depth.rate_hz),
        ("camera", cfg.vehicle.camera.rate_hz),
    ):
        assert abs(m[sensor]["stamp_s"].size - rate * span) <= 1.0 + 1e-9, sensor
    for sensor, rate in (("dvl", s.dvl.rate_hz), ("usbl", s.usbl.rate_hz)):
        n = m[sensor]["stamp_s"].size
        assert 1 <= n <= rate * span + 1.0, sensor
    assert m["dvl"]["stamp_s"].size >= 0.8 * s.dvl.rate_hz * span
    assert m["ahrs"]["rpy_rad"].shape == (m["ahrs"]["stamp_s"].size, 3)
    assert m["camera"]["K"].shape == (m["camera"]["stamp_s"].size, 3, 3)
    assert len(rec.jpeg) == m["camera"]["stamp_s"].size
    img = rec.image(0)
    assert img.shape == (cfg.vehicle.camera.height_px, cfg.vehicle.camera.width_px, 3)


def test_every_tick_has_its_estimate_phase_wrench_and_command(recorded: Recorded) -> None:
    path, cfg, report = recorded
    rec = read_recording(path)
    n = report["loop"]["ticks"]
    assert rec.estimates["stamp_s"].size == n
    assert rec.phases["phase"].size == n
    assert rec.wrenches["wrench"].shape == (n, 6)
    # one command per tick, plus the zero command at the end of the run
    assert rec.commands["setpoints"].shape == (n + 1, len(cfg.vehicle.thrusters))
    assert np.all(rec.commands["setpoints"][-1] == 0.0)
    assert rec.end["outcome"] == report["outcome"] == "TIMEOUT"
    # the filter's state and covariance once it initialised
    valid = rec.estimates["valid"]
    assert not valid[0] and valid[-1] and valid.sum() > 0.8 * n  # from the first USBL fix
    k = int(np.flatnonzero(valid)[-1])
    f = rec.filter_states[k]
    assert f is not None and f["P"].shape == (f["x"].size, f["x"].size)
    cov = rec.estimates["position_covariance_m2"][k]
    assert np.all(np.linalg.eigvalsh(cov) > 0.0)
    # the phases and their times are those of the report
    assert [(c["t_s"], c["phase"]) for c in report["phase_changes"]] == [
        (t, ph) for t, ph, _ in rec.phase_changes
    ]


def test_detections_carry_the_pose_and_covariance_in_the_body_frame(recorded: Recorded) -> None:
    path, _, report = recorded
    rec = read_recording(path)
    d = rec.detections
    assert d["stamp_s"].size == rec.measurements["camera"]["stamp_s"].size  # every frame
    assert int(d["found"].sum()) == report["detections"] > 0
    pos = d["position_body_m"][d["found"]]
    rng = np.linalg.norm(pos, axis=1)
    assert np.all((rng > 1.0) & (rng < 4.0))  # started 3 m in front of the target
    C = d["covariance"][d["found"]]
    assert C.shape[1:] == (6, 6) and np.allclose(C, np.swapaxes(C, 1, 2))
    assert np.all(np.isnan(d["position_body_m"][~d["found"]]))


def test_the_configuration_and_rough_fix_are_kept(recorded: Recorded) -> None:
    path, cfg, report = recorded
    rec = read_recording(path)
    assert rec.config() == cfg
    fix = rec.rough_panel
    true = report["true_panel"]
    # the seeded rough-fix error is mission.rough_fix.position_error_m away from the truth
    err = math.hypot(fix.north_m - true["north_m"], fix.east_m - true["east_m"])
    assert err == pytest.approx(cfg.mission.rough_fix.position_error_m, abs=1e-9)
    assert rec.source == "sim" and rec.info["seed"] == 3


def test_foxglove_schemas_and_log_times_are_the_measurement_stamps(recorded: Recorded) -> None:
    path, _, _ = recorded
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        schemas = {
            c.topic: (c.message_encoding, summary.schemas[c.schema_id].name)
            for c in summary.channels.values()
        }
        want = {
            TOPICS["image"]: "foxglove.CompressedImage",
            TOPICS["calibration"]: "foxglove.CameraCalibration",
            TOPICS["detection_pose"]: "foxglove.PoseInFrame",
            TOPICS["estimate_pose"]: "foxglove.PoseInFrame",
            TOPICS["panel_pose"]: "foxglove.PoseInFrame",
            TOPICS["tf"]: "foxglove.FrameTransforms",
            TOPICS["scene"]: "foxglove.SceneUpdate",
        }
        for topic, name in want.items():
            assert schemas[topic] == ("protobuf", name), topic
        for key in ("ahrs", "dvl", "depth", "usbl", "detection", "estimate", "phase", "command"):
            assert schemas[TOPICS[key]][0] == "json", key
        fh.seek(0)
        images = list(reader.iter_decoded_messages(topics=[TOPICS["image"]]))
    rec = read_recording(path)
    stamps = rec.measurements["camera"]["stamp_s"]
    assert len(images) == stamps.size
    _, _, msg, img = images[0]
    assert img.format == "jpeg" and img.frame_id == "camera"
    assert decode_jpeg(img.data).shape[2] == 3
    # log time = the exposure stamp in ns (vehicle clock), never the wall clock
    assert sorted(m.log_time for _, _, m, _ in images) == [round(s * 1e9) for s in np.sort(stamps)]
    assert img.timestamp.seconds * 10**9 + img.timestamp.nanos == msg.log_time


def test_an_existing_file_is_never_overwritten(tmp_path: Path) -> None:
    p = tmp_path / "run.mcap"
    p.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="already exists"):
        check_record_path(p)
    with pytest.raises(RecordingError, match="not a directory"):
        check_record_path(p / "x.mcap")
    assert check_record_path(tmp_path / "new" / "run.mcap") == tmp_path / "new" / "run.mcap"


def test_dock_refuses_an_existing_record_file_before_the_mission_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "run.mcap"
    p.write_bytes(b"precious")
    out = tmp_path / "out"
    rc = main(["dock", "--record", str(p), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and str(p) in err[0] and "--record" in err[0]
    assert p.read_bytes() == b"precious"
    assert not (out / "report.json").exists()  # no mission ran
