"""Pipeline stage 3-4: robust homography panel plane -> image, and its degeneracy checks.

``fit_homography`` runs RANSAC (or a USAC variant) on the matches; ``degeneracy_reason`` says
why a homography cannot be a view of the target (singular, ill-conditioned, corners on both
sides of the camera, a folded or mirrored quad, too small, inliers on too small a part of the
target), or ``None`` when it can.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from ..config.perception import MatchingConfig, PlausibilityConfig
from . import pose as pz
from .template import PanelTemplate

FloatArray = NDArray[np.float64]

#: config name -> OpenCV robust estimator flag
ROBUST_METHODS = {
    "ransac": cv2.RANSAC,
    "usac_magsac": cv2.USAC_MAGSAC,
    "usac_fast": cv2.USAC_FAST,
    "usac_default": cv2.USAC_DEFAULT,
}


def fit_homography(
    points_panel_m: FloatArray, uv_px: FloatArray, cfg: MatchingConfig
) -> tuple[FloatArray, NDArray[np.bool_]] | None:
    """Robust homography from panel-plane ``(y, z)`` [m] to image pixels.

    Parameters
    ----------
    points_panel_m : (N, 3) matched template points, panel frame [m] (x = 0).
    uv_px : (N, 2) their image positions [px].
    cfg : estimator, threshold, iterations, confidence and RNG seed.

    Returns
    -------
    ``(H (3, 3), inlier mask (N,))`` or ``None`` when no homography was found.
    """
    if cfg.ransac_seed >= 0:
        cv2.setRNGSeed(cfg.ransac_seed)  # the same image gives the same answer
    H, mask = cv2.findHomography(
        points_panel_m[:, 1:],
        uv_px,
        ROBUST_METHODS[cfg.robust_method],
        cfg.ransac_threshold_px,
        maxIters=cfg.ransac_max_iters,
        confidence=cfg.ransac_confidence,
    )
    if H is None or mask is None:
        return None
    return np.asarray(H, np.float64), mask.ravel().astype(bool)


def enough_inliers(n_inliers: int, n_matches: int, cfg: MatchingConfig) -> bool:
    """At least ``min_inliers`` inliers and ``min_inlier_ratio`` of the matches."""
    return n_inliers >= cfg.min_inliers and n_inliers >= cfg.min_inlier_ratio * n_matches


def target_quad_px(H: FloatArray, template: PanelTemplate) -> FloatArray:
    """(4, 2) image pixels of the target corners under homography ``H``."""
    corners = template.corners_panel_m()[:, 1:]
    return np.asarray(
        cv2.perspectiveTransform(corners.reshape(-1, 1, 2), H).reshape(-1, 2), dtype=np.float64
    )


def corners_in_front(H: FloatArray, template: PanelTemplate) -> bool:
    """All target corners have the same sign of projective depth under ``H``."""
    corners = template.corners_panel_m()[:, 1:]
    w_h = (H @ np.column_stack([corners, np.ones(4)]).T)[2]
    return bool(np.all(w_h > 0) or np.all(w_h < 0))


def degeneracy_reason(
    H: FloatArray,
    image_size: tuple[int, int],
    inlier_points_m: FloatArray,
    template: PanelTemplate,
    cfg: PlausibilityConfig,
) -> str | None:
    """Why homography ``H`` (panel plane -> image) is degenerate, or ``None``.

    Parameters
    ----------
    H : (3, 3) homography panel ``(y, z)`` [m] -> image pixels.
    image_size : (width_px, height_px).
    inlier_points_m : (N, 3) the inliers' template points, panel frame [m].
    template : the target (its size and corners).
    cfg : limits.
    """
    if not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-12:
        return "singular homography"
    cond = pz.homography_condition(H, image_size)
    if cond > cfg.max_homography_condition:
        return f"homography condition number {cond:.3g} > {cfg.max_homography_condition:.3g}"
    # every corner must be in front of the camera (positive projective depth)
    if not corners_in_front(H, template):
        return "target corners on both sides of the camera"
    quad = target_quad_px(H, template)
    if not pz.quad_is_convex(quad):
        return "projected target is not a convex quad"
    # same winding as the template (not mirrored): y right, z down -> clockwise in image
    e1, e2 = quad[1] - quad[0], quad[3] - quad[0]
    if e1[0] * e2[1] - e1[1] * e2[0] <= 0:
        return "projected target is mirrored"
    area = pz.quad_area_px(quad)
    if area < cfg.min_target_area_px:
        return f"projected target covers {area:.0f} px^2 < {cfg.min_target_area_px:.0f}"
    hull = cv2.convexHull(inlier_points_m[:, 1:].astype(np.float32))
    support = cv2.contourArea(hull) / (template.width_m * template.height_m)
    if support < cfg.min_support_fraction:
        return (
            f"inliers span {support:.1%} of the target (< {cfg.min_support_fraction:.0%}): "
            "too little support for a pose"
        )
    return None
