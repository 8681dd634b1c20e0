"""Regenerate the panel's texture-rich target image (iauv_toolbox/data/panel_target.png).

A seeded collage of filled polygons, circles, bars and text at several scales: many corners at
every scale, so ORB finds keypoints from 4 m away down to a partial view at 0.5 m.
Run: python tools/make_target.py
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def make_target(width_px: int = 800, height_px: int = 600, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.full((height_px, width_px, 3), 235, np.uint8)
    # large blocks (visible from far)
    for _ in range(28):
        c = tuple(int(v) for v in rng.integers(0, 200, 3))
        x, y = rng.integers(0, width_px), rng.integers(0, height_px)
        w, h = rng.integers(40, 200), rng.integers(40, 160)
        pts = np.array([[x, y], [x + w, y + rng.integers(-30, 30)], [x + w, y + h], [x, y + h]])
        cv2.fillPoly(img, [pts.astype(np.int32)], c)
    # medium shapes
    for _ in range(60):
        c = tuple(int(v) for v in rng.integers(0, 255, 3))
        cv2.circle(
            img,
            (int(rng.integers(0, width_px)), int(rng.integers(0, height_px))),
            int(rng.integers(8, 40)),
            c,
            -1,
        )
    for _ in range(60):
        c = tuple(int(v) for v in rng.integers(0, 255, 3))
        p1 = (int(rng.integers(0, width_px)), int(rng.integers(0, height_px)))
        p2 = (p1[0] + int(rng.integers(-120, 120)), p1[1] + int(rng.integers(-120, 120)))
        cv2.line(img, p1, p2, c, int(rng.integers(3, 12)))
    # small detail (close range)
    words = ["GIRONA", "I-AUV", "TRITON", "PANEL", "DOCK", "CIRS", "VALVE", "HOTSTAB", "500"]
    for _ in range(45):
        c = tuple(int(v) for v in rng.integers(0, 160, 3))
        cv2.putText(
            img,
            str(rng.choice(words)),
            (int(rng.integers(0, width_px - 60)), int(rng.integers(20, height_px))),
            cv2.FONT_HERSHEY_SIMPLEX,
            float(rng.uniform(0.5, 1.6)),
            c,
            int(rng.integers(1, 4)),
        )
    # a thick dark border so the edge of the target is well defined
    cv2.rectangle(img, (0, 0), (width_px - 1, height_px - 1), (20, 20, 20), 12)
    return img


if __name__ == "__main__":
    out = Path(__file__).resolve().parents[1] / "iauv_toolbox" / "data" / "panel_target.png"
    cv2.imwrite(str(out), make_target())
    print(out)
