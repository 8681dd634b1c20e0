"""Board clocks mapped onto the companion's: offsets, TIMESYNC and reboots."""

from __future__ import annotations

import numpy as np
import pytest

from hw_interfaces.clock import BoardClock


def test_lower_envelope_of_receipt_minus_stamp_finds_the_offset() -> None:
    """Transport delays are >= 0, so the smallest receipt - stamp is the offset (to 1 ms)."""
    rng = np.random.default_rng(0)
    clk = BoardClock()
    offset = 1234.5
    for k in range(200):
        board = 0.05 * k
        clk.observe(board, board + offset + rng.exponential(0.004), "ATTITUDE")
    assert clk.offset_s == pytest.approx(offset, abs=1e-3)
    assert clk.to_companion(10.0) == pytest.approx(10.0 + offset, abs=1e-3)


def test_old_stamps_of_delayed_readings_do_not_bias_it() -> None:
    """A USBL fix stamped at its ping (0.5 s before delivery) leaves the offset alone."""
    clk = BoardClock()
    for k in range(20):
        clk.observe(0.05 * k, 0.05 * k + 7.0, "ATTITUDE")
        clk.observe(0.05 * k - 0.5, 0.05 * k + 7.0, "GPS_INPUT")
    assert clk.offset_s == pytest.approx(7.0, abs=1e-9)
    assert clk.reboots == 0


def test_timesync_shortest_round_trip_wins() -> None:
    clk = BoardClock()
    clk.observe(0.0, 100.02, "ATTITUDE")  # 20 ms of delay on the first message
    # asymmetric slow trip, then a fast one: the fast one decides (offset 100.0)
    clk.timesync(sent_s=101.0, board_s=1.0 - 0.02, received_s=101.08)
    clk.timesync(sent_s=102.0, board_s=2.0 + 0.0005, received_s=102.001)
    assert clk.offset_s == pytest.approx(100.0, abs=1e-3)
    assert clk.timesyncs == 2


def test_a_reboot_restarts_the_mapping_instead_of_making_everything_old() -> None:
    clk = BoardClock(reboot_jump_s=1.0)
    for k in range(100):  # board up for 5 s, companion clock 50 s ahead
        clk.observe(0.05 * k, 50.0 + 0.05 * k, "ATTITUDE")
    assert clk.offset_s == pytest.approx(50.0)
    # the board reboots at companion time 55 s: its time restarts at 0
    assert clk.observe(0.0, 55.2, "ATTITUDE") == "reboot"
    assert clk.reboots == 1
    for k in range(1, 40):
        clk.observe(0.05 * k, 55.2 + 0.05 * k, "ATTITUDE")
    # later stamps map onto "now", not 50 s into the past
    assert clk.to_companion(1.0) == pytest.approx(56.2, abs=1e-9)
    assert clk.reboots == 1


def test_one_stamp_from_the_future_cannot_drag_the_clock() -> None:
    """A corrupted or forged stamp an hour ahead is refused and leaves the offset alone."""
    clk = BoardClock(max_future_s=0.5)
    for k in range(20):
        assert clk.observe(0.05 * k, 3.0 + 0.05 * k, "ATTITUDE") == "ok"
    assert clk.observe(1.0 + 3600.0, 4.0, "ATTITUDE") == "future"
    assert clk.offset_s == pytest.approx(3.0)
    assert clk.observe(1.05, 4.05, "ATTITUDE") == "ok"
    assert clk.future_stamps == 1 and clk.reboots == 0


def test_a_forged_first_stamp_is_not_taken_for_a_reboot() -> None:
    """Before the offset is known a stamp an hour ahead cannot be refused. The board's next
    stamp, 50 ms later and an hour behind, cannot come from a board booted since (its 3.35 s
    of uptime exceed the 50 ms since): the forged one is counted as a future stamp, no reboot,
    and the mapping comes from the genuine stamps (lossy-link test, thruster board)."""
    clk = BoardClock(reboot_jump_s=1.0)
    assert clk.observe(3603.3, 0.40, "ATTITUDE") == "ok"  # forged, first of its board
    assert clk.observe(3.35, 0.45, "ATTITUDE") == "ok"
    assert clk.reboots == 0 and clk.future_stamps == 1 and not clk.reboot_events
    for k in range(1, 20):
        clk.observe(3.35 + 0.05 * k, 0.45 + 0.05 * k, "ATTITUDE")
    assert clk.offset_s == pytest.approx(0.45 - 3.35, abs=1e-9)
