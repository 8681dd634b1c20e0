"""Bounded history for late and out-of-order input: the AHRS attitude over time, and the
measurements and filter states the EKF replays from.

A measurement stamped before the filter's time (a camera detection delivered after its
exposure, a reordered packet) is applied at its own stamp: the filter restores the newest
stored state not later than that stamp, inserts the measurement in stamp order and re-runs
the buffered measurements after it. States are stored every ``snapshot_interval_s``; both
buffers keep ``window_s`` of history (and at most ``max_entries`` measurements).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from ..geometry.rotations import rpy_to_matrix

FloatArray = NDArray[np.float64]
S = TypeVar("S")


@dataclass(frozen=True)
class AttitudeSample:
    """Attitude input at a time: rpy [rad], body rates [rad/s], R body -> NED, and ``age_s``,
    the time since the newest AHRS reading at or before the query [s]."""

    rpy: FloatArray
    rates: FloatArray
    R: FloatArray
    age_s: float


class AttitudeHistory:
    """AHRS readings by stamp; ``at(t)`` interpolates between the readings around ``t``."""

    def __init__(self, keep_s: float, max_gap_s: float) -> None:
        self.keep_s = keep_s
        self.max_gap_s = max_gap_s
        self._t: list[float] = []
        self._rpy: list[FloatArray] = []
        self._rates: list[FloatArray] = []
        self._R: list[FloatArray] = []

    def __len__(self) -> int:
        return len(self._t)

    @property
    def latest_stamp(self) -> float | None:
        """Stamp of the newest reading, or None."""
        return self._t[-1] if self._t else None

    def add(self, stamp_s: float, rpy: FloatArray, rates: FloatArray) -> None:
        """Insert a reading in stamp order and forget readings older than ``keep_s``."""
        i = bisect.bisect_right(self._t, stamp_s)
        self._t.insert(i, stamp_s)
        self._rpy.insert(i, rpy.copy())
        self._rates.insert(i, rates.copy())
        self._R.insert(i, rpy_to_matrix(*rpy.tolist()))
        cut = bisect.bisect_left(self._t, self._t[-1] - self.keep_s)
        if cut > 1:
            k = cut - 1  # keep one reading older than the horizon to hold from
            del self._t[:k], self._rpy[:k], self._rates[:k], self._R[:k]

    def at(self, t: float) -> AttitudeSample | None:
        """Attitude at ``t``: interpolated between the readings around ``t`` if they are at most
        ``max_gap_s`` apart, else held from the newest reading before ``t``; None if none."""
        i = bisect.bisect_right(self._t, t)
        if i == 0:
            return None
        t0 = self._t[i - 1]
        age = t - t0
        if i < len(self._t) and age > 0.0:
            t1 = self._t[i]
            if t1 - t0 <= self.max_gap_s:
                a = age / (t1 - t0)
                d = self._rpy[i] - self._rpy[i - 1]
                d = (d + math.pi) % (2.0 * math.pi) - math.pi
                rpy = self._rpy[i - 1] + a * d
                rates = (1.0 - a) * self._rates[i - 1] + a * self._rates[i]
                return AttitudeSample(rpy, rates, rpy_to_matrix(*rpy), age)
        return AttitudeSample(self._rpy[i - 1], self._rates[i - 1], self._R[i - 1], age)

    def clear(self) -> None:
        self._t.clear()
        self._rpy.clear()
        self._rates.clear()
        self._R.clear()


@dataclass
class Entry:
    """One buffered measurement and the outcome it last had (to correct counters on replay)."""

    stamp_s: float
    seq: int
    item: Any
    outcome: Any = None


@dataclass
class Snapshot(Generic[S]):
    """Filter state after the first ``index`` buffered entries (absolute), at ``stamp_s``."""

    stamp_s: float
    index: int
    state: S


class ReplayBuffer(Generic[S]):
    """Measurements in stamp order plus states to restart from.

    Indices are absolute (they survive pruning through ``base``).
    """

    def __init__(self, window_s: float, snapshot_interval_s: float, max_entries: int) -> None:
        self.window_s = window_s
        self.snapshot_interval_s = snapshot_interval_s
        self.max_entries = max_entries
        self.entries: list[Entry] = []
        self.stamps: list[float] = []
        self.base = 0
        self.snapshots: list[Snapshot[S]] = []
        self._seq = 0

    @property
    def end(self) -> int:
        """Absolute index one past the newest entry."""
        return self.base + len(self.entries)

    def reset(self, initial: S) -> None:
        """Empty buffer with ``initial`` as the state before everything."""
        self.entries.clear()
        self.stamps.clear()
        self.base = 0
        self.snapshots = [Snapshot(-math.inf, 0, initial)]

    def append(self, stamp_s: float, item: Any) -> Entry:
        """Add an entry that is not older than the newest one."""
        e = Entry(stamp_s, self._seq, item)
        self._seq += 1
        self.entries.append(e)
        self.stamps.append(stamp_s)
        return e

    def restart_point(self, stamp_s: float) -> Snapshot[S] | None:
        """The newest snapshot taken at or before ``stamp_s``, or None (too late)."""
        ts = [s.stamp_s for s in self.snapshots]
        i = bisect.bisect_right(ts, stamp_s)
        return self.snapshots[i - 1] if i else None

    def insert(self, stamp_s: float, item: Any) -> tuple[Entry, int]:
        """Insert a late entry in stamp order (after entries with the same stamp).

        Returns the entry and its absolute index.
        """
        e = Entry(stamp_s, self._seq, item)
        self._seq += 1
        i = bisect.bisect_right(self.stamps, stamp_s)
        self.entries.insert(i, e)
        self.stamps.insert(i, stamp_s)
        return e, self.base + i

    def entries_from(self, index: int) -> list[Entry]:
        """Entries from absolute ``index`` to the end."""
        return self.entries[index - self.base :]

    def drop_snapshots_after(self, index: int) -> None:
        """Forget snapshots taken after more than ``index`` entries (they are being redone)."""
        self.snapshots = [s for s in self.snapshots if s.index <= index]

    def maybe_snapshot(self, stamp_s: float, index: int, make: Any) -> None:
        """Store ``make()`` if the newest snapshot is ``snapshot_interval_s`` older."""
        if stamp_s - self.snapshots[-1].stamp_s >= self.snapshot_interval_s:
            self.snapshots.append(Snapshot(stamp_s, index, make()))

    def prune(self, now_s: float) -> None:
        """Keep ``window_s`` of history: drop older snapshots (but one) and entries before it."""
        horizon = now_s - self.window_s
        keep_from = 0
        for k, s in enumerate(self.snapshots):  # in stamp order: stop at the first newer one
            if s.stamp_s > horizon:
                break
            keep_from = k
        over = len(self.entries) - self.max_entries
        if over > 0:  # hard cap: move the restart point forward far enough
            for k in range(keep_from, len(self.snapshots)):
                if self.snapshots[k].index - self.base >= over:
                    keep_from = k
                    break
            else:
                keep_from = len(self.snapshots) - 1
        if keep_from:
            self.snapshots = self.snapshots[keep_from:]
        n_drop = self.snapshots[0].index - self.base
        if n_drop > 0:
            del self.entries[:n_drop], self.stamps[:n_drop]
            self.base += n_drop
