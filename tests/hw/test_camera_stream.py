"""Camera frames from the board emulator's MJPEG server to :class:`CameraStream`, stamped.

Real parts only: OpenCV's JPEG codec for the strip, and for the stream an :class:`MjpegServer`
in a separate process (``python -c``) read with ``cv2.VideoCapture`` (FFmpeg) in this one.
The server process publishes a frame only when told, so the lockstep property -- a published
frame is delivered while the next is withheld -- is checked for what it is.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from hw_interfaces.camera import CLOSE_JOIN_S, CameraStream, StampedImage, unwrap_index
from hw_interfaces.emulator.video_server import MjpegServer
from hw_interfaces.frame_stamp import (
    BLOCK_PX,
    STAMP_MAX_US,
    embed_stamp,
    read_stamp,
    strip_rows,
)

REPO = Path(__file__).resolve().parents[2]
H_PX, W_PX = 240, 320
LOCKSTEP_DEADLINE_S = 1.0  # a published frame must be read within this, the next one withheld
TAKE_MAX_S = 0.2  # take() must return within this even with the source dead
JPEG90_MEAN_ABS_TOL = 3.0  # grey levels at quality 90 (_scene: 1.9 measured, 2.1 worst)


# -- helpers -----------------------------------------------------------------------------------


def _jpeg_round_trip(image_rgb: NDArray[np.uint8], quality: int) -> NDArray[np.uint8]:
    ok, data = cv2.imencode(".jpg", image_rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return np.asarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1], dtype=np.uint8)


def _scene(rng: np.random.Generator, h_px: int = H_PX, w_px: int = W_PX) -> NDArray[np.uint8]:
    """A rendered-looking frame: colour gradients, a few flat shapes, sensor noise sigma 2."""
    y, x = np.mgrid[0:h_px, 0:w_px].astype(np.float64)
    base = rng.uniform(20, 200, 3)
    slope = rng.uniform(-0.3, 0.3, (2, 3))
    img = base + x[..., None] * slope[0] + y[..., None] * slope[1]
    for _ in range(4):
        r0, c0 = rng.integers(0, h_px - 40), rng.integers(0, w_px - 40)
        img[r0 : r0 + rng.integers(10, 40), c0 : c0 + rng.integers(10, 40)] = rng.uniform(0, 255, 3)
    img += rng.normal(0.0, 2.0, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


_SERVER_SCRIPT = textwrap.dedent(
    """
    import sys
    import numpy as np
    from hw_interfaces.emulator.video_server import MjpegServer

    server = MjpegServer(port=int(sys.argv[1]), jpeg_quality=int(sys.argv[2]))
    server.start()
    out, inp = sys.stdout, sys.stdin.buffer
    out.write(f"ready {server.port}\\n")
    out.flush()
    for line in iter(inp.readline, b""):
        stamp_us, index, h, w = map(int, line.split())
        image = np.frombuffer(inp.read(h * w * 3), dtype=np.uint8).reshape(h, w, 3)
        server.publish(image, stamp_us, index)
        out.write(f"ok {server.clients_connected}\\n")
        out.flush()
    server.close()
    """
)


class ServerProcess:
    """An :class:`MjpegServer` in a child process that publishes only when told."""

    def __init__(self, port: int = 0, quality: int = 90) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _SERVER_SCRIPT, str(port), str(quality)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            cwd=REPO,
        )
        assert self.proc.stdout is not None and self.proc.stdin is not None
        self._out, self._in = self.proc.stdout, self.proc.stdin
        word, port_str = self._out.readline().split()
        assert word == b"ready", "the server process did not start"
        self.port = int(port_str)
        self.url = f"http://127.0.0.1:{self.port}/camera.mjpg"

    def publish(self, image: NDArray[np.uint8], stamp_us: int, index: int) -> int:
        """Publish one frame; returns the server's client count once publish() has returned."""
        h, w = image.shape[:2]
        self._in.write(f"{stamp_us} {index} {h} {w}\n".encode() + image.tobytes())
        self._in.flush()
        word, clients = self._out.readline().split()
        assert word == b"ok"
        return int(clients)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=5)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self._in.close()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.kill()
        self._out.close()


@pytest.fixture
def server() -> Iterator[ServerProcess]:
    s = ServerProcess()
    yield s
    s.stop()


def _stamp_us(board_stamp_s: float | None) -> int:
    assert board_stamp_s is not None
    return round(board_stamp_s * 1e6)


# -- the strip ----------------------------------------------------------------------------------


