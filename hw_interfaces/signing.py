"""MAVLink 2 message signing for one link: the key, its persisted timestamps, the counters.

The 32-byte secret comes from a key file (raw 32 bytes, or 64 hexadecimal characters and an
optional newline) named in ``mavlink.signing.key_file`` — never from the main configuration —
and never appears in a log, a report, an exception or a configuration dump: errors about the
file name the file and what is wrong with it, not its content.

Signing is pymavlink's (``setup_signing``: a 48-bit SHA-256 signature over the frame with a
monotonic 10 µs timestamp, REFERENCE §5). Two things are added here:

- **The signature is verified before the timestamp is believed.** pymavlink records a frame's
  timestamp for its stream before comparing signatures, so one forged frame with a timestamp
  far ahead would make every later genuine frame of that stream look replayed. Here a frame
  whose signature does not match is rejected without touching the stream's window.
- **Timestamps survive restarts** (a JSON state file beside the key, ``<key>.state.json`` by
  default): the last timestamp this end signed with and the last one accepted from each peer
  stream. On start the outgoing timestamp continues above both the saved one and the clock,
  so the peer never sees it go back; and a frame captured before a restart stays older than
  the restored stream window, so it cannot be replayed after it.

Rejected frames come back from pymavlink as BAD_DATA ("Invalid signature") and are counted by
kind: unsigned, bad signature (wrong key or tampered), replayed (timestamp not newer than the
stream's last), stale (a new stream more than a minute behind this end's clock).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections import Counter
from pathlib import Path
from typing import Any

#: pymavlink's signing epoch: 1 January 2015, in 10 µs units
_EPOCH_2015_S = 1420070400
_STALE_10US = 6000 * 1000  # a new stream may lag this end's clock by one minute


class SigningError(ValueError):
    """A key file that cannot be used (names the file, never its content)."""


def read_key(path: str | Path) -> bytes:
    """The 32-byte secret of a key file (32 raw bytes, or 64 hex characters)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise SigningError(f"{p}: cannot read the signing key file ({err.strerror})") from None
    if len(raw) == 32:
        return raw
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningError(
        f"{p}: a signing key file holds 32 raw bytes or 64 hexadecimal characters; this one "
        f"holds {len(raw)} bytes that are neither"
    )


def write_key(path: str | Path, key: bytes | None = None) -> Path:
    """Write a new key file (64 hex characters, mode 0600); refuses to overwrite one."""
    p = Path(path)
    key = os.urandom(32) if key is None else key
    if len(key) != 32:
        raise SigningError("a signing key is 32 bytes")
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    return p


def now_10us() -> int:
    """The wall clock as a signing timestamp (10 µs since 2015)."""
    return int((time.time() - _EPOCH_2015_S) * 100_000)


class Signing:
    """Signing of one pymavlink connection, with persisted timestamps and counters.

    Parameters
    ----------
    conn
        A pymavlink ``mavfile``.
    key : bytes
        The 32-byte secret.
    state_file : path
        Where the timestamps are kept between runs.
    link_id : int
        This end's signing link id (0-255).
    """

    def __init__(self, conn: Any, key: bytes, state_file: str | Path, link_id: int = 0) -> None:
        if len(key) != 32:
            raise SigningError("a signing key is 32 bytes")
        self.conn = conn
        self._key = key
        self.state_file = Path(state_file)
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        saved = self._load()
        start = max(now_10us(), int(saved.get("timestamp", 0)) + 1)
        conn.setup_signing(
            key,
            sign_outgoing=True,
            allow_unsigned_callback=self._unsigned,
            initial_timestamp=start,
            link_id=int(link_id),
        )
        sg = conn.mav.signing
        # a restored stream's window starts no earlier than this restart: a frame signed
        # before it (captured, say, after the last save and before a crash) is old now; a
        # peer's genuine frames carry its clock (or ours, once it has heard us: senders sign
        # with the max of their own and every received timestamp), so they stay newer
        for k, v in saved.get("streams", {}).items():
            lid, sysid, comp = (int(x) for x in k.split(","))
            sg.stream_timestamps[(lid, sysid, comp)] = max(int(v), start - 1)
        # verify before believing the timestamp (see the module docstring)
        conn.mav.check_signature = self._check

    def __repr__(self) -> str:  # never the key
        return f"Signing(state_file={str(self.state_file)!r}, key=<32 bytes, not shown>)"

    # ------------------------------------------------------------------ pymavlink hooks
    def _unsigned(self, mav: Any, msg_id: int) -> bool:
        # called for unsigned frames and, after a failed check, for signed ones; the check
        # has counted the latter already
        if not getattr(self, "_in_check_failure", False):
            self.rejected["unsigned"] += 1
        self._in_check_failure = False
        return False

    def _check(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        sg = self.conn.mav.signing
        ts_buf = bytes(msgbuf[-12:-6])
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(ts_buf, "little")
        h = hashlib.sha256()
        h.update(self._key)
        h.update(bytes(msgbuf[:-6]))
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return self._fail("bad_signature")
        key = (link_id, src_system, src_component)
        last = sg.stream_timestamps.get(key)
        if last is not None and timestamp <= last:
            return self._fail("replayed")
        if last is None and timestamp + _STALE_10US < sg.timestamp:
            return self._fail("stale")
        sg.stream_timestamps[key] = timestamp
        sg.timestamp = max(sg.timestamp, timestamp)
        self.accepted += 1
        return True

    def _fail(self, kind: str) -> bool:
        self.rejected[kind] += 1
        self._in_check_failure = True
        return False

    # ------------------------------------------------------------------ persistence
    def _load(self) -> dict[str, Any]:
        try:
            data = json.loads(self.state_file.read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as err:
            raise SigningError(f"{self.state_file}: unreadable signing state ({err})") from None
        if not isinstance(data, dict):
            raise SigningError(f"{self.state_file}: signing state is not a JSON object")
        return data

    def save(self) -> None:
        """Persist the outgoing timestamp and every peer stream's last one (atomic replace)."""
        sg = self.conn.mav.signing
        data = {
            "timestamp": int(sg.timestamp),
            "streams": {f"{k[0]},{k[1]},{k[2]}": int(v) for k, v in sg.stream_timestamps.items()},
        }
        tmp = self.state_file.with_name(self.state_file.name + ".tmp")
        tmp.write_text(json.dumps(data))
        os.replace(tmp, self.state_file)

    def counters(self) -> dict[str, Any]:
        """Frames accepted, and rejected by kind (no key material)."""
        return {"accepted": self.accepted, "rejected": dict(self.rejected)}


__all__ = ["Signing", "SigningError", "now_10us", "read_key", "write_key"]
