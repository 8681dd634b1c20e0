"""What the detector did with the last image: keypoints, matches, inliers, the projected
target and the reason a candidate was rejected, and a drawing of it."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass
class DetectionDebug:
    """What happened in the last call, for drawing and diagnosis (pixels in the image)."""

    n_keypoints: int = 0
    image_keypoints_px: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    matched_image_px: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    matched_template_px: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    inlier_mask: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))
    quad_px: FloatArray | None = None
    correlation: float = float("nan")
    reason: str | None = None
    """Why the candidate was rejected; ``None`` when a panel was detected."""

    @property
    def n_matches(self) -> int:
        return int(self.matched_image_px.shape[0])

    @property
    def n_inliers(self) -> int:
        return int(self.inlier_mask.sum())


def draw_debug(image: NDArray[np.uint8], dbg: DetectionDebug) -> NDArray[np.uint8]:
    """RGB copy of ``image`` with keypoints (grey), inliers (green), outliers (red) and the
    projected target outline (yellow) of the last detection attempt."""
    out = np.array(image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2RGB), np.uint8)
    for u, v in dbg.image_keypoints_px:
        cv2.circle(out, (round(u), round(v)), 1, (160, 160, 160), -1)
    for (u, v), ok in zip(dbg.matched_image_px, dbg.inlier_mask, strict=False):
        cv2.circle(out, (round(u), round(v)), 3, (0, 255, 0) if ok else (255, 0, 0), 1)
    if dbg.quad_px is not None and np.all(np.isfinite(dbg.quad_px)):
        cv2.polylines(out, [np.round(dbg.quad_px).astype(np.int32)], True, (255, 255, 0), 2)
    return out
