"""`iauv dock` progress: one updating line with phase, simulated time, range to the panel and
speed relative to real time, on a terminal only (issue 13, item 5)."""

from __future__ import annotations

import io
import os
import pty
import select

import pytest

from iauv_toolbox.commands._progress import ProgressLine, progress_text
from iauv_toolbox.config import load_config
from sim.trial import ProgressInfo, TrialOptions, run_trial

INFO = ProgressInfo(
    phase="HOMING",
    sim_time_s=123.4,
    range_to_panel_m=2.345,
    range_from="mapped",
    realtime_factor=4.2,
)


def test_progress_text_names_phase_time_range_and_speed() -> None:
    text = progress_text(INFO)
    for part in ("HOMING", "123.4 s", "2.35 m (mapped)", "4.2x real time"):
        assert part in text, text
    assert "\n" not in text
    early = ProgressInfo("SEARCH", 0.0, None, "rough fix", None)
    assert "panel range -" in progress_text(early)


def _pty_output(draw: object, enabled: bool | None = None) -> str:
    """What ``ProgressLine`` writes to a pseudo-terminal while ``draw(line)`` runs.

    The terminal side is closed before reading, then the master is read to its end (EIO on
    Linux once the slave is closed and drained): a single non-blocking read could return only
    the part of the output the line discipline had passed on so far.
    """
    master, slave = pty.openpty()
    tty = os.fdopen(slave, "w")
    try:
        with ProgressLine(tty, enabled=enabled) as line:
            draw(line)  # type: ignore[operator]
    finally:
        tty.close()
    chunks: list[bytes] = []
    try:
        while True:
            ready, _, _ = select.select([master], [], [], 2.0)
            if not ready:
                break
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: slave closed and everything read
                break
            if not data:
                break
            chunks.append(data)
    finally:
        os.close(master)
    return b"".join(chunks).decode()


def test_line_is_drawn_on_a_terminal_and_cleared_at_the_end() -> None:
    def draw(line: ProgressLine) -> None:
        assert line.enabled
        line(INFO)
        line(INFO)

    data = _pty_output(draw)
    assert data.count("\r") >= 3 and "\n" not in data  # redrawn in place, then cleared
    assert "HOMING" in data and "2.35 m (mapped)" in data


def test_silent_when_not_a_terminal_or_quiet() -> None:
    buf = io.StringIO()
    with ProgressLine(buf) as line:
        assert not line.enabled
        line(INFO)
    assert buf.getvalue() == ""
    assert _pty_output(lambda line: line(INFO), enabled=False) == ""  # --quiet


def test_trial_reports_progress_with_range_to_the_rough_fix(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A short simulated mission (no camera, 6 s timeout): the callback gets the phase, a rising
    simulated time within 0.5 s of the run's end, a range to the rough fix (the panel is not
    mapped without the camera) and a positive speed; the options still pickle for campaigns."""
    import pickle

    monkeypatch.setattr("sim.trial.PROGRESS_EVERY_S", 0.0)  # every tick, however fast the run
    cfg = load_config(overrides={"mission": {"timeout_s": 6.0, "hold_s": 0.0}})
    got: list[ProgressInfo] = []
    report = run_trial(cfg, TrialOptions(seed=3, camera=False, progress=got.append))
    times = [p.sim_time_s for p in got]
    assert len(got) >= 2 and times == sorted(times) and 5.5 <= times[-1] <= 6.5
    assert {p.range_from for p in got} == {"rough fix"}
    ranged = [p.range_to_panel_m for p in got if p.range_to_panel_m is not None]
    assert ranged and all(0.0 < r < 30.0 for r in ranged)
    assert all(p.realtime_factor > 0 for p in got[1:] if p.realtime_factor is not None)
    assert report["outcome"] != "STOPPED"
    pickle.dumps(TrialOptions(seed=1))


SHORT = "mission:\n  timeout_s: 4.0\n  hold_s: 0.0\n"


def test_dock_on_a_terminal_shows_the_line_then_the_summary(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """`iauv dock` in a pseudo-terminal (a 4 s mission): the progress line is drawn with `\\r`
    and cleared, the summary follows; exit 1 (TIMEOUT, not docked)."""
    import subprocess
    import sys

    cfg = tmp_path / "short.yaml"
    cfg.write_text(SHORT)
    master, slave = pty.openpty()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "COLUMNS": "120"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "iauv_toolbox.cli",
            "dock",
            "--config",
            str(cfg),
            "--out",
            str(tmp_path / "run"),
        ],
        stdin=slave,
        stdout=slave,
        stderr=slave,
        env=env,
        close_fds=True,
    )
    os.close(slave)
    chunks: list[bytes] = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    code = proc.wait(timeout=300)
    os.close(master)
    text = b"".join(chunks).decode(errors="replace")
    assert code == 1, text
    assert "\r" in text and "real time" in text and " t " in text and "panel" in text, text
    assert "outcome              TIMEOUT" in text
    assert (tmp_path / "run" / "report.json").exists()


def test_dock_not_on_a_terminal_prints_no_progress(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from cli_helpers import run_cli

    cfg = tmp_path / "short.yaml"
    cfg.write_text(SHORT)
    r = run_cli("dock", "--config", cfg, "--out", tmp_path / "run")
    assert r.code == 1, r.err
    assert "\r" not in r.out + r.err and "real time" not in r.out + r.err
    assert "outcome              TIMEOUT" in r.out
