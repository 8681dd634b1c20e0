"""Robustness of the ORB panel detector on synthetic underwater scenes with a known truth.

Scenes come from :mod:`iauv_toolbox.perception.scenes`: the target at a random pose over a
textured seabed under each named condition (a quarter hidden by an arm, motion blur 5-9 px,
turbid water, 25-40 deg oblique, uneven lighting, and combinations), at 1-3 m and at 3-5 m
(camera to target centre), plus negative scenes (seabed and other printed pictures, no target).
Each scene is searched in full (no tracking prior). Seeds are ``range(N)`` per condition.

Prints one JSON object: per condition and range band the detection rate, the position error
as a percentage of the range (mean, max), the orientation error [deg] (mean, max) and the
fraction of frames found within 2 % of the range; for the negatives the false-positive rate.

``every_frame_within_2pct_1_3m`` answers the issue's "every frame within 3 m" per condition
(all 1-3 m frames found within 2 % of the range); ``recovered`` counts the frames found only by
the second looks after a weak first match (blurred template views, guided matching).

Run: ``python benchmarks/detector_robustness.py`` (``--scenes N``, ``--negatives N``,
``--seed S``, ``--perception JSON`` to override perception settings, e.g.
``'{"blur_views": {"enabled": false}, "guided": {"enabled": false}}'`` for the detector
without its second looks).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from iauv_toolbox.config import load_config  # noqa: E402
from iauv_toolbox.geometry.camera import camera_matrix  # noqa: E402
from iauv_toolbox.perception import PanelDetector  # noqa: E402
from iauv_toolbox.perception.scenes import (  # noqa: E402
    CONDITION_NAMES,
    draw_conditions,
    negative_scene,
    pose_errors,
    target_scene,
)
from iauv_toolbox.perception.template import read_image, resolve_template_path  # noqa: E402

BANDS = {"1-3m": (1.0, 3.0), "3-5m": (3.0, 5.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=16, help="scenes per condition and band")
    ap.add_argument("--negatives", type=int, default=60, help="negative scenes")
    ap.add_argument("--seed", type=int, default=0, help="base seed")
    ap.add_argument(
        "--perception", default="", help="JSON overrides of the perception configuration"
    )
    args = ap.parse_args()
    cv2.setNumThreads(1)

    overrides = json.loads(args.perception) if args.perception else {}
    cfg = load_config(overrides={"perception": overrides} if overrides else None)
    cam, tgt = cfg.vehicle.camera, cfg.panel.target
    size = (cam.width_px, cam.height_px)
    K = camera_matrix(cam.hfov_deg, *size)
    tpl = read_image(resolve_template_path(tgt.template_file), cfg.perception.max_image_pixels)
    det = PanelDetector.from_config(cfg)
    out: dict[str, Any] = {
        "opencv": cv2.__version__,
        "seed": args.seed,
        "perception_overrides": overrides,
        "conditions": {},
    }
    t_cpu = 0.0
    n_det_calls = 0
    for ci, name in enumerate(CONDITION_NAMES):
        res: dict[str, Any] = {}
        for bi, (band, (lo, hi)) in enumerate(BANDS.items()):
            found, rel, ang = 0, [], []
            for i in range(args.scenes):
                rng = np.random.default_rng([args.seed, ci, bi, i])
                cond = draw_conditions(name, float(rng.uniform(lo, hi)), rng)
                sc = target_scene(tpl, tgt.width_m, tgt.height_m, K, size, cond, rng)
                t0 = time.process_time()
                r = det.detect_in_camera(sc.image, K)
                t_cpu += time.process_time() - t0
                n_det_calls += 1
                if r is None:
                    continue
                found += 1
                e, a = pose_errors(r.rvec, r.tvec, sc)
                rel.append(e)
                ang.append(a)
            n = args.scenes
            res[band] = {
                "detection_rate": found / n,
                "within_2pct_rate": sum(e <= 0.02 for e in rel) / n,
                "pos_err_pct_mean": 100 * float(np.mean(rel)) if rel else None,
                "pos_err_pct_max": 100 * float(np.max(rel)) if rel else None,
                "ang_err_deg_mean": float(np.mean(ang)) if ang else None,
                "ang_err_deg_max": float(np.max(ang)) if ang else None,
                "frames": n,
            }
        out["conditions"][name] = res
    out["every_frame_within_2pct_1_3m"] = {
        name: r["1-3m"]["within_2pct_rate"] == 1.0 for name, r in out["conditions"].items()
    }
    out["recovered"] = {
        "blur_views": det.blur_view_detections,
        "guided": det.guided_detections,
    }
    fp = 0
    for i in range(args.negatives):
        rng = np.random.default_rng([args.seed, 1000, i])
        name = CONDITION_NAMES[i % len(CONDITION_NAMES)].replace("occlusion", "clean")
        cond = draw_conditions(name, 2.0, rng)
        sc = negative_scene(K, size, rng, cond)
        t0 = time.process_time()
        fp += det.detect_in_camera(sc.image, K) is not None
        t_cpu += time.process_time() - t0
        n_det_calls += 1
    out["negatives"] = {
        "frames": args.negatives,
        "false_positives": fp,
        "false_positive_rate": fp / max(1, args.negatives),
    }
    out["cpu_ms_per_frame_mean"] = 1000 * t_cpu / max(1, n_det_calls)
    try:
        out["load_avg_1min"] = os.getloadavg()[0]
    except OSError:
        pass
    print(json.dumps(out))


if __name__ == "__main__":
    main()
