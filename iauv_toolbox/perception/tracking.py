"""Where to look: the search region from the last detection (tracking) and the zoomed second
look at a small, far target.

Both return boxes ``(x0, y0, x1, y1)`` in image pixels (``x1``, ``y1`` exclusive); the
detector cuts the region out and runs the feature stage on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..config.perception import TrackingConfig, ZoomConfig
from . import pose as pz
from .homography import target_quad_px
from .template import PanelTemplate

FloatArray = NDArray[np.float64]
Box = tuple[int, int, int, int]


@dataclass
class TemplateSubsets:
    """Template descriptors restricted to a set of scales, computed once per set."""

    template: PanelTemplate
    _cache: dict[tuple[int, ...], tuple[NDArray[np.uint8], NDArray[np.int64]]] = field(
        default_factory=dict
    )

    def get(self, scales: tuple[int, ...]) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
        """(descriptors, keypoint indices) of the template scales ``scales``."""
        hit = self._cache.get(scales)
        if hit is None:
            tpl = self.template
            idx = np.flatnonzero(np.isin(tpl.scale_index, scales)).astype(np.int64)
            hit = (np.ascontiguousarray(tpl.descriptors[idx]), idx)
            self._cache[scales] = hit
        return hit


def quad_width_px(quad_px: FloatArray) -> float:
    """Width of the projected target: the longer of its top and bottom edges [px]."""
    return max(
        float(np.linalg.norm(quad_px[1] - quad_px[0])),
        float(np.linalg.norm(quad_px[2] - quad_px[3])),
    )


def scales_near(widths_px: tuple[int, ...], width_px: float, window: float) -> tuple[int, ...]:
    """Indices of the template widths within ``[width / window, width * window]`` (the
    nearest one when none is)."""
    widths = np.array(widths_px, dtype=np.float64)
    keep = tuple(
        int(i)
        for i in np.flatnonzero((widths >= width_px / window) & (widths <= width_px * window))
    )
    return keep if keep else (int(np.argmin(np.abs(widths - width_px))),)


def prior_region(
    quad_px: FloatArray, image_size: tuple[int, int], cfg: TrackingConfig
) -> Box | None:
    """Search box around the last projected target ``quad_px`` (4, 2), grown by
    ``cfg.region_margin`` of its size on each side and clipped to the image; ``None`` when
    the clipped box is smaller than 32 px."""
    w_img, h_img = image_size
    lo, hi = quad_px.min(axis=0), quad_px.max(axis=0)
    pad = cfg.region_margin * (hi - lo)
    x0, y0 = (int(max(0, v)) for v in np.floor(lo - pad))
    x1 = int(min(w_img, np.ceil(hi[0] + pad[0])))
    y1 = int(min(h_img, np.ceil(hi[1] + pad[1])))
    if x1 - x0 < 32 or y1 - y0 < 32:
        return None
    return x0, y0, x1, y1


def zoom_regions(
    H: FloatArray,
    inlier_px: FloatArray,
    image_size: tuple[int, int],
    template: PanelTemplate,
    cfg: ZoomConfig,
) -> list[Box]:
    """Regions a weak first homography points at, for the enlarged second look, in order.

    The projected target when the weak homography gives a convex quad in front of the
    camera, then the box around its inliers (a weak fit's quad is often wrong where its
    inliers are right); each grown to at least ``cfg.min_region_px``, plus ``cfg.margin``,
    and kept when at most ``cfg.max_region_px``. None when there are fewer than
    ``cfg.min_inliers`` inliers.
    """
    if len(inlier_px) < cfg.min_inliers:
        return []
    quad = target_quad_px(H, template)
    boxes = [(inlier_px.min(axis=0), inlier_px.max(axis=0))]
    corners = template.corners_panel_m()[:, 1:]
    w_h = (H @ np.column_stack([corners, np.ones(4)]).T)[2]
    if np.all(w_h > 0) and pz.quad_is_convex(quad):
        boxes.insert(0, (quad.min(axis=0), quad.max(axis=0)))
    w_img, h_img = image_size
    out: list[Box] = []
    for lo, hi in boxes:
        c, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 0.5 * cfg.min_region_px)
        pad = cfg.margin * 2.0 * half
        x0, y0 = (max(0, int(v)) for v in np.floor(c - half - pad))
        x1 = min(w_img, int(np.ceil(c[0] + half[0] + pad[0])))
        y1 = min(h_img, int(np.ceil(c[1] + half[1] + pad[1])))
        if x1 - x0 >= 16 and y1 - y0 >= 16 and max(x1 - x0, y1 - y0) <= cfg.max_region_px:
            out.append((x0, y0, x1, y1))
    return out
