"""Compiled per-pixel passes of the simulated camera (numba), bit for bit OpenCV's.

:class:`sim.camera.CameraRenderer` turns the colour and depth buffers of a render pass into the
8-bit image with the water model, the sensor noise and the rounding. Written as OpenCV passes
(``sim.camera._water``) every step reads and writes a whole float32 buffer; here all steps of
an image row run one after the other on a row-sized buffer that stays in the L1 cache, and the
result is written straight into the flipped (top-down) output rows. The kernels, by the names
:func:`load` returns them:

1. ``exponent_rows``: ``-beta_c r = (-beta_c ray zd) / (depth + zc)`` per channel
   (``cv2.add`` of a scalar, then ``cv2.divide``); the transmission is then ``cv2.exp`` of it
   (OpenCV's own float32 exponential, which is not the C library's and is kept as is);
2. ``shade_rows``: ``255 I^(1/2) = (255^2 B + t (255^2 J - 255^2 B))^(1/2)`` (look-up table,
   add, multiply, add, square root, as ``_water``) or the rendered value as is, then the noise
   ``n std + v`` as ``cv2.scaleAdd`` computes it, and ``cv2.convertScaleAbs``'s rounding:
   ``|v|`` rounded half to even and saturated to [0, 255];
3. ``water_rows`` / ``finish_rows``: the same split in two around a ``cv2.remap``
   (a plant camera's intrinsics, resampled before the noise).

Every operation is the float32 operation OpenCV performs, in the same order, so the image is
the same bit for bit (``tests/sim/test_camera_kernels.py`` compares them). OpenCV's
``scaleAdd`` rounds once (a fused multiply-add) where the CPU has FMA instructions: which one it
does is probed once, at import, and the kernels do the same (:data:`SCALEADD_FUSED`).

The kernels are compiled on the first :func:`load` (or loaded from numba's disk cache), which
the renderer calls when it is made.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np


def _scaleadd_fused() -> bool:
    """Does ``cv2.scaleAdd`` round ``a alpha + b`` once (FMA) on this machine?

    ``a = alpha = 1 + 2^-12``, ``b = -1``: the exact ``a alpha + b = 2^-11 + 2^-24`` is a
    float32, which a separately rounded product (a multiple of 2^-23 above 1) cannot give.
    """
    e = np.float32(1.0 + 2.0**-12)
    a = np.full((1, 64), e, np.float32)
    b = np.full((1, 64), -1.0, np.float32)
    out = np.asarray(cv2.scaleAdd(a, float(e), b))
    return bool(np.all(out == np.float32(2.0**-11 + 2.0**-24)))


SCALEADD_FUSED = _scaleadd_fused()
"""True if OpenCV's ``scaleAdd`` is a fused multiply-add here (the kernels then use one)."""


# The kernels, written as plain Python over rows of interleaved channels, (rows, 3 W), so that
# every inner loop runs over contiguous memory with unit stride and LLVM vectorises it; the
# noise bank is passed whole with the row and column (3 j) of its crop. ``load`` compiles them
# (numba resolves the module globals ``_fma32`` and ``_finish_row`` when it compiles a caller,
# so these are set to their compiled versions first).


def _fma32_py(a: Any, b: Any, c: Any) -> Any:
    """``a b + c`` (the plain-Python stand-in of the compiled intrinsic, which rounds once;
    this one rounds twice, through float64)."""
    return np.float32(np.float64(a) * np.float64(b) + np.float64(c))


def _finish_row_py(
    v: Any, nrow: Any, j3: Any, std: Any, has_noise: Any, fused: Any, orow: Any
) -> None:
    """Noise on the float32 row ``v`` (in place), then rounded into the 8-bit row ``orow``."""
    n = orow.shape[0]
    if has_noise:  # cv2.scaleAdd(noise, std, v, dst=v)
        if fused:
            for i in range(n):
                v[i] = _fma32(nrow[j3 + i], std, v[i])
        else:
            for i in range(n):
                v[i] = nrow[j3 + i] * std + v[i]
    # cv2.convertScaleAbs: |v| rounded half to even, saturated; below 2^23, adding and taking
    # off 2^23 rounds a float32 to the nearest integer, ties to even
    big = np.float32(8388608.0)
    top = np.float32(255.0)
    for i in range(n):
        a = min(abs(v[i]), top)
        orow[i] = np.uint8((a + big) - big)


_fma32: Any = _fma32_py
_finish_row: Any = _finish_row_py


