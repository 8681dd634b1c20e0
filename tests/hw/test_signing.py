"""MAVLink 2 signing between two real pymavlink endpoints on loopback UDP (issue 11, item 2).

Counted kinds: unsigned, bad signature (another key, a tampered frame), replayed (a captured
frame sent again, also after the receiver restarts), stale. Timestamps persist across restarts
so the peer never rejects a restarted end. The key never appears in what the link writes.
"""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from link_runs import free_port
from pymavlink.generator.mavcrc import x25crc

from hw_interfaces.link import Link
from hw_interfaces.mavlink import dialect
from hw_interfaces.signing import Signing, SigningError, read_key, write_key

HB = dialect.MAVLink(None).heartbeat_encode(12, 0, 0, 0, 4)


def _types(link: Link, wait_s: float = 0.3) -> list[str]:
    end = time.monotonic() + wait_s
    got: list[str] = []
    while time.monotonic() < end:
        got += [m.get_type() for m in link.wait(0.05)]
    return got


def _tampered(frame: bytes) -> bytes:
    """``frame`` (a signed MAVLink 2 HEARTBEAT) with one payload byte changed and its CRC
    recomputed, so only the signature can tell."""
    b = bytearray(frame)
    n = b[1]  # payload length; the v2 header is 10 bytes
    b[10] ^= 0x01
    crc = x25crc(bytes(b[1 : 10 + n]))
    crc.accumulate([dialect.MAVLink_heartbeat_message.crc_extra])
    b[10 + n : 12 + n] = struct.pack("<H", crc.crc)
    return bytes(b)


def _pair(tmp: Path, key: bytes, port: int) -> tuple[Link, Link]:
    rx = Link(f"udpin:127.0.0.1:{port}", 255, 191, signing_key=key, signing_state=tmp / "rx.json")
    tx = Link(f"udpout:127.0.0.1:{port}", 1, 1, signing_key=key, signing_state=tmp / "tx.json")
    return rx, tx


def test_unsigned_foreign_tampered_and_replayed_frames_are_rejected_and_counted(
    tmp_path: Path,
) -> None:
    key = os.urandom(32)
    port = free_port()
    rx, tx = _pair(tmp_path, key, port)
    try:
        tx.send(HB)
        assert _types(rx) == ["HEARTBEAT"]
        # an unsigned impostor, and one signing with another key
        plain = Link(f"udpout:127.0.0.1:{port}", 1, 1)
        plain.send(HB)  # an unsigned heartbeat and an unsigned sensor message
        plain.send(dialect.MAVLink(None).attitude_encode(1000, 0.5, 0.1, 1.0, 0.0, 0.0, 0.0))
        other = Link(
            f"udpout:127.0.0.1:{port}", 1, 1,
            signing_key=os.urandom(32), signing_state=tmp_path / "o.json",
        )  # fmt: skip
        other.send(HB)
        # a frame captured off the wire, sent once (accepted), again (replay), and tampered
        frame = bytes(HB.pack(tx.conn.mav))
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.sendto(frame, ("127.0.0.1", port))
        time.sleep(0.05)
        raw.sendto(frame, ("127.0.0.1", port))
        # tampered: a payload byte changed and the CRC fixed up, the signature kept
        raw.sendto(_tampered(frame), ("127.0.0.1", port))
        # and an unsigned copy of a genuine message
        msg = dialect.MAVLink(None).decode(bytearray(frame))
        raw.sendto(
            bytes(msg.pack(dialect.MAVLink(None, srcSystem=1, srcComponent=1))), ("127.0.0.1", port)
        )
        got = _types(rx)
        assert got == ["HEARTBEAT"], got  # only the first copy of the captured frame
        c = rx.counters()["signing"]
        assert c["rejected"] == {"unsigned": 3, "bad_signature": 2, "replayed": 1}, c
        assert rx.counters()["bad_data"] == 0  # signature rejections are not line noise
        plain.close()
        other.close()
        raw.close()
    finally:
        rx.close()
        tx.close()


