"""Camera frames through ``cv2.VideoCapture`` on a thread of their own, with capture times.

:class:`CameraStream` reads a camera -- the board emulator's MJPEG stream
(:mod:`hw_interfaces.emulator.video_server`) or a real camera -- on a daemon thread and queues
:class:`StampedImage` records that the control loop collects with :meth:`CameraStream.take`,
which never blocks. Frames from the emulator carry their simulated capture time and index in a
burn-in strip below the image (:mod:`hw_interfaces.frame_stamp`); the strip is cropped off
before anyone sees the image. A real camera has no strip: its frames are stamped with their
receipt time only (``board_stamp_s`` is None).

The reader never dies: a failed open is retried, a failed or timed-out read releases the
capture and reopens it (an FFmpeg capture is useless after a read timeout, see the measurements
in :mod:`hw_interfaces.emulator.video_server`), and an exception in handling one frame is
counted, logged and survived. Open attempts start at most once every ``reconnect_s``, so a dead
source costs one attempt per ``reconnect_s``, never a busy loop.

For URL sources the FFmpeg backend is used with :data:`FFMPEG_CAPTURE_OPTIONS` (set in
``OPENCV_FFMPEG_CAPTURE_OPTIONS`` only for the duration of the open, unless the user has set
that variable), an open timeout and a read timeout of :data:`FFMPEG_TIMEOUT_MS`; the read
timeout bounds how long :meth:`CameraStream.close` can wait for the thread.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

# FFmpeg's and OpenCV's own console chatter ("[tcp @ ...] Connection refused", "global
# cap.cpp ... can't be used") would reach the user's terminal on every reconnect; this module
# counts and logs those events itself, once, in one line
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET
import cv2  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from hw_interfaces.frame_stamp import INDEX_MODULUS, read_stamp  # noqa: E402

try:  # OpenCV's logger: errors only
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
except AttributeError:  # pragma: no cover - builds without the logging module
    pass

log = logging.getLogger(__name__)

FFMPEG_CAPTURE_OPTIONS = "probesize;32|fpsprobesize;0"
"""FFmpeg demuxer options for the emulator's MJPEG stream (``key;value|key;value``).

``probesize;32`` and ``fpsprobesize;0`` stop stream probing after the first frame, so an open
never waits for a second frame (which, in lockstep, is not rendered until this one has been
processed). ``fflags;nobuffer`` is deliberately absent: it discards the frame read while
probing, and the first read then waits for a frame that never comes.
"""

FFMPEG_TIMEOUT_MS = 1000
"""Open and read timeout of an FFmpeg capture, milliseconds (``CAP_PROP_*_TIMEOUT_MSEC``).

