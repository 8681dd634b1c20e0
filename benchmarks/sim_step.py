"""Benchmark of the MuJoCo simulator: physics rate, real-time factor, Python overhead, rendering.

Prints ONE JSON object. Run: ``python benchmarks/sim_step.py [--seconds S]``.

* ``physics_steps_per_s``: physics steps (``sim.physics_step_s``) per wall second through
  ``Simulator.advance`` in open water (hydrodynamics, sensors, contact monitor; no camera).
* ``realtime_factor_no_camera``: simulated / wall time for the same run, advanced in 0.1 s
  control periods (the runtime loop's pattern); ``..._cpu_time`` divides by this process's CPU
  time instead (less sensitive to other load on the machine). ``realtime_factor_near_panel``: the same at
  the 0.7 m pre-docking point with the perturbation jet on, where collision detection runs.
* ``realtime_factor_with_camera`` (and ``..._cpu_time``): the same at the 2 m approach point
  with the camera rendering at its configured rate and resolution (the simulator's whole share
  of a closed-loop run: the detector and the rest of the on-board stack not included), for
  ``min(--seconds, 10)`` simulated seconds.
* ``python_us_per_tick``: Python time per hydro tick (forces, sensors, contacts), and
  ``mujoco_us_per_step``: ``mj_step`` alone, both in open water.
* ``render_ms_640x480`` / ``render_ms_1024x768``: one camera frame (``Simulator.render_camera``).
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")  # per core: one rasterizer thread

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from iauv_toolbox.config import load_config  # noqa: E402
from iauv_toolbox.geometry.layout import pose_in_front  # noqa: E402
from iauv_toolbox.interfaces.measurements import ThrusterCommand  # noqa: E402
from iauv_toolbox.types import NedPose  # noqa: E402
from sim import Simulator  # noqa: E402


def _rtf(sim: Simulator, seconds: float) -> tuple[float, float, float]:
    """(real-time factor by wall clock, wall time [s], real-time factor by process CPU time)."""
    sim.command(ThrusterCommand(0.0, np.array([0.1, 0.1, 0.05, 0.05, 0.0])))
    n = int(round(seconds / 0.1))
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(1, n + 1):
        sim.advance(0.1 * k)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return seconds / wall, wall, seconds / cpu


def _render_ms(width: int, height: int, frames: int) -> float:
    cfg = load_config(overrides={"vehicle": {"camera": {"width_px": width, "height_px": height}}})
    p, yaw = pose_in_front(cfg.panel, cfg.mission.approach_distance_m)
    with Simulator(cfg, seed=0, camera=False) as sim:
        sim.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))
        sim.render_camera()  # context creation and first upload
        t0 = time.perf_counter()
        for _ in range(frames):
            sim.render_camera()
        return (time.perf_counter() - t0) / frames * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--frames", type=int, default=20, help="frames per rendering measurement")
    args = ap.parse_args()

    cfg = load_config()
    sim = Simulator(cfg, seed=0, camera=False, perturbation=False)
    sim.reset(NedPose(4.0, 4.0, 2.5))
    rtf, wall, rtf_cpu = _rtf(sim, args.seconds)
    steps = args.seconds / cfg.sim.physics_step_s

    # the pieces, in open water
    sim.reset(NedPose(4.0, 4.0, 2.5))
    sim.advance(1.0)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        sim._update_forces()
        sim._on_tick()
    py_us = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    mujoco.mj_step(sim.model, sim.data, 5000)
    mj_us = (time.perf_counter() - t0) / 5000 * 1e6

    near = Simulator(cfg, seed=0, camera=False, perturbation=True)
    p, yaw = pose_in_front(cfg.panel, cfg.mission.predock_distance_m)
    near.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))
    rtf_near, _, _ = _rtf(near, min(args.seconds, 20.0))

    cam = Simulator(cfg, seed=0, camera=True, perturbation=False)
    p, yaw = pose_in_front(cfg.panel, cfg.mission.approach_distance_m)
    cam.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))
    rtf_cam, _, rtf_cam_cpu = _rtf(cam, min(args.seconds, 10.0))
    cam.close()

    out = {
        "physics_step_s": cfg.sim.physics_step_s,
        "hydro_substeps": cfg.sim.hydro_substeps,
        "physics_steps_per_s": round(steps / wall),
        "realtime_factor_no_camera": round(rtf, 1),
        "realtime_factor_no_camera_cpu_time": round(rtf_cpu, 1),
        "realtime_factor_near_panel": round(rtf_near, 1),
        "realtime_factor_with_camera": round(rtf_cam, 2),
        "realtime_factor_with_camera_cpu_time": round(rtf_cam_cpu, 2),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "python_us_per_tick": round(py_us, 1),
        "mujoco_us_per_step": round(mj_us, 2),
        "render_ms_640x480": round(_render_ms(640, 480, args.frames), 1),
        "render_ms_1024x768": round(_render_ms(1024, 768, args.frames), 1),
        "n_geoms": int(sim.model.ngeom),
        "mujoco_version": mujoco.__version__,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
