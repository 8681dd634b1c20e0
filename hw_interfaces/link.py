"""One pymavlink connection: MAVLink 2, who sends, counters and a telemetry log.

A :class:`Link` is used from one thread at a time for receiving; :meth:`Link.send` is
thread-safe. Corrupted bytes never raise: pymavlink returns them as ``BAD_DATA`` (bad CRC,
bad prefix, bad signature, REFERENCE §5), which the link counts and drops. Every frame sent
and received is written to the optional ``.tlog`` (an 8-byte big-endian microsecond time
followed by the raw frame: what ``mavlogdump.py`` reads); the file holds this link only.
"""

from __future__ import annotations

import errno
import logging
import struct
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, BinaryIO

from .mavlink import mavutil
from .signing import Signing

log = logging.getLogger(__name__)


class LinkError(RuntimeError):
    """The connection string cannot be opened (one line, names the string)."""


class Link:
    """A MAVLink 2 endpoint.

    Parameters
    ----------
    url : str
        pymavlink connection string (``udpin:127.0.0.1:14550``, ``udpout:...``, a serial port).
    system_id, component_id : int
        Who this end is (its messages carry these unless :meth:`send` names another component).
    tlog : path, optional
        Write every frame sent and received to this telemetry log. An existing file is
        replaced, never appended to (frames of another session would follow this one's in
        it): whether it may be replaced is the caller's to check (``--force``) before the
        link opens.
    """

    def __init__(
        self,
        url: str,
        system_id: int,
        component_id: int,
        tlog: str | Path | None = None,
        signing_key: bytes | None = None,
        signing_state: str | Path | None = None,
        signing_link_id: int = 0,
    ) -> None:
        self.url = url
        self.system_id = int(system_id)
        self.component_id = int(component_id)
        try:
            self.conn: Any = mavutil.mavlink_connection(
                url,
                source_system=self.system_id,
                source_component=self.component_id,
                dialect="ardupilotmega",
                autoreconnect=True,
            )
        except (OSError, ValueError) as err:
            raise LinkError(f"cannot open MAVLink connection {url!r}: {err}") from None
        self.conn.robust_parsing = True
        self._last_addr: Any = None
        if isinstance(self.conn, mavutil.mavudp):
            # pymavlink's UDP server answers every address it has ever heard, and does not
            # say which address a message came from: both matter for pinning a peer
            self.conn.recv = self._udp_recv
            self.conn.write = self._udp_write
        self._lock = threading.Lock()
        self.sent: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.bad_data = 0
        self.send_errors = 0
        self._tlog: BinaryIO | None = None
        if tlog is not None:
            p = Path(tlog)
            p.parent.mkdir(parents=True, exist_ok=True)
            self._tlog = open(p, "wb")  # noqa: SIM115 - closed in close()
        self._closed = False
        self._save_warned = False
        self.signing: Signing | None = None
        if signing_key is not None:
            if signing_state is None:
                raise ValueError("signing needs a state file for its timestamps")
            self.signing = Signing(self.conn, signing_key, signing_state, signing_link_id)
        self._saved_at = time.monotonic()
        # peer pinning: once pinned, only (address, system id) of the peer is heard and written to
        self.pinned: tuple[Any, int] | None = None
        self.impostors: Counter[str] = Counter()

    def pin(self, address: Any, system_id: int) -> None:
        """Hear only ``(address, system_id)`` from now on, and send only to ``address``."""
        self.pinned = (address, int(system_id))

    def _udp_recv(self, n: int | None = None) -> bytes:
        conn = self.conn
        try:
            data, addr = conn.port.recvfrom(65535)
        except BlockingIOError:
            return b""
        except OSError as err:
            if err.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                return b""
            raise
        self._last_addr = addr
        if conn.udp_server:
            conn.clients.add(addr)
            conn.clients_last_alive[addr] = time.time()
        return bytes(data)

    def _udp_write(self, buf: bytes) -> None:
        conn = self.conn
        try:
            if not conn.udp_server:
                conn.port.sendto(buf, conn.destination_addr)
            elif self.pinned is not None:
                conn.port.sendto(buf, self.pinned[0])
            else:
                for addr in list(conn.clients):
                    conn.port.sendto(buf, addr)
        except OSError:
            self.send_errors += 1

    # ------------------------------------------------------------------ sending
    def send(self, msg: Any, component_id: int | None = None) -> None:
        """Pack and send ``msg`` (built with any ``MAVLink`` encoder) as ``component_id``.

        Never raises on a socket error (a peer that has gone away): the error is counted.
        """
        if self._closed:
            return
        mav = self.conn.mav
        with self._lock:
            saved = mav.srcComponent
            if component_id is not None:
                mav.srcComponent = int(component_id)
            try:
                mav.send(msg)
                self.sent[msg.get_type()] += 1
                self._log(msg)
            except OSError:
                self.send_errors += 1
            finally:
                mav.srcComponent = saved

    # ------------------------------------------------------------------ receiving
    def poll(self) -> list[Any]:
        """Every message waiting now (never blocks); ``BAD_DATA`` counted and dropped."""
        out: list[Any] = []
        if self._closed:
            return out
        while True:
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError, struct.error, IndexError):
                self.bad_data += 1
                continue
            if msg is None:
                self._save_signing()
                return out
            t = msg.get_type()
            if t == "BAD_DATA":
                if "signature" not in str(getattr(msg, "reason", "")).lower():
                    self.bad_data += 1  # signature rejections are counted by Signing
                continue
            addr = self._last_addr
            if self.pinned is not None and (addr, msg.get_srcSystem()) != self.pinned:
                self.impostors[f"{addr} system {msg.get_srcSystem()}"] += 1
                continue
            msg._link_address = addr
            self.received[t] += 1
            self._log(msg)
            out.append(msg)

    def wait(self, timeout_s: float) -> list[Any]:
        """Block up to ``timeout_s`` (wall) for traffic, then return what is waiting."""
        msgs = self.poll()
        if msgs or timeout_s <= 0 or self._closed:
            return msgs
        try:
            self.conn.select(timeout_s)
        except (OSError, ValueError):
            time.sleep(min(timeout_s, 0.01))
        return self.poll()

    # ------------------------------------------------------------------ bookkeeping
    def _log(self, msg: Any) -> None:
        if self._tlog is None:
            return
        buf = msg.get_msgbuf()
        if buf:
            self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(buf))

    def _save_signing(self, force: bool = False) -> None:
        """Persist the signing timestamps about once a second (and at close)."""
        if self.signing is None:
            return
        now = time.monotonic()
        if force or now - self._saved_at >= 1.0:
            self._saved_at = now
            try:
                self.signing.save()
            except OSError as err:
                if not self._save_warned:
                    self._save_warned = True
                    log.error("cannot save the signing state: %s", err)

    def counters(self) -> dict[str, Any]:
        """Messages sent and received by type, corrupted frames, send errors, signature
        rejections by kind and messages from senders other than the pinned peer."""
        return {
            "sent": dict(self.sent),
            "received": dict(self.received),
            "bad_data": self.bad_data,
            "send_errors": self.send_errors,
            "receive_errors": int(getattr(self.conn.mav, "total_receive_errors", 0)),
            "signing": self.signing.counters() if self.signing is not None else None,
            "pinned_peer": None
            if self.pinned is None
            else {"address": str(self.pinned[0]), "system_id": self.pinned[1]},
            "impostor_messages": dict(self.impostors),
        }

    def close(self) -> None:
        """Close the socket and the telemetry log; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._save_signing(force=True)
        try:
            self.conn.close()
        except OSError:
            pass
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None


__all__ = ["Link", "LinkError"]
