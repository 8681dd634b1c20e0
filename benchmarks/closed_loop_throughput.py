"""Benchmark of the closed loop with rendering and detection: real-time factor per core.

Prints ONE JSON object. Run (one core, as a campaign worker runs)::

    taskset -c 0 python benchmarks/closed_loop_throughput.py [--trials N] [--controllers pid,mpc]

Each controller back end runs ``--trials`` whole simulated docking trials
(:func:`sim.trial.run_trial`, seeds ``--seed``, ``--seed + 1``, ...; camera at its configured
rate and resolution, ORB detector, EKF-SLAM, mission, controller), one after the other in this
process with one thread per library (``iauv_toolbox.runtime.campaign.WORKER_THREAD_ENV``).

* ``<controller>.realtime_factor``: simulated seconds per wall second over the trials
  (sum of ``sim_time_s`` / sum of ``wall_time_s``, as ``iauv campaign`` records it).
  ``realtime_factor_cpu_time`` divides by this process's CPU time instead (less sensitive to
  other load on the machine).
* ``<controller>.parts_s``: wall time by part, each part's own time (a part called inside
  another is not counted twice): ``physics`` (stepping and the force update),
  ``sensors`` (sensor models and measurement delivery), ``contacts`` (the contact monitor),
  ``rendering`` (the camera), ``detector``, ``ekf``, ``controller`` (incl. guidance and
  allocation), ``mission`` and ``other`` (the rest: runtime loop, recorder, fault wrappers,
  trial set-up and evaluation). The timers themselves add about a microsecond per call.
* ``<controller>.parts_cpu_s``: the same by this process's CPU time (``time.process_time``:
  less sensitive to other load on the machine), ``ms_per_frame_cpu`` of rendering and the
  detector per camera frame, and of the rendering's OpenGL pass alone (``rendering_gl_pass``:
  scene update, draw, colour and depth read-back; the rest of ``rendering`` is the per-pixel
  passes and the frame).
* ``load_average_1min``: the machine's load when the run ended (other processes share it).
* ``texture_filter``: ``sim.render.texture_filter`` of the trials (``--texture-filter``
  overrides it; other than ``trilinear`` the images, and so the trials, change).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time
from collections.abc import Callable
from typing import Any

from iauv_toolbox.runtime.campaign import WORKER_THREAD_ENV

for _k, _v in WORKER_THREAD_ENV.items():
    os.environ.setdefault(_k, _v)
os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402

cv2.setNumThreads(1)

from iauv_toolbox.config import load_config  # noqa: E402
from iauv_toolbox.runtime.loop import MissionRunner  # noqa: E402

PARTS = (
    "physics",
    "sensors",
    "contacts",
    "rendering",
    "detector",
    "ekf",
    "controller",
    "mission",
)


class PartTimer:
    """Exclusive wall and CPU time per part: time spent in a nested part is taken off its
    caller's."""

    def __init__(self) -> None:
        self.parts: dict[str, float] = dict.fromkeys(PARTS, 0.0)
        self.parts_cpu: dict[str, float] = dict.fromkeys(PARTS, 0.0)
        self._stack: list[list[float]] = []  # [start, cpu start, nested wall, nested cpu]
        self.within: dict[str, float] = {}
        """CPU time of functions within a part (see :meth:`wrap_within`) [s]."""

    def wrap(self, part: str, f: Callable[..., Any]) -> Callable[..., Any]:
        """``f`` with its own time added to ``part``."""
        stack, parts, parts_cpu = self._stack, self.parts, self.parts_cpu
        clock, cpu = time.perf_counter, time.process_time

        @functools.wraps(f)
        def timed(*args: Any, **kwargs: Any) -> Any:
            frame = [clock(), cpu(), 0.0, 0.0]
            stack.append(frame)
            try:
                return f(*args, **kwargs)
            finally:
                stack.pop()
                dt, dc = clock() - frame[0], cpu() - frame[1]
                parts[part] += dt - frame[2]
                parts_cpu[part] += dc - frame[3]
                if stack:
                    stack[-1][2] += dt
                    stack[-1][3] += dc

        return timed

    def wrap_within(self, name: str, f: Callable[..., Any]) -> Callable[..., Any]:
        """``f`` with its CPU time also added to ``within[name]`` (a share of the part it runs
        in, not a part of its own: the parts' accounting is unchanged)."""
        within, cpu = self.within, time.process_time
        within.setdefault(name, 0.0)

        @functools.wraps(f)
        def timed(*args: Any, **kwargs: Any) -> Any:
            c0 = cpu()
            try:
                return f(*args, **kwargs)
            finally:
                within[name] += cpu() - c0

        return timed

    def patch_class(self, part: str, cls: type, names: tuple[str, ...]) -> None:
        """Time the methods ``names`` of ``cls`` (all instances) as ``part``."""
        for n in names:
            if n in vars(cls):
                setattr(cls, n, self.wrap(part, vars(cls)[n]))

    def patch_object(self, part: str, obj: object, names: tuple[str, ...]) -> None:
        """Time the methods ``names`` of the instance ``obj`` as ``part``."""
        for n in names:
            f = getattr(obj, n, None)
            if callable(f):
                setattr(obj, n, self.wrap(part, f))


