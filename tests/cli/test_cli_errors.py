"""The command line as a person meets it: every error is one line on stderr naming the flag,
key or file, exit 2, no traceback, and nothing already on disk is lost (issue 13, item 4)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from cli_helpers import assert_one_line_error, run_cli, snapshot, write_rgb

from iauv_toolbox.perception.template import read_image

BINARY = b"\x89\xff\xfe\x00\x81binary\x00\xc3"


@pytest.mark.parametrize(
    "command", [["config", "--check"], ["dock", "--config"], ["sim-demo", "--config"]]
)
def test_binary_configuration_file_is_one_line_naming_the_file(
    tmp_path: Path, command: list[str]
) -> None:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_bytes(BINARY)
    r = run_cli(*command, cfg, *(["--out", tmp_path / "o"] if command[0] != "config" else []))
    assert_one_line_error(r, "cfg.yaml", "not a text file")
    assert not (tmp_path / "o").exists()


def test_binary_configuration_file_for_detect(tmp_path: Path, photo_rgb: np.ndarray) -> None:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_bytes(BINARY)
    r = run_cli("detect", write_rgb(tmp_path / "p.png", photo_rgb), "--config", cfg)
    assert_one_line_error(r, "cfg.yaml", "not a text file")


def test_wrong_type_in_configuration_names_the_key(tmp_path: Path) -> None:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("vehicle:\n  mass_kg: true\nsim:\n  perturbation:\n    enabled: 1\n")
    r = run_cli("config", "--check", cfg)
    assert_one_line_error(r, "vehicle.mass_kg", "sim.perturbation.enabled", "cfg.yaml")


def test_dock_negative_seed_is_refused_before_anything_runs(tmp_path: Path) -> None:
    r = run_cli("dock", "--seed", "-1", "--out", tmp_path / "o")
    assert_one_line_error(r, "--seed")
    assert r.out == "" and not (tmp_path / "o").exists()


def test_dock_out_that_is_a_file_is_refused_and_kept(tmp_path: Path) -> None:
    f = tmp_path / "results.txt"
    f.write_text("precious")
    r = run_cli("dock", "--out", f)
    assert_one_line_error(r, "--out", "not a folder")
    assert f.read_text() == "precious" and r.out == ""


def test_dock_out_holding_a_report_is_refused_unless_force(tmp_path: Path) -> None:
    (tmp_path / "report.json").write_text('{"outcome": "DOCKED"}')
    before = snapshot(tmp_path)
    r = run_cli("dock", "--out", tmp_path)
    assert_one_line_error(r, "--out", str(tmp_path), "report.json", "--force")
    assert snapshot(tmp_path) == before and r.out == ""


def test_sim_demo_out_that_is_a_file_is_refused_and_kept(tmp_path: Path) -> None:
    f = tmp_path / "results.txt"
    f.write_text("precious")
    r = run_cli("sim-demo", "--out", f)
    assert_one_line_error(r, "--out", "not a folder")
    assert f.read_text() == "precious" and r.out == ""


def test_sim_demo_out_holding_a_summary_is_refused_unless_force(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text('{"simulated_s": 60.0}')
    before = snapshot(tmp_path)
    r = run_cli("sim-demo", "--out", tmp_path)
    assert_one_line_error(r, "--out", "summary.json", "--force")
    assert snapshot(tmp_path) == before and r.out == ""


def test_dock_out_below_a_file_is_refused(tmp_path: Path) -> None:
    """A place nobody can write, root included (the tests run as root in CI): below a file."""
    (tmp_path / "afile").write_text("x")
    before = snapshot(tmp_path)
    r = run_cli("dock", "--out", tmp_path / "afile" / "run")
    assert_one_line_error(r, "--out", "not writable")
    assert snapshot(tmp_path) == before


def test_replay_out_below_a_file_is_refused_before_the_recording_is_read(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")
    before = snapshot(tmp_path)
    r = run_cli("replay", tmp_path / "run.mcap", "--out", tmp_path / "afile" / "cmp")
    assert_one_line_error(r, "--out", "not writable")
    assert snapshot(tmp_path) == before


def test_dock_out_that_cannot_be_created_is_refused(tmp_path: Path) -> None:
    r = run_cli("dock", "--out", "/proc/iauv-no-such/run")
    assert_one_line_error(r, "--out", "not writable")


def test_dock_record_where_no_folder_can_be_made_is_refused_before_the_mission(
    tmp_path: Path,
) -> None:
    r = run_cli("dock", "--record", "/proc/iauv-no-such/run.mcap", "--out", tmp_path / "o")
    assert_one_line_error(r, "--record", "not writable")
    assert r.out == ""


def test_dock_flag_out_of_range_names_the_flag_and_key(tmp_path: Path) -> None:
    r = run_cli("dock", "--hold-s", "-5", "--out", tmp_path / "o")
    assert_one_line_error(r, "--hold-s", "mission.hold_s")


def test_argparse_errors_are_one_line_naming_the_argument() -> None:
    r = run_cli("dock", "--seed", "two")
    assert_one_line_error(r, "--seed", "iauv dock --help")


def test_campaign_argument_errors_one_line_each_on_stderr(tmp_path: Path) -> None:
    r = run_cli(
        "campaign",
        "--trials",
        "0",
        "--workers",
        "0",
        "--perturbed-fraction",
        "1.5",
        "--out",
        tmp_path / "c",
    )
    assert r.code == 2 and r.out == "" and "Traceback" not in r.err
    lines = r.err_lines
    assert len(lines) == 3
    for line, flag in zip(lines, ("--trials", "--workers", "--perturbed-fraction"), strict=True):
        assert flag in line
    assert not (tmp_path / "c").exists()


def _campaign_folder(tmp_path: Path, plan: str | None, trials: str | None) -> Path:
    d = tmp_path / "camp"
    d.mkdir()
    if plan is not None:
        (d / "campaign_plan.json").write_text(plan)
    if trials is not None:
        (d / "trials.jsonl").write_text(trials)
    return d


def test_resume_without_plan_is_refused_and_trials_kept(tmp_path: Path) -> None:
    d = _campaign_folder(tmp_path, None, '{"seed": 0, "outcome": "DOCKED"}\n')
    before = snapshot(d)
    r = run_cli("campaign", "--trials", "2", "--out", d, "--resume")
    assert_one_line_error(r, "campaign_plan.json", str(d))
    assert snapshot(d) == before


def test_resume_of_a_missing_folder_is_refused(tmp_path: Path) -> None:
    r = run_cli("campaign", "--trials", "2", "--out", tmp_path / "nope", "--resume")
    assert_one_line_error(r, "does not exist")
    assert not (tmp_path / "nope").exists()


def test_corrupt_plan_names_the_file(tmp_path: Path) -> None:
    d = _campaign_folder(tmp_path, '{"seed": 0, "tri', "42\n")
    before = snapshot(d)
    r = run_cli("campaign", "--trials", "2", "--out", d, "--resume")
    assert_one_line_error(r, str(d / "campaign_plan.json"), "corrupt")
    assert snapshot(d) == before


def test_fresh_campaign_into_a_campaign_folder_is_refused(tmp_path: Path) -> None:
    d = _campaign_folder(tmp_path, "{}", '{"seed": 0}\n')
    before = snapshot(d)
    r = run_cli("campaign", "--trials", "2", "--out", d)
    assert_one_line_error(r, "--resume", "--force")
    assert snapshot(d) == before


def test_detect_zero_template_width_is_an_error() -> None:
    r = run_cli("detect", "whatever.png", "--template-width-m", "0")
    assert_one_line_error(r, "--template-width-m")


@pytest.mark.parametrize("name", ["debug", "debug.txt"])
def test_detect_debug_image_without_image_extension_is_refused(
    tmp_path: Path, photo_rgb: np.ndarray, name: str
) -> None:
    r = run_cli(
        "detect", write_rgb(tmp_path / "p.png", photo_rgb), "--debug-image", tmp_path / name
    )
    assert_one_line_error(r, "--debug-image", ".png")
    assert not (tmp_path / name).exists()


def test_detect_debug_image_does_not_replace_a_file_unless_force(
    tmp_path: Path, photo_rgb: np.ndarray
) -> None:
    img = write_rgb(tmp_path / "p.png", photo_rgb)
    dbg = tmp_path / "dbg.png"
    dbg.write_bytes(b"old")
    assert_one_line_error(run_cli("detect", img, "--debug-image", dbg), "--force")
    assert dbg.read_bytes() == b"old"
    assert_one_line_error(run_cli("detect", img, "--debug-image", img, "--force"), "input")
    assert run_cli("detect", img, "--debug-image", dbg, "--force").code == 0
    assert cv2.imread(str(dbg)) is not None


def test_detect_directory_as_image_says_folder(tmp_path: Path) -> None:
    assert_one_line_error(run_cli("detect", tmp_path), "is a folder")


def test_dock_record_into_a_folder_says_folder_before_the_mission(tmp_path: Path) -> None:
    (tmp_path / "rec").mkdir()
    r = run_cli("dock", "--record", tmp_path / "rec", "--out", tmp_path / "o")
    assert_one_line_error(r, "--record", "is a folder")
    assert r.out == "" and not any((tmp_path / "rec").iterdir())


def test_replay_directory_as_recording_says_folder(tmp_path: Path) -> None:
    assert_one_line_error(run_cli("replay", tmp_path), str(tmp_path), "is a folder")


def test_detect_finds_the_panel_in_a_16_bit_png_holding_12_bit_values(
    tmp_path: Path, photo_rgb: np.ndarray
) -> None:
    """12-bit values (0..4095) in a 16-bit PNG are scaled to 8 bits by their depth (x 255/4095),
    not by 1/256: the image reads back within 1 grey level of the 8-bit one and the panel is
    found at the same range within 1 cm."""
    p16 = tmp_path / "p16.png"
    assert cv2.imwrite(str(p16), photo_rgb[:, :, ::-1].astype(np.uint16) * 16 + 8)
    back = read_image(p16, 10**8)
    assert np.max(np.abs(back.astype(int) - photo_rgb.astype(int))) <= 1
    r8 = run_cli("detect", write_rgb(tmp_path / "p8.png", photo_rgb), "--json")
    r16 = run_cli("detect", p16, "--json")
    assert r8.code == 0 and r16.code == 0, r16.err
    z8, z16 = (json.loads(r.out)["pose"]["z_m"] for r in (r8, r16))
    assert abs(z8 - z16) <= 0.01


def test_unexpected_exception_is_one_line_with_a_traceback_file(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import iauv_toolbox.commands.config_cmd as config_cmd

    def broken(_args: object) -> int:
        raise RuntimeError("something\nbroke")

    monkeypatch.setattr(config_cmd, "run", broken)
    monkeypatch.delenv("IAUV_DEBUG", raising=False)
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    r = run_cli("config", "--dump")
    assert_one_line_error(r, "internal error: RuntimeError: something broke", "IAUV_DEBUG=1")
    saved = list(tmp_path.glob("iauv-traceback-*.txt"))
    assert len(saved) == 1 and "Traceback" in saved[0].read_text()
    monkeypatch.setenv("IAUV_DEBUG", "1")
    r = run_cli("config", "--dump")
    assert r.code == 2 and "Traceback" in r.err


def test_exit_codes_of_commands_pass_through(tmp_path: Path) -> None:
    """detect's 'not found' is exit 1 with no error line (the CLI keeps a command's own codes)."""
    blank = np.full((240, 320, 3), 100, np.uint8)
    blank[::7] = 30
    r = run_cli("detect", write_rgb(tmp_path / "b.png", blank))
    assert r.code == 1 and r.err == "" and "no panel" in r.out
