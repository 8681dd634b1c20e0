"""Linear motion blur: the kernel a camera moving during the exposure convolves the image with.

Used to degrade synthetic scenes (:mod:`.scenes`) and to make motion-blurred views of the
template (:func:`.template.with_blurred_views`), so that a blurred image has template features
that look like its own.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray


def motion_blur_kernel(length_px: float, angle_rad: float) -> NDArray[np.float32]:
    """Normalised linear motion-blur kernel ``length_px`` long in direction ``angle_rad``."""
    n = max(1, int(math.ceil(length_px)))
    n += 1 - n % 2  # odd size, centred
    k = np.zeros((n, n), np.float32)
    c = (n - 1) / 2.0
    d = 0.5 * (length_px - 1.0)
    p0 = (c - d * math.cos(angle_rad), c - d * math.sin(angle_rad))
    p1 = (c + d * math.cos(angle_rad), c + d * math.sin(angle_rad))
    sh = 8  # sub-pixel line drawing
    cv2.line(
        k,
        (round(p0[0] * 2**sh), round(p0[1] * 2**sh)),
        (round(p1[0] * 2**sh), round(p1[1] * 2**sh)),
        1.0,
        1,
        cv2.LINE_AA,
        sh,
    )
    s = float(k.sum())
    if s <= 0:
        k[int(c), int(c)] = 1.0
        s = 1.0
    return k / s
