"""Panel detector configuration (paper §4.1).

The detector (``iauv_toolbox.perception``) matches ORB features of the camera image against
ORB features of the template image taken at several scales, fits a RANSAC homography,
solves planar PnP (IPPE + Levenberg-Marquardt), refines the homography photometrically
(ECC) and checks the result before it hands a :class:`~iauv_toolbox.interfaces.PanelDetection`
to the estimator. The target's metric size and template file are in ``panel.target``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from .base import StrictModel


class OrbConfig(StrictModel):
    """ORB feature extraction (Rublee et al. 2011), same settings for template and image."""

    image_features: int = Field(1000, ge=50, le=20000)
    """Maximum number of keypoints extracted from a camera image [-]."""
    template_features_per_scale: int = Field(150, ge=20, le=5000)
    """Maximum number of keypoints extracted from each template scale [-]. 120 saved about
    0.5 ms per frame but lost the one long-range detection that maps the panel in turbid
    water (hard profile, seed 1: no detection in 42 s, where 150 detects at 38 s)."""
    scale_factor: float = Field(1.2, gt=1.0, le=2.0)
    """Ratio between ORB pyramid levels [-]."""
    image_levels: int = Field(3, ge=1, le=16)
    """ORB pyramid levels on the camera image [-]."""
    template_levels: int = Field(2, ge=1, le=16)
    """ORB pyramid levels on each template scale [-]."""
    patch_size_px: int = Field(15, ge=7, le=63)
    """ORB descriptor patch size (also the border left out) [px]; small patches keep keypoints
    on a target only ~60 px wide (4 m away)."""
    fast_threshold: int = Field(7, ge=1, le=100)
    """FAST corner threshold [grey levels]. Low, for the faint corners of a target seen
    through turbid water at range (12 was faster but, with 120 template features, missed the
    hard profile's long-range detections)."""
    score: Literal["harris", "fast"] = "harris"
    """Keypoint ranking: Harris response (stabler) or FAST score (cheaper) [-]."""


class TemplateConfig(StrictModel):
    """How the template image is turned into features at several scales (an image pyramid)."""

    widths_px: tuple[int, ...] = (500, 312, 195, 122, 76)
    """Template widths the features are computed at [px]. Together with the image pyramid they
    must cover the target's size in the image over the whole approach: ~60 px at 4 m to
    ~500 px at the 0.7 m pre-docking point for the default 0.40 m target and camera (the
    image pyramid extends the largest scale by scale_factor^(image_levels - 1), to ~720 px).
    Every extra scale costs matching time."""
    min_keypoints: int = Field(40, ge=4)
    """A template yielding fewer keypoints in total is rejected as featureless [-]."""

    @model_validator(mode="after")
    def _widths(self) -> TemplateConfig:
        if not self.widths_px or any(w < 16 for w in self.widths_px):
            raise ValueError("perception.template.widths_px must be non-empty, each >= 16 px")
        return self


class MatchingConfig(StrictModel):
    """Descriptor matching and the RANSAC homography."""

    ratio: float = Field(0.8, gt=0.0, le=1.0)
    """Lowe ratio test: best / second-best Hamming distance must be below this [-]."""
    same_place_tol_m: float = Field(0.004, ge=0.0)
    """Two best candidates closer than this on the target are one corner at two template
    scales, not an ambiguity: the ratio test lets such a match pass [m]."""
    same_place_max_distance: int = Field(48, ge=0, le=256)
    """... but only when the best Hamming distance is at most this (out of 256 bits) [-]."""
    min_matches: int = Field(15, ge=4)
    """Minimum matched keypoints (after the ratio test) for a detection (paper §4.1) [-]."""
    min_inliers: int = Field(12, ge=4)
    """Minimum RANSAC homography inliers [-]."""
    min_inlier_ratio: float = Field(0.15, gt=0.0, le=1.0)
    """Minimum fraction of matches that are homography inliers [-]."""
    robust_method: Literal["ransac", "usac_magsac", "usac_fast", "usac_default"] = "usac_magsac"
    """Robust homography estimator: OpenCV's RANSAC, or a USAC variant (MAGSAC++ is robust
    to many outliers and ~5x faster than RANSAC on a far target's matches) [-]."""
    ransac_threshold_px: float = Field(3.0, gt=0.0)
    """RANSAC reprojection threshold [px]."""
    ransac_max_iters: int = Field(2000, ge=10)
    """RANSAC iteration cap [-]."""
    ransac_seed: int = Field(0, ge=-1)
    """Seed OpenCV's RNG before each RANSAC so an image always gives the same answer
    (-1: leave OpenCV's process-wide RNG alone) [-]."""
    ransac_confidence: float = Field(0.995, gt=0.0, lt=1.0)
    """RANSAC confidence [-]."""


class BlurViewsConfig(StrictModel):
    """Second match against motion-blurred views of the template: when the full-image search
    finds too few homography inliers (and the zoomed second look, when tried, failed too), the
    image's descriptors (already computed) are matched again against the template's features
    plus those of its views blurred by a linear kernel in several directions (a camera moving
    during the exposure smears the fine texture the sharp template's descriptors encode).
    Costs one more descriptor search (~5x the template's descriptors) on the frames the first
    search failed, none on the others.

    Off by default, with ``guided``: together they find 81 % instead of 44 % of synthetic
    1-3 m frames with a quarter of the target hidden and 5-9 px of blur, 31 % instead of 19 %
    under every condition at once, 0 false positives in 260 seabed scenes
    (``benchmarks/detector_robustness.py``); but a frame without the target, every frame of a
    search, costs about twice as much (median 8.4 -> 17.9 ms on one thread), and beyond 3 m
    some recovered frames are 2-3.4 % of the range off, which the mission's mapping at long
    range has not been measured with."""

    enabled: bool = False
    """Try the blurred-views match."""
    length_px: float = Field(9.0, gt=1.0, le=31.0)
    """Blur length applied to each template scale [px of that scale]."""
    directions: int = Field(4, ge=1, le=16)
    """Blur directions, evenly spread over 180 deg [-]."""


class GuidedMatchingConfig(StrictModel):
    """Guided matching: when the full-image matches give only a weak homography, the template
    keypoints it projects into the image are paired with the image keypoints near them whose
    descriptors are close (no ratio test, a geometric gate instead) and the homography is fit
    again on those pairs. It recovers the targets whose true matches the ratio test mostly
    rejected (blur, occlusion, haze); on clutter the rough fit predicts nothing that matches.
    Off by default (see ``blur_views``)."""

    enabled: bool = False
    """Try guided matching after a weak first fit."""
    min_seed_inliers: int = Field(6, ge=4)
    """Inliers the weak homography needs to be used as a guide [-]."""
    radius_px: float = Field(8.0, gt=0.0)
    """An image keypoint is paired with template keypoints projected at most this far [px]."""
    max_distance: int = Field(48, ge=0, le=256)
    """Largest Hamming distance of a guided pair [bits of 256]."""
    scale_window: float = Field(2.0, gt=1.0, le=8.0)
    """Template scales between the guided target width / window and width x window are
    used [-]."""
    rounds: int = Field(2, ge=1, le=5)
    """Guided matching and refit rounds (each from the last fit) [-]."""


class ZoomConfig(StrictModel):
    """Second look at a small, far target: when the full image gives a homography with too few
    inliers, the region it points at is cut out, enlarged and matched again."""

    enabled: bool = True
    """Try the zoomed second pass."""
    factor: float = Field(2.5, gt=1.0, le=6.0)
    """Enlargement of the region [-]."""
    min_inliers: int = Field(5, ge=4)
    """First-pass homography inliers needed to locate the region [-]."""
    max_region_px: int = Field(220, ge=32)
    """Only regions (target box plus margin) up to this size are zoomed [px]."""
    min_region_px: int = Field(80, ge=16)
    """The box around the target (before the margin) is grown to at least this size [px]."""
    margin: float = Field(0.4, ge=0.0, le=2.0)
    """Margin added around the projected target, as a fraction of its size [-]."""
    features: int = Field(500, ge=50)
    """ORB keypoints extracted from the enlarged region [-]."""
    max_zoomed_px: int = Field(560, ge=32)
    """The enlargement is reduced so that the enlarged region is at most this large (a large
    region is searched again at about its own resolution, with all the keypoints on it) [px]."""


class TrackingConfig(StrictModel):
    """Use the last detection as a prior: match only in the region where the target was and
    only against template scales near its last size (several times cheaper, fewer false
    matches). Falls back to the full search on the same frame when the tracked search fails.
    Time is the frames' stamps, never the wall clock."""

    enabled: bool = True
    """Track between frames in :meth:`PanelDetector.detect`."""
    max_age_s: float = Field(0.5, gt=0.0)
    """The prior is used for frames stamped at most this long after the last detection [s]."""
    region_margin: float = Field(0.6, ge=0.0, le=5.0)
    """The search region is the last projected target grown by this fraction of its size on
    each side [-]."""
    scale_window: float = Field(2.0, gt=1.0, le=8.0)
    """Template scales between last width / window and last width x window are matched [-]."""
    features: int = Field(500, ge=50, le=20000)
    """Maximum number of ORB keypoints extracted from the tracked region [-]: the region is
    mostly target, so half the full image's keypoints suffice (and cost half the matching)."""


class RefinementConfig(StrictModel):
    """Photometric (ECC) refinement of the homography and verification by correlation."""

    enabled: bool = True
    """Refine the feature homography with ECC (cv2.findTransformECC) before the final PnP."""
    max_template_width_px: int = Field(160, ge=32, le=2000)
    """The template is resampled to its size in the image, at most this wide [px]."""
    min_template_width_px: int = Field(48, ge=16)
    """... and at least this wide [px]."""
    iterations: int = Field(30, ge=1, le=500)
    """ECC iteration cap [-]."""
    epsilon: float = Field(1e-4, gt=0.0)
    """ECC convergence threshold on the warp increment [-]."""
    gauss_filter_px: int = Field(3, ge=1, le=15)
    """ECC Gaussian pre-filter size (odd) [px]."""
    min_correlation: float = Field(0.55, ge=-1.0, le=1.0)
    """Reject the detection when the template and the warped image correlate less than this
    (zero-mean normalised correlation over the visible target) [-]."""
    max_corner_shift_px: float = Field(8.0, gt=0.0)
    """Reject when ECC moves any visible target corner farther than this from the feature
    solution (it converged elsewhere) [px]."""
    max_verified_shift_px: float = Field(40.0, gt=0.0)
    """... unless it moved them at most this far and its homography explains at least
    ``min_verified_support`` times as many feature matches (within the RANSAC threshold) as
    the feature fit had inliers: then the feature fit was the poor one (an occluded target's
    inliers on one part of it extrapolate badly) and the ECC result is kept [px]."""
    min_verified_support: float = Field(1.0, gt=0.0)
    """See ``max_verified_shift_px`` [-]."""
    min_visible_fraction: float = Field(0.25, gt=0.0, le=1.0)
    """Fraction of the target that must be inside the image for ECC to run [-]."""
    gain_normalisation_px: float = Field(0.0, ge=0.0)
    """When positive, the template and the image are divided by their Gaussian-smoothed
    selves (this sigma) before ECC, so that uneven lighting (a spotlight gradient, vignetting,
    backscatter) does not pull the alignment; 0: off [px of the resampled template]. Measured
    with 20: on the synthetic scenes it halved the position error under uneven lighting and
    blur, on rendered frames it lowered the position error at 2-4 m by 20-45 % but raised the
    orientation error (to 1.4 deg on one 2 m view, from under 0.2): off by default."""
    occluded_min_correlation: float = Field(0.4, ge=-1.0, le=1.0)
    """A plain ECC correlation between this and ``min_correlation`` (an occluder hides part of
    the target) is not rejected outright: the occlusion-masked ECC below must then reach
    ``min_correlation`` on the unoccluded part [-]."""
    robust_below_correlation: float = Field(0.8, ge=-1.0, le=1.0)
    """When the plain ECC reaches less than this correlation, it is run again with the
    pixels that disagree with the template masked out (an occluder in front of the target: a
    manipulator arm, a fish), and that result is kept when it passes the same checks [-]."""
    occlusion_residual: float = Field(1.0, gt=0.0)
    """Pixels whose normalised grey levels (zero mean, unit standard deviation over the target)
    differ from the template's by more than this are taken as occluded [standard deviations]."""
    occlusion_smoothing_px: float = Field(2.0, ge=0.0)
    """Gaussian sigma applied to both normalised images before they are compared, so that a
    small misalignment of the feature pose is not taken for occlusion [template px]."""
    min_unoccluded_fraction: float = Field(0.6, gt=0.0, le=1.0)
    """The occlusion-masked ECC runs only when at least this fraction of the target is left
    unmasked; below, the plain ECC's result stands [-]."""


class PlausibilityConfig(StrictModel):
    """Rejection of degenerate homographies and implausible poses."""

    min_target_area_px: float = Field(1200.0, gt=0.0)
    """The projected target (whole quad) must cover at least this many pixels [px^2]."""
    max_homography_condition: float = Field(1.0e7, gt=1.0)
    """Upper limit on the condition number of the (pixel-normalised) homography [-]."""
    min_support_fraction: float = Field(0.04, gt=0.0, le=1.0)
    """The homography inliers' convex hull must cover at least this fraction of the target's
    area (a pose from a small cluster of points is ill-conditioned) [-]."""
    max_reprojection_rms_px: float = Field(2.5, gt=0.0)
    """RMS reprojection error of the inliers under the final pose [px]."""
    min_range_m: float = Field(0.2, gt=0.0)
    """Nearest plausible camera-to-target distance [m]."""
    max_range_m: float = Field(8.0, gt=0.0)
    """Farthest plausible camera-to-target distance [m]."""
    max_view_angle_deg: float = Field(65.0, gt=0.0, lt=90.0)
    """Largest angle between the viewing ray and the target normal (target facing the camera) [deg]."""
    max_relative_tilt_deg: float = Field(30.0, gt=0.0, le=180.0)
    """Largest roll or pitch of the panel relative to the vehicle body (the panel is upright and
    the vehicle passively stable) [deg]; only applied when detecting in the body frame."""

    @model_validator(mode="after")
    def _ranges(self) -> PlausibilityConfig:
        if self.min_range_m >= self.max_range_m:
            raise ValueError("perception.plausibility.min_range_m must be < max_range_m")
        return self


class CovarianceConfig(StrictModel):
    """Measurement covariance handed to the EKF.

    First-order model in the camera frame, two terms:

    * random: ``sigma_px^2 D (J^T J)^-1 D`` with J the Jacobian of the inlier reprojections
      with respect to the pose (rotation vector, translation), sigma_px the inliers' RMS
      residual (floored) and D = diag(k_rot I3, k I3) the ratios of the refined pose's errors
      to what the features alone would give; it shrinks with the number and spread of inliers;
    * systematic: an error of the target's apparent size that does not average out over
      keypoints (blur, texture filtering, haze, focal-length error) moves the pose along the
      line of sight: ``(r sigma_sys / w_px)^2 u u^T`` on the translation, with r the range,
      w_px the target's width in the image and u the unit line of sight; it grows with
      range squared.

    Both grow with range (a smaller target) and fewer inliers. The sum is mapped to the body
    frame ``[position, rpy]`` by the pose Jacobian and a floor is added.
    ``tests/perception`` checks the model against the errors on rendered frames (NEES).
    """

    pixel_sigma_floor_px: float = Field(0.5, gt=0.0)
    """Lower bound on the per-keypoint pixel noise [px]."""
    refined_scale: float = Field(0.5, gt=0.0)
    """k for the translation when the ECC refinement was applied [-] (features alone: 1)."""
    refined_rotation_scale: float = Field(0.1, gt=0.0)
    """k for the rotation when the ECC refinement was applied [-]: the photometric fit pins
    the perspective (orientation) far better than the keypoints do."""
    systematic_px: float = Field(0.4, ge=0.0)
    """sigma_sys: error of the target's apparent width [px]."""
    position_floor_m: float = Field(0.002, ge=0.0)
    """Standard deviation added to each position axis [m]."""
    angle_floor_deg: float = Field(0.1, ge=0.0)
    """Standard deviation added to each angle [deg]."""


class PerceptionConfig(StrictModel):
    """ORB panel detector."""

    landmark_id: str = "panel"
    """Identifier of the landmark the detections are of (EKF-SLAM landmark key)."""
    orb: OrbConfig = OrbConfig()
    """ORB feature extraction."""
    template: TemplateConfig = TemplateConfig()
    """Template feature pyramid."""
    matching: MatchingConfig = MatchingConfig()
    """Matching and homography."""
    blur_views: BlurViewsConfig = BlurViewsConfig()
    """Second match against motion-blurred views of the template."""
    guided: GuidedMatchingConfig = GuidedMatchingConfig()
    """Guided matching from a weak homography."""
    zoom: ZoomConfig = ZoomConfig()
    """Zoomed second pass for far targets."""
    tracking: TrackingConfig = TrackingConfig()
    """Frame-to-frame prior."""
    refinement: RefinementConfig = RefinementConfig()
    """Photometric refinement and verification."""
    plausibility: PlausibilityConfig = PlausibilityConfig()
    """Degeneracy and plausibility checks."""
    covariance: CovarianceConfig = CovarianceConfig()
    """Measurement covariance model."""
    max_image_pixels: int = Field(40_000_000, ge=4096)
    """Images larger than this are refused (``iauv detect`` on a huge file) [px]."""
