"""The ORB panel detector (paper §4.1): the stateful shell that chains the pipeline stages.

Pipeline for one image (each stage in a module of its own)
----------------------------------------------------------
1. :mod:`.features`: ORB keypoints and descriptors of the image (a small image pyramid).
2. :mod:`.features`: k = 2 Hamming matching (:mod:`.hamming`) against the template's
   multi-scale descriptors; Lowe ratio test; at least ``matching.min_matches`` matches (the
   paper's detection requirement).
3. :mod:`.homography`: RANSAC homography panel plane (metres) -> image; inlier count and
   ratio. :mod:`.tracking`: the region of the last detection searched first, and a zoomed
   second look at a far target whose first fit is weak. When that fails too (a blurred,
   occluded or hazy target, not a small one), the full image's descriptors are matched again
   against the template plus its motion-blurred views (:func:`.template.with_blurred_views`,
   ``blur_views``), and then, from the best weak homography, by guided matching
   (:mod:`.guided`, ``guided``). Frames that the first search finds never pay for these.
4. :mod:`.homography`: degeneracy checks: finite, condition number, the projected target a
   convex quad with the template's winding, a minimum projected area, the inliers spread over
   a minimum part of the target.
5. :mod:`.pose`: planar PnP on the inliers: ``cv2.solvePnP(SOLVEPNP_IPPE)`` then
   ``cv2.solvePnPRefineLM``.
6. :mod:`.refine`: ECC refinement (``cv2.findTransformECC``, homography model) of the
   template resampled to its size in the image, initialised by step 5; the correlation it
   reaches verifies the detection, then PnP again on points of the refined homography.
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
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import Config
from ..config.perception import PerceptionConfig
from ..interfaces.detection import PanelDetection
from ..interfaces.measurements import CameraFrame
from . import pose as pz
from .debug import DetectionDebug, draw_debug
from .features import image_features, match_descriptors, ratio_test
from .guided import guided_matches
from .hamming import load as load_knn2
from .homography import (
    corners_in_front,
    degeneracy_reason,
    enough_inliers,
    fit_homography,
    target_quad_px,
)
from .refine import EccRefiner, FeatureSupport
from .template import PanelTemplate, load_template, make_orb, to_gray, with_blurred_views
from .tracking import TemplateSubsets, prior_region, quad_width_px, scales_near, zoom_regions

__all__ = [
    "CameraPanelPose",
    "DetectionDebug",
    "PanelDetector",
    "draw_debug",
    "ratio_test",
]

FloatArray = NDArray[np.float64]
#: a matching stage's result: (H, panel points (N, 3), image points (N, 2), inlier mask) or why
#: it failed
_Stage = tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]] | str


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
        self._knn = load_knn2()  # compiled (or loaded from numba's cache) now, not on a frame
        self.last_debug = DetectionDebug()
        self.rejections: Counter[str] = Counter()
        self.n_detections = 0
        self._zoom_orb: cv2.ORB | None = None
        self._track_orb = make_orb(cfg, cfg.tracking.features, cfg.orb.image_levels)
        self._prior: tuple[float, tuple[int, ...], FloatArray] | None = None
        self._subsets = TemplateSubsets(template)
        self.tracking_fallbacks = 0
        """Frames where the tracked search failed and the full search ran."""
        self.tracked_detections = 0
        """Frames detected by the tracked search."""
        self._refiner = EccRefiner(cfg.refinement, template)
        b = cfg.blur_views
        self._blurred: PanelTemplate | None = (  # built now, not on a frame that needs it
            with_blurred_views(template, cfg, b.length_px, b.directions) if b.enabled else None
        )
        self._features: tuple[FloatArray, NDArray[np.uint8] | None] | None = None
        self._last_reject = ""
        self.blur_view_detections = 0
        """Frames whose homography came from the blurred-views match."""
        self.guided_detections = 0
        """Frames whose homography came from guided matching."""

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
        self._last_reject = key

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
            box = prior_region(prior, size, cfg.tracking)
            if box is None:
                return None
            x0, y0, x1, y1 = box
            scales = scales_near(tpl.widths_px, quad_width_px(prior), cfg.tracking.scale_window)
            region = gray[y0:y1, x0:x1]
            stage = self._match(region, self._track_orb, dbg, 1.0, (x0, y0), scales=scales)
        else:
            stage = self._match(gray, self._orb, dbg)
            if isinstance(stage, str):
                stage = self._recover(stage, size, dbg)
        if isinstance(stage, str):
            return None
        H, obj, uv, inl = stage
        n_in = int(inl.sum())
        if not enough_inliers(n_in, len(uv), m):
            # a far target: look again at the region the weak homography points at
            first = (dbg.matched_image_px, dbg.matched_template_px, dbg.inlier_mask)
            full_image = self._features
            zoomed = self._zoom(gray, H, uv[inl], dbg) if cfg.zoom.enabled else None
            if zoomed is None and prior is None:
                # a blurred, occluded or hazy target: the full image's features again
                self._features = full_image
                recovered = self._recover(stage, size, dbg)
                if not isinstance(recovered, str) and self._good(recovered):
                    zoomed = recovered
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
        reason = degeneracy_reason(H, size, obj[inl], tpl, pl)
        if reason is not None:
            self._reject(reason, "degenerate_homography")
            return None
        corners = tpl.corners_panel_m()
        dbg.quad_px = target_quad_px(H, tpl)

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
            support = FeatureSupport(obj, uv, n_in, m.ransac_threshold_px)
            out = self._refiner.refine(gray, K, rvec, tvec, support)
            if isinstance(out, str):
                dbg.correlation = self._refiner.last_correlation
                self._reject(out, "refinement_rejected")
                return None
            rvec, tvec, rho = out
            refined = True
            dbg.correlation = rho
            dbg.quad_px = pz.project(K, rvec, tvec, corners)

        # 7. plausibility of the final pose
        rms = pz.reprojection_rms_px(K, rvec, tvec, obj[inl], uv[inl])
        if refined and rms > pl.max_reprojection_rms_px:
            # the refinement corrected a poor feature fit (an occluded target): the inliers
            # are the matches the refined pose explains
            d = np.linalg.norm(pz.project(K, rvec, tvec, obj) - uv, axis=1)
            inl2 = d <= m.ransac_threshold_px
            if int(inl2.sum()) >= m.min_inliers:
                inl, n_in = inl2, int(inl2.sum())
                dbg.inlier_mask = inl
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
        scales: tuple[int, ...] | None = None,
        template: PanelTemplate | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]] | str:
        """Features, matches and robust homography on ``gray`` (stages 1-3).

        ``gray`` may be a region of the image enlarged by ``scale`` whose top-left pixel
        is at ``offset_px`` in the image; returned pixels are image pixels. ``scales``
        restricts the template to those scales. Returns
        ``(H, obj (N, 3), uv (N, 2), inlier mask)`` or the reason it failed.
        """
        train, subset = self._subsets.get(scales) if scales is not None else (None, None)
        self._features = image_features(gray, orb, scale, offset_px)
        return self._fit(
            self.template if template is None else template, dbg, record, subset, train
        )

    def _fit(
        self,
        template: PanelTemplate,
        dbg: DetectionDebug,
        record: bool = True,
        subset: NDArray[np.int64] | None = None,
        train: NDArray[np.uint8] | None = None,
    ) -> _Stage:
        """Matches of the last extracted features to ``template`` and their robust homography
        (stages 2-3); see :meth:`_match`."""
        m = self.cfg.matching
        assert self._features is not None
        fm = match_descriptors(*self._features, self._knn, template, m, subset, train)
        if record:
            dbg.n_keypoints = fm.n_keypoints
            dbg.image_keypoints_px = fm.keypoints_px
        if fm.n_keypoints < m.min_matches:
            if record:
                self._reject(f"only {fm.n_keypoints} keypoints in the image", "few_keypoints")
            return "few keypoints"
        uv, obj = fm.uv_px, fm.points_panel_m
        dbg.matched_image_px = uv
        dbg.matched_template_px = fm.template_px
        dbg.inlier_mask = np.zeros(len(uv), bool)
        if len(uv) < m.min_matches:
            if record:
                self._reject(f"{len(uv)} matches < min_matches {m.min_matches}", "few_matches")
            return "few matches"
        fit = fit_homography(obj, uv, m)
        if fit is None:
            if record:
                self._reject("no homography", "no_homography")
            return "no homography"
        H, inl = fit
        dbg.inlier_mask = inl
        return H, obj, uv, inl

    def _good(self, stage: _Stage) -> bool:
        """A matching stage with enough homography inliers."""
        return not isinstance(stage, str) and enough_inliers(
            int(stage[3].sum()), len(stage[2]), self.cfg.matching
        )

    def _recover(self, stage: _Stage, size: tuple[int, int], dbg: DetectionDebug) -> _Stage:
        """After a weak full-image match: the same features against the blurred template views,
        then guided matching from the best rough homography. Returns the first good stage, or
        ``stage`` unchanged."""
        cfg = self.cfg
        tried = [stage]
        out: _Stage = "not recovered"
        if cfg.blur_views.enabled:
            out = self._match_blurred(dbg)
            tried.append(out)
            if self._good(out):
                self.blur_view_detections += 1
        if not self._good(out) and cfg.guided.enabled:
            seeds = [t for t in tried if not isinstance(t, str)]
            if seeds:
                best = max(seeds, key=lambda t: int(t[3].sum()))
                if int(best[3].sum()) >= cfg.guided.min_seed_inliers:
                    out = self._guided(best[0], size, dbg)
                    self.guided_detections += self._good(out)
        if not self._good(out):
            return stage
        if isinstance(stage, str) and dbg.reason is not None:
            self.rejections[self._last_reject] -= 1  # not a rejection after all
            dbg.reason = None
        return out

    def _guided(self, H: FloatArray, size: tuple[int, int], dbg: DetectionDebug) -> _Stage:
        """Guided matching (:mod:`.guided`) of the last full-image features from the rough
        homography ``H``, then a robust refit, ``guided.rounds`` times."""
        g, m = self.cfg.guided, self.cfg.matching
        assert self._features is not None
        uv_all, desc = self._features
        if desc is None:
            return "no features"
        tpl = self._blurred if self._blurred is not None else self.template
        for _ in range(g.rounds):
            if not corners_in_front(H, tpl):
                return "guide behind the camera"
            quad = target_quad_px(H, tpl)
            scales = scales_near(tpl.widths_px, quad_width_px(quad), g.scale_window)
            subset = np.flatnonzero(np.isin(tpl.scale_index, scales)).astype(np.int64)
            fm = guided_matches(H, uv_all, desc, tpl, subset, g.radius_px, g.max_distance)
            if fm.n_matches < m.min_matches:
                return "few guided matches"
            fit = fit_homography(fm.points_panel_m, fm.uv_px, m)
            if fit is None:
                return "no guided homography"
            H, inl = fit
        out = (H, fm.points_panel_m, fm.uv_px, inl)
        if self._good(out):
            dbg.matched_image_px, dbg.matched_template_px = fm.uv_px, fm.template_px
            dbg.inlier_mask = inl
        return out

    def _match_blurred(self, dbg: DetectionDebug) -> _Stage:
        """The last full-image features matched to the template plus its blurred views (the
        debug record is kept only when this match is the better one)."""
        if self._features is None or self._features[1] is None or self._blurred is None:
            return "no features"
        saved = (dbg.matched_image_px, dbg.matched_template_px, dbg.inlier_mask)
        out = self._fit(self._blurred, dbg, record=False)
        if not self._good(out):
            dbg.matched_image_px, dbg.matched_template_px, dbg.inlier_mask = saved
        return out

    def _zoom(
        self,
        gray: NDArray[np.uint8],
        H: FloatArray,
        inlier_px: FloatArray,
        dbg: DetectionDebug,
    ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]] | None:
        """Second pass on the enlarged region where a weak first fit puts the target (the
        projected target, then the box of its inliers)."""
        z = self.cfg.zoom
        h_img, w_img = gray.shape
        if self._zoom_orb is None:
            self._zoom_orb = make_orb(self.cfg, z.features, self.cfg.orb.image_levels)
        for x0, y0, x1, y1 in zoom_regions(H, inlier_px, (w_img, h_img), self.template, z):
            f = max(1.0, min(z.factor, z.max_zoomed_px / max(x1 - x0, y1 - y0)))
            size_z = (round((x1 - x0) * f), round((y1 - y0) * f))
            region = gray[y0:y1, x0:x1]
            if f > 1.0:
                region = np.asarray(cv2.resize(region, size_z, interpolation=cv2.INTER_CUBIC))
                f = size_z[0] / (x1 - x0)
            out = self._match(region, self._zoom_orb, dbg, f, (x0, y0), record=False)
            if not isinstance(out, str) and self._good(out):
                return out
        return None