def test_strip_rows_is_whole_mcus_and_fits_80_bits() -> None:
    for width in (16, 17, 64, 160, 320, 640, 1279, 1280, 1920):
        rows = strip_rows(width)
        assert rows % BLOCK_PX == 0
        assert (width // BLOCK_PX) * (rows // BLOCK_PX) >= 80
        assert (width // BLOCK_PX) * (rows // BLOCK_PX - 1) < 80, "one line of blocks too many"
    assert strip_rows(640) == 32 and strip_rows(1280) == 16


@pytest.mark.parametrize("quality", [90, 70])
def test_strip_round_trip_through_jpeg_is_exact(quality: int) -> None:
    """120 random-noise images (JPEG's worst case for ringing next to the strip) of random
    size, heights not multiples of 16 included: stamp and index (mod 2**16) come back exact."""
    rng = np.random.default_rng(quality)
    for _ in range(120):
        h, w = int(rng.integers(8, 300)), int(rng.integers(16, 400))
        image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        stamp_us = int(rng.integers(0, STAMP_MAX_US, endpoint=True))
        index = int(rng.integers(0, 1_000_000))
        decoded = _jpeg_round_trip(embed_stamp(image, stamp_us, index), quality)
        result = read_stamp(decoded, h)
        assert result is not None, f"strip lost at {w}x{h}, quality {quality}"
        cropped, got_stamp, got_index = result
        assert (got_stamp, got_index) == (stamp_us, index % 65536)
        assert cropped.shape == image.shape
    for stamp_us in (0, STAMP_MAX_US):  # the ends of the range, next to a white and black image
        for fill in (0, 255):
            image = np.full((64, 160, 3), fill, np.uint8)
            result = read_stamp(_jpeg_round_trip(embed_stamp(image, stamp_us, 65535), quality), 64)
            assert result is not None and result[1:] == (stamp_us, 65535)


def test_embed_stamp_appends_below_and_leaves_the_input_alone() -> None:
    image = np.random.default_rng(1).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    before = image.copy()
    out = embed_stamp(image, 123_456, 7)
    assert out.shape == (48 + strip_rows(64), 64, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out[:48], image)
    np.testing.assert_array_equal(image, before)
    assert set(np.unique(out[48:])) <= {0, 255}
    result = read_stamp(out, 48)
    assert result is not None and result[1:] == (123_456, 7)


def test_corrupted_or_missing_strip_reads_as_none() -> None:
    rng = np.random.default_rng(2)
    image = rng.integers(0, 256, (96, 320, 3), dtype=np.uint8)
    framed = embed_stamp(image, 987_654_321, 42)
    for bit in (0, 30, 63, 79):  # in the stamp, the index and the CRC
        bad = framed.copy()
        r0, c0 = 96 + (bit // 20) * BLOCK_PX, (bit % 20) * BLOCK_PX
        block = bad[r0 : r0 + BLOCK_PX, c0 : c0 + BLOCK_PX]
        block[...] = 255 - block
        assert read_stamp(_jpeg_round_trip(bad, 90), 96) is None, f"bit {bit} flipped"
    assert read_stamp(image, 96) is None, "no strip at all"
    assert read_stamp(image, 96 - strip_rows(320)) is None, "image rows are no strip"
    assert read_stamp(framed[:-BLOCK_PX], 96) is None, "strip cut short"
    for fill in (0, 255):  # a uniform strip is never a valid stamp (CRC initial value 0xFFFF)
        flat = framed.copy()
        flat[96:] = fill
        assert read_stamp(flat, 96) is None


def test_strip_functions_reject_bad_input_with_clear_errors() -> None:
    image = np.zeros((32, 64, 3), np.uint8)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        embed_stamp(np.zeros((32, 64), np.uint8), 0, 0)
    with pytest.raises(ValueError, match="uint8"):
        embed_stamp(image.astype(np.float32), 0, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="stamp_us"):
        embed_stamp(image, STAMP_MAX_US + 1, 0)
    with pytest.raises(ValueError, match="stamp_us"):
        embed_stamp(image, -1, 0)
    with pytest.raises(ValueError, match="index"):
        embed_stamp(image, 0, -1)
    with pytest.raises(ValueError, match="at least 16 px"):
        embed_stamp(np.zeros((32, 15, 3), np.uint8), 0, 0)
    with pytest.raises(ValueError, match="at least 16 px"):
        strip_rows(8)
    with pytest.raises(ValueError, match="height_px"):
        read_stamp(embed_stamp(image, 0, 0), 0)


def test_unwrap_index_follows_wraps_and_restarts() -> None:
    assert unwrap_index(5, None) == 5
    assert unwrap_index(0, 65535) == 65536
    assert unwrap_index(3, 65536 + 65534) == 2 * 65536 + 3
    assert unwrap_index(0, 57) == 0, "a restarted emulator counts from 0 again"


# -- the server on its own ----------------------------------------------------------------------


def test_server_never_blocks_on_a_client_that_does_not_read() -> None:
    """A client that connects and reads nothing: 60 incompressible 640x480 frames (~17 MB)
    overflow its socket buffers and queue; every publish() still returns within 0.1 s and the
    overflow is counted as dropped. Clients that hang up stop being counted within 1 s."""
    frames = np.random.default_rng(3).integers(0, 256, (4, 480, 640, 3), dtype=np.uint8)
    with MjpegServer(port=0) as srv:
        assert srv.url == f"http://127.0.0.1:{srv.port}/camera.mjpg"
        with socket.create_connection(("127.0.0.1", srv.port), timeout=2.0) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            sock.sendall(b"GET /camera.mjpg HTTP/1.1\r\nHost: x\r\n\r\n")
            deadline = time.monotonic() + 2.0
            while srv.clients_connected == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert srv.clients_connected == 1
            slowest = 0.0
            for i in range(60):
                t0 = time.monotonic()
                srv.publish(frames[i % 4], 1000 * i, i)
                slowest = max(slowest, time.monotonic() - t0)
            assert slowest < 0.1, f"publish() took {slowest:.3f} s with a stuck client"
            assert srv.frames_published == 60
            assert srv.frames_dropped_slow_client > 0
            assert sock.recv(64).startswith(b"HTTP/1.1 200")
        with socket.create_connection(("127.0.0.1", srv.port), timeout=2.0) as sock:
            sock.sendall(b"GET /other HTTP/1.1\r\nHost: x\r\n\r\n")
            assert sock.recv(64).startswith(b"HTTP/1.1 404")
        with socket.create_connection(("127.0.0.1", srv.port), timeout=2.0) as sock:
            sock.sendall(b"GET /camera.mjpg HTTP/1.1\r\nHost: x\r\n\r\n")
            assert sock.recv(64).startswith(b"HTTP/1.1 200")
        deadline = time.monotonic() + 1.0  # idle clients are checked every 0.2 s
        while srv.clients_connected > 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert srv.clients_connected == 0, "clients that hung up are no longer counted"
        srv.close()
        srv.close()  # idempotent
    with pytest.raises(RuntimeError):
        srv.publish(frames[0], 0, 0)


# -- server process -> CameraStream -------------------------------------------------------------


def test_each_frame_arrives_with_its_stamp_while_the_next_is_withheld(
    server: ServerProcess,
) -> None:
    """Lockstep: frame 0 is published before the client connects and must arrive at once; then
    20 frames, each published alone, must each be read within 1.0 s with their exact stamp
    (microseconds) and index, before the next one is published. The image comes back within
    3.0 grey levels mean absolute difference (JPEG quality 90; 1.9 measured,
    2.1 worst, most of it the scene's sensor noise)."""
    rng = np.random.default_rng(4)
    images = [_scene(rng) for _ in range(21)]
    stamps_us = [1_000_000_000 + 50_000 * i + i % 3 for i in range(21)]
    server.publish(images[0], stamps_us[0], 0)
    latencies_s = []
    with CameraStream(server.url, H_PX, reconnect_s=0.2) as stream:
        for i in range(21):
            t_publish = time.monotonic()
            if i > 0:
                server.publish(images[i], stamps_us[i], i)
            assert stream.wait_for_index(i, LOCKSTEP_DEADLINE_S), (
                f"frame {i} not read within {LOCKSTEP_DEADLINE_S} s of its publication "
                f"(counters {stream.counters()})"
            )
            frames = stream.take()
            assert [f.index for f in frames] == [i], "exactly the one frame published"
            frame: StampedImage = frames[0]
            assert _stamp_us(frame.board_stamp_s) == stamps_us[i]
            assert frame.image.shape == (H_PX, W_PX, 3) and frame.image.dtype == np.uint8
            error = np.abs(frame.image.astype(np.int16) - images[i]).mean()
            assert error < JPEG90_MEAN_ABS_TOL, f"frame {i}: mean |diff| {error:.2f} grey levels"
            if i > 0:
                latencies_s.append(frame.received_s - t_publish)
        counters = stream.counters()
    assert max(latencies_s) < LOCKSTEP_DEADLINE_S
    assert counters["frames_unstamped"] == 0 and counters["read_errors"] == 0, counters
    print(  # shown with pytest -s: the measured lockstep latency
        f"lockstep latency over 20 frames: median {1e3 * np.median(latencies_s):.1f} ms, "
        f"max {1e3 * max(latencies_s):.1f} ms"
    )


def test_dead_server_never_stalls_take_and_the_stream_comes_back(server: ServerProcess) -> None:
    """Kill the server process: take() keeps returning [] within 0.2 s per call while the
    reader fails to reconnect; a new server process on the same port gets its frames read
    again (within 3 s: reconnect_s is 0.2 s, the FFmpeg open and read timeouts 1 s)."""
    rng = np.random.default_rng(5)
    with CameraStream(server.url, H_PX, reconnect_s=0.2) as stream:
        server.publish(_scene(rng), 10_000, 0)
        assert stream.wait_for_index(0, LOCKSTEP_DEADLINE_S)
        stream.take()
        server.kill()
        slowest = 0.0
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            t0 = time.monotonic()
            assert stream.take() == []
            slowest = max(slowest, time.monotonic() - t0)
            time.sleep(0.01)
        assert slowest < TAKE_MAX_S, f"take() took {slowest:.3f} s with the server dead"
        assert stream.counters()["open_failures"] >= 2, "the reader kept trying"

        second = ServerProcess(port=server.port)
        try:
            image = _scene(rng)
            second.publish(image, 20_000, 1)
            assert stream.wait_for_index(1, 3.0), f"no frame after restart {stream.counters()}"
            second.publish(_scene(rng), 30_000, 2)  # and the stream flows on
            assert stream.wait_for_index(2, LOCKSTEP_DEADLINE_S)
            frames = stream.take()
            assert [(f.index, _stamp_us(f.board_stamp_s)) for f in frames] == [
                (1, 20_000),
                (2, 30_000),
            ]
            assert stream.counters()["reconnects"] >= 1
        finally:
            second.stop()


def test_close_returns_promptly_while_the_reader_waits_on_a_silent_stream(
    server: ServerProcess,
) -> None:
    """The server stays up but publishes nothing after the first frame: the reader sits in
    VideoCapture.read(); take() returns at once and close() returns within 2 s (the FFmpeg read
    timeout is 1 s). Going silent past the read timeout costs a reconnect, and the latest frame
    re-sent on reconnecting is recognised as a duplicate, not delivered twice."""
    server.publish(_scene(np.random.default_rng(6)), 5, 0)
    stream = CameraStream(server.url, H_PX, reconnect_s=0.2)
    stream.start()
    assert stream.wait_for_index(0, LOCKSTEP_DEADLINE_S)
    time.sleep(1.6)  # past one read timeout (1 s) and the reconnect after it
    t0 = time.monotonic()
    frames = stream.take()
    assert time.monotonic() - t0 < TAKE_MAX_S
    assert [f.index for f in frames] == [0]
    t0 = time.monotonic()
    stream.close()
    closing_s = time.monotonic() - t0
    stream.close()  # idempotent
    assert closing_s < CLOSE_JOIN_S, f"close() took {closing_s:.2f} s"
    counters = stream.counters()
    assert counters["reconnects"] >= 1 and counters["frames_duplicate"] >= 1, counters
    assert stream.take() == []


def test_a_stream_without_a_strip_is_counted_unstamped_or_passed_through(
    server: ServerProcess,
) -> None:
    """Read with the wrong image height, the emulator's frames fail the strip check and are
    counted, not queued; with stamp_strip=False every frame is passed on with board_stamp_s
    None and the strip left in (this is how a real camera's frames come through)."""
    rng = np.random.default_rng(7)
    with (
        CameraStream(server.url, H_PX + 16, reconnect_s=0.2) as wrong,
        CameraStream(server.url, H_PX, stamp_strip=False, reconnect_s=0.2) as plain,
    ):
        deadline = time.monotonic() + 2.0
        while server.publish(_scene(rng), 1, 0) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)  # until both have connected
        deadline = time.monotonic() + LOCKSTEP_DEADLINE_S
        while time.monotonic() < deadline and (
            wrong.counters()["frames_unstamped"] == 0 or plain.counters()["frames_read"] == 0
        ):
            time.sleep(0.01)
        assert wrong.take() == [] and wrong.counters()["frames_unstamped"] >= 1
        frames = plain.take()
        assert frames and all(f.board_stamp_s is None and f.index is None for f in frames)
        assert frames[0].image.shape == (H_PX + strip_rows(W_PX), W_PX, 3)
        with pytest.raises(ValueError, match="stamp_strip"):
            plain.wait_for_index(0, 0.1)
