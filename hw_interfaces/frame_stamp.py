"""Timecode burn-in strip: a frame's capture time and index carried inside the image.

In lockstep mode the board emulator's simulated clock has nothing to do with wall time, so a
frame's capture time cannot be inferred from when it arrives. It travels with the pixels
instead: :func:`embed_stamp` appends a strip of rows *below* the image holding

* the capture time, 48 bits, in microseconds (about 8.9 years of range),
* the frame index, 16 bits (it wraps at 65536),
* a CRC-16/CCITT-FALSE of the eight bytes above (:func:`binascii.crc_hqx`, initial value
  0xFFFF, so that an all-black or all-white strip is never valid),

80 bits in all, most significant bit first (big-endian bytes: stamp, index, CRC). Each bit is a
16 x 16 px block, black (0) for 0 and white (255) for 1, laid out left to right, then in further
lines of blocks as the width requires. The strip is a whole number of 16-row lines, so when the
image height is a multiple of 16 every block sits on whole JPEG MCUs (16 x 16 for 4:2:0
chroma); :func:`read_stamp` thresholds each block on the mean of its central 8 x 8 pixels, so
JPEG ringing at the block edges does not matter even when it does not.

A real camera has no strip: its frames are stamped on receipt (see :mod:`hw_interfaces.camera`).
"""

from __future__ import annotations

import binascii

import numpy as np
from numpy.typing import NDArray

BLOCK_PX = 16
"""Side of one bit block, pixels (one JPEG MCU at 4:2:0 chroma subsampling)."""

STAMP_BITS = 48
INDEX_BITS = 16
CRC_BITS = 16
PAYLOAD_BITS = STAMP_BITS + INDEX_BITS + CRC_BITS
"""Bits in the strip: capture time, frame index and CRC."""

STAMP_MAX_US = (1 << STAMP_BITS) - 1
"""Largest capture time the strip can carry, microseconds."""

INDEX_MODULUS = 1 << INDEX_BITS
"""The frame index is carried modulo this."""

_CRC_INIT = 0xFFFF
_SAMPLE_LO = BLOCK_PX // 4  # central pixels of a block: rows / columns 4..11
_SAMPLE_HI = BLOCK_PX - BLOCK_PX // 4


def _blocks_per_line(width_px: int) -> int:
    if width_px < BLOCK_PX:
        raise ValueError(
            f"image width must be at least {BLOCK_PX} px to carry a stamp strip, is {width_px}"
        )
    return width_px // BLOCK_PX