def instrument(timer: PartTimer) -> None:
    """Put the timers on the simulator's classes and on every runner's on-board stack."""
    import sim.camera
    import sim.contacts
    import sim.sensors
    import sim.simulator

    timer.patch_class("physics", sim.simulator.Simulator, ("advance",))
    timer.patch_class("sensors", sim.sensors.SensorSuite, ("poll",))
    timer.patch_class("contacts", sim.contacts.ContactMonitor, ("update", "report"))
    timer.patch_class("rendering", sim.camera.CameraRenderer, ("render",))
    cr = sim.camera.CameraRenderer
    cr._render_pass = timer.wrap_within("rendering_gl_pass", cr._render_pass)  # type: ignore[method-assign]
    try:  # the simulator's own modules, once the simulator is split into them
        import sim.sensor_delivery

        timer.patch_class(
            "sensors", sim.sensor_delivery.SensorDelivery, ("on_tick", "deliver", "push")
        )
    except ImportError:
        pass
    init = MissionRunner.__init__

    @functools.wraps(init)
    def init_timed(self: MissionRunner, *args: Any, **kwargs: Any) -> None:
        init(self, *args, **kwargs)
        timer.patch_object("detector", self.detector, ("detect",))
        timer.patch_object(
            "ekf",
            self.estimator,
            ("process", "process_detection", "vehicle_state", "landmark", "ahrs_stale"),
        )
        timer.patch_object("controller", self.controller, ("step", "reset"))
        timer.patch_object("controller", self.allocator, ("allocate",))
        self.los = timer.wrap("controller", self.los)  # type: ignore[assignment]
        timer.patch_object("mission", self.mission, ("step",))

    MissionRunner.__init__ = init_timed  # type: ignore[method-assign]


def run_controller(
    controller: str, trials: int, seed: int, timer: PartTimer, texture_filter: str | None = None
) -> dict[str, Any]:
    """Run the trials with one controller back end; returns its JSON entry."""
    from sim.trial import TrialOptions, run_trial

    overrides: dict[str, Any] = {"control": {"backend": controller}}
    if texture_filter is not None:
        overrides["sim"] = {"render": {"texture_filter": texture_filter}}
    cfg = load_config(overrides=overrides)
    for k in timer.parts:
        timer.parts[k] = timer.parts_cpu[k] = 0.0
    for k in timer.within:
        timer.within[k] = 0.0
    rows = []
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(trials):
        rep = run_trial(cfg, TrialOptions(seed=seed + i, perturbation=bool(i % 2)))
        rows.append(rep)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim_s = sum(float(r["end_s"]) for r in rows)
    trial_wall = sum(float(r["wall_time_s"]) for r in rows)
    frames = sum(int(r.get("frames") or 0) for r in rows)
    parts = {k: round(v, 2) for k, v in timer.parts.items()}
    parts["other"] = round(wall - sum(timer.parts.values()), 2)
    parts_cpu = {k: round(v, 2) for k, v in timer.parts_cpu.items()}
    parts_cpu["other"] = round(cpu - sum(timer.parts_cpu.values()), 2)
    return {
        "realtime_factor": round(sim_s / trial_wall, 2),
        "realtime_factor_cpu_time": round(sim_s / cpu, 2),
        "sim_time_s": round(sim_s, 1),
        "wall_time_s": round(wall, 1),
        "outcomes": [r["outcome"] for r in rows],
        "frames": frames,
        "parts_s": parts,
        "parts_fraction": {k: round(v / wall, 3) for k, v in parts.items()},
        "cpu_time_s": round(cpu, 1),
        "parts_cpu_s": parts_cpu,
        "ms_per_frame_cpu": {
            **{k: round(1e3 * parts_cpu[k] / max(frames, 1), 2) for k in ("rendering", "detector")},
            **{k: round(1e3 * v / max(frames, 1), 2) for k, v in timer.within.items()},
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=1, help="trials per controller back end")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first trial")
    ap.add_argument("--controllers", default="pid,mpc", help="comma-separated back ends")
    ap.add_argument(
        "--texture-filter",
        default=None,
        help="sim.render.texture_filter for the trials (default: the configuration's)",
    )
    args = ap.parse_args()
    timer = PartTimer()
    instrument(timer)
    out: dict[str, Any] = {}
    for c in args.controllers.split(","):
        out[c] = run_controller(c, args.trials, args.seed, timer, args.texture_filter)
    cfg = load_config()
    out["texture_filter"] = args.texture_filter or cfg.sim.render.texture_filter
    cam = cfg.vehicle.camera
    out["camera"] = {"width_px": cam.width_px, "height_px": cam.height_px, "rate_hz": cam.rate_hz}
    out["affinity_cores"] = len(os.sched_getaffinity(0))
    out["load_average_1min"] = round(os.getloadavg()[0], 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
