"""Run the board emulator and the companion as two processes over loopback UDP.

Shared by the tests that dock across the link: ``iauv boards`` plays the vehicle's boards
(the MuJoCo simulator behind MAVLink and an MJPEG camera stream), ``iauv dock --vehicle
mavlink`` is the companion. Nothing is mocked: real pymavlink endpoints, real sockets, real
processes, real rendered frames through OpenCV's VideoCapture.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.geometry.layout import pose_in_front
from iauv_toolbox.types import NedPose

IAUV = [sys.executable, "-m", "iauv_toolbox.cli"]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port nobody is bound to right now."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def short_start(cfg: Config, seed: int) -> tuple[NedPose, NedPose]:
    """A seeded start 3.5 m in front of the panel (offset, turned) and a rough fix 0.3 m off:
    a short mission (panel seen at once, phase 2 only) that still exercises every phase."""
    rng = np.random.default_rng(10_000 + seed)
    p, yaw = pose_in_front(cfg.panel, 3.5)
    lat = rng.uniform(-0.4, 0.4)
    start = NedPose(
        float(p[0] - lat * math.sin(yaw)),
        float(p[1] + lat * math.cos(yaw)),
        float(p[2] + rng.uniform(-0.2, 0.2)),
        0.0,
        0.0,
        float(yaw + math.radians(rng.uniform(-15, 15))),
    )
    tp = cfg.panel.pose
    ang = rng.uniform(-math.pi, math.pi)
    rough = NedPose(
        tp.north_m + 0.3 * math.cos(ang),
        tp.east_m + 0.3 * math.sin(ang),
        tp.down_m,
        0.0,
        0.0,
        math.radians(tp.yaw_deg + rng.uniform(-5, 5)),
    )
    return start, rough


def pose_args(p: NedPose) -> list[str]:
    return [
        f"{p.north_m:.6f}",
        f"{p.east_m:.6f}",
        f"{p.down_m:.6f}",
        f"{math.degrees(p.yaw_rad):.6f}",
    ]


@dataclass
class LinkRun:
    """What one run across the link left behind."""

    dock_rc: int
    boards_rc: int
    dock: dict[str, Any]
    boards: dict[str, Any]
    dock_stderr: str
    boards_stderr: str


def write_overlay(path: Path, overlay: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(overlay))
    load_config(path)  # fail early, in the test, on a bad overlay
    return path


def run_over_link(
    tmp: Path,
    seed: int,
    overlay: dict[str, Any],
    start: NedPose | None,
    rough: NedPose,
    boards_args: list[str] | None = None,
    dock_args: list[str] | None = None,
    timeout_s: float = 400.0,
    on_running: Any = None,
    linger_s: float = 2.0,
    middle: Any = None,
) -> LinkRun:
    """``iauv boards`` and ``iauv dock --vehicle mavlink`` side by side; both reports.

    ``middle(boards_port, companion_port)``, if given, starts a process between the two (a
    fault proxy, MAVProxy) that listens where the boards send and forwards to where the
    companion listens; it is stopped at the end.
    """
    udp, video = free_port(), free_port(socket.SOCK_STREAM)
    boards_port = free_port() if middle is not None else udp
    ov = json.loads(json.dumps(overlay))
    ov.setdefault("mavlink", {}).setdefault("camera", {})["source"] = (
        f"http://127.0.0.1:{video}/camera.mjpg"
    )
    cfg_path = write_overlay(tmp / "link.yaml", ov)
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
    b_cmd = IAUV + [
        "boards", "--config", str(cfg_path), "--seed", str(seed),
        "--connect", f"udpout:127.0.0.1:{boards_port}", "--video-port", str(video),
        "--out", str(tmp / "boards"), "--exit-after-companion-lost-s", str(linger_s),
    ]  # fmt: skip
    if start is not None:
        b_cmd += ["--start", *pose_args(start)]
    b_cmd += boards_args or []
    d_cmd = IAUV + [
        "dock", "--vehicle", "mavlink", "--config", str(cfg_path),
        "--connect", f"udpin:127.0.0.1:{udp}", "--panel-fix", *pose_args(rough),
        "--out", str(tmp / "dock"),
    ]  # fmt: skip
    d_cmd += dock_args or []
    with open(tmp / "boards.err", "w") as be, open(tmp / "dock.err", "w") as de:
        mid = middle(boards_port, udp) if middle is not None else None
        boards = subprocess.Popen(b_cmd, env=env, stdout=subprocess.DEVNULL, stderr=be)
        procs: list[subprocess.Popen] = [boards] + ([mid] if mid is not None else [])
        try:
            # the companion starts once the boards are on the link, as on the vehicle (boards
            # powered, then the companion's mission): started side by side, the boards'
            # start-up (MuJoCo, the renderer, numba caches) under a loaded suite once outlasted
            # the companion's mavlink.link_timeout_s wait for their first heartbeats
            if not wait_until(lambda: boards.poll() is not None or _sending(tmp / "boards"), 180):
                raise AssertionError("the boards sent nothing within 180 s of their start")
            dock = subprocess.Popen(d_cmd, env=env, stdout=subprocess.DEVNULL, stderr=de)
            procs.insert(0, dock)
            if on_running is not None:
                on_running(boards, dock)
            dock_rc = dock.wait(timeout=timeout_s)
            try:  # the boards leave 2 s after the companion (unless a router keeps beating)
                boards_rc = boards.wait(timeout=linger_s + 8.0)
            except subprocess.TimeoutExpired:
                boards.send_signal(signal.SIGTERM)  # writes its report and exits
                boards_rc = boards.wait(timeout=30)
        finally:
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
                    try:
                        p.wait(timeout=20)
                    except subprocess.TimeoutExpired:
                        p.kill()
    rd, rb = tmp / "dock" / "report.json", tmp / "boards" / "report.json"
    return LinkRun(
        dock_rc,
        boards_rc,
        json.loads(rd.read_text()) if rd.exists() else {},
        json.loads(rb.read_text()) if rb.exists() else {},
        (tmp / "dock.err").read_text(),
        (tmp / "boards.err").read_text(),
    )


def _sending(out: Path) -> bool:
    """The boards of :func:`run_over_link` have sent (their ``link.tlog`` holds data)."""
    tlog = out / "link.tlog"
    return tlog.exists() and tlog.stat().st_size > 0


def wait_until(pred: Any, timeout_s: float, poll_s: float = 0.05) -> bool:
    """Poll ``pred()`` until it is true or ``timeout_s`` (wall) passes."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(poll_s)
    return bool(pred())