A read blocked on a silent stream returns after this long; :meth:`CameraStream.close` waits
at most :data:`CLOSE_JOIN_S` for the thread.
"""

CLOSE_JOIN_S = 2.0
"""The longest :meth:`CameraStream.close` waits for the reader thread, seconds."""

_ENV_KEY = "OPENCV_FFMPEG_CAPTURE_OPTIONS"
_ENV_LOCK = threading.Lock()  # the variable is process-wide: one open at a time sets it
_LOG_EVERY_S = 5.0  # repeated errors are logged at most this often


@dataclass(frozen=True)
class StampedImage:
    """One camera frame with its capture time.

    Attributes
    ----------
    image : ndarray of uint8, shape (H, W, 3)
        The frame, RGB, stamp strip removed.
    board_stamp_s : float or None
        Capture time from the strip, seconds on the board's (simulated) clock; None when the
        source has no strip (a real camera).
    index : int or None
        Frame index from the strip, unwrapped past 2**16 (it grows by one per frame across
        wraps); None when the source has no strip.
    received_s : float
        ``time.monotonic()`` when the frame was read, seconds.
    """

    image: NDArray[np.uint8]
    board_stamp_s: float | None
    index: int | None
    received_s: float


def unwrap_index(raw: int, previous: int | None) -> int:
    """Unwrap a 16-bit frame index against the previous unwrapped one.

    Parameters
    ----------
    raw : int
        Index as carried in the strip, ``[0, 2**16)``.
    previous : int or None
        The previous frame's unwrapped index; None for the first frame.

    Returns
    -------
    int
        The unwrapped index: the one congruent to ``raw`` modulo 2**16 nearest to
        ``previous`` (a step back of less than half the range is taken as a step back, e.g. a
        restarted emulator, not as a wrap).
    """
    if previous is None:
        return raw
    step = (raw - previous) % INDEX_MODULUS
    if step >= INDEX_MODULUS // 2:
        step -= INDEX_MODULUS
    return previous + step


class CameraStream:
    """Read a camera on a daemon thread; hand out stamped frames without ever blocking.

    Parameters
    ----------
    source : str or int
        A URL (e.g. ``http://127.0.0.1:8554/camera.mjpg``, read with FFmpeg) or a device index.
    height_px : int
        Height of the real image, pixels, above the stamp strip.
    stamp_strip : bool
        True when frames carry the stamp strip (the emulator); frames without a valid strip are
        then counted as ``frames_unstamped`` and dropped. False for a real camera.
    reconnect_s : float
        Open attempts start at most this often, seconds.
    max_queued : int
        Frames kept for :meth:`take`; when it is not called, the oldest are dropped (and
        counted in ``frames_dropped_unread``).
    ffmpeg_options : str or None
        FFmpeg options for URL sources, ``key;value|...``; None leaves
        ``OPENCV_FFMPEG_CAPTURE_OPTIONS`` alone.
    """

    def __init__(
        self,
        source: str | int,
        height_px: int,
        stamp_strip: bool = True,
        reconnect_s: float = 1.0,
        max_queued: int = 64,
        ffmpeg_options: str | None = FFMPEG_CAPTURE_OPTIONS,
    ) -> None:
        if isinstance(source, bool) or not isinstance(source, str | int):
            raise ValueError(f"source must be a URL or a device index, is {source!r}")
        if int(height_px) < 1:
            raise ValueError(f"height_px must be at least 1, is {height_px}")
        if not reconnect_s > 0.0:
            raise ValueError(f"reconnect_s must be positive, is {reconnect_s} s")
        if int(max_queued) < 1:
            raise ValueError(f"max_queued must be at least 1, is {max_queued}")
        self._source = source
        self._height_px = int(height_px)
        self._stamp_strip = bool(stamp_strip)
        self._reconnect_s = float(reconnect_s)
        self._ffmpeg_options = ffmpeg_options
        self._cond = threading.Condition()
        self._queue: deque[StampedImage] = deque(maxlen=int(max_queued))
        self._last_index: int | None = None
        self._last_stamp_us: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._counts = dict.fromkeys(
            (
                "frames_read",
                "frames_unstamped",
                "frames_duplicate",
                "frames_dropped_unread",
                "read_errors",
                "reconnects",
                "open_failures",
            ),
            0,
        )
        self._last_log_s: dict[str, float] = {}

    # -- the control loop's side --------------------------------------------------------------

    def start(self) -> None:
        """Start the reader thread.

        Raises
        ------
        RuntimeError
            If the stream was already started or has been closed.
        """
        if self._thread is not None or self._stop.is_set():
            raise RuntimeError("CameraStream.start() may be called once, before close()")
        self._thread = threading.Thread(
            target=self._run, name=f"camera:{self._source}", daemon=True
        )
        self._thread.start()

    def take(self) -> list[StampedImage]:
        """Return the frames read since the last call, oldest first, and forget them.

        Never blocks: with a stalled or dead source it returns ``[]`` at once.
        """
        with self._cond:
            frames = list(self._queue)
            self._queue.clear()
        return frames

    def wait_for_index(self, index: int, timeout_s: float) -> bool:
        """Block until a frame whose unwrapped index is ``>= index`` has been read.

        Parameters
        ----------
        index : int
            Unwrapped frame index to wait for (equal to the published index for runs shorter
            than 65536 frames).
        timeout_s : float
            The longest wait, seconds.

        Returns
        -------
        bool
            True when such a frame has been read (it is, or was, in :meth:`take`'s queue);
            False when the timeout passed first.

        Raises
        ------
        ValueError
            If the stream has no stamp strip (its frames have no index).
        """
        if not self._stamp_strip:
            raise ValueError("wait_for_index needs stamp_strip=True: frames have no index")
        with self._cond:
            return self._cond.wait_for(
                lambda: self._last_index is not None and self._last_index >= index,
                timeout=max(0.0, float(timeout_s)),
            )

    def counters(self) -> dict[str, int]:
        """Counts since construction.

        Returns
        -------
        dict of str to int
            ``frames_read`` (decoded from the source), ``frames_unstamped`` (strip missing or
            CRC bad; not queued), ``frames_duplicate`` (the frame re-sent on reconnecting, same
            index and stamp as the last one; not queued), ``frames_dropped_unread`` (pushed out
            of a full queue), ``read_errors`` (failed reads and frames that raised),
            ``reconnects`` (successful opens after the first) and ``open_failures``.
        """
        with self._cond:
            return dict(self._counts)

    def close(self) -> None:
        """Stop the reader and release the capture. Idempotent.

        Waits at most :data:`CLOSE_JOIN_S` for the thread; a read still blocked after that
        (not seen with the FFmpeg read timeout set) finishes on its own and releases the
        capture on the daemon thread.
        """
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=CLOSE_JOIN_S)
            if thread.is_alive():
                log.warning(
                    "camera %s: reader still blocked after %.1f s", self._source, CLOSE_JOIN_S
                )

    def __enter__(self) -> CameraStream:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the reader thread --------------------------------------------------------------------

    def _count(self, name: str, n: int = 1) -> None:
        with self._cond:
            self._counts[name] += n

    def _log_limited(self, key: str, msg: str, *args: Any, exc_info: bool = False) -> None:
        now = time.monotonic()
        if now - self._last_log_s.get(key, -np.inf) >= _LOG_EVERY_S:
            self._last_log_s[key] = now
            log.warning(msg, *args, exc_info=exc_info)

    def _open(self) -> cv2.VideoCapture:
        if isinstance(self._source, int):
            return cv2.VideoCapture(self._source)
        params = [
            cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
            FFMPEG_TIMEOUT_MS,
            cv2.CAP_PROP_READ_TIMEOUT_MSEC,
            FFMPEG_TIMEOUT_MS,
        ]
        if self._ffmpeg_options is None or _ENV_KEY in os.environ:
            if "nobuffer" in os.environ.get(_ENV_KEY, ""):
                self._log_limited(
                    "env",
                    "camera %s: %s has fflags nobuffer, which loses the first frame "
                    "(a lockstep stream then stalls)",
                    self._source,
                    _ENV_KEY,
                )
            return cv2.VideoCapture(self._source, cv2.CAP_FFMPEG, params)
        with _ENV_LOCK:  # OpenCV reads the variable inside each open
            os.environ[_ENV_KEY] = self._ffmpeg_options
            try:
                return cv2.VideoCapture(self._source, cv2.CAP_FFMPEG, params)
            finally:
                os.environ.pop(_ENV_KEY, None)

    def _run(self) -> None:
        opened_once = False
        next_attempt_s = time.monotonic()
        while not self._stop.is_set():
            if self._stop.wait(max(0.0, next_attempt_s - time.monotonic())):
                break
            next_attempt_s = time.monotonic() + self._reconnect_s
            cap: cv2.VideoCapture | None = None
            try:
                cap = self._open()
                if not cap.isOpened():
                    self._count("open_failures")
                    self._log_limited("open", "camera %s: cannot open", self._source)
                    continue
                if opened_once:
                    self._count("reconnects")
                opened_once = True
                self._read_until_failure(cap)
            except Exception:  # the thread must survive anything; count it and go on
                self._count("read_errors")
                self._log_limited("exc", "camera %s: reader error", self._source, exc_info=True)
            finally:
                if cap is not None:
                    try:
                        cap.release()
                    except Exception:  # a failed release must not kill the reader either
                        log.debug("camera %s: release failed", self._source, exc_info=True)

    def _read_until_failure(self, cap: cv2.VideoCapture) -> None:
        while not self._stop.is_set():
            ok, frame = cap.read()  # releases the GIL while it waits
            received_s = time.monotonic()
            if not ok or frame is None:
                self._count("read_errors")
                self._log_limited("read", "camera %s: read failed, reopening", self._source)
                return
            self._count("frames_read")
            try:
                self._handle(np.asarray(frame, dtype=np.uint8), received_s)
            except Exception:  # one bad frame must not end the stream
                self._count("read_errors")
                self._log_limited("frame", "camera %s: bad frame", self._source, exc_info=True)

    def _handle(self, frame_bgr: NDArray[np.uint8], received_s: float) -> None:
        code = cv2.COLOR_GRAY2RGB if frame_bgr.ndim == 2 else cv2.COLOR_BGR2RGB
        rgb = np.asarray(cv2.cvtColor(frame_bgr, code), dtype=np.uint8)
        if not self._stamp_strip:
            item = StampedImage(image=rgb, board_stamp_s=None, index=None, received_s=received_s)
            self._enqueue(item)
            return
        decoded = read_stamp(rgb, self._height_px)
        if decoded is None:
            self._count("frames_unstamped")
            self._log_limited("strip", "camera %s: frame without a valid stamp", self._source)
            return
        image, stamp_us, raw_index = decoded
        with self._cond:
            if (
                raw_index
                == (None if self._last_index is None else self._last_index % INDEX_MODULUS)
                and stamp_us == self._last_stamp_us
            ):
                self._counts["frames_duplicate"] += 1  # the latest frame, re-sent on reconnect
                return
            index = unwrap_index(raw_index, self._last_index)
            item = StampedImage(
                image=np.ascontiguousarray(image),
                board_stamp_s=stamp_us * 1e-6,
                index=index,
                received_s=received_s,
            )
            self._last_index, self._last_stamp_us = index, stamp_us
            self._push(item)

    def _enqueue(self, item: StampedImage) -> None:
        with self._cond:
            self._push(item)

    def _push(self, item: StampedImage) -> None:  # caller holds self._cond
        if len(self._queue) == self._queue.maxlen:
            self._counts["frames_dropped_unread"] += 1
        self._queue.append(item)
        self._cond.notify_all()