def exponent_rows_py(depth: Any, zc: Any, num: Any, den3: Any, out: Any) -> None:
    """``out = num / (depth + zc)`` per channel, rows of ``depth`` (n, W) and (n, 3 W) arrays."""
    for y in range(depth.shape[0]):
        drow = depth[y]
        for x in range(drow.shape[0]):
            d = drow[x] + zc  # cv2.add(depth, zc), then cv2.merge([den] * 3)
            den3[3 * x] = d
            den3[3 * x + 1] = d
            den3[3 * x + 2] = d
        nrow, orow = num[y], out[y]
        for i in range(orow.shape[0]):
            orow[i] = nrow[i] / den3[i]  # cv2.divide


def water_rows_py(rgb: Any, t: Any, lut: Any, neg_veil: Any, veil: Any, out: Any) -> None:
    """The water model of 8-bit rows ``rgb`` with transmission ``t`` into float32 ``out``."""
    for y in range(rgb.shape[0]):
        c, tr, orow = rgb[y], t[y], out[y]
        for i in range(orow.shape[0]):
            orow[i] = lut[c[i]]
        for i in range(orow.shape[0]):  # _water: sqrt((lut[rgb] - B) t + B)
            orow[i] = np.sqrt((orow[i] + neg_veil[i]) * tr[i] + veil[i])


def shade_rows_py(
    rgb: Any,
    t: Any,
    lut: Any,
    neg_veil: Any,
    veil: Any,
    water: Any,
    bank: Any,
    bank_row: Any,
    bank_col3: Any,
    std: Any,
    has_noise: Any,
    fused: Any,
    v: Any,
    out: Any,
    row0: Any,
) -> None:
    """Water model (or the rendered value), noise and rounding of rows ``rgb`` straight into
    rows ``row0 ...`` counted from the bottom of the (top-down) 8-bit ``out``."""
    h = out.shape[0]
    for y in range(rgb.shape[0]):
        c = rgb[y]
        if water:
            tr = t[y]
            for i in range(v.shape[0]):
                v[i] = lut[c[i]]
            for i in range(v.shape[0]):
                v[i] = np.sqrt((v[i] + neg_veil[i]) * tr[i] + veil[i])
        else:
            for i in range(v.shape[0]):
                v[i] = np.float32(c[i])
        orow = out[h - 1 - (row0 + y)]  # the output runs top-down
        _finish_row(v, bank[bank_row + y], bank_col3, std, has_noise, fused, orow)


def finish_rows_py(
    img: Any,
    bank: Any,
    bank_row: Any,
    bank_col3: Any,
    std: Any,
    has_noise: Any,
    fused: Any,
    out: Any,
    row0: Any,
) -> None:
    """Noise and rounding of float32 rows ``img`` (in place) into ``out`` as
    :func:`shade_rows_py` writes it."""
    h = out.shape[0]
    for y in range(img.shape[0]):
        orow = out[h - 1 - (row0 + y)]
        _finish_row(img[y], bank[bank_row + y], bank_col3, std, has_noise, fused, orow)


def _make_fma32() -> Any:
    """The compiled ``fma32``: LLVM's ``fma`` (a libm call without FMA hardware)."""
    from numba import types
    from numba.extending import intrinsic

    @intrinsic  # type: ignore[misc]
    def fma32(typingctx: Any, a: Any, b: Any, c: Any) -> Any:  # pragma: no cover - compiled
        sig = types.float32(types.float32, types.float32, types.float32)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return builder.fma(*args)

        return sig, codegen

    return fma32


_kernels: dict[str, Any] = {}


def load() -> dict[str, Any]:
    """The compiled kernels by name (``exponent_rows``, ``water_rows``, ``shade_rows``,
    ``finish_rows``): compiled, or read from numba's disk cache, on the first call."""
    global _fma32, _finish_row
    if not _kernels:
        import numba

        jit = numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
        _fma32 = _make_fma32()
        _finish_row = jit(_finish_row_py)
        k: dict[str, Any] = {
            "exponent_rows": jit(exponent_rows_py),
            "water_rows": jit(water_rows_py),
            "shade_rows": jit(shade_rows_py),
            "finish_rows": jit(finish_rows_py),
        }
        # compile now, for the argument types the renderer passes, not on the first frame
        f32 = np.float32
        row = np.zeros((1, 6), f32)
        rgb = np.zeros((1, 6), np.uint8)
        v3 = np.zeros(6, f32)
        one = f32(1.0)
        k["exponent_rows"](np.zeros((1, 2), f32), f32(0.0), row, v3, row)
        k["water_rows"](rgb, row, np.zeros(256, f32), v3, v3, row)
        k["shade_rows"](rgb, row, np.zeros(256, f32), v3, v3, True, row, 0, 0, one,
                        True, SCALEADD_FUSED, v3, rgb, 0)  # fmt: skip
        k["finish_rows"](row, row, 0, 0, one, True, SCALEADD_FUSED, rgb, 0)
        _kernels.update(k)
    return _kernels


__all__ = ["SCALEADD_FUSED", "load"]
