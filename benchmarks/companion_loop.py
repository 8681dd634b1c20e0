"""The companion computer's budget: the whole on-board stack replayed on one core.

Replays a recorded docking mission (``iauv dock --record``) through a fresh stack, open loop
(:func:`iauv_toolbox.runtime.recording.replay_recording`), on one CPU with one thread for every
library (OpenMP, OpenBLAS, MKL and OpenCV), and measures the CPU time of every control tick —
from the return of ``advance`` to the thruster command, what the runtime loop counts as the
tick's compute — and of each part inside it, by wrapping the parts the runner holds (never
by editing the loop): ``ekf`` (every estimator call: measurement updates, the detection
update, the state and map queries), ``detector``, ``mission``, ``controller`` and
``allocator``. Guidance and bookkeeping are in the tick total only. Decoding the recorded JPEG
frames happens in ``advance`` (the camera driver's work), outside the tick.

Prints one JSON object::

    {"controller": "pid",
     "tick_ms": {"mean": ..., "p99": ..., "max": ...},       # time.process_time per tick
     "tick_wall_ms": {"mean": ..., "p99": ..., "max": ...},  # time.perf_counter per tick
     "parts_ms": {"ekf": {"mean", "p99", "max", "calls"}, "detector": {...}, "mission": {...},
                  "controller": {...}, "allocator": {...}},  # per tick (0 in ticks without it)
     "period_ms": 50.0, "ticks": ..., "recording": ..., "replay_identical": ...}

Without ``--recording`` it first records a simulated mission of its own (a default docking
with the camera, from ``--seed``, with the chosen controller) into a temporary file.

    .venv/bin/python benchmarks/companion_loop.py [--controller pid|mpc] [--recording FILE]
"""

from __future__ import annotations

import os

for _var in (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
):
    os.environ[_var] = "1"  # before numpy (and anything that loads a BLAS) is imported

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

PARTS = ("ekf", "detector", "mission", "controller", "allocator")
EKF_CALLS = ("process", "process_detection", "vehicle_state", "landmark", "ahrs_stale")


def pin_one_core() -> int | None:
    """Run this process on one CPU (the first it may use); returns it, None if unsupported."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


class TickClock:
    """CPU (``time.process_time``) and wall (``time.perf_counter``) time per tick and per part."""

    def __init__(self) -> None:
        self.ticks_cpu: list[float] = []
        self.ticks_wall: list[float] = []
        self.parts: dict[str, list[float]] = {p: [] for p in PARTS}
        self.calls: dict[str, int] = dict.fromkeys(PARTS, 0)
        self._cur: dict[str, float] = dict.fromkeys(PARTS, 0.0)
        self._start: tuple[float, float] | None = None

    def begin(self) -> None:
        self._cur = dict.fromkeys(PARTS, 0.0)
        self._start = (time.process_time(), time.perf_counter())

    def end(self) -> None:
        if self._start is None:  # a command outside a tick (the final zero command)
            return
        c0, w0 = self._start
        self.ticks_cpu.append(time.process_time() - c0)
        self.ticks_wall.append(time.perf_counter() - w0)
        for p in PARTS:
            self.parts[p].append(self._cur[p])
        self._start = None

    def timed(self, part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self._cur[part] += time.process_time() - t0
                self.calls[part] += 1

        return wrapper


class _Proxy:
    """Everything of ``inner``, with some methods replaced by timed ones."""

    def __init__(self, inner: Any, timed: dict[str, Callable[..., Any]]) -> None:
        self._inner = inner
        self.__dict__.update(timed)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _TickVehicle(_Proxy):
    def __init__(self, inner: Any, clock: TickClock) -> None:
        super().__init__(inner, {})
        self._clock = clock

    def advance(self, until_s: float) -> Any:
        out = self._inner.advance(until_s)
        self._clock.begin()
        return out

    def command(self, cmd: Any) -> None:
        self._clock.end()
        self._inner.command(cmd)


def instrument(clock: TickClock) -> Callable[[Any, Any], None]:
    """The ``prepare`` hook of the replay: wrap the runner's parts in timers."""

    def prepare(runner: Any, vehicle: Any) -> None:
        est = runner.estimator
        runner.estimator = _Proxy(est, {n: clock.timed("ekf", getattr(est, n)) for n in EKF_CALLS})
        det = runner.detector
        runner.detector = _Proxy(det, {"detect": clock.timed("detector", det.detect)})
        mis = runner.mission
        runner.mission = _Proxy(mis, {"step": clock.timed("mission", mis.step)})
        ctl = runner.controller
        runner.controller = _Proxy(
            ctl,
            {
                "step": clock.timed("controller", ctl.step),
                "reset": clock.timed("controller", ctl.reset),
                "name": ctl.name,
            },
        )
        alc = runner.allocator
        runner.allocator = _Proxy(alc, {"allocate": clock.timed("allocator", alc.allocate)})
        runner.vehicle = _TickVehicle(runner.vehicle, clock)

    return prepare


