"""One clock: every board stamp mapped onto the companion's clock.

Each board stamps its messages with its own boot clock (``time_boot_ms``, ``time_usec``).
:class:`BoardClock` keeps the offset ``companion = board + offset`` of one board:

- before any TIMESYNC it takes the lower envelope of ``receipt - stamp`` over messages that
  carry the board's *current* time (attitude, pressure, SYSTEM_TIME): transport delay is
  never negative, so the smallest difference is the closest to the true offset;
- a TIMESYNC round trip (companion sends ``ts1`` = its time, the board answers with its own
  ``tc1``) gives ``offset = (t_send + t_receive) / 2 - board``; the estimate of the fastest
  round trip in a sliding window is kept (the NTP rule: the shortest trip has the least
  asymmetry);
- a board clock that steps back by more than ``reboot_jump_s`` is a reboot: the estimates are
  dropped and the offset re-established from the next current-time stamp, so later messages
  do not all look old (or from the future).
"""

from __future__ import annotations

import math
from collections import deque


class BoardClock:
    """``companion_s = board_s + offset_s`` for one board.

    Parameters
    ----------
    reboot_jump_s : float
        A current-time stamp this far behind the previous one is taken as a reboot [s].
    window : int
        TIMESYNC round trips kept for the shortest-trip choice.
    """

    def __init__(
        self, reboot_jump_s: float = 1.0, window: int = 8, max_future_s: float = 0.5
    ) -> None:
        self.reboot_jump_s = float(reboot_jump_s)
        self.max_future_s = float(max_future_s)
        self.future_stamps = 0
        self.offset_s: float | None = None
        self.reboots = 0
        self.timesyncs = 0
        self._envelope: float | None = None
        self._last_board_s: dict[str, float] = {}
        self._last_receipt_s: dict[str, float] = {}
        self._trips: deque[tuple[float, float]] = deque(maxlen=window)  # (rtt, offset)
        self.reboot_events: deque[dict[str, float | str]] = deque(maxlen=8)
        """The last reboots seen: stream, the stamp before and after, companion time."""

    def observe(self, board_s: float, companion_s: float, stream: str = "") -> str:
        """Stamp ``board_s`` of a message of ``stream`` (its type) received at
        ``companion_s``: ``"ok"``, ``"reboot"`` (it reveals one) or ``"future"``.

        Stamps of the same stream only move forward on a running board, so one that steps
        back by more than ``reboot_jump_s`` is a reboot. Stamps older than their receipt
        (a USBL fix stamped at its ping) never lower the envelope, so any message may be fed.
        A stamp that, mapped with the current offset, lies more than ``max_future_s`` ahead
        of its receipt is impossible (a corrupted or forged field): it is reported and changes
        nothing, so one bad stamp cannot drag the clock.

        Before the offset is known such a stamp cannot be told, so a step back is a reboot
        only if the board can have booted since the stream's previous message: ``board_s``
        (its time since boot) at most the companion time since that message, plus
        ``reboot_jump_s``. Otherwise the previous stamp was the impossible one (lossy-link
        test: a forged ATTITUDE 3600 s ahead as the thruster board's first, then 3.35 s
        50 ms later, once counted as a reboot): it is counted as a future stamp, and the
        envelope it set is dropped.
        """
        d = companion_s - board_s
        if self.offset_s is not None and d < self.offset_s - self.max_future_s:
            self.future_stamps += 1
            return "future"
        rebooted = False
        last = self._last_board_s.get(stream)
        if last is not None and board_s < last - self.reboot_jump_s:
            since_s = companion_s - self._last_receipt_s[stream]
            if board_s <= since_s + self.reboot_jump_s:  # booted since the last message
                self.reboots += 1
                self.reboot_events.append(
                    {"stream": stream, "before_s": last, "after_s": board_s, "at_s": companion_s}
                )
                self._trips.clear()
                self._last_board_s.clear()
                self._last_receipt_s.clear()
                rebooted = True
            else:  # the previous stamp lay ahead of the board's own clock
                self.future_stamps += 1
            self._envelope = None
        self._last_board_s[stream] = board_s
        self._last_receipt_s[stream] = companion_s
        self._envelope = d if self._envelope is None else min(self._envelope, d)
        if not self._trips:
            self.offset_s = self._envelope
        return "reboot" if rebooted else "ok"

    def timesync(self, sent_s: float, board_s: float, received_s: float) -> None:
        """A TIMESYNC round trip: sent at ``sent_s``, the board's time ``board_s``, back at
        ``received_s`` (companion clock)."""
        rtt = received_s - sent_s
        if not (math.isfinite(rtt) and rtt >= 0.0):
            return
        self.timesyncs += 1
        self._trips.append((rtt, 0.5 * (sent_s + received_s) - board_s))
        self.offset_s = min(self._trips)[1]

    def to_companion(self, board_s: float) -> float | None:
        """``board_s`` on the companion's clock (None before the first observation)."""
        return None if self.offset_s is None else board_s + self.offset_s

    def state(self) -> dict[str, object]:
        """Offset, reboots seen (and the last few, what revealed them), TIMESYNC round trips
        used (for the report)."""
        best_rtt = min(self._trips)[0] if self._trips else None
        return {
            "offset_s": self.offset_s,
            "reboots": self.reboots,
            "timesyncs": self.timesyncs,
            "future_stamps": self.future_stamps,
            "best_rtt_s": best_rtt,
            "reboot_events": list(self.reboot_events),
        }


__all__ = ["BoardClock"]