def strip_rows(width_px: int) -> int:
    """Rows of the stamp strip appended below an image of the given width.

    Parameters
    ----------
    width_px : int
        Image width, pixels; at least ``BLOCK_PX`` (16).

    Returns
    -------
    int
        Strip height, pixels: ``BLOCK_PX`` times the number of lines of blocks needed for
        ``PAYLOAD_BITS`` (80) bits, so always a multiple of 16 (16 rows from 1280 px wide up,
        32 rows at 640 px).

    Raises
    ------
    ValueError
        If ``width_px`` is narrower than one block.
    """
    per_line = _blocks_per_line(int(width_px))
    lines = -(-PAYLOAD_BITS // per_line)  # ceil
    return lines * BLOCK_PX


def _payload_bits(stamp_us: int, index: int) -> NDArray[np.uint8]:
    body = stamp_us.to_bytes(STAMP_BITS // 8, "big") + (index % INDEX_MODULUS).to_bytes(2, "big")
    crc = binascii.crc_hqx(body, _CRC_INIT)
    payload = np.frombuffer(body + crc.to_bytes(2, "big"), dtype=np.uint8)
    return np.unpackbits(payload)  # MSB first, PAYLOAD_BITS long


def embed_stamp(image: NDArray[np.uint8], stamp_us: int, index: int) -> NDArray[np.uint8]:
    """Return a copy of ``image`` with the stamp strip appended below it.

    Parameters
    ----------
    image : ndarray of uint8, shape (H, W, 3)
        RGB image; ``W >= 16``. Not modified.
    stamp_us : int
        Capture time, microseconds, in ``[0, 2**48 - 1]``.
    index : int
        Frame index; any non-negative integer, carried modulo 2**16.

    Returns
    -------
    ndarray of uint8, shape (H + strip_rows(W), W, 3)
        The image on top, the strip of black / white 16 x 16 blocks below.

    Raises
    ------
    ValueError
        If the image is not an (H, W, 3) uint8 array, is narrower than 16 px, or the stamp or
        index is out of range.
    """
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", None)
        raise ValueError(f"image must be an (H, W, 3) RGB array, is {shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8, is {image.dtype}")
    if image.shape[0] < 1:
        raise ValueError(f"image must have at least one row, has {image.shape[0]}")
    if isinstance(stamp_us, bool) or not isinstance(stamp_us, int | np.integer):
        raise ValueError(f"stamp_us must be an integer number of microseconds, is {stamp_us!r}")
    if isinstance(index, bool) or not isinstance(index, int | np.integer):
        raise ValueError(f"index must be an integer, is {index!r}")
    stamp_us, index = int(stamp_us), int(index)
    if not 0 <= stamp_us <= STAMP_MAX_US:
        raise ValueError(f"stamp_us must be in [0, {STAMP_MAX_US}] us, is {stamp_us}")
    if index < 0:
        raise ValueError(f"index must be non-negative, is {index}")
    height_px, width_px = image.shape[:2]
    rows = strip_rows(width_px)
    per_line = width_px // BLOCK_PX

    out = np.zeros((height_px + rows, width_px, 3), dtype=np.uint8)
    out[:height_px] = image
    for bit_no, bit in enumerate(_payload_bits(stamp_us, index)):
        if bit:
            line, col = divmod(bit_no, per_line)
            r0 = height_px + line * BLOCK_PX
            c0 = col * BLOCK_PX
            out[r0 : r0 + BLOCK_PX, c0 : c0 + BLOCK_PX] = 255
    return out


def read_stamp(
    image: NDArray[np.uint8], height_px: int
) -> tuple[NDArray[np.uint8], int, int] | None:
    """Decode the stamp strip of a (possibly JPEG-decoded) frame.

    Parameters
    ----------
    image : ndarray of uint8, shape (height_px + strip_rows(W), W, 3)
        A frame as :func:`embed_stamp` made it, after any lossy coding; RGB or BGR (the
        blocks are grey, so channel order does not matter).
    height_px : int
        Height of the real image above the strip, pixels.

    Returns
    -------
    tuple of (ndarray, int, int) or None
        ``(image[:height_px], stamp_us, index)``, the index modulo 2**16; None when the frame
        has no strip of the expected height (it is not ``height_px + strip_rows(W)`` rows tall)
        or the strip fails its CRC.

    Raises
    ------
    ValueError
        If ``image`` is not an (N, W, 3) uint8 array with ``W >= 16`` or ``height_px < 1``.
    """
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", None)
        raise ValueError(f"image must be an (N, W, 3) array, is {shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8, is {image.dtype}")
    if height_px < 1:
        raise ValueError(f"height_px must be at least 1, is {height_px}")
    width_px = image.shape[1]
    rows = strip_rows(width_px)
    if image.shape[0] != height_px + rows:
        return None
    per_line = width_px // BLOCK_PX
    lines = rows // BLOCK_PX
    strip = image[height_px:, : per_line * BLOCK_PX].astype(np.float32).mean(axis=2)
    # (lines, 16, per_line, 16) -> mean of the central 8 x 8 pixels of every block
    blocks = strip.reshape(lines, BLOCK_PX, per_line, BLOCK_PX)
    centre = blocks[:, _SAMPLE_LO:_SAMPLE_HI, :, _SAMPLE_LO:_SAMPLE_HI].mean(axis=(1, 3))
    bits = (centre.reshape(-1)[:PAYLOAD_BITS] >= 127.5).astype(np.uint8)
    payload = np.packbits(bits).tobytes()
    body, crc = payload[:8], int.from_bytes(payload[8:10], "big")
    if binascii.crc_hqx(body, _CRC_INIT) != crc:
        return None
    stamp_us = int.from_bytes(body[:6], "big")
    index = int.from_bytes(body[6:8], "big")
    return image[:height_px], stamp_us, index
