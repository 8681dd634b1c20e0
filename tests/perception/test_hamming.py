"""The k = 2 Hamming search (``perception.hamming``) gives OpenCV's answer exactly.

The detector's matches (and so every pose) must not depend on which search ran: the compiled
search must return the distances and indices of ``cv2.BFMatcher(NORM_HAMMING).knnMatch(k=2)``,
equal distances resolved alike (exact equality: there is no tolerance on an index).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from iauv_toolbox.perception import hamming as hm


def _opencv_knn(q: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's matcher as the reference, padded like ``knn2`` where a row lacks a second."""
    dist = np.full((len(q), 2), hm.NO_MATCH, np.int64)
    idx = np.full((len(q), 2), -1, np.int64)
    for row in cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(q, t, k=2):
        for j, m in enumerate(row):
            dist[m.queryIdx, j], idx[m.queryIdx, j] = int(m.distance), m.trainIdx
    return dist, idx


@pytest.mark.parametrize("n_train", [1, 2, 7, 300])
def test_knn2_equals_opencv_knnmatch_with_ties(n_train: int) -> None:
    """Random descriptors plus exact duplicates (ties): identical distances and indices."""
    rng = np.random.default_rng(n_train)
    t = rng.integers(0, 256, (n_train, 32), dtype=np.uint8)
    if n_train > 3:
        t[n_train // 2] = t[1]  # two train rows at equal distance from every query
    q = rng.integers(0, 256, (200, 32), dtype=np.uint8)
    q[:20] = t[rng.integers(0, n_train, 20)]  # distance 0 matches
    q[20:40] = t[rng.integers(0, n_train, 20)] ^ np.uint8(1)  # one bit off
    ref_d, ref_i = _opencv_knn(q, t)
    for fn in (hm.knn2, hm.knn2_opencv):
        d, i = fn(q, t)
        np.testing.assert_array_equal(d, ref_d)
        np.testing.assert_array_equal(i, ref_i)


def test_knn2_on_real_orb_descriptors_equals_opencv() -> None:
    """ORB descriptors of a textured image against themselves shifted: OpenCV's answer."""
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (240, 320), dtype=np.uint8), (0, 0), 1.5)
    orb = cv2.ORB.create(nfeatures=400)
    _, d1 = orb.detectAndCompute(img, None)
    _, d2 = orb.detectAndCompute(np.ascontiguousarray(img[5:, 7:]), None)
    ref_d, ref_i = _opencv_knn(d1, d2)
    d, i = hm.knn2(d1, d2)
    np.testing.assert_array_equal(d, ref_d)
    np.testing.assert_array_equal(i, ref_i)


def test_the_detector_gets_the_compiled_search() -> None:
    """numba is a dependency: the search the detector loads is the compiled one (else the
    comparisons above would only compare OpenCV with itself)."""
    assert hm.COMPILED
    assert hm.load() is hm.knn2_compiled
    assert hm._knn2_compiled is not None


def test_knn2_rejects_mismatched_descriptors() -> None:
    """Descriptors of different lengths or types are an error, not a silent reshape."""
    with pytest.raises(ValueError, match="descriptors"):
        hm.knn2(np.zeros((3, 32), np.uint8), np.zeros((3, 16), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        hm.knn2(np.zeros((3, 32), np.float32), np.zeros((3, 32), np.float32))


def test_knn2_with_no_query_or_no_train_rows_is_empty() -> None:
    """No descriptors: no neighbours (index -1), no error."""
    d, i = hm.knn2(np.zeros((0, 32), np.uint8), np.zeros((5, 32), np.uint8))
    assert d.shape == (0, 2) and i.shape == (0, 2)
    d, i = hm.knn2(np.zeros((3, 32), np.uint8), np.zeros((0, 32), np.uint8))
    assert (i == -1).all()
