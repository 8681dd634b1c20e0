"""Benchmark of the simulated camera on ONE core: milliseconds per frame, by stage and mode.

Prints ONE JSON object. Run: ``python benchmarks/camera_render.py [--frames N]``.

Software OpenGL (llvmpipe through EGL) is limited to one thread (``LP_NUM_THREADS=1``) unless
the variable is already set, so the numbers are per core. Reported (640 x 480 by default, from
the 2 m approach point looking at the panel):

* ``frame_ms_<model>``: :meth:`sim.camera.CameraRenderer.render` for each optics model
  (``beer_lambert`` = default, ``mujoco_fog``, ``clear``), wall clock; ``..._cpu`` by process
  CPU time (less sensitive to other load on the machine).
* ``render_pass_ms``: one OpenGL colour + depth pass and read-back alone.
* ``water_model_ms``: the per-pixel attenuation / veiling-light model alone
  (:func:`sim.camera.underwater_image` from a range image); ``water_whole_image_ms``: the
  renderer's OpenCV water passes from the depth buffer on whole-image arrays (the path before
  the strips).
* ``pixel_passes_ms``: everything a frame does after the OpenGL pass (water model, noise,
  rounding, flip) as the renderer runs it (compiled kernels of :mod:`sim.pixel_kernels` on
  strips of rows); ``pixel_passes_opencv_ms``: the same image from the same buffers with the
  OpenCV passes the kernels replaced (water model on strips of rows, ``cv2.scaleAdd`` noise,
  ``cv2.convertScaleAbs``, ``cv2.flip``), measured in the same run. ``..._cpu`` by CPU time.
* ``context_ms``: creating a renderer (OpenGL context, textures).
* ``gl_pass_ms_cpu_by_pose``: the OpenGL pass by stage at three poses of a docking (``far``
  4.5 m off and 12 deg to the side, ``mid`` 1.6 m, ``docked``: the target fills the frame),
  process CPU time per frame: ``cull`` (the view test of :mod:`sim.view_culling`),
  ``scene`` (``mjv_updateScene``), ``draw`` (``mjr_render`` up to ``mjr_finish``),
  ``read`` (colour and depth read-back), and the same pass with nothing culled
  (``pass_uncull``) and with each ``sim.render.texture_filter`` (``pass_<filter>``, these
  change the image); ``culled`` is the number of geoms left out.
* ``antialias_samples``: the offscreen multisampling in use; ``--antialias N`` overrides it
  (``--antialias 4 --plane-grid 0.01`` reproduces the settings before they were configurable).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from typing import get_args

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import sim.camera as camera  # noqa: E402
from iauv_toolbox.config import Config, load_config  # noqa: E402
from iauv_toolbox.config.simulation import RenderConfig, TextureFilter  # noqa: E402
from iauv_toolbox.geometry.layout import docked_distance_m, panel_frame, pose_in_front  # noqa: E402
from iauv_toolbox.types import NedPose  # noqa: E402
from sim import Simulator  # noqa: E402
from sim.camera import CameraRenderer, _water, underwater_image  # noqa: E402


def _time(f, n: int) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    f()
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        f()
    return (time.perf_counter() - t0) / n * 1e3, (time.process_time() - c0) / n * 1e3


def _opencv_passes(r: CameraRenderer) -> np.ndarray:
    """The frame of the renderer's buffers with the OpenCV passes the compiled kernels
    replaced (the renderer's path before them): strips of rows, noise, rounding, flip."""
    h, w, pad = r.height_px, r.width_px, r._pad
    i, j = r._rng.integers(0, pad, size=2)
    noise = r._noise_up[pad - int(i) : pad - int(i) + h, j : j + w]
    img, u8 = r._img, np.empty((h, w, 3), np.uint8)
    std = float(r.optics.pixel_noise_std)
    for r0 in range(0, h, camera._STRIP_ROWS):
        r1 = min(h, r0 + camera._STRIP_ROWS)
        den = cv2.add(r._depth[r0:r1], r._zc)
        t = cv2.exp(cv2.divide(r._expo_num[r0:r1], cv2.merge([den, den, den])))
        _water(r._rgb[r0:r1], t, r._tables, out=img[r0:r1])
        cv2.scaleAdd(noise[r0:r1], std, img[r0:r1], dst=img[r0:r1])
        cv2.convertScaleAbs(img[r0:r1], dst=u8[r0:r1])
    return np.asarray(cv2.flip(u8, 0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30, help="frames per measurement")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--antialias", type=int, default=None, help="MSAA samples (default: config)")
    ap.add_argument("--plane-grid", type=float, default=None, help="plane grid [m] (config)")
    args = ap.parse_args()
    optics: dict[str, object] = {}
    if args.antialias is not None:
        optics["antialias_samples"] = args.antialias
    if args.plane_grid is not None:
        optics["plane_grid_m"] = args.plane_grid
    cfg = load_config(
        overrides={
            "vehicle": {"camera": {"width_px": args.width, "height_px": args.height}},
            "sim": {"optics": optics},
        }
    )
    p, yaw = pose_in_front(cfg.panel, cfg.mission.approach_distance_m)
    out: dict[str, object] = {
        "width_px": args.width,
        "height_px": args.height,
        "lp_num_threads": os.environ.get("LP_NUM_THREADS"),
        "antialias_samples": cfg.sim.optics.antialias_samples,
    }
    with Simulator(cfg, seed=0, camera=False) as sim:
        sim.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))
        t0 = time.perf_counter()
        r = CameraRenderer(sim.model, cfg, rng=np.random.default_rng(0))
        out["context_ms"] = (time.perf_counter() - t0) * 1e3
        for model in ("beer_lambert", "mujoco_fog", "clear"):
            r.set_optics(cfg.sim.optics.model_copy(update={"model": model}))
            wall, cpu = _time(lambda: r.render(sim.data, 0.0), args.frames)
            out[f"frame_ms_{model}"] = round(wall, 2)
            out[f"frame_ms_{model}_cpu"] = round(cpu, 2)
        r.set_optics(cfg.sim.optics)
        wall, cpu = _time(lambda: r._render_pass(sim.data, depth=True), args.frames)
        out["render_pass_ms"] = round(wall, 2)
        rng = r.render_range(sim.data)
        rgb = np.ascontiguousarray(r._rgb[::-1])
        wall, cpu = _time(lambda: underwater_image(rgb, rng, cfg.sim.optics), args.frames)
        out["water_model_ms"] = round(wall, 2)
        r._render_pass(sim.data, depth=True)
        wall, cpu = _time(r._image_from_buffers, args.frames)
        out["pixel_passes_ms"] = round(wall, 2)
        out["pixel_passes_ms_cpu"] = round(cpu, 2)
        wall, cpu = _time(lambda: _opencv_passes(r), args.frames)
        out["pixel_passes_opencv_ms"] = round(wall, 2)
        out["pixel_passes_opencv_ms_cpu"] = round(cpu, 2)
        seed = r._rng.bit_generator.state
        fast = r._image_from_buffers()
        r._rng.bit_generator.state = seed
        out["pixel_passes_identical"] = bool(np.array_equal(fast, _opencv_passes(r)))
        wall, cpu = _time(lambda: _water(r._rgb, r._transmission_up(), r._tables), args.frames)
        out["water_whole_image_ms"] = round(wall, 2)
        out["water_whole_image_ms_cpu"] = round(cpu, 2)
        r.close()
        out["gl_pass_ms_cpu_by_pose"] = _gl_pass_by_pose(sim, cfg, args.frames)
    print(json.dumps(out))


