"""The runtime loop's tick bookkeeping alone: the t0 + k dt grid, skipped ticks, deadline misses."""

from __future__ import annotations

import pytest

from iauv_toolbox.runtime.loop import LoopMonitor

DT = 0.05  # s, a 20 Hz loop


def test_a_clock_on_the_next_boundary_skips_nothing() -> None:
    """A simulator's clock is the boundary up to its physics-step rounding (here 1e-12 s)."""
    m = LoopMonitor(10.0, DT)
    assert m.next_tick(3, m.boundary_s(3) + 1e-12) == 4
    assert m.next_tick(4, m.boundary_s(5)) == 5  # exactly at the next boundary: run it
    assert m.next_tick(5, m.boundary_s(5) - 1e-12) == 6
    assert m.skipped_ticks == 0


def test_a_clock_past_the_next_boundary_resumes_at_the_first_future_one() -> None:
    """Tick 3's work ended 2.4 periods after its boundary: ticks 4 and 5 have passed, 6 is next."""
    m = LoopMonitor(10.0, DT)
    assert m.next_tick(3, m.boundary_s(3) + 2.4 * DT) == 6
    assert m.skipped_ticks == 2
    # the grid is kept: tick 6 is at t0 + 6 dt, not at the late clock plus dt
    assert m.boundary_s(6) == pytest.approx(10.0 + 6 * DT, abs=1e-12)
    assert m.next_tick(6, m.boundary_s(6) + 0.1 * DT) == 7
    assert m.skipped_ticks == 2


def test_only_ticks_longer_than_the_period_are_deadline_misses() -> None:
    m = LoopMonitor(0.0, DT)
    for c in (0.001, 0.049, 0.051, 0.2, 0.05):
        m.record(c)
    d = m.as_dict()
    assert d["ticks"] == 5
    assert d["deadline_misses"] == 2
    assert d["period_ms"] == pytest.approx(50.0, abs=1e-9)
    assert d["tick_compute_ms"]["worst"] == pytest.approx(200.0, abs=1e-9)
    assert d["tick_compute_ms"]["mean"] == pytest.approx(1e3 * 0.351 / 5, abs=1e-9)
    assert 51.0 < d["tick_compute_ms"]["p99"] <= 200.0


def test_statistics_before_the_first_tick_are_none() -> None:
    d = LoopMonitor(0.0, DT).as_dict()
    assert d["ticks"] == 0 and d["deadline_misses"] == 0 and d["skipped_ticks"] == 0
    assert d["tick_compute_ms"] == {"mean": None, "p99": None, "worst": None}


def test_a_non_positive_period_is_refused() -> None:
    with pytest.raises(ValueError, match="period_s"):
        LoopMonitor(0.0, 0.0)