def test_timestamps_persist_so_restarts_are_accepted_and_old_frames_are_not(
    tmp_path: Path,
) -> None:
    key = os.urandom(32)
    port = free_port()
    rx, tx = _pair(tmp_path, key, port)
    tx.send(HB)
    assert _types(rx) == ["HEARTBEAT"]
    captured = bytes(HB.pack(tx.conn.mav))  # signed before any restart, never delivered
    last_tx = tx.conn.mav.signing.timestamp
    tx.close()
    rx.close()
    # both ends restart with their state files
    rx, tx = _pair(tmp_path, key, port)
    try:
        assert tx.conn.mav.signing.timestamp > last_tx  # never goes back
        tx.send(HB)
        assert _types(rx) == ["HEARTBEAT"], "the restarted sender was accepted at once"
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        raw.sendto(captured, ("127.0.0.1", port))
        assert _types(rx) == [], "a frame signed before the restart is not taken after it"
        assert rx.counters()["signing"]["rejected"].get("replayed", 0) == 1
        raw.close()
    finally:
        rx.close()
        tx.close()


def test_a_forged_frame_cannot_block_the_genuine_stream(tmp_path: Path) -> None:
    """pymavlink alone would record a forged frame's far-future timestamp before checking its
    signature, so every genuine frame after it would look replayed."""
    key = os.urandom(32)
    port = free_port()
    rx, tx = _pair(tmp_path, key, port)
    try:
        evil = Link(
            f"udpout:127.0.0.1:{port}", 1, 1,
            signing_key=os.urandom(32), signing_state=tmp_path / "e.json",
        )  # fmt: skip
        evil.conn.mav.signing.timestamp += 10**12  # far ahead, same stream ids
        evil.conn.mav.signing.link_id = tx.conn.mav.signing.link_id
        evil.send(HB)
        time.sleep(0.05)
        tx.send(HB)
        assert _types(rx) == ["HEARTBEAT"]
        evil.close()
    finally:
        rx.close()
        tx.close()


def test_key_files_and_the_key_never_shown(tmp_path: Path) -> None:
    p = write_key(tmp_path / "k.key")
    key = read_key(p)
    assert len(key) == 32 and oct(p.stat().st_mode & 0o777) == "0o600"
    with pytest.raises(FileExistsError):
        write_key(p)
    (tmp_path / "raw.key").write_bytes(key)
    assert read_key(tmp_path / "raw.key") == key
    (tmp_path / "bad.key").write_text("not a key, and a secret-looking 1234\n")
    with pytest.raises(SigningError) as err:
        read_key(tmp_path / "bad.key")
    assert "secret-looking" not in str(err.value) and "bad.key" in str(err.value)
    s = Signing(Link("udpout:127.0.0.1:9", 1, 1).conn, key, tmp_path / "st.json")
    assert key.hex() not in repr(s) and key.hex() not in str(s.counters())
    # the CLI: a new key, never printed, never overwritten; the config dump shows only the path
    cli = [sys.executable, "-m", "iauv_toolbox.cli"]
    r = subprocess.run([*cli, "keygen", str(tmp_path / "n.key")], capture_output=True, text=True)
    assert r.returncode == 0
    k2 = (tmp_path / "n.key").read_text().strip()
    assert k2 not in r.stdout + r.stderr
    r = subprocess.run([*cli, "keygen", str(tmp_path / "n.key")], capture_output=True, text=True)
    assert r.returncode == 2 and "already exists" in r.stderr
    assert (tmp_path / "n.key").read_text().strip() == k2
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"mavlink:\n  signing:\n    enabled: true\n    key_file: {tmp_path / 'n.key'}\n")
    r = subprocess.run([*cli, "config", "--check", str(cfg)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([*cli, "config", "--dump"], capture_output=True, text=True)
    assert k2 not in r.stdout
