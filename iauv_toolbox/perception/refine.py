"""Pipeline stage 6: photometric (ECC) refinement of a feature pose, and verification.

The template, resampled to the target's size in the image, is aligned to the image by
``cv2.findTransformECC`` (homography model), starting from the feature pose. The zero-mean
normalised correlation it reaches verifies the detection (a false match does not correlate);
PnP on points of the refined homography gives the refined pose. This turns ~1 px of feature
noise into a small fraction of a pixel, which the orientation needs (1 deg of yaw at 2 m is
~0.4 px of perspective).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..config.perception import RefinementConfig
from . import pose as pz
from .synthetic import pixel_to_panel_matrix
from .template import PanelTemplate
from .tracking import quad_width_px

FloatArray = NDArray[np.float64]

#: at most this many resampled templates are kept
_CACHE_SIZE = 64


@dataclass(frozen=True)
class FeatureSupport:
    """Feature matches a refined homography must explain (geometric verification).

    Attributes
    ----------
    points_panel_m : (N, 3) matched template points, panel frame [m].
    uv_px : (N, 2) their image positions [px].
    n_inliers : inliers of the feature homography [-].
    threshold_px : a match is explained when reprojected within this distance [px].
    """

    points_panel_m: FloatArray
    uv_px: FloatArray
    n_inliers: int
    threshold_px: float

    def explained_by(self, H: FloatArray) -> int:
        """Number of matches that homography ``H`` (panel -> image) reprojects within
        ``threshold_px``."""
        p = cv2.perspectiveTransform(self.points_panel_m[:, 1:].reshape(-1, 1, 2), H)
        d = np.linalg.norm(p.reshape(-1, 2) - self.uv_px, axis=1)
        return int(np.count_nonzero(d <= self.threshold_px))


class EccRefiner:
    """ECC refinement against the template, with the resampled templates cached per width.

    Parameters
    ----------
    cfg : refinement settings.
    template : the target.
    """

    def __init__(self, cfg: RefinementConfig, template: PanelTemplate) -> None:
        self.cfg = cfg
        self.template = template
        self._cache: dict[int, tuple[NDArray[np.float32], FloatArray]] = {}
        self.last_correlation = float("nan")
        """Correlation reached by the last call (also when it rejected) [-]."""

    def template_at(self, width_px: int) -> tuple[NDArray[np.float32], FloatArray]:
        """Template resampled to ``width_px`` (float32) and its pixel -> panel-plane map."""
        hit = self._cache.get(width_px)
        if hit is None:
            img = self.template.resampled(width_px)
            A = pixel_to_panel_matrix(
                img.shape[1], img.shape[0], self.template.width_m, self.template.height_m
            )
            T = img.astype(np.float32)
            if self.cfg.gain_normalisation_px > 0:
                T = self._gain_normalised(T)
            hit = (T, A)
            if len(self._cache) < _CACHE_SIZE:
                self._cache[width_px] = hit
        return hit

    def refine(
        self,
        gray: NDArray[np.uint8],
        K: FloatArray,
        rvec: FloatArray,
        tvec: FloatArray,
        matches: FeatureSupport | None = None,
    ) -> tuple[FloatArray, FloatArray, float] | str:
        """ECC-refined pose and correlation, or the reason the refinement rejects the candidate.

        An ECC result farther than ``max_corner_shift_px`` from the feature pose (an occluded
        target whose inliers cluster on one part extrapolates poorly) is kept only when it is
        at most ``max_verified_shift_px`` away and ``matches`` are given that it explains at
        least as well as the feature fit did (``min_verified_support`` of its inliers).

        Parameters
        ----------
        gray : (H, W) uint8 image.
        K : (3, 3) intrinsics.
        rvec, tvec : (3,) feature pose of the panel in the camera frame [rad, m].
        matches : the feature matches and the feature fit's inlier count.

        Returns
        -------
        ``(rvec, tvec, correlation)`` or the reason for rejection.
        """
        r, tpl = self.cfg, self.template
        self.last_correlation = float("nan")
        h, w = gray.shape
        H0 = pz.plane_homography(K, rvec, tvec)
        quad = pz.project(K, rvec, tvec, tpl.corners_panel_m())
        width_in_image = quad_width_px(quad)
        tw = int(np.clip(round(width_in_image), r.min_template_width_px, r.max_template_width_px))
        T, A = self.template_at(tw)
        # ECC works on the target's box only, resampled to the template's scale: the cost no
        # longer grows with the image, and a large close-up target is not aliased
        m_px = r.max_corner_shift_px + 4.0
        x0 = int(np.clip(np.floor(quad[:, 0].min() - m_px), 0, w - 1))
        y0 = int(np.clip(np.floor(quad[:, 1].min() - m_px), 0, h - 1))
        x1 = int(np.clip(np.ceil(quad[:, 0].max() + m_px), x0 + 1, w))
        y1 = int(np.clip(np.ceil(quad[:, 1].max() + m_px), y0 + 1, h))
        s = min(1.0, tw / max(width_in_image, 1.0))
        crop: NDArray[np.uint8] = gray[y0:y1, x0:x1]
        if s < 1.0:
            crop = cv2.resize(  # type: ignore[assignment]
                crop,
                (max(8, round((x1 - x0) * s)), max(8, round((y1 - y0) * s))),
                interpolation=cv2.INTER_AREA,
            )
        if min(crop.shape) < 8:
            return "target box too small for the refinement"
        sx, sy = crop.shape[1] / (x1 - x0), crop.shape[0] / (y1 - y0)
        # image pixel -> crop pixel (pixel centres at integers)
        C = np.array(
            [[sx, 0.0, 0.5 * sx - 0.5 - sx * x0], [0.0, sy, 0.5 * sy - 0.5 - sy * y0], [0, 0, 1.0]]
        )
        W0 = (C @ H0 @ A).astype(np.float32)
        W0 /= W0[2, 2]
        g = r.gauss_filter_px if r.gauss_filter_px % 2 == 1 else r.gauss_filter_px + 1
        crop_f = crop.astype(np.float32)
        if r.gain_normalisation_px > 0:  # uneven lighting: divide out the local brightness
            crop_f = self._gain_normalised(crop_f)
        plain = self._align(T, crop_f, W0, None, g)
        # the plain ECC judged with the occluded target's lower correlation floor
        verdict = self._verdict(plain, C, A, H0, (w, h), matches, r.occluded_min_correlation)
        if isinstance(verdict, str) or isinstance(plain, str):
            return verdict
        if verdict[2] >= r.robust_below_correlation:
            return self._pose(verdict, K)
        # an occluder in front of the target pulls the plain ECC and lowers its correlation:
        # mask the pixels that disagree with the template under its warp and align again
        # (from the feature pose); the masked result must pass the full correlation
        mask = self.unoccluded_mask(T, crop_f, plain[1])
        robust: tuple[FloatArray, FloatArray, float] | str = "no unoccluded mask"
        if mask is not None:
            aligned = self._align(T, crop_f, W0, mask, g)
            robust = self._verdict(aligned, C, A, H0, (w, h), matches, r.min_correlation)
        if isinstance(robust, tuple):
            return self._pose(robust, K)
        if verdict[2] >= r.min_correlation:
            return self._pose(verdict, K)
        self.last_correlation = verdict[2]
        return f"template correlation {verdict[2]:.2f} < {r.min_correlation} (not the target)"

    def _gain_normalised(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        """``x`` divided by its Gaussian-smoothed self (sigma ``gain_normalisation_px``).

        The smooth brightness is computed at a quarter of the resolution (it is smooth)."""
        sigma = self.cfg.gain_normalisation_px
        h, w = x.shape
        k = 4 if min(h, w) >= 32 else 1
        small = cv2.resize(x, (max(1, w // k), max(1, h // k)), interpolation=cv2.INTER_AREA)
        small = cv2.GaussianBlur(small, (0, 0), sigma / k)
        local = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        return np.asarray(x / np.maximum(local, 1.0), np.float32)

    def _align(
        self,
        T: NDArray[np.float32],
        crop: NDArray[np.float32],
        W0: NDArray[np.float32],
        template_mask: NDArray[np.uint8] | None,
        gauss_px: int,
    ) -> tuple[float, NDArray[np.float32]] | str:
        """``findTransformECC`` (with a template mask when given): (correlation, warp)."""
        r = self.cfg
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, r.iterations, r.epsilon)
        try:
            if template_mask is None:
                rho, W = cv2.findTransformECC(  # type: ignore[call-overload]
                    T, crop, W0.copy(), cv2.MOTION_HOMOGRAPHY, crit, None, gauss_px
                )
            else:
                rho, W = cv2.findTransformECCWithMask(  # type: ignore[call-overload]
                    T,
                    crop,
                    template_mask,
                    np.full(crop.shape, 255, np.uint8),
                    W0.copy(),
                    cv2.MOTION_HOMOGRAPHY,
                    crit,
                    gauss_px,
                )
        except cv2.error as err:
            return f"ECC refinement failed ({err.msg.strip()[:80]})"
        self.last_correlation = float(rho)
        return float(rho), W

    def unoccluded_mask(
        self, T: NDArray[np.float32], crop: NDArray[np.float32], W: NDArray[np.float32]
    ) -> NDArray[np.uint8] | None:
        """Template-sized mask (255 = the image agrees with the template under warp ``W``), or
        ``None`` when less than ``min_unoccluded_fraction`` of the target agrees."""
        r = self.cfg
        th, tw = T.shape
        warped: NDArray[np.float32] = cv2.warpPerspective(  # type: ignore[assignment]
            crop, W, (tw, th), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=-1.0
        )
        inside = cv2.warpPerspective(
            np.ones(crop.shape, np.float32),
            W,
            (tw, th),
            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        )
        ok = inside > 0.5
        if ok.mean() < r.min_unoccluded_fraction:
            return None

        def normalised(x: NDArray[np.float32]) -> NDArray[np.float32]:
            v = x[ok]
            z = (x - float(v.mean())) / max(float(v.std()), 1e-6)
            if r.occlusion_smoothing_px > 0:
                z = cv2.GaussianBlur(z, (0, 0), r.occlusion_smoothing_px)  # type: ignore[assignment]
            return np.asarray(z, np.float32)

        agree = (np.abs(normalised(T) - normalised(warped)) <= r.occlusion_residual) & ok
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
        mask = np.asarray(
            cv2.morphologyEx(agree.astype(np.uint8) * 255, cv2.MORPH_OPEN, kernel), np.uint8
        )
        if np.count_nonzero(mask) < r.min_unoccluded_fraction * mask.size:
            return None
        return np.asarray(mask, np.uint8)

    def _verdict(
        self,
        aligned: tuple[float, NDArray[np.float32]] | str,
        C: FloatArray,
        A: FloatArray,
        H0: FloatArray,
        image_size: tuple[int, int],
        matches: FeatureSupport | None,
        min_correlation: float,
    ) -> tuple[FloatArray, FloatArray, float] | str:
        """Check an ECC result: (refined points, panel points, correlation) or why not."""
        r, tpl = self.cfg, self.template
        w, h = image_size
        if isinstance(aligned, str):
            return aligned
        rho, W = aligned
        if not np.isfinite(rho) or rho < min_correlation:
            return f"template correlation {rho:.2f} < {min_correlation} (not the target)"
        H1 = np.linalg.inv(C) @ W.astype(np.float64) @ np.linalg.inv(A)
        if not np.all(np.isfinite(H1)):
            return "ECC diverged"
        # sample points of the refined homography inside the image, PnP on them
        n = 7
        ys, zs = np.meshgrid(
            np.linspace(-tpl.width_m / 2, tpl.width_m / 2, n),
            np.linspace(-tpl.height_m / 2, tpl.height_m / 2, n),
        )
        yz = np.column_stack([ys.ravel(), zs.ravel()])
        p0 = cv2.perspectiveTransform(yz.reshape(-1, 1, 2), H0).reshape(-1, 2)
        p1 = cv2.perspectiveTransform(yz.reshape(-1, 1, 2), H1).reshape(-1, 2)
        inside = (p0[:, 0] >= 0) & (p0[:, 0] < w) & (p0[:, 1] >= 0) & (p0[:, 1] < h)
        if inside.sum() < 4:
            return "too few refined points in view"
        shift = float(np.max(np.linalg.norm(p1[inside] - p0[inside], axis=1)))
        if shift > r.max_corner_shift_px:
            n_req = 0 if matches is None else r.min_verified_support * matches.n_inliers
            n_sup = 0 if matches is None else matches.explained_by(H1)
            if shift > r.max_verified_shift_px or matches is None or n_sup < n_req:
                return (
                    f"ECC moved the target {shift:.1f} px (> {r.max_corner_shift_px}) "
                    f"from the feature fit, explaining {n_sup} matches (< {n_req:.0f})"
                )
        obj = np.column_stack([np.zeros(len(yz)), yz])
        return obj, np.asarray(p1, np.float64), float(rho)

    @staticmethod
    def _pose(
        verdict: tuple[FloatArray, FloatArray, float], K: FloatArray
    ) -> tuple[FloatArray, FloatArray, float]:
        obj, p1, rho = verdict
        rv, tv = pz.solve_planar_pnp(obj, p1, K)
        return rv, tv, rho
