"""``iauv tune``: writes an overlay that loads with --config (layered on a base), refuses an
existing --out before any test runs, and reports every error as one line with exit 2."""

from __future__ import annotations

import argparse
import contextlib
import io
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from iauv_toolbox.cli import build_parser, main
from iauv_toolbox.commands._common import config_from_args
from iauv_toolbox.config import Config


@dataclass
class Ran:
    code: int
    out: str
    err: str

    @property
    def err_lines(self) -> list[str]:
        return [x for x in self.err.splitlines() if x.strip()]


def run_cli(*args: str | Path) -> Ran:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse errors
            code = int(exc.code) if isinstance(exc.code, int) else 2
    return Ran(code, out.getvalue(), err.getvalue())


def assert_one_line_error(r: Ran, *must_contain: str) -> None:
    assert r.code == 2, (r.code, r.out, r.err)
    assert len(r.err_lines) == 1, r.err
    assert "Traceback" not in r.err + r.out
    for text in must_contain:
        assert text in r.err, (text, r.err)


def layered(*configs: Path) -> Config:
    """The configuration ``iauv dock --config A --config B ...`` would run with."""
    args = build_parser().parse_args(["dock", *(f"--config={c}" for c in configs)])
    cfg = config_from_args(args)
    assert cfg is not None
    return cfg


BASE_YAML = """\
control:
  rate_hz: 20.0
  velocity:
    gains:
      surge: {kp: 123.0, integral_limit: 90.0}
mission:
  hold_s: 7.0
"""


@pytest.fixture(scope="module")
def tuned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Ran]:
    """``iauv tune --config base.yaml --axes heave yaw`` (simulator step tests)."""
    d = tmp_path_factory.mktemp("tune")
    base = d / "base.yaml"
    base.write_text(BASE_YAML)
    out = d / "tuned.yaml"
    r = run_cli("tune", "--config", base, "--out", out, "--axes", "heave", "yaw")
    return base, out, r


def test_tune_writes_an_overlay_with_the_design_inputs_as_comments(
    tuned: tuple[Path, Path, Ran],
) -> None:
    _, out, r = tuned
    assert r.code == 0, r.err
    text = out.read_text()
    for what in ("identified M", "R^2", "latency allowance", "phase margin >= 60", "seed 0"):
        assert what in text, what
    assert "heave" in r.out and "yaw" in r.out and "PM" in r.out  # models and design table
    data = yaml.safe_load(text)
    assert set(data) == {"control"}
    assert set(data["control"]) == {"pose", "velocity", "feedforward"}
    assert set(data["control"]["velocity"]["gains"]) == {"heave", "yaw"}


def test_the_overlay_layers_on_its_base_with_a_second_config(
    tuned: tuple[Path, Path, Ran],
) -> None:
    base, out, _ = tuned
    cfg = layered(base, out)
    over = yaml.safe_load(out.read_text())["control"]
    assert cfg.control.velocity.gains.heave.kp == over["velocity"]["gains"]["heave"]["kp"]
    assert cfg.control.pose.gains.yaw.kp == over["pose"]["gains"]["yaw"]["kp"]
    # the base's keys the overlay leaves alone survive
    assert cfg.control.velocity.gains.surge.kp == 123.0
    assert cfg.control.velocity.gains.surge.integral_limit == 90.0
    assert cfg.mission.hold_s == 7.0
    # untuned axes keep the base's feed-forward (its damping), tuned ones get the identified
    ff = cfg.control.feedforward
    assert ff.source == "explicit"
    assert ff.coefficients.surge.c == cfg.vehicle.damping_quadratic[0]
    assert ff.coefficients.heave.c == over["feedforward"]["coefficients"]["heave"]["c"]


def test_an_existing_out_is_refused_before_any_step_test_and_left_untouched(
    tuned: tuple[Path, Path, Ran],
) -> None:
    _, out, _ = tuned
    before = out.read_bytes()
    r = run_cli("tune", "--out", out, "--axes", "yaw")
    assert_one_line_error(r, "--out", str(out), "never overwrites")
    assert "step tests" not in r.out
    assert out.read_bytes() == before


def test_a_missing_recording_is_one_line_naming_the_flag(tmp_path: Path) -> None:
    r = run_cli("tune", "--out", tmp_path / "o.yaml", "--from-recording", tmp_path / "no.mcap")
    assert_one_line_error(r, "--from-recording", "no.mcap")
    assert not (tmp_path / "o.yaml").exists()


