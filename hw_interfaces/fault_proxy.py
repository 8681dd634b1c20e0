"""A seeded UDP proxy that puts a bad tether between the boards and the companion.

    python -m hw_interfaces.fault_proxy --listen 127.0.0.1:14560 --forward 127.0.0.1:14550 \\
        --seed 1 --drop 0.2 --corrupt 0.01 --truncate 0.01 --absurd 0.02 --stats stats.json

The boards send to ``--listen`` (``iauv boards --connect udpout:127.0.0.1:14560``); the
proxy forwards each datagram to ``--forward`` (where the companion listens) and the
companion's answers back to the boards (the first sender on ``--listen``; datagrams from any
other address are dropped and counted as ``foreign_datagrams``). Per datagram and direction,
seeded:

- ``--drop P``: lost;
- ``--corrupt P``: one to four random bytes overwritten (the CRC no longer matches);
- ``--truncate P``: cut short at a random length;
- ``--absurd P`` (boards → companion, unsigned links only): a sensor message rewritten with a
  physically absurd value — NaN or out-of-range attitude, negative or sub-vacuum pressure, a
  50 m/s DVL speed, a stamp an hour in the future — and re-packed with a valid CRC, so only
  the companion's plausibility checks can catch it.

It runs until SIGTERM / SIGINT or ``--max-s`` (wall) and then writes what it did to
``--stats`` (JSON). Loopback only: it refuses other addresses.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import math
import selectors
import signal
import socket
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from .mavlink import dialect


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"{text}: the proxy runs on loopback addresses only")
    return host, int(port)


class FaultProxy:
    """The proxy's state: sockets, seeded random faults and counters."""

    def __init__(
        self,
        listen: tuple[str, int],
        forward: tuple[str, int],
        seed: int,
        drop: float,
        corrupt: float,
        truncate: float,
        absurd: float,
    ) -> None:
        self.rng = np.random.default_rng(seed)
        self.p = {"drop": drop, "corrupt": corrupt, "truncate": truncate, "absurd": absurd}
        self.forward = forward
        self.boards_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.boards_side.bind(listen)
        self.companion_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.companion_side.bind((listen[0], 0))
        self.boards_addr: tuple[str, int] | None = None
        self.counts: Counter[str] = Counter()
        self._parser = dialect.MAVLink(None)
        self._parser.robust_parsing = True
        self._stop = False
        self.first_error: str | None = None

    def stop(self, *_: Any) -> None:
        self._stop = True

    def _fault(self, data: bytes, direction: str) -> bytes | None:
        c, rng, p = self.counts, self.rng, self.p
        c[f"{direction}_datagrams"] += 1
        if rng.random() < p["drop"]:
            c[f"{direction}_dropped"] += 1
            return None
        if direction == "to_companion" and rng.random() < p["absurd"]:
            out = self._absurd(data)
            if out is not None:
                c[f"{direction}_absurd"] += 1
                return out
        if rng.random() < p["corrupt"] and len(data) > 1:
            b = bytearray(data)
            for _ in range(int(rng.integers(1, 5))):
                b[int(rng.integers(1, len(b)))] = int(rng.integers(0, 256))
            c[f"{direction}_corrupted"] += 1
            return bytes(b)
        if rng.random() < p["truncate"] and len(data) > 2:
            c[f"{direction}_truncated"] += 1
            return data[: int(rng.integers(1, len(data)))]
        return data

    def _absurd(self, data: bytes) -> bytes | None:
        try:
            msg = self._parser.decode(bytearray(data))
        except Exception:  # noqa: BLE001 - not a frame we can rewrite: leave it alone
            return None
        if msg is None or (msg.get_header().incompat_flags & 1):  # signed: cannot re-sign
            return None
        t = msg.get_type()
        k = int(self.rng.integers(0, 3))
        if t == "ATTITUDE":
            if k == 0:
                msg.roll = math.nan
            elif k == 1:
                msg.pitch = 3.0  # beyond ±90°
            else:
                msg.time_boot_ms = (msg.time_boot_ms + 3_600_000) & 0xFFFFFFFF  # an hour ahead
        elif t == "SCALED_PRESSURE2":
            msg.press_abs = (-5.0, math.nan, 10.0)[k]  # below vacuum / NaN / 10 hPa
        elif t == "VISION_POSITION_DELTA":
            dt = msg.time_delta_usec * 1e-6
            msg.position_delta = [50.0 * dt, 0.0, 0.0]  # 50 m/s
        else:
            return None
        self.counts[f"absurd_{t}"] += 1
        mav = dialect.MAVLink(
            None, srcSystem=msg.get_srcSystem(), srcComponent=msg.get_srcComponent()
        )
        mav.seq = msg.get_seq()
        return bytes(msg.pack(mav, force_mavlink1=False))

    def run(self, max_s: float) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.boards_side, selectors.EVENT_READ, "from_boards")
        sel.register(self.companion_side, selectors.EVENT_READ, "from_companion")
        end = time.monotonic() + max_s
        while not self._stop and time.monotonic() < end:
            for key, _ in sel.select(timeout=0.1):
                sock: socket.socket = key.fileobj  # type: ignore[assignment]
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if key.data == "from_boards":
                    if self.boards_addr is None:
                        self.boards_addr = addr  # the first sender is the boards
                    elif addr != self.boards_addr:
                        # anyone else sending to the boards' port (a stray process on a
                        # reused port) must not redirect the companion's traffic: counted
                        self.counts["foreign_datagrams"] += 1
                        continue
                    out = self._faulted(data, "to_companion")
                    if out is not None:
                        self._send(self.companion_side, out, self.forward)
                elif self.boards_addr is not None:
                    out = self._faulted(data, "to_boards")
                    if out is not None:
                        self._send(self.boards_side, out, self.boards_addr)

    def _faulted(self, data: bytes, direction: str) -> bytes | None:
        """:meth:`_fault`, never raising: a datagram it fails on is forwarded unchanged and the
        error counted (the first one kept in ``first_error``), so one odd datagram cannot
        take the whole link down."""
        try:
            return self._fault(data, direction)
        except Exception as err:  # noqa: BLE001 - counted and reported in the stats
            self.counts["internal_errors"] += 1
            if self.first_error is None:
                self.first_error = f"{type(err).__name__}: {err}"
            return data

    def _send(self, sock: socket.socket, data: bytes, addr: tuple[str, int]) -> None:
        try:
            sock.sendto(data, addr)
        except OSError:
            self.counts["send_errors"] += 1

    def close(self) -> None:
        self.boards_side.close()
        self.companion_side.close()


