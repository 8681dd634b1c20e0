"""Benchmark of the ORB panel detector against OpenCV ArUco on simulator-rendered frames.

Prints one JSON object:

* ``ms_640x480``, ``ms_1024x768``: median detector time per frame [ms] over 12 frames at
  1-4 m and relative yaw -20..20 deg, each searched in full (no tracking prior), as process
  CPU time with OpenCV on one thread (robust to other load on the machine), each frame timed
  ``--repeat`` times with the best kept (``*_max`` the slowest frame);
  ``ms_640x480_tracking`` the median over an approach from 4 m to 0.7 m at 10 Hz where each
  frame has the previous detection as its prior (how the mission runs it), the same way (per
  frame the best of ``--repeat`` approaches, then the median);
* ``wall_ms_640x480``, ``wall_ms_1024x768``, ``wall_ms_640x480_tracking``: the same as
  wall-clock time with OpenCV's default thread count (``opencv_threads``), for comparison;
  ``hamming_search`` which descriptor search ran (``numba`` or ``opencv``, see
  :mod:`iauv_toolbox.perception.hamming`);
* ``pos_err_m_at_2m``, ``yaw_err_deg_at_2m``: mean position error [m] and mean absolute yaw
  error [deg] of the panel pose in the body frame at 2 m, relative yaw -30..30 deg
  (``*_max`` the worst of them);
* ``aruco_*``: the same poses with the target texture swapped for an ArUco marker
  (DICT_4X4_50, id 0) as large as fits the target with a white quiet zone (0.675 of its
  width: 0.216 m on the default 0.32 x 0.24 m target), detected with ``cv2.aruco.ArucoDetector`` and its corners solved with IPPE + LM;
* ``*_by_range``: mean position error per distance for both.

Run: ``python benchmarks/detector.py`` (``--repeat N``, ``--quick``, ``--perception JSON`` to
override perception settings, e.g. ``'{"guided": {"enabled": false}}'``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys  # noqa: E402
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
# run from a checkout: the repository root (with the ``sim`` package) comes first
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from iauv_toolbox.config import Config, load_config  # noqa: E402
from iauv_toolbox.geometry.layout import panel_frame  # noqa: E402
from iauv_toolbox.geometry.rotations import relative_pose, wrap_angle  # noqa: E402
from iauv_toolbox.interfaces.measurements import CameraFrame  # noqa: E402
from iauv_toolbox.perception import PanelDetector, hamming  # noqa: E402
from iauv_toolbox.perception import pose as pz  # noqa: E402
from iauv_toolbox.types import NedPose  # noqa: E402

#: ArUco marker as drawn in the 800 x 600 texture [px]; 540 px of 800 = 0.675 of the target width
TEXTURE_PX = (800, 600)
MARKER_PX = 540


def _poses(cfg: Config, distances: list[float], bearings_deg: list[float]) -> list[NedPose]:
    p0, R = panel_frame(cfg.panel)
    yaw0 = math.radians(cfg.panel.pose.yaw_deg)
    out = []
    for d in distances:
        for b in bearings_deg:
            br = math.radians(b)
            pos = p0 + R @ np.array([-d * math.cos(br), -d * math.sin(br), 0.0])
            out.append(NedPose.from_arrays(pos, (0.0, 0.0, yaw0 + br)))
    return out


def _render(cfg: Config, poses: list[NedPose]) -> list[tuple[CameraFrame, Any, Any]]:
    from sim import Simulator

    sim = Simulator(cfg, seed=0, camera=True)
    out = []
    for pose in poses:
        sim.reset(pose)
        fr = sim.render_camera()
        s, tp = sim.true_state().pose, sim.true_panel_pose()
        p, rpy = relative_pose(s.position, s.rpy, tp.position, tp.rpy)
        out.append((fr, p, rpy))
    sim.close()
    return out


def _time_ms(fn: Any, repeat: int, clock: Any = time.perf_counter) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return 1000.0 * best


def _aruco_texture(path: Path) -> float:
    """Write the marker texture; returns the marker side as a fraction of the target width."""
    marker = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 0, MARKER_PX
    )
    w, h = TEXTURE_PX
    img = np.full((h, w), 255, np.uint8)
    y0, x0 = (h - MARKER_PX) // 2, (w - MARKER_PX) // 2
    img[y0 : y0 + MARKER_PX, x0 : x0 + MARKER_PX] = marker
    cv2.imwrite(str(path), img)
    return MARKER_PX / w


class ArucoBaseline:
    """ArUco marker centred on the target: corners -> IPPE + LM -> body-frame pose."""

    def __init__(self, side_m: float) -> None:
        self.det = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
            cv2.aruco.DetectorParameters(),
        )
        s = side_m / 2.0
        # ArUco corner order: top-left, top-right, bottom-right, bottom-left (panel y right, z down)
        self.obj = np.array([[0, -s, -s], [0, s, -s], [0, s, s], [0, -s, s]], np.float64)

    def detect(self, frame: CameraFrame) -> tuple[np.ndarray, np.ndarray] | None:
        gray = cv2.cvtColor(frame.image, cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self.det.detectMarkers(gray)
        if ids is None or 0 not in ids.ravel():
            return None
        c = corners[list(ids.ravel()).index(0)].reshape(4, 2).astype(np.float64)
        rvec, tvec = pz.solve_planar_pnp(self.obj, c, frame.K)
        return pz.panel_in_body(rvec, tvec, frame.R_body_camera, frame.t_body_camera_m)


def _errors(est: tuple[np.ndarray, np.ndarray] | None, p: Any, rpy: Any) -> tuple[float, float]:
    if est is None:
        return math.nan, math.nan
    pe = float(np.linalg.norm(est[0] - p))
    ye = abs(math.degrees(float(wrap_angle(est[1][2] - rpy[2]))))
    return pe, ye


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="timings per frame (best kept)")
    ap.add_argument("--quick", action="store_true", help="fewer poses")
    ap.add_argument(
        "--perception", default="", help="JSON overrides of the perception configuration"
    )
    args = ap.parse_args()

    ov: dict[str, Any] = {"perception": json.loads(args.perception)} if args.perception else {}
    cfg = load_config(overrides=ov or None)
    timing_poses = _poses(cfg, [1.0, 2.0, 3.0, 4.0], [-20.0, 0.0, 20.0])
    acc_poses = _poses(cfg, [2.0], [-30.0, -15.0, 0.0, 15.0, 30.0])
    range_poses = _poses(cfg, [1.0, 3.0, 4.0], [-15.0, 0.0, 15.0])
    if args.quick:
        timing_poses = timing_poses[::3]

    det = PanelDetector.from_config(cfg)
    out: dict[str, Any] = {
        "perception_overrides": ov.get("perception", {}),
        "opencv": cv2.__version__,
        "opencv_threads": cv2.getNumThreads(),
        "hamming_search": "numba" if hamming.load() is hamming.knn2_compiled else "opencv",
    }

    # ORB detector: timing at both resolutions, accuracy at 640 x 480
    for w, h in ((640, 480), (1024, 768)):
        c = (
            cfg
            if w == 640
            else load_config(
                overrides={**ov, "vehicle": {"camera": {"width_px": w, "height_px": h}}}
            )
        )
        frames = _render(c, timing_poses)
        cold = [lambda f=f: det.detect_in_camera(f[0].image, f[0].K) for f in frames]
        wall = [_time_ms(fn, args.repeat) for fn in cold]
        out[f"wall_ms_{w}x{h}"] = float(np.median(wall))
        out[f"wall_ms_{w}x{h}_max"] = float(np.max(wall))
        threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        cpu = [_time_ms(fn, args.repeat, time.process_time) for fn in cold]
        cv2.setNumThreads(threads)
        out[f"ms_{w}x{h}"] = float(np.median(cpu))
        out[f"ms_{w}x{h}_max"] = float(np.max(cpu))
        out[f"detected_{w}x{h}"] = int(sum(fn() is not None for fn in cold))
        out[f"frames_{w}x{h}"] = len(frames)

    # the mission's way: an approach at 10 Hz, each frame with the previous detection as prior
    approach = _render(cfg, _poses(cfg, [float(d) for d in np.arange(4.0, 0.69, -0.1)], [10.0]))
    seq = [dataclasses.replace(f[0], stamp_s=0.1 * i) for i, f in enumerate(approach)]

    def run_approach(clock: Any) -> tuple[list[float], int]:
        det.reset_tracking()
        ms, n = [], 0
        for f in seq:
            t0 = clock()
            n += det.detect(f) is not None
            ms.append(1000.0 * (clock() - t0))
        det.reset_tracking()
        return ms, n

    ms_track, n_track = run_approach(time.perf_counter)
    out["wall_ms_640x480_tracking"] = float(np.median(ms_track))
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    runs = [run_approach(time.process_time)[0] for _ in range(args.repeat)]
    cv2.setNumThreads(threads)
    out["ms_640x480_tracking"] = float(np.median(np.min(np.array(runs), axis=0)))
    out["detected_tracking"] = int(n_track)
    out["frames_tracking"] = len(seq)

    def accuracy(prefix: str, estimate: Any, c: Config) -> None:
        frames = _render(c, acc_poses)
        errs = np.array([_errors(estimate(f[0]), f[1], f[2]) for f in frames])
        out[f"{prefix}pos_err_m_at_2m"] = float(np.nanmean(errs[:, 0]))
        out[f"{prefix}pos_err_m_at_2m_max"] = float(np.nanmax(errs[:, 0]))
        out[f"{prefix}yaw_err_deg_at_2m"] = float(np.nanmean(errs[:, 1]))
        out[f"{prefix}yaw_err_deg_at_2m_max"] = float(np.nanmax(errs[:, 1]))
        out[f"{prefix}detected_at_2m"] = int(np.sum(np.isfinite(errs[:, 0])))
        by_range: dict[str, float | None] = {}
        frames = _render(c, range_poses)
        for d in (1.0, 3.0, 4.0):
            sel = [f for f, pose in zip(frames, range_poses, strict=True) if _dist(cfg, pose) == d]
            e = [_errors(estimate(f[0]), f[1], f[2])[0] for f in sel]
            by_range[f"{d:g}m"] = float(np.nanmean(e)) if np.any(np.isfinite(e)) else None
        out[f"{prefix}pos_err_m_by_range"] = by_range

    def orb_estimate(f: CameraFrame) -> tuple[np.ndarray, np.ndarray] | None:
        det.reset_tracking()
        d = det.detect(f)
        return None if d is None else (d.position_body_m, d.rpy_body_rad)

    accuracy("", orb_estimate, cfg)

    # ArUco baseline on the same poses, the target texture swapped for the marker
    with tempfile.TemporaryDirectory() as tmp:
        tex = Path(tmp) / "aruco_target.png"
        frac = _aruco_texture(tex)
        side = frac * cfg.panel.target.width_m
        c = load_config(overrides={"panel": {"target": {"template_file": str(tex)}}})
        aru = ArucoBaseline(side)
        frames = _render(c, timing_poses)
        ms = [_time_ms(lambda f=f: aru.detect(f[0]), args.repeat) for f in frames]
        out["aruco_ms_640x480"] = float(np.median(ms))
        out["aruco_detected_640x480"] = int(sum(aru.detect(f[0]) is not None for f in frames))
        out["aruco_marker_side_m"] = side
        accuracy("aruco_", aru.detect, c)

    try:
        out["load_avg_1min"] = os.getloadavg()[0]
    except OSError:
        pass
    print(json.dumps(out))


def _dist(cfg: Config, pose: NedPose) -> float:
    p0, _ = panel_frame(cfg.panel)
    return round(float(np.linalg.norm(pose.position[:2] - p0[:2])), 6)


if __name__ == "__main__":
    main()
