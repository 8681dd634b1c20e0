"""MJPEG-over-HTTP camera server: the emulator's rendered frames, stamped, on loopback.

The board emulator publishes each rendered camera frame with :meth:`MjpegServer.publish`; the
companion reads ``MjpegServer.url`` with ``cv2.VideoCapture`` (see
:class:`hw_interfaces.camera.CameraStream`). Each frame carries its simulated capture time and
index in a burn-in strip below the image (:mod:`hw_interfaces.frame_stamp`).

Wire format
-----------
``GET /camera.mjpg`` answers ``200`` with ``Content-Type: multipart/x-mixed-replace;
boundary=frame``; every part is ::

    --frame\\r\\n
    Content-Type: image/jpeg\\r\\n
    Content-Length: <n>\\r\\n
    \\r\\n
    <n bytes of JPEG>\\r\\n

and is written to the socket in one ``sendall`` as soon as it is published. A client that
connects gets the most recent frame at once, then every later one. Each client has a bounded
queue (``client_queue_len`` frames); when it is full the oldest frame is dropped and counted in
``frames_dropped_slow_client``, so :meth:`MjpegServer.publish` never waits for a client.

What the FFmpeg backend does (measured)
---------------------------------------
Measured with opencv-python-headless 5.1.0 (its bundled libavformat / libavcodec 63.1.102) on
loopback, 2 shared cores, server and reader in separate processes, 640 x 480 frames (+ the
32-row strip), JPEG quality 90, one frame published at a time and the next one withheld (the
lockstep case); 100 to 200 frames per case:

* No look-ahead. FFmpeg's ``mpjpeg`` demuxer reads a part that has a ``Content-Length`` header
  as exactly that many bytes and hands the packet on at once; it searches for the next
  boundary only when the header is missing. The MJPEG decoder returns each packet's picture
  at once (``CAP_PROP_N_THREADS`` reads 1: no frame-threading delay). So frame *k* is readable
  while frame *k + 1* is withheld, and the server sends no early boundary for the next part.
* Latency from the start of :meth:`MjpegServer.publish` to the end of ``VideoCapture.read()``
  in the other process: median 8.0 ms, worst 14 ms for random-noise images (276 kB JPEGs;
  ``publish`` itself takes 3.1 ms of that, ``imdecode`` 3.0 ms); median 2.6 ms, worst 8 ms for
  a black image (6 kB). Well under the 100 ms required, with or without the capture options.
  The lockstep test (320 x 240 scenes, frame sent through a pipe to the server process
  first) measures median 1.5 ms, worst 2.4 to 8.8 ms over 20 frames.
* Opening: with a frame already published, ``VideoCapture(url, CAP_FFMPEG)`` returns in 2 to
  3 ms and the first ``read()`` gives that frame (it was decoded while probing and is kept in
  FFmpeg's packet buffer). With no frame published yet the open blocks until the first one
  arrives and returns 7 to 9 ms after it. ``avformat_find_stream_info`` stops after the first
  frame with FFmpeg's defaults too (presumably because the mpjpeg demuxer declares no
  timestamps, so no ``fpsprobesize`` frames are awaited); :data:`hw_interfaces.camera.FFMPEG_CAPTURE_OPTIONS`
  (``probesize;32|fpsprobesize;0``) pins that down. ``analyzeduration;0`` is no limit at all
  (FFmpeg reads 0 as its 5 s default) and is left out.
* ``fflags;nobuffer`` -- the usual low-latency advice -- must NOT be used: it makes FFmpeg
  drop the packets read while probing, i.e. the first frame. The first ``read()`` then waits
  for a second frame, which in lockstep never comes: it failed after the read timeout in every
  trial (5 s with a 5 s timeout, 1 s with 1 s).
* The format probe does not wait for 2048 bytes of stream: a 1 kB first part (64 x 48 px)
  opened in 2 ms. A blank-line preamble before the first boundary, by contrast, made the open
  time out, so the response starts directly with ``--frame``.
* ``CAP_PROP_OPEN_TIMEOUT_MSEC`` and ``CAP_PROP_READ_TIMEOUT_MSEC`` are honoured (a read with
  nothing published returns False after 1.00 s with a 1000 ms timeout; ``get`` reads them back
  as -1). After such a timeout the capture stays ``isOpened()`` but every later ``read()``
  fails at once, even when frames arrive: the reader must release and reopen it, and gets the
  latest frame again on reconnecting. A read on a stream whose server has exited returns False
  at once; opening a closed port fails in about 1 ms.

See the module's tests (``tests/hw/test_camera_stream.py``) for the lockstep property checked
across processes.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
from numpy.typing import NDArray

from hw_interfaces.frame_stamp import embed_stamp

log = logging.getLogger(__name__)

PATH = "/camera.mjpg"
"""The stream's path on the server."""