def _gl_pass_by_pose(sim: Simulator, cfg: Config, frames: int) -> dict[str, dict[str, float]]:
    """CPU ms per frame of the OpenGL pass by stage, per pose (see the module docstring)."""
    p0, R = panel_frame(cfg.panel)
    poses = {
        "far": (4.5, 0.6, 12.0),
        "mid": (1.6, -0.15, -6.0),
        "docked": (docked_distance_m(cfg.vehicle, cfg.panel) + 0.01, 0.0, 0.0),
    }
    renderers = {
        f: CameraRenderer(
            sim.model,
            cfg.model_copy(
                update={
                    "sim": cfg.sim.model_copy(update={"render": RenderConfig(texture_filter=f)})
                }
            ),
        )
        for f in get_args(TextureFilter)
    }
    r = renderers["trilinear"]
    clock = time.process_time
    res: dict[str, dict[str, float]] = {}
    m, d = sim.model, sim.data
    for name, (ahead, right, yaw_deg) in poses.items():
        pos = p0 + R @ np.array([-ahead, right, 0.0])
        sim.reset(
            NedPose.from_arrays(pos, (0.0, 0.0, math.radians(cfg.panel.pose.yaw_deg + yaw_deg)))
        )
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        t = dict.fromkeys(("cull", "scene", "draw", "read"), 0.0)
        r._render_pass(d, depth=True)
        for _ in range(frames):
            c0 = clock()
            culled = r._culled(d)
            c1 = clock()
            groups = m.geom_group
            saved = groups[culled]
            groups[culled] = camera._CULLED_GROUP
            mujoco.mjv_updateScene(
                m, d, r._option, None, r._mjcam, mujoco.mjtCatBit.mjCAT_ALL.value, r._scene
            )
            groups[culled] = saved
            c2 = clock()
            mujoco.mjr_render(r._rect, r._scene, r._con)
            mujoco.mjr_finish()
            c3 = clock()
            mujoco.mjr_readPixels(r._rgb, r._depth, r._rect, r._con)
            c4 = clock()
            for k, dt in zip(t, (c1 - c0, c2 - c1, c3 - c2, c4 - c3), strict=True):
                t[k] += dt
        row = {k: round(1e3 * v / frames, 3) for k, v in t.items()}
        row["culled"] = len(culled)
        for f, rf in renderers.items():
            _, cpu = _time(lambda rf=rf: rf._render_pass(d, depth=True), frames)
            row[f"pass_{f}"] = round(cpu, 2)
        cull = r._culled
        r._culled = lambda data: np.zeros(0, dtype=np.intp)  # type: ignore[method-assign]
        _, cpu = _time(lambda: r._render_pass(d, depth=True), frames)
        r._culled = cull  # type: ignore[method-assign]
        row["pass_uncull"] = round(cpu, 2)
        res[name] = row
    for rf in renderers.values():
        rf.close()
    return res


if __name__ == "__main__":
    main()
