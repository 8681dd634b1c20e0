"""Pipeline stage 2: brute-force k = 2 nearest neighbours of binary (ORB) descriptors.

``knn2(query, train)`` returns, for every query descriptor, the two train descriptors of least
Hamming distance, as arrays ``(distances (N, 2), indices (N, 2))``: the answer of OpenCV's
``cv2.batchDistance(..., NORM_HAMMING, K=2)`` (what ``BFMatcher.knnMatch(k=2)`` runs), equal
distances resolved the same way (the lower train index first), a missing second neighbour
(one train descriptor) as distance ``NO_MATCH`` and index ``-1``.

With numba installed the search is a compiled loop over 64-bit words whose bit count LLVM
turns into the CPU's ``popcnt``: about 3x faster on one thread than the OpenCV wheels, whose
Hamming distance is not dispatched to ``popcnt``. Without numba, OpenCV's
``batchDistance`` answers. Either way no ``cv2.DMatch`` objects are made (reading them from
Python costs as much as a third of the search). The kernel is compiled (or loaded from
numba's disk cache) on the first :func:`load`, which the detector calls when it is built, so
that the first frame does not pay for it.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

COMPILED = importlib.util.find_spec("numba") is not None
"""True if numba is installed (the compiled search is used; numba is imported by the first
:func:`load`, not with this module: importing it costs some tenths of a second)."""

NO_MATCH = 1 << 30
"""Distance reported for a missing neighbour (fewer than two train descriptors) [-]."""

Knn2 = Callable[[NDArray[np.uint8], NDArray[np.uint8]], tuple[NDArray[np.int32], NDArray[np.int32]]]

_M1 = np.uint64(0x5555555555555555)
_M2 = np.uint64(0x3333333333333333)
_M4 = np.uint64(0x0F0F0F0F0F0F0F0F)
_H01 = np.uint64(0x0101010101010101)


def _popcount64(x: np.uint64) -> np.uint64:
    """Set bits of a 64-bit word (the SWAR count, which LLVM compiles to ``popcnt``)."""
    x = x - ((x >> np.uint64(1)) & _M1)
    x = (x & _M2) + ((x >> np.uint64(2)) & _M2)
    x = (x + (x >> np.uint64(4))) & _M4
    return (x * _H01) >> np.uint64(56)


def _knn2_words(
    q: NDArray[np.uint64], t: NDArray[np.uint64]
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """k = 2 nearest train rows of each query row (descriptors as 64-bit words).

    A distance replaces a kept one only when strictly smaller, so of equal distances the
    lower train index is kept, as in OpenCV."""
    n, m, w = q.shape[0], t.shape[0], q.shape[1]
    dist = np.full((n, 2), NO_MATCH, np.int32)
    idx = np.full((n, 2), -1, np.int32)
    for i in range(n):
        b0, b1, i0, i1 = NO_MATCH, NO_MATCH, -1, -1
        for j in range(m):
            s = 0
            for k in range(w):
                s += int(_popcount(q[i, k] ^ t[j, k]))
            if s < b0:
                b1, i1, b0, i0 = b0, i0, s, j
            elif s < b1:
                b1, i1 = s, j
        dist[i, 0], dist[i, 1], idx[i, 0], idx[i, 1] = b0, b1, i0, i1
    return dist, idx


#: the bit count ``_knn2_words`` calls: the plain function, or its numba compilation once
#: :func:`load` has run (numba resolves it when it compiles ``_knn2_words``)
_popcount: Any = _popcount64
_knn2_compiled: Any = None


def _compile() -> None:
    """Compile the search with numba (or load it from numba's disk cache)."""
    global _popcount, _knn2_compiled
    import numba

    _popcount = numba.njit(cache=True, inline="always")(_popcount64)
    _knn2_compiled = numba.njit(cache=True, nogil=True, boundscheck=False)(_knn2_words)
    z = np.zeros((2, 4), np.uint64)
    _knn2_compiled(z, z)


def knn2_opencv(
    query: NDArray[np.uint8], train: NDArray[np.uint8]
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """OpenCV's answer (``batchDistance``, Hamming, K = 2); missing neighbours as in
    :func:`knn2`."""
    dist, idx = cv2.batchDistance(query, train, cv2.CV_32S, normType=cv2.NORM_HAMMING, K=2)
    n = len(query)
    out_d = np.full((n, 2), NO_MATCH, np.int32)
    out_i = np.full((n, 2), -1, np.int32)
    k = min(2, np.asarray(idx).reshape(n, -1).shape[1])  # (N, 1) when train has one row
    out_d[:, :k] = np.asarray(dist).reshape(n, -1)[:, :k]
    out_i[:, :k] = np.asarray(idx).reshape(n, -1)[:, :k]
    out_d[out_i < 0] = NO_MATCH
    return out_d, out_i


def knn2_compiled(
    query: NDArray[np.uint8], train: NDArray[np.uint8]
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """The compiled search (numba, after :func:`load`); descriptors whose length is not a
    multiple of 8 bytes, or before :func:`load`, go to OpenCV."""
    if _knn2_compiled is None or query.shape[1] % 8 or query.shape[1] != train.shape[1]:
        return knn2_opencv(query, train)
    q = np.ascontiguousarray(query).view(np.uint64)
    t = np.ascontiguousarray(train).view(np.uint64)
    dist, idx = _knn2_compiled(q, t)
    return dist, idx


_loaded: list[Knn2] = []


def load() -> Knn2:
    """The fastest k = 2 search available (compiled on the first call in a process)."""
    if not _loaded:
        fn: Knn2 = knn2_opencv
        if COMPILED:
            _compile()
            fn = knn2_compiled
        _loaded.append(fn)
    return _loaded[0]


def knn2(
    query: NDArray[np.uint8], train: NDArray[np.uint8]
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """For every row of ``query`` (N, B) the two rows of ``train`` (M, B) of least Hamming
    distance: ``(distances (N, 2), indices (N, 2))``, ``NO_MATCH`` / ``-1`` where ``M < 2``.

    Parameters
    ----------
    query : (N, B) uint8 binary descriptors.
    train : (M, B) uint8 binary descriptors, M >= 1.
    """
    if query.ndim != 2 or train.ndim != 2 or query.shape[1] != train.shape[1]:
        raise ValueError(
            f"descriptors must be (N, B) and (M, B) uint8 arrays, are {query.shape} and "
            f"{train.shape}"
        )
    if query.dtype != np.uint8 or train.dtype != np.uint8:
        raise ValueError(f"descriptors must be uint8, are {query.dtype} and {train.dtype}")
    if len(train) == 0 or len(query) == 0:
        return np.full((len(query), 2), NO_MATCH, np.int32), np.full((len(query), 2), -1, np.int32)
    return load()(query, train)
