"""Pipeline stage 1-2: ORB keypoints of an image and their matches to the template.

``match_features`` extracts ORB keypoints and descriptors of a grey image (or a region of
it), matches them k = 2 against the template's multi-scale descriptors (Hamming distance) and
keeps the matches that pass Lowe's ratio test, as 3-D (panel frame) <-> 2-D (image pixel)
correspondences. ``image_features`` and ``match_descriptors`` are its two halves, so that one
image's descriptors can be matched again (against the blurred template views) without
extracting them twice.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..config.perception import MatchingConfig
from .hamming import Knn2
from .template import PanelTemplate

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FeatureMatches:
    """Keypoints of an image and those of them matched to the template.

    Attributes
    ----------
    keypoints_px : (K, 2) all keypoints, image pixels (pixel centres at integers).
    uv_px : (N, 2) matched keypoints, image pixels.
    points_panel_m : (N, 3) the template points they match, panel frame [m].
    template_px : (N, 2) the template points they match, full-resolution template pixels.
    """

    keypoints_px: FloatArray
    uv_px: FloatArray
    points_panel_m: FloatArray
    template_px: FloatArray

    @property
    def n_keypoints(self) -> int:
        return int(self.keypoints_px.shape[0])

    @property
    def n_matches(self) -> int:
        return int(self.uv_px.shape[0])


def ratio_test(
    knn: Sequence[Sequence[cv2.DMatch]],
    template_points_m: FloatArray,
    ratio: float,
    same_place_tol_m: float,
    same_place_max_distance: float,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Lowe's ratio test on OpenCV's k = 2 matches (``knnMatch``): :func:`ratio_test_arrays`
    on their distances and indices. Returns (query, train) indices."""
    # one pass over the DMatch objects (they are slow to touch from Python)
    rows = [
        (p[0].queryIdx, p[0].trainIdx, p[1].trainIdx, p[0].distance, p[1].distance)
        for p in knn
        if len(p) == 2
    ]
    if not rows:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    r = np.array(rows, np.float64)
    q_idx, t_idx = ratio_test_arrays(
        r[:, 3:],
        r[:, 1:3].astype(np.int64),
        template_points_m,
        ratio,
        same_place_tol_m,
        same_place_max_distance,
    )
    return r[q_idx, 0].astype(np.int64), t_idx


def ratio_test_arrays(
    distances: NDArray[np.generic],
    indices: NDArray[np.generic],
    template_points_m: FloatArray,
    ratio: float,
    same_place_tol_m: float,
    same_place_max_distance: float,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Lowe's ratio test on k = 2 matches, scale-pyramid aware.

    A match passes when ``best < ratio * second``, or when both candidates are the same spot of
    the target (within ``same_place_tol_m``) and the best is a close match (Hamming distance
    <= ``same_place_max_distance``): the template holds each corner at several scales, and two
    scales of one corner are not an ambiguity.

    Parameters
    ----------
    distances : (N, 2) best and second-best Hamming distance of each query descriptor.
    indices : (N, 2) their train (template) indices; a row whose second index is negative
        (no second neighbour) never passes.
    template_points_m : (M, 3) template points of the train indices, panel frame [m].

    Returns
    -------
    (query, train) indices of the passing matches.
    """
    a = np.asarray(indices, np.int64).reshape(-1, 2)
    d = np.asarray(distances, np.float64).reshape(-1, 2)
    q = np.flatnonzero(a[:, 1] >= 0)
    a, d = a[q], d[q]
    gap = np.linalg.norm(template_points_m[a[:, 0]] - template_points_m[a[:, 1]], axis=1)
    ok = (d[:, 0] < ratio * d[:, 1]) | (
        (gap < same_place_tol_m) & (d[:, 0] <= same_place_max_distance)
    )
    return q[ok].astype(np.int64), a[ok, 0]


def image_features(
    gray: NDArray[np.uint8],
    orb: cv2.ORB,
    scale: float = 1.0,
    offset_px: tuple[float, float] = (0.0, 0.0),
) -> tuple[FloatArray, NDArray[np.uint8] | None]:
    """ORB keypoints (image pixels) and descriptors of ``gray``.

    Parameters
    ----------
    gray : (h, w) uint8 image, or a region of the image enlarged by ``scale`` whose top-left
        pixel is at ``offset_px`` in the image; returned pixels are image pixels.
    orb : the ORB extractor.

    Returns
    -------
    ``(keypoints (K, 2) [px], descriptors (K, 32) uint8 or None)``.
    """
    kps, desc = orb.detectAndCompute(gray, None)
    uv_all = np.asarray(cv2.KeyPoint.convert(kps), dtype=np.float64).reshape(-1, 2)
    # region pixel -> image pixel (pixel centres at integers)
    uv_all = (uv_all + 0.5) / scale - 0.5 + np.asarray(offset_px)
    return uv_all, (None if desc is None else np.asarray(desc, np.uint8))


def match_descriptors(
    uv_all: FloatArray,
    desc: NDArray[np.uint8] | None,
    knn: Knn2,
    template: PanelTemplate,
    cfg: MatchingConfig,
    subset: NDArray[np.int64] | None = None,
    train: NDArray[np.uint8] | None = None,
) -> FeatureMatches:
    """Ratio-tested matches of image keypoints ``uv_all`` (descriptors ``desc``) to the
    template; see :func:`match_features` for the parameters."""
    empty = np.zeros((0, 2))
    if desc is None or len(uv_all) < 2:
        return FeatureMatches(uv_all, empty, np.zeros((0, 3)), empty)
    if subset is None:
        train_d, points = template.descriptors, template.points_panel_m
    else:
        train_d = train if train is not None else template.descriptors[subset]
        points = template.points_panel_m[subset]
    dist, nn = knn(desc, train_d)
    q_idx, t_idx = ratio_test_arrays(
        dist,
        nn,
        points,
        cfg.ratio,
        cfg.same_place_tol_m,
        cfg.same_place_max_distance,
    )
    if subset is not None:
        t_idx = subset[t_idx]
    return FeatureMatches(
        keypoints_px=uv_all,
        uv_px=uv_all[q_idx].reshape(-1, 2),
        points_panel_m=template.points_panel_m[t_idx].reshape(-1, 3),
        template_px=template.points_px[t_idx].reshape(-1, 2),
    )


def match_features(
    gray: NDArray[np.uint8],
    orb: cv2.ORB,
    knn: Knn2,
    template: PanelTemplate,
    cfg: MatchingConfig,
    scale: float = 1.0,
    offset_px: tuple[float, float] = (0.0, 0.0),
    subset: NDArray[np.int64] | None = None,
    train: NDArray[np.uint8] | None = None,
) -> FeatureMatches:
    """ORB keypoints of ``gray`` and their ratio-tested matches to the template.

    Parameters
    ----------
    gray : (h, w) uint8 image, or a region of the image enlarged by ``scale`` whose top-left
        pixel is at ``offset_px`` in the image; returned pixels are image pixels.
    orb : the ORB extractor.
    knn : the k = 2 Hamming nearest-neighbour search (:func:`.hamming.load`).
    template : the target's features.
    cfg : matching settings (ratio test).
    subset : template keypoint indices to match against (all when ``None``).
    train : ``template.descriptors[subset]`` when the caller keeps it (saves a copy a frame).

    Returns
    -------
    The keypoints and matches (none when the image has no descriptors).
    """
    uv_all, desc = image_features(gray, orb, scale, offset_px)
    return match_descriptors(uv_all, desc, knn, template, cfg, subset, train)