def stats_ms(values: list[float]) -> dict[str, float | None]:
    """mean, p99 and max of times [s], in ms (None when there are none)."""
    a = np.asarray(values, dtype=np.float64) * 1e3
    if not a.size:
        return {"mean": None, "p99": None, "max": None}
    return {
        "mean": float(np.mean(a)),
        "p99": float(np.percentile(a, 99.0)),
        "max": float(np.max(a)),
    }


def record_own(path: Path, controller: str, seed: int, hold_s: float | None) -> None:
    """A simulated default docking with the camera, recorded into ``path``."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from iauv_toolbox.config import load_config
    from sim.trial import TrialOptions, run_trial

    over: dict[str, Any] = {"control": {"backend": controller}}
    if hold_s is not None:
        over["mission"] = {"hold_s": hold_s}
    cfg = load_config(overrides=over)
    run_trial(cfg, TrialOptions(seed=seed, record=str(path), raise_on_stop=False))


def measure(recording: Path, controller: str | None) -> dict[str, Any]:
    """Replay ``recording`` with timers around every part; the JSON object to print."""
    from iauv_toolbox.runtime.recording import (
        compare_replay,
        read_recording,
        replay_config,
        replay_recording,
    )

    rec = read_recording(recording)
    cfg = replay_config(rec, controller=controller)
    clock = TickClock()
    rep = replay_recording(rec, cfg, prepare=instrument(clock))
    cmp = compare_replay(rep)
    parts: dict[str, Any] = {}
    for p in PARTS:
        parts[p] = {**stats_ms(clock.parts[p]), "calls": clock.calls[p]}
    return {
        "controller": cfg.control.backend,
        "tick_ms": stats_ms(clock.ticks_cpu),
        "tick_wall_ms": stats_ms(clock.ticks_wall),
        "parts_ms": parts,
        "period_ms": 1e3 / cfg.control.rate_hz,
        "ticks": len(clock.ticks_cpu),
        "mission_s": rec.duration_s,
        "recorded_outcome": rec.end.get("outcome"),
        "replayed_outcome": rep.result.outcome.value,
        "replay_identical": cmp["identical"],
        "recording": str(recording),
        "clock": "time.process_time (CPU), one core, one thread per library",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", choices=("pid", "mpc"), help="default: the recorded one")
    ap.add_argument("--recording", metavar="FILE", help="a recording (default: record one)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the own recording")
    ap.add_argument("--hold-s", type=float, help="docked hold of the own recording [s]")
    args = ap.parse_args(argv)
    cpu = pin_one_core()
    from iauv_toolbox.runtime.recording import RecordingError

    try:
        if args.recording is not None:
            out = measure(Path(args.recording), args.controller)
        else:
            with tempfile.TemporaryDirectory(prefix="companion_loop_") as tmp:
                path = Path(tmp) / "mission.mcap"
                record_own(path, args.controller or "pid", args.seed, args.hold_s)
                out = measure(path, args.controller)
                out["recording"] = f"own (seed {args.seed}, deleted)"
    except RecordingError as err:
        print(f"companion_loop: {err}", file=sys.stderr)
        return 2
    out["cpu"] = cpu
    json.dump(out, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
