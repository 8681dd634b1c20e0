"""The single updating progress line of ``iauv dock`` (on a terminal only)."""

from __future__ import annotations

import shutil
import sys
from typing import Any, Protocol, TextIO


class Progress(Protocol):
    """What the line shows (``sim.trial.ProgressInfo`` has these fields)."""

    phase: str
    sim_time_s: float
    range_to_panel_m: float | None
    range_from: str
    realtime_factor: float | None


def progress_text(p: Progress) -> str:
    """One line: phase, simulated time, range to the panel, speed relative to real time."""
    rng = (
        "panel range -"
        if p.range_to_panel_m is None
        else f"panel {p.range_to_panel_m:5.2f} m ({p.range_from})"
    )
    speed = "" if p.realtime_factor is None else f"   {p.realtime_factor:4.1f}x real time"
    return f"{p.phase:<18s} t {p.sim_time_s:6.1f} s   {rng}{speed}"


class ProgressLine:
    """Redraws one line on ``stream`` with ``\\r``; silent unless ``enabled``.

    ``enabled=None`` decides by the stream: on only when it is a terminal, so a redirected or
    piped run, a log file and a CI job get no progress (and ``--quiet`` turns it off).
    """

    def __init__(self, stream: TextIO | None = None, enabled: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self._drawn = False

    def __call__(self, p: Progress) -> None:
        if not self.enabled:
            return
        width = shutil.get_terminal_size((100, 24)).columns
        text = progress_text(p)[: max(width - 1, 10)]
        self.stream.write("\r" + text + "\x1b[K")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """Clear the line (the summary follows on a clean line)."""
        if self._drawn:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self._drawn = False

    def __enter__(self) -> ProgressLine:
        return self

    def __exit__(self, *_exc: Any) -> None:
        self.close()