def main(argv: list[str] | None = None) -> int:
    """Entry point; exit 2 with one line on a bad argument."""
    ap = argparse.ArgumentParser(prog="python -m hw_interfaces.fault_proxy", description=__doc__)
    ap.add_argument("--listen", required=True, help="HOST:PORT the boards send to")
    ap.add_argument("--forward", required=True, help="HOST:PORT the companion listens on")
    ap.add_argument("--seed", type=int, default=0)
    for name in ("drop", "corrupt", "truncate", "absurd"):
        ap.add_argument(f"--{name}", type=float, default=0.0, metavar="P")
    ap.add_argument("--max-s", type=float, default=900.0, help="stop after this long (wall)")
    ap.add_argument("--stats", help="write the counters here (JSON) at the end")
    args = ap.parse_args(argv)
    try:
        listen, forward = _addr(args.listen), _addr(args.forward)
        for name in ("drop", "corrupt", "truncate", "absurd"):
            v = getattr(args, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"--{name} {v}: a probability lies in [0, 1]")
        proxy = FaultProxy(
            listen, forward, args.seed, args.drop, args.corrupt, args.truncate, args.absurd
        )
    except (ValueError, OSError) as err:
        print(f"fault_proxy: {err}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, proxy.stop)
    signal.signal(signal.SIGINT, proxy.stop)
    print(f"fault_proxy: {args.listen} <-> {args.forward}", flush=True)
    try:
        proxy.run(args.max_s)
    finally:
        proxy.close()
        if args.stats:
            stats: dict[str, Any] = dict(proxy.counts)
            if proxy.first_error is not None:
                stats["first_error"] = proxy.first_error
            Path(args.stats).write_text(json.dumps(stats, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
