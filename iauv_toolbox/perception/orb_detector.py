"""ORB panel detector (paper §4.1), with photometric refinement and degeneracy checks.

Pipeline for one image
----------------------
1. ORB keypoints and descriptors of the image (a small image pyramid).
2. k = 2 Hamming matching against the template's multi-scale descriptors; Lowe ratio test;
   at least ``matching.min_matches`` matches (the paper's detection requirement).
3. RANSAC homography panel plane (metres) -> image; inlier count and ratio.
4. Degeneracy checks on the homography: finite, condition number, the projected target
   a convex quad with the template's winding, a minimum projected area, the inliers
   spread over a minimum part of the target.
5. Planar PnP on the inliers: ``cv2.solvePnP(SOLVEPNP_IPPE)`` then ``cv2.solvePnPRefineLM``.
6. ECC refinement (``cv2.findTransformECC``, homography model) of the template resampled to
   its size in the image, initialised by step 5; the zero-mean normalised correlation it
   reaches verifies the detection (a false match does not correlate), then PnP again on
   points of the refined homography. This turns ~1 px feature noise into a small fraction of a
   pixel, which the orientation needs (1 deg of yaw at 2 m is ~0.4 px of perspective).
7. Plausibility: range, target facing the camera, feature residual under the final pose
   and, in the body frame, roll/pitch of the panel relative to the vehicle.
8. Covariance (see :class:`~iauv_toolbox.config.perception.CovarianceConfig`) and the
   transformation to the body frame through the camera extrinsics.

Use :meth:`PanelDetector.detect` (a :class:`CameraFrame` in, a body-frame
:class:`PanelDetection` or ``None`` out) in the mission, :meth:`PanelDetector.detect_in_camera`
for a bare image and intrinsics. After each call :attr:`PanelDetector.last_debug` holds the
keypoints, matches, inliers, projected quad and the reason a candidate was rejected (for
drawing with :func:`draw_debug`); :attr:`PanelDetector.rejections` counts the reasons.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import Config
from ..config.perception import PerceptionConfig
from ..interfaces.detection import PanelDetection
from ..interfaces.measurements import CameraFrame
from . import pose as pz
from .synthetic import pixel_to_panel_matrix
from .template import PanelTemplate, load_template, make_orb, to_gray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CameraPanelPose:
    """The panel found in one image, in the camera's optical frame.

    ``rvec``/``tvec`` give ``p_cam = R(rvec) p_panel + tvec`` (panel frame as in
    :mod:`iauv_toolbox.perception.pose`); ``tvec`` is the target centre [m].
    ``covariance_camera`` is the (6, 6) covariance of ``[rvec (rad), tvec (m)]``.
    """

    rvec: FloatArray
    tvec: FloatArray
    homography: FloatArray
    inliers: int
    matches: int
    reprojection_rms_px: float
    correlation: float
    refined: bool
    visible_fraction: float
    covariance_camera: FloatArray

    @property
    def R_cam_panel(self) -> FloatArray:
        R, _ = cv2.Rodrigues(self.rvec)
        return np.asarray(R, dtype=np.float64)

    @property
    def range_m(self) -> float:
        return float(np.linalg.norm(self.tvec))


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


#: config name -> OpenCV robust estimator flag
_ROBUST = {
    "ransac": cv2.RANSAC,
    "usac_magsac": cv2.USAC_MAGSAC,
    "usac_fast": cv2.USAC_FAST,
    "usac_default": cv2.USAC_DEFAULT,
}


def ratio_test(
    knn: Sequence[Sequence[cv2.DMatch]],
    template_points_m: FloatArray,
    ratio: float,
    same_place_tol_m: float,
    same_place_max_distance: float,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Lowe's ratio test on k = 2 matches, scale-pyramid aware.

    A match passes when ``best < ratio * second``, or when both candidates are the same spot of
    the target (within ``same_place_tol_m``) and the best is a close match (Hamming distance
    <= ``same_place_max_distance``): the template holds each corner at several scales, and two
    scales of one corner are not an ambiguity. Returns (query, train) indices.
    """
    pairs = [p for p in knn if len(p) == 2]
    if not pairs:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    a = np.array([(p[0].queryIdx, p[0].trainIdx, p[1].trainIdx) for p in pairs], np.int64)
    d = np.array([(p[0].distance, p[1].distance) for p in pairs], np.float64)
    gap = np.linalg.norm(template_points_m[a[:, 1]] - template_points_m[a[:, 2]], axis=1)
    ok = (d[:, 0] < ratio * d[:, 1]) | (
        (gap < same_place_tol_m) & (d[:, 0] <= same_place_max_distance)
    )
    return a[ok, 0], a[ok, 1]