def test_a_folder_given_as_the_recording_says_folder(tmp_path: Path) -> None:
    r = run_cli("tune", "--out", tmp_path / "o.yaml", "--from-recording", tmp_path)
    assert_one_line_error(r, "--from-recording", str(tmp_path), "is a folder")
    assert not (tmp_path / "o.yaml").exists()


def test_an_out_inside_a_file_names_that_file_as_its_folder(tmp_path: Path) -> None:
    f = tmp_path / "notes.txt"
    f.write_text("precious")
    r = run_cli("tune", "--out", f / "o.yaml")
    assert_one_line_error(r, "--out", f"its folder {str(f)!r}", "not a folder")
    assert f.read_text() == "precious" and "step tests" not in r.out


def test_a_file_that_is_not_a_recording_is_one_line_naming_the_flag(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    r = run_cli("tune", "--out", tmp_path / "o.yaml", "--from-recording", bad)
    assert_one_line_error(r, "--from-recording", "bad.mcap")


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["--bandwidth", "1", "2"], "--bandwidth"),
        (["--bandwidth", "-1"], "--bandwidth"),
        (["--latency", "-0.1"], "--latency"),
        (["--seed", "-3"], "--seed"),
        (["--axes", "roll"], "--axes"),
        (["--pose-factor", "0"], "--pose-factor"),
        (["--min-r2", "nan"], "--min-r2"),
        (["--min-r2", "1.5"], "--min-r2"),
        (["--min-r2", "-0.1"], "--min-r2"),
        (["--controller", "mpc"], "--controller"),
    ],
)
def test_bad_flags_are_one_line_errors_naming_the_flag_before_any_step_test(
    tmp_path: Path, args: list[str], flag: str
) -> None:
    r = run_cli("tune", "--out", tmp_path / "o.yaml", *args)
    assert_one_line_error(r, flag)
    assert "step tests" not in r.out
    assert not (tmp_path / "o.yaml").exists()


@pytest.mark.parametrize(
    ("args", "flag"), [(["--seed", "3"], "--seed"), (["--profile", "realistic"], "--profile")]
)
def test_simulator_flags_with_a_recording_are_refused_naming_them(
    tmp_path: Path, args: list[str], flag: str
) -> None:
    r = run_cli(
        "tune", "--out", tmp_path / "o.yaml", "--from-recording", tmp_path / "r.mcap", *args
    )
    assert_one_line_error(r, flag, "--from-recording")
    assert not (tmp_path / "o.yaml").exists()


def test_an_unknown_key_in_a_layered_config_names_its_file(tmp_path: Path) -> None:
    good = tmp_path / "good.yaml"
    good.write_text("mission: {hold_s: 3.0}\n")
    bad = tmp_path / "bad.yaml"
    bad.write_text("control: {velocityy: {}}\n")
    r = run_cli("tune", "--config", good, "--config", bad, "--out", tmp_path / "o.yaml")
    assert_one_line_error(r, "bad.yaml", "velocityy")


def test_tune_from_a_recording_writes_an_overlay_naming_the_file_and_its_hash(
    recorded_run: Path, tmp_path: Path
) -> None:
    out = tmp_path / "from_rec.yaml"
    r = run_cli("tune", "--from-recording", recorded_run, "--out", out, "--axes", "surge", "yaw")
    assert r.code == 0, r.err
    text = out.read_text()
    assert str(recorded_run) in text and "sha256" in text
    assert layered(out).control.feedforward.source == "explicit"


def test_an_axis_the_recording_does_not_identify_is_refused(
    recorded_run: Path, tmp_path: Path
) -> None:
    out = tmp_path / "o.yaml"
    r = run_cli(
        "tune", "--from-recording", recorded_run, "--out", out, "--axes", "yaw", "--min-r2", "1"
    )
    assert_one_line_error(r, "--axes", "yaw", "--min-r2")
    assert not out.exists()


def test_the_parser_layers_repeated_config_flags_in_order() -> None:
    ns = build_parser().parse_args(["tune", "--out", "x.yaml", "--config", "a", "--config", "b"])
    assert isinstance(ns, argparse.Namespace) and ns.config == ["a", "b"]