def fault_proxy(tmp: Path, seed: int, **p: float) -> Any:
    """A ``middle`` for :func:`run_over_link`: the seeded fault proxy (drop, corrupt,
    truncate, absurd probabilities); its counters land in ``tmp/proxy.json``."""

    def start(boards_port: int, companion_port: int) -> subprocess.Popen:
        cmd = [
            sys.executable, "-m", "hw_interfaces.fault_proxy",
            "--listen", f"127.0.0.1:{boards_port}", "--forward", f"127.0.0.1:{companion_port}",
            "--seed", str(seed), "--stats", str(tmp / "proxy.json"),
        ]  # fmt: skip
        for k, v in p.items():
            cmd += [f"--{k}", str(v)]
        with open(tmp / "proxy.err", "w") as err:  # a proxy that stops early says why here
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        time.sleep(0.5)  # bound before the boards send
        return proc

    return start


def mavproxy(tmp: Path) -> Any:
    """A ``middle``: MAVProxy (headless) routing between the boards and the companion."""

    def start(boards_port: int, companion_port: int) -> subprocess.Popen:
        exe = Path(sys.executable).with_name("mavproxy.py")
        cmd = [
            sys.executable, str(exe), f"--master=udpin:127.0.0.1:{boards_port}",
            f"--out=udpout:127.0.0.1:{companion_port}", "--daemon", "--non-interactive",
            "--state-basedir", str(tmp / "mavproxy"), "--logfile", str(tmp / "mavproxy.tlog"),
        ]  # fmt: skip
        (tmp / "mavproxy").mkdir(exist_ok=True)
        proc = subprocess.Popen(
            cmd, stdout=open(tmp / "mavproxy.out", "w"), stderr=subprocess.STDOUT, cwd=tmp
        )
        time.sleep(2.0)  # MAVProxy loads its modules before it binds
        return proc

    return start


def wait_connected(tmp: Path, timeout_s: float = 60.0) -> bool:
    """Wait until the companion of :func:`run_over_link` in ``tmp`` reads its link: its
    ``link.tlog`` (opened empty when the vehicle is made, after the stack is built) has data.
    Start-up (imports, numba caches, the stack) takes a few seconds more on a loaded machine,
    so a test timing something "into the mission" counts from here, not from the spawn."""
    tlog = tmp / "dock" / "link.tlog"
    return wait_until(lambda: tlog.exists() and tlog.stat().st_size > 0, timeout_s)