BOUNDARY = "frame"
"""The multipart boundary token (each part starts with ``--frame``)."""

_WAIT_SLICE_S = 0.2
"""How often an idle client thread wakes to check whether the server is closing, seconds."""


_SEND_TIMEOUT_S = 5.0
"""A client that takes no data for this long is disconnected, seconds."""


class _Client:
    """One connected client: its socket and bounded queue of encoded parts."""

    def __init__(self, sock: socket.socket, maxlen: int) -> None:
        self.sock = sock
        self.parts: deque[bytes] = deque()
        self.maxlen = maxlen
        self.closed = False

    def hung_up(self) -> bool:
        """True when the peer has closed its end (it sends nothing after its request)."""
        try:
            readable, _, _ = select.select([self.sock], [], [], 0.0)
            return bool(readable) and not self.sock.recv(4096, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return False
        except OSError:
            return True

    def shutdown(self) -> None:
        """Unblock a send in progress and end the connection."""
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:  # already gone
            pass


class MjpegServer:
    """Serve published RGB frames as an MJPEG stream over HTTP on loopback.

    Parameters
    ----------
    host : str
        Address to bind; loopback by default.
    port : int
        TCP port; 0 picks a free one (read it back from :attr:`port` or :attr:`url`).
    jpeg_quality : int
        JPEG quality, 1..100.
    client_queue_len : int
        Frames a slow client may have queued before its oldest is dropped.

    Attributes
    ----------
    frames_published : int
        Frames given to :meth:`publish` so far.
    clients_connected : int
        Clients connected now.
    frames_dropped_slow_client : int
        Frames dropped from a full client queue, summed over clients.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8554,
        jpeg_quality: int = 90,
        client_queue_len: int = 4,
    ) -> None:
        if not 1 <= int(jpeg_quality) <= 100:
            raise ValueError(f"jpeg_quality must be in [1, 100], is {jpeg_quality}")
        if not 0 <= int(port) <= 65535:
            raise ValueError(f"port must be in [0, 65535], is {port}")
        if int(client_queue_len) < 1:
            raise ValueError(f"client_queue_len must be at least 1, is {client_queue_len}")
        self._host = host
        self._port = int(port)
        self._jpeg_quality = int(jpeg_quality)
        self._queue_len = int(client_queue_len)
        self._cond = threading.Condition()
        self._clients: set[_Client] = set()
        self._latest: bytes | None = None
        self._closing = False
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self.frames_published = 0
        self.frames_dropped_slow_client = 0

    # -- life cycle ---------------------------------------------------------------------------

    def start(self) -> None:
        """Bind the socket and start serving on a daemon thread.

        Raises
        ------
        RuntimeError
            If the server was already started or has been closed.
        OSError
            If the address cannot be bound.
        """
        if self._httpd is not None or self._closing:
            raise RuntimeError("MjpegServer.start() may be called once, before close()")
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"
            timeout = _SEND_TIMEOUT_S  # socket timeout: a stuck client cannot hold its thread

            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                server._serve_client(self)

            def log_message(self, format: str, *args: object) -> None:  # noqa: A002
                log.debug("mjpeg %s: " + format, self.address_string(), *args)

        class Httpd(ThreadingHTTPServer):
            daemon_threads = True
            allow_reuse_address = True  # a restarted emulator rebinds the same port at once

        self._httpd = Httpd((self._host, self._port), Handler)
        self._port = int(self._httpd.server_address[1])
        self._thread = threading.Thread(
            target=self._httpd.serve_forever,
            kwargs={"poll_interval": _WAIT_SLICE_S},
            name=f"mjpeg-server:{self._port}",
            daemon=True,
        )
        self._thread.start()
        log.info("mjpeg server on %s", self.url)

    def close(self) -> None:
        """Stop serving, disconnect every client and close the socket. Idempotent."""
        with self._cond:
            if self._closing:
                return
            self._closing = True
            clients = list(self._clients)
            for client in clients:
                client.closed = True
            self._cond.notify_all()
        for client in clients:
            client.shutdown()
        if self._httpd is not None:
            self._httpd.shutdown()  # returns once serve_forever has stopped
            self._httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> MjpegServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- properties ---------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The TCP port (the one picked when 0 was asked for, once started)."""
        return self._port

    @property
    def url(self) -> str:
        """The stream's URL, e.g. ``http://127.0.0.1:8554/camera.mjpg``."""
        return f"http://{self._host}:{self._port}{PATH}"

    @property
    def clients_connected(self) -> int:
        """Clients connected now."""
        with self._cond:
            return len(self._clients)

    # -- publishing ---------------------------------------------------------------------------

    def publish(self, image_rgb: NDArray[np.uint8], stamp_us: int, index: int) -> None:
        """Stamp, encode and send one frame to every connected client; never blocks on them.

        Parameters
        ----------
        image_rgb : ndarray of uint8, shape (H, W, 3)
            The rendered frame, RGB.
        stamp_us : int
            Its (simulated) capture time, microseconds, ``[0, 2**48 - 1]``.
        index : int
            Its frame index (non-negative; carried modulo 2**16).

        Raises
        ------
        ValueError
            If the image or stamp is invalid (see :func:`hw_interfaces.frame_stamp.embed_stamp`).
        RuntimeError
            If the server has been closed or OpenCV fails to encode the frame.
        """
        if self._closing:
            raise RuntimeError("MjpegServer.publish() after close()")
        stamped = embed_stamp(image_rgb, stamp_us, index)
        bgr = cv2.cvtColor(stamped, cv2.COLOR_RGB2BGR)
        ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self._jpeg_quality])
        if not ok:
            raise RuntimeError("cv2.imencode failed to encode the frame as JPEG")
        data = jpeg.tobytes()
        part = (
            (
                f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n"
            ).encode("ascii")
            + data
            + b"\r\n"
        )
        with self._cond:
            self._latest = part
            self.frames_published += 1
            for client in self._clients:
                if len(client.parts) >= client.maxlen:
                    client.parts.popleft()
                    self.frames_dropped_slow_client += 1
                client.parts.append(part)
            self._cond.notify_all()

    # -- per-client thread --------------------------------------------------------------------

    def _serve_client(self, handler: BaseHTTPRequestHandler) -> None:
        """Answer one GET on the handler's thread: stream parts until the client or we go."""
        if handler.path.split("?", 1)[0] != PATH:
            handler.send_error(404, f"the camera stream is at {PATH}")
            return
        handler.close_connection = True
        handler.send_response(200)
        handler.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        handler.send_header("Cache-Control", "no-cache, no-store")
        handler.send_header("Pragma", "no-cache")
        handler.send_header("Connection", "close")
        handler.end_headers()
        sock = handler.connection
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:  # not a TCP socket
            pass
        client = _Client(sock, self._queue_len)
        with self._cond:
            if self._closing:
                client.shutdown()
                return
            if self._latest is not None:
                client.parts.append(self._latest)
            self._clients.add(client)
        try:
            while True:
                with self._cond:
                    while not client.parts and not client.closed:
                        if not self._cond.wait(_WAIT_SLICE_S) and client.hung_up():
                            return  # idle and gone: stop counting it as connected
                    if client.closed:
                        return
                    part = client.parts.popleft()
                handler.wfile.write(part)
                handler.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, ConnectionAbortedError, TimeoutError):
            log.debug("mjpeg client %s went away", handler.address_string())
        except OSError as exc:
            log.debug("mjpeg client %s: %s", handler.address_string(), exc)
        finally:
            with self._cond:
                self._clients.discard(client)
            client.shutdown()
