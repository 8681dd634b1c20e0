"""Pipeline stage 2b: guided matching, the matches a rough homography predicts.

When the ratio-tested matches give only a weak homography (a blurred, occluded or hazy
target: few inliers among many seabed matches), that homography still says roughly where
each template keypoint is in the image. ``guided_matches`` pairs every image keypoint
near a projected template keypoint (within ``radius_px``) with the template descriptor
there that it is closest to, when the Hamming distance is small (``max_distance``): no
ratio test, which rejects most true matches of a degraded image, but a tight geometric
gate instead (as ORB-SLAM's search by projection). A robust homography on these matches
then has many more inliers when the rough one was right, and none to speak of when it was
a chance fit to clutter (unrelated ORB descriptors differ in ~128 of 256 bits).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .features import FeatureMatches
from .template import PanelTemplate

FloatArray = NDArray[np.float64]

#: set bits of every byte value
_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], np.uint8)


def guided_matches(
    H: FloatArray,
    keypoints_px: FloatArray,
    descriptors: NDArray[np.uint8],
    template: PanelTemplate,
    subset: NDArray[np.int64],
    radius_px: float,
    max_distance: int,
) -> FeatureMatches:
    """Matches of image keypoints to the template keypoints ``H`` projects near them.

    Parameters
    ----------
    H : (3, 3) homography panel plane ``(y, z)`` [m] -> image pixels (a rough fit).
    keypoints_px : (K, 2) image keypoints [px].
    descriptors : (K, 32) their ORB descriptors.
    template : the target's features.
    subset : template keypoint indices to consider (the scales near the target's size).
    radius_px : an image keypoint is a candidate for a template keypoint projected at most
        this far from it [px].
    max_distance : largest Hamming distance of a kept pair [bits of 256].

    Returns
    -------
    One match per image keypoint (its closest candidate), possibly none.
    """
    empty = FeatureMatches(keypoints_px, np.zeros((0, 2)), np.zeros((0, 3)), np.zeros((0, 2)))
    if len(keypoints_px) == 0 or len(subset) == 0:
        return empty
    pts = template.points_panel_m[subset, 1:]
    proj = cv2.perspectiveTransform(pts.reshape(-1, 1, 2).astype(np.float64), H).reshape(-1, 2)
    ok = np.all(np.isfinite(proj), axis=1)
    subset, proj = subset[ok], proj[ok]
    near = cKDTree(keypoints_px).query_ball_point(proj, r=radius_px)
    counts = np.fromiter((len(n) for n in near), np.int64, len(near))
    if counts.sum() == 0:
        return empty
    t_idx = np.repeat(subset, counts)
    q_idx = np.concatenate([np.asarray(n, np.int64) for n in near if n])
    # Hamming distance of each candidate pair: bit count of the XOR of the descriptors
    d = _POPCOUNT[np.bitwise_xor(descriptors[q_idx], template.descriptors[t_idx])].sum(
        axis=1, dtype=np.int64
    )
    keep = d <= max_distance
    q_idx, t_idx, d = q_idx[keep], t_idx[keep], d[keep]
    if len(q_idx) == 0:
        return empty
    # the closest template candidate of each image keypoint
    order = np.lexsort((d, q_idx))
    q_idx, t_idx = q_idx[order], t_idx[order]
    first = np.r_[True, q_idx[1:] != q_idx[:-1]]
    q_idx, t_idx = q_idx[first], t_idx[first]
    return FeatureMatches(
        keypoints_px=keypoints_px,
        uv_px=keypoints_px[q_idx].reshape(-1, 2),
        points_panel_m=template.points_panel_m[t_idx].reshape(-1, 3),
        template_px=template.points_px[t_idx].reshape(-1, 2),
    )