def _visible_fraction(quad_px: FloatArray, image_size: tuple[int, int]) -> float:
    """Fraction of the projected target's area inside the image [-]."""
    w, h = image_size
    area = pz.quad_area_px(quad_px)
    if area <= 0:
        return 0.0
    rect = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    inter, _ = cv2.intersectConvexConvex(quad_px.astype(np.float32), rect)
    return float(min(1.0, inter / area))


class PanelDetector:
    """Detects the panel's target in camera images and measures its pose.

    Parameters
    ----------
    cfg : the perception section of the configuration.
    template : features of the target (:func:`~iauv_toolbox.perception.template.load_template`).
    landmark_id : key of the landmark in the estimator; ``cfg.landmark_id`` when ``None``.

    Examples
    --------
    >>> det = PanelDetector.from_config(load_config())        # doctest: +SKIP
    >>> d = det.detect(frame)    # PanelDetection in the body frame, or None
    """

    def __init__(
        self, cfg: PerceptionConfig, template: PanelTemplate, landmark_id: str | None = None
    ) -> None:
        self.cfg = cfg
        self.template = template
        self.landmark_id = landmark_id if landmark_id is not None else cfg.landmark_id
        self._orb = make_orb(cfg, cfg.orb.image_features, cfg.orb.image_levels)
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self.last_debug = DetectionDebug()
        self.rejections: Counter[str] = Counter()
        self.n_detections = 0
        self._zoom_orb: cv2.ORB | None = None
        self._prior: tuple[float, tuple[int, ...], FloatArray] | None = None
        self._subsets: dict[tuple[int, ...], tuple[NDArray[np.uint8], NDArray[np.int64]]] = {}
        self.tracking_fallbacks = 0
        """Frames where the tracked search failed and the full search ran."""
        self.tracked_detections = 0
        """Frames detected by the tracked search."""
        self._ecc_cache: dict[int, tuple[NDArray[np.float32], FloatArray]] = {}

    @classmethod
    def from_config(cls, cfg: Config) -> PanelDetector:
        """Detector for the configured panel target (``panel.target``) and ``perception``."""
        t = cfg.panel.target
        template = load_template(t.template_file, t.width_m, t.height_m, cfg.perception)
        return cls(cfg.perception, template)

    # -- public API ---------------------------------------------------------------------

    def detect(self, frame: CameraFrame) -> PanelDetection | None:
        """Panel pose relative to the vehicle body from one camera frame, or ``None``.

        The covariance is that of ``[position_body_m, rpy_body_rad]``.
        """
        res = self.detect_in_camera(frame.image, frame.K, stamp_s=frame.stamp_s)
        if res is None:
            return None
        p_body, rpy_body = pz.panel_in_body(
            res.rvec, res.tvec, frame.R_body_camera, frame.t_body_camera_m
        )
        tilt = math.radians(self.cfg.plausibility.max_relative_tilt_deg)
        if abs(rpy_body[0]) > tilt or abs(rpy_body[1]) > tilt:
            self._reject(
                f"panel roll/pitch relative to the body ({math.degrees(rpy_body[0]):.1f}, "
                f"{math.degrees(rpy_body[1]):.1f} deg) exceeds "
                f"{self.cfg.plausibility.max_relative_tilt_deg} deg",
                "relative_tilt",
            )
            self.n_detections -= 1
            return None
        c = self.cfg.covariance
        cov = pz.body_covariance(
            res.rvec,
            res.tvec,
            frame.R_body_camera,
            frame.t_body_camera_m,
            res.covariance_camera,
            c.position_floor_m,
            math.radians(c.angle_floor_deg),
        )
        return PanelDetection(
            stamp_s=frame.stamp_s,
            landmark_id=self.landmark_id,
            position_body_m=p_body,
            rpy_body_rad=rpy_body,
            covariance=cov,
            inliers=res.inliers,
            reprojection_error_px=res.reprojection_rms_px,
        )

    def detect_in_camera(
        self, image: ArrayLike, K: ArrayLike, stamp_s: float | None = None
    ) -> CameraPanelPose | None:
        """Panel pose in the camera's optical frame from an undistorted image, or ``None``.

        Parameters
        ----------
        image : (H, W, 3) RGB or (H, W) grey uint8 image.
        K : (3, 3) intrinsic matrix of that image.
        stamp_s : exposure time [s]; with it, a detection at most ``tracking.max_age_s``
            older (same image size) is used as a prior (see ``TrackingConfig``); ``None``
            searches the whole image against all template scales.

        Raises
        ------
        ValueError
            The image or ``K`` is malformed (wrong shape or type, non-finite, empty).
        """
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.ndim not in (2, 3) or img.size == 0:
            raise ValueError(
                f"image must be a non-empty uint8 HxW[x3] array, is {img.shape} {img.dtype}"
            )
        if img.shape[0] * img.shape[1] > self.cfg.max_image_pixels:
            raise ValueError(
                f"image has {img.shape[0] * img.shape[1]} px, more than "
                f"perception.max_image_pixels = {self.cfg.max_image_pixels}"
            )
        Km = np.asarray(K, dtype=np.float64)
        if Km.shape != (3, 3) or not np.all(np.isfinite(Km)) or Km[0, 0] <= 0 or Km[1, 1] <= 0:
            raise ValueError(
                f"K must be a finite (3, 3) intrinsic matrix with fx, fy > 0, is {Km.tolist()}"
            )
        gray = to_gray(img)
        dbg = DetectionDebug()
        self.last_debug = dbg
        tr = self.cfg.tracking
        prior = self._prior
        res = None
        if (
            tr.enabled
            and stamp_s is not None
            and prior is not None
            and prior[1] == gray.shape
            and 0.0 <= stamp_s - prior[0] <= tr.max_age_s
        ):
            res = self._detect(gray, Km, dbg, prior=prior[2])
            self.tracked_detections += res is not None
            if res is None:
                self.tracking_fallbacks += 1
                dbg = DetectionDebug()
                self.last_debug = dbg
        if res is None:
            res = self._detect(gray, Km, dbg)
        if res is not None and stamp_s is not None:
            quad = pz.project(Km, res.rvec, res.tvec, self.template.corners_panel_m())
            self._prior = (float(stamp_s), gray.shape, quad)
        return res

    def reset_tracking(self) -> None:
        """Forget the last detection (the next frame is searched in full)."""
        self._prior = None

    # -- pipeline -----------------------------------------------------------------------

    def _reject(self, reason: str, key: str) -> None:
        self.last_debug.reason = reason
        self.rejections[key] += 1

    def _prior_region(
        self, quad_px: FloatArray, size: tuple[int, int]
    ) -> tuple[tuple[int, int, int, int], NDArray[np.int64]] | None:
        """Search box (x0, y0, x1, y1) and template subset from the last projected target."""
        tr, tpl = self.cfg.tracking, self.template
        w_img, h_img = size
        lo, hi = quad_px.min(axis=0), quad_px.max(axis=0)
        pad = tr.region_margin * (hi - lo)
        x0, y0 = (int(max(0, v)) for v in np.floor(lo - pad))
        x1 = int(min(w_img, np.ceil(hi[0] + pad[0])))
        y1 = int(min(h_img, np.ceil(hi[1] + pad[1])))
        if x1 - x0 < 32 or y1 - y0 < 32:
            return None
        width_px = max(
            float(np.linalg.norm(quad_px[1] - quad_px[0])),
            float(np.linalg.norm(quad_px[2] - quad_px[3])),
        )
        widths = np.array(tpl.widths_px, dtype=np.float64)
        keep = tuple(
            int(i)
            for i in np.flatnonzero(
                (widths >= width_px / tr.scale_window) & (widths <= width_px * tr.scale_window)
            )
        )
        if not keep:
            keep = (int(np.argmin(np.abs(widths - width_px))),)
        hit = self._subsets.get(keep)
        if hit is None:
            idx = np.flatnonzero(np.isin(tpl.scale_index, keep)).astype(np.int64)
            hit = (np.ascontiguousarray(tpl.descriptors[idx]), idx)
            self._subsets[keep] = hit
        return (x0, y0, x1, y1), hit[1]

    def _detect(
        self,
        gray: NDArray[np.uint8],
        K: FloatArray,
        dbg: DetectionDebug,
        prior: FloatArray | None = None,
    ) -> CameraPanelPose | None:
        cfg, tpl = self.cfg, self.template
        m, pl = cfg.matching, cfg.plausibility
        h_img, w_img = gray.shape
        size = (w_img, h_img)

        # 1-3. features, matches, RANSAC homography (whole image, or around the prior)
        if prior is not None:
            region = self._prior_region(prior, size)
            if region is None:
                return None
            (x0, y0, x1, y1), subset = region
            stage = self._match(gray[y0:y1, x0:x1], self._orb, dbg, 1.0, (x0, y0), subset=subset)
        else:
            stage = self._match(gray, self._orb, dbg)
        if isinstance(stage, str):
            return None
        H, obj, uv, inl = stage
        n_in = int(inl.sum())
        if n_in < m.min_inliers or n_in < m.min_inlier_ratio * len(uv):
            # a far target: look again at the region the weak homography points at
            first = (dbg.matched_image_px, dbg.matched_template_px, dbg.inlier_mask)
            zoomed = self._zoom(gray, H, uv[inl], dbg) if cfg.zoom.enabled else None
            if zoomed is None:
                dbg.matched_image_px, dbg.matched_template_px, dbg.inlier_mask = first
                self._reject(
                    f"{n_in} inliers of {len(uv)} matches (need {m.min_inliers} and "
                    f"{m.min_inlier_ratio:.0%})",
                    "few_inliers",
                )
                return None
            H, obj, uv, inl = zoomed
            n_in = int(inl.sum())

        # 4. degeneracy of the homography
        reason = self._degenerate(H, size, obj[inl])
        if reason is not None:
            self._reject(reason, "degenerate_homography")
            return None
        corners = tpl.corners_panel_m()
        dbg.quad_px = np.asarray(
            cv2.perspectiveTransform(corners[:, 1:].reshape(-1, 1, 2), H).reshape(-1, 2),
            dtype=np.float64,
        )

        # 5. planar PnP on the inliers
        try:
            rvec, tvec = pz.solve_planar_pnp(obj[inl], uv[inl], K)
        except (ValueError, cv2.error) as err:
            self._reject(f"PnP failed: {err}", "pnp_failed")
            return None
        visible = _visible_fraction(pz.project(K, rvec, tvec, corners), size)

        # 6. photometric refinement and verification
        refined, rho = False, float("nan")
        r = cfg.refinement
        if r.enabled:
            if visible < r.min_visible_fraction:
                self._reject(
                    f"only {visible:.0%} of the target in view (< {r.min_visible_fraction:.0%})",
                    "too_little_visible",
                )
                return None
            out = self._ecc(gray, K, rvec, tvec, size)
            if isinstance(out, str):
                self._reject(out, "refinement_rejected")
                return None
            rvec, tvec, rho = out
            refined = True
            dbg.correlation = rho
            dbg.quad_px = pz.project(K, rvec, tvec, corners)

        # 7. plausibility of the final pose
        rms = pz.reprojection_rms_px(K, rvec, tvec, obj[inl], uv[inl])
        rng_m = float(np.linalg.norm(tvec))
        view = pz.view_angle_rad(rvec, tvec)
        if not pl.min_range_m <= rng_m <= pl.max_range_m:
            self._reject(
                f"range {rng_m:.2f} m outside [{pl.min_range_m}, {pl.max_range_m}]", "range"
            )
            return None
        if math.degrees(view) > pl.max_view_angle_deg:
            self._reject(
                f"target seen {math.degrees(view):.0f} deg off its normal "
                f"(> {pl.max_view_angle_deg})",
                "view_angle",
            )
            return None
        if rms > pl.max_reprojection_rms_px:
            self._reject(
                f"inlier reprojection RMS {rms:.2f} px > {pl.max_reprojection_rms_px}",
                "reprojection",
            )
            return None

        # 8. covariance in the camera frame
        c = cfg.covariance
        sigma = max(c.pixel_sigma_floor_px, rms)
        cov = pz.camera_pose_covariance(K, rvec, tvec, obj[inl], sigma)
        if refined:  # D Sigma D with D = diag(k_rot I3, k I3)
            d = np.array([c.refined_rotation_scale] * 3 + [c.refined_scale] * 3)
            cov = cov * np.outer(d, d)
        if c.systematic_px > 0:
            quad = pz.project(K, rvec, tvec, tpl.corners_panel_m())
            cov = cov + pz.line_of_sight_covariance(tvec, quad, c.systematic_px)
        self.n_detections += 1
        return CameraPanelPose(
            rvec=rvec,
            tvec=tvec,
            homography=pz.plane_homography(K, rvec, tvec),
            inliers=n_in,
            matches=len(uv),
            reprojection_rms_px=rms,
            correlation=rho,
            refined=refined,
            visible_fraction=visible,
            covariance_camera=cov,
        )

    def _match(
        self,
        gray: NDArray[np.uint8],
        orb: cv2.ORB,
        dbg: DetectionDebug,
        scale: float = 1.0,
        offset_px: tuple[float, float] = (0.0, 0.0),
        record: bool = True,
        subset: NDArray[np.int64] | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]] | str:
        """ORB + ratio-test matching + RANSAC homography on ``gray``.

        ``gray`` may be a region of the image enlarged by ``scale`` whose top-left pixel
        is at ``offset_px`` in the image; returned pixels are image pixels. ``subset``
        restricts the template to those keypoint indices. Returns
        ``(H, obj (N, 3), uv (N, 2), inlier mask)`` or the reason it failed.
        """
        m, tpl = self.cfg.matching, self.template
        kps, desc = orb.detectAndCompute(gray, None)
        uv_all = np.asarray(cv2.KeyPoint.convert(kps), dtype=np.float64).reshape(-1, 2)
        # region pixel -> image pixel (pixel centres at integers)
        uv_all = (uv_all + 0.5) / scale - 0.5 + np.asarray(offset_px)
        if record:
            dbg.n_keypoints = len(kps)
            dbg.image_keypoints_px = uv_all
        if desc is None or len(kps) < m.min_matches:
            if record:
                self._reject(f"only {len(kps)} keypoints in the image", "few_keypoints")
            return "few keypoints"
        if subset is None:
            train, points = tpl.descriptors, tpl.points_panel_m
        else:
            train = tpl.descriptors[subset]
            points = tpl.points_panel_m[subset]
        q_idx, t_idx = ratio_test(
            self._matcher.knnMatch(desc, train, k=2),
            points,
            m.ratio,
            m.same_place_tol_m,
            m.same_place_max_distance,
        )
        if subset is not None:
            t_idx = subset[t_idx]
        uv = uv_all[q_idx].reshape(-1, 2)
        obj = tpl.points_panel_m[t_idx].reshape(-1, 3)
        dbg.matched_image_px = uv
        dbg.matched_template_px = tpl.points_px[t_idx].reshape(-1, 2)
        dbg.inlier_mask = np.zeros(len(uv), bool)
        if len(uv) < m.min_matches:
            if record:
                self._reject(f"{len(uv)} matches < min_matches {m.min_matches}", "few_matches")
            return "few matches"
        if m.ransac_seed >= 0:
            cv2.setRNGSeed(m.ransac_seed)  # the same image gives the same answer
        H, mask = cv2.findHomography(
            obj[:, 1:],
            uv,
            _ROBUST[m.robust_method],
            m.ransac_threshold_px,
            maxIters=m.ransac_max_iters,
            confidence=m.ransac_confidence,
        )
        if H is None or mask is None:
            if record:
                self._reject("no homography", "no_homography")
            return "no homography"
        inl = mask.ravel().astype(bool)
        dbg.inlier_mask = inl
        return np.asarray(H, np.float64), obj, uv, inl

    def _zoom(
        self,
        gray: NDArray[np.uint8],
        H: FloatArray,
        inlier_px: FloatArray,
        dbg: DetectionDebug,
    ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]] | None:
        """Second pass on the enlarged region where a weak first fit puts the target.

        The region is the projected target when the weak homography gives a convex quad,
        else the box around its inliers (grown to at least ``zoom.min_region_px``).
        """
        z, m = self.cfg.zoom, self.cfg.matching
        if len(inlier_px) < z.min_inliers:
            return None
        corners = self.template.corners_panel_m()[:, 1:]
        w_h = (H @ np.column_stack([corners, np.ones(4)]).T)[2]
        quad = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), H).reshape(-1, 2)
        boxes = [(inlier_px.min(axis=0), inlier_px.max(axis=0))]
        if np.all(w_h > 0) and pz.quad_is_convex(quad):
            boxes.insert(0, (quad.min(axis=0), quad.max(axis=0)))
        h_img, w_img = gray.shape
        for lo, hi in boxes:
            c, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 0.5 * z.min_region_px)
            pad = z.margin * 2.0 * half
            x0, y0 = (max(0, int(v)) for v in np.floor(c - half - pad))
            x1 = min(w_img, int(np.ceil(c[0] + half[0] + pad[0])))
            y1 = min(h_img, int(np.ceil(c[1] + half[1] + pad[1])))
            if x1 - x0 >= 16 and y1 - y0 >= 16 and max(x1 - x0, y1 - y0) <= z.max_region_px:
                break
        else:
            return None
        region = np.asarray(
            cv2.resize(
                gray[y0:y1, x0:x1],
                (round((x1 - x0) * z.factor), round((y1 - y0) * z.factor)),
                interpolation=cv2.INTER_CUBIC,
            ),
            dtype=np.uint8,
        )
        if self._zoom_orb is None:
            self._zoom_orb = make_orb(self.cfg, z.features, self.cfg.orb.image_levels)
        out = self._match(region, self._zoom_orb, dbg, z.factor, (x0, y0), record=False)
        if isinstance(out, str):
            return None
        n_in = int(out[3].sum())
        if n_in < m.min_inliers or n_in < m.min_inlier_ratio * len(out[2]):
            return None
        return out

    def _degenerate(
        self, H: FloatArray, size: tuple[int, int], inlier_points_m: FloatArray
    ) -> str | None:
        """Why homography ``H`` (panel plane -> image) is degenerate, or ``None``."""
        pl, tpl = self.cfg.plausibility, self.template
        if not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-12:
            return "singular homography"
        cond = pz.homography_condition(H, size)
        if cond > pl.max_homography_condition:
            return f"homography condition number {cond:.3g} > {pl.max_homography_condition:.3g}"
        corners = tpl.corners_panel_m()[:, 1:]
        # every corner must be in front of the camera (positive projective depth)
        w_h = (H @ np.column_stack([corners, np.ones(4)]).T)[2]
        if not (np.all(w_h > 0) or np.all(w_h < 0)):
            return "target corners on both sides of the camera"
        quad = cv2.perspectiveTransform(corners.reshape(-1, 1, 2), H).reshape(-1, 2)
        if not pz.quad_is_convex(quad):
            return "projected target is not a convex quad"
        # same winding as the template (not mirrored): y right, z down -> clockwise in image
        e1, e2 = quad[1] - quad[0], quad[3] - quad[0]
        if e1[0] * e2[1] - e1[1] * e2[0] <= 0:
            return "projected target is mirrored"
        area = pz.quad_area_px(quad)
        if area < pl.min_target_area_px:
            return f"projected target covers {area:.0f} px^2 < {pl.min_target_area_px:.0f}"
        hull = cv2.convexHull(inlier_points_m[:, 1:].astype(np.float32))
        support = cv2.contourArea(hull) / (tpl.width_m * tpl.height_m)
        if support < pl.min_support_fraction:
            return (
                f"inliers span {support:.1%} of the target (< {pl.min_support_fraction:.0%}): "
                "too little support for a pose"
            )
        return None

    def _ecc_template(self, width_px: int) -> tuple[NDArray[np.float32], FloatArray]:
        """Template resampled to ``width_px`` (float32) and its pixel -> panel-plane map."""
        hit = self._ecc_cache.get(width_px)
        if hit is None:
            img = self.template.resampled(width_px)
            A = pixel_to_panel_matrix(
                img.shape[1], img.shape[0], self.template.width_m, self.template.height_m
            )
            hit = (img.astype(np.float32), A)
            if len(self._ecc_cache) < 64:
                self._ecc_cache[width_px] = hit
        return hit

    def _ecc(
        self,
        gray: NDArray[np.uint8],
        K: FloatArray,
        rvec: FloatArray,
        tvec: FloatArray,
        size: tuple[int, int],
    ) -> tuple[FloatArray, FloatArray, float] | str:
        """ECC-refined pose and correlation, or the reason the refinement rejects the candidate."""
        r, tpl = self.cfg.refinement, self.template
        H0 = pz.plane_homography(K, rvec, tvec)
        quad = pz.project(K, rvec, tvec, tpl.corners_panel_m())
        width_in_image = max(
            float(np.linalg.norm(quad[1] - quad[0])), float(np.linalg.norm(quad[2] - quad[3]))
        )
        tw = int(np.clip(round(width_in_image), r.min_template_width_px, r.max_template_width_px))
        T, A = self._ecc_template(tw)
        # ECC works on the target's box only, resampled to the template's scale: the cost no
        # longer grows with the image, and a large close-up target is not aliased
        w, h = size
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
        try:
            rho, W = cv2.findTransformECC(  # type: ignore[call-overload]
                T,
                crop.astype(np.float32),
                W0,
                cv2.MOTION_HOMOGRAPHY,
                (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, r.iterations, r.epsilon),
                None,
                g,
            )
        except cv2.error as err:
            return f"ECC refinement failed ({err.msg.strip()[:80]})"
        if not np.isfinite(rho) or rho < r.min_correlation:
            self.last_debug.correlation = float(rho)
            return f"template correlation {rho:.2f} < {r.min_correlation} (not the target)"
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
            return f"ECC moved the target {shift:.1f} px (> {r.max_corner_shift_px}) from the feature fit"
        obj = np.column_stack([np.zeros(len(yz)), yz])
        rv, tv = pz.solve_planar_pnp(obj, p1, K)
        return rv, tv, float(rho)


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
