"""The panel template: ORB features of a known planar image of known metric size.

Every template keypoint carries its metric position on the target (panel frame: x = 0 on the
surface, y right, z down, origin at the target centre), so a match is directly a 3-D <-> 2-D
correspondence for PnP. Features are computed on the template resampled to several widths
(an image pyramid) so that the target is matched from far away, where it is only some tens of
pixels wide, down to a close, partial view.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import PIL.Image
from numpy.typing import NDArray

from ..config.perception import PerceptionConfig
from .blur import motion_blur_kernel
from .synthetic import pixel_to_panel_matrix

FloatArray = NDArray[np.float64]

DATA_DIR = Path(__file__).resolve().parents[1] / "data"


class TemplateError(ValueError):
    """A template image that cannot be used (unreadable, empty, featureless, bad size)."""


@dataclass(frozen=True)
class PanelTemplate:
    """ORB features of the target at several scales.

    Attributes
    ----------
    gray : (h, w) uint8 template image (full resolution).
    width_m, height_m : metric size of the target [m].
    descriptors : (N, 32) uint8 ORB descriptors of all scales.
    points_panel_m : (N, 3) metric keypoint positions in the panel frame [m].
    points_px : (N, 2) keypoint positions in the full-resolution template [px].
    scale_index : (N,) which entry of ``widths_px`` each keypoint came from.
    widths_px : template widths the features were computed at [px].
    """

    gray: NDArray[np.uint8]
    width_m: float
    height_m: float
    descriptors: NDArray[np.uint8]
    points_panel_m: FloatArray
    points_px: FloatArray
    scale_index: NDArray[np.int64]
    widths_px: tuple[int, ...]

    @property
    def n_keypoints(self) -> int:
        return int(self.descriptors.shape[0])

    def corners_panel_m(self) -> FloatArray:
        """(4, 3) target corners in the panel frame, clockwise from top-left as seen [m]."""
        w, h = self.width_m / 2.0, self.height_m / 2.0
        return np.array([[0.0, -w, -h], [0.0, w, -h], [0.0, w, h], [0.0, -w, h]])

    def resampled(self, width_px: int) -> NDArray[np.uint8]:
        """The template resampled to ``width_px`` wide (aspect kept)."""
        h, w = self.gray.shape
        height_px = max(1, round(h * width_px / w))
        interp = cv2.INTER_AREA if width_px < w else cv2.INTER_LINEAR
        return np.asarray(cv2.resize(self.gray, (width_px, height_px), interpolation=interp))


def make_orb(cfg: PerceptionConfig, n_features: int, n_levels: int) -> cv2.ORB:
    """ORB extractor with the configured shape parameters."""
    o = cfg.orb
    return cv2.ORB.create(
        nfeatures=n_features,
        scaleFactor=o.scale_factor,
        nlevels=n_levels,
        edgeThreshold=o.patch_size_px,
        patchSize=o.patch_size_px,
        fastThreshold=o.fast_threshold,
        scoreType=cv2.ORB_HARRIS_SCORE if o.score == "harris" else cv2.ORB_FAST_SCORE,
    )


def to_gray(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """uint8 grey image from a grey, RGB or RGBA array (RGB channel order assumed)."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, is {img.dtype}")
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 3:
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
    if img.ndim == 3 and img.shape[2] == 4:
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_RGBA2GRAY))
    raise ValueError(f"image must be HxW, HxWx3 or HxWx4, is {img.shape}")


def build_template(
    image: NDArray[np.uint8], width_m: float, height_m: float, cfg: PerceptionConfig
) -> PanelTemplate:
    """Compute the multi-scale ORB features of a template image.

    Parameters
    ----------
    image : (h, w) or (h, w, 3) uint8 template (RGB), upright as seen by a docked vehicle.
    width_m, height_m : metric size of the printed target [m]; their ratio should match the
        image's aspect ratio (a mismatch above 2 % is an error: the metric map would be wrong).
    cfg : perception configuration.

    Raises
    ------
    TemplateError
        Empty image, wrong aspect ratio or fewer than ``cfg.template.min_keypoints`` keypoints.
    """
    if not (width_m > 0 and height_m > 0):
        raise TemplateError(f"target size must be positive, is {width_m} x {height_m} m")
    try:
        gray = to_gray(image)
    except ValueError as err:
        raise TemplateError(f"template: {err}") from None
    h, w = gray.shape
    if h < 16 or w < 16:
        raise TemplateError(f"template image is {w} x {h} px: too small (>= 16 x 16)")
    aspect_img, aspect_m = w / h, width_m / height_m
    if abs(aspect_img / aspect_m - 1.0) > 0.02:
        raise TemplateError(
            f"template image aspect {aspect_img:.3f} ({w} x {h} px) does not match the target "
            f"size {width_m} x {height_m} m (aspect {aspect_m:.3f})"
        )
    if float(gray.std()) < 2.0:
        raise TemplateError("template image is (nearly) uniform: no features to match")
    widths = tuple(cfg.template.widths_px)
    descs, px, idx = _scale_features(gray, widths, cfg, None)
    if len(descs) < cfg.template.min_keypoints:
        raise TemplateError(
            f"template yields {len(descs)} ORB keypoints over {len(widths)} scales, needs >= "
            f"{cfg.template.min_keypoints}: it is too plain (featureless) to be detected"
        )
    return PanelTemplate(
        gray=gray,
        width_m=float(width_m),
        height_m=float(height_m),
        descriptors=descs,
        points_panel_m=_panel_points(px, gray.shape, width_m, height_m),
        points_px=px,
        scale_index=idx,
        widths_px=widths,
    )


def _scale_features(
    gray: NDArray[np.uint8],
    widths: tuple[int, ...],
    cfg: PerceptionConfig,
    kernel: NDArray[np.float32] | None,
) -> tuple[NDArray[np.uint8], FloatArray, NDArray[np.int64]]:
    """ORB (descriptors, full-resolution pixels, scale index) of ``gray`` resampled to each
    of ``widths``, each resampled image convolved with ``kernel`` first when given."""
    h, w = gray.shape
    orb = make_orb(cfg, cfg.orb.template_features_per_scale, cfg.orb.template_levels)
    descs, pts_px, idx = [], [], []
    for i, width_px in enumerate(widths):
        h_px = max(1, round(h * width_px / w))
        interp = cv2.INTER_AREA if width_px < w else cv2.INTER_LINEAR
        small = cv2.resize(gray, (width_px, h_px), interpolation=interp)
        if kernel is not None:
            small = cv2.filter2D(small, -1, kernel, borderType=cv2.BORDER_REFLECT)
        kps, d = orb.detectAndCompute(small, None)
        if d is None or not kps:
            continue
        uv = np.array([k.pt for k in kps], dtype=np.float64)
        # keypoint in the resampled image -> full-resolution pixel (pixel centres at integers)
        s = w / width_px
        pts_px.append((uv + 0.5) * s - 0.5)
        descs.append(d)
        idx.append(np.full(len(kps), i, dtype=np.int64))
    if not descs:
        return np.zeros((0, 32), np.uint8), np.zeros((0, 2)), np.zeros(0, np.int64)
    return np.vstack(descs), np.vstack(pts_px), np.concatenate(idx)


def _panel_points(
    px: FloatArray, shape: tuple[int, ...], width_m: float, height_m: float
) -> FloatArray:
    """(N, 3) panel-frame points [m] of full-resolution template pixels ``px``."""
    A = pixel_to_panel_matrix(shape[1], shape[0], width_m, height_m)
    yz = px @ A[:2, :2].T + A[:2, 2]
    return np.column_stack([np.zeros(len(px)), yz])


def with_blurred_views(
    template: PanelTemplate, cfg: PerceptionConfig, length_px: float, directions: int
) -> PanelTemplate:
    """The template's features plus those of its motion-blurred views.

    Every template scale is blurred by a linear kernel ``length_px`` long (in the resampled
    template's pixels) in each of ``directions`` directions evenly spread over 180 deg, and its
    ORB features are added (same scale index, same metric positions). A camera image smeared
    by motion has lost the fine texture that the sharp template's descriptors encode; the
    blurred views' descriptors look like it.

    Parameters
    ----------
    template : the sharp template's features.
    cfg : perception configuration (ORB settings, template widths).
    length_px : blur length [px of each resampled template scale].
    directions : number of blur directions [-].
    """
    descs, pxs, idxs = [template.descriptors], [template.points_px], [template.scale_index]
    for k in range(directions):
        kernel = motion_blur_kernel(length_px, math.pi * k / directions)
        d, p, i = _scale_features(template.gray, template.widths_px, cfg, kernel)
        descs.append(d)
        pxs.append(p)
        idxs.append(i)
    px = np.vstack(pxs)
    return replace(
        template,
        descriptors=np.ascontiguousarray(np.vstack(descs)),
        points_panel_m=_panel_points(px, template.gray.shape, template.width_m, template.height_m),
        points_px=px,
        scale_index=np.concatenate(idxs),
    )


def resolve_template_path(name: str | Path) -> Path:
    """A template file: an existing path, else a file name in the package's data folder."""
    p = Path(name).expanduser()
    if p.is_file():
        return p
    q = DATA_DIR / str(name)
    if q.is_file():
        return q
    raise TemplateError(f"template file {name!s} not found (nor in {DATA_DIR})")


def to_uint8(img: np.ndarray) -> NDArray[np.uint8]:
    """An image of any depth as uint8, scaled by the bits its values use.

    A 16-bit file from a machine-vision camera often holds 10- or 12-bit values (0..4095);
    dividing by 256 would leave it almost black and featureless, so integers are scaled from
    the smallest bit depth (8, 10, 12, 14 or 16) that holds their maximum to 0..255.
    Floating-point images are taken as 0..1 when their maximum is at most 1, else scaled by
    their maximum; NaN and negative values become 0.
    """
    if img.dtype == np.uint8:
        return img
    if np.issubdtype(img.dtype, np.integer):
        top = int(img.max()) if img.size else 0
        bits = next((b for b in (8, 10, 12, 14, 16) if top < (1 << b)), 16)
        if top >= (1 << 16):
            bits = int(top).bit_length()
        x = np.clip(img.astype(np.float64), 0.0, None) * (255.0 / ((1 << bits) - 1))
    else:
        x = np.nan_to_num(img.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        x = np.clip(x, 0.0, None)
        top_f = float(x.max()) if x.size else 0.0
        x = x * (255.0 if top_f <= 1.0 else 255.0 / top_f)
    return np.asarray(np.clip(np.rint(x), 0, 255), dtype=np.uint8)


def read_image(path: str | Path, max_pixels: int) -> NDArray[np.uint8]:
    """Read an image file as RGB uint8 with clear errors for empty, corrupt or huge files.

    Images of more than 8 bits per channel (16-bit PNG or TIFF, float TIFF) are scaled to
    8 bits by :func:`to_uint8` (a 12-bit image in a 16-bit PNG keeps its contrast).

    Raises
    ------
    TemplateError
        Missing, a folder, unreadable, empty, undecodable or larger than ``max_pixels`` pixels.
    """
    p = Path(path)
    if p.is_dir():
        raise TemplateError(f"{p}: is a folder, not an image file")
    if not p.is_file():
        raise TemplateError(f"{p}: no such file" if not p.exists() else f"{p}: not a file")
    size = p.stat().st_size
    if size == 0:
        raise TemplateError(f"{p}: the file is empty")
    # read the size from the header first, so a huge (or decompression-bomb) file is refused
    # before any pixel buffer is allocated
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PIL.Image.DecompressionBombWarning)
            with PIL.Image.open(p) as im:
                w, h = im.size
    except PIL.Image.DecompressionBombError as err:
        raise TemplateError(f"{p}: image too large ({err})") from None
    except PermissionError as err:
        raise TemplateError(f"{p}: cannot read ({err.strerror})") from None
    except Exception as err:  # noqa: BLE001 - PIL's plugins raise many kinds on bad files
        msg = " ".join(str(err).split()) or type(err).__name__
        raise TemplateError(
            f"{p}: not a readable image (corrupt or unsupported format): {msg}"
        ) from None
    if h * w > max_pixels:
        raise TemplateError(
            f"{p}: image is {w} x {h} = {h * w} px, more than the limit of {max_pixels} px "
            "(perception.max_image_pixels)"
        )
    try:
        data = np.fromfile(str(p), dtype=np.uint8)
    except OSError as err:
        raise TemplateError(f"{p}: cannot read ({err.strerror or err})") from None
    try:  # ANYDEPTH keeps 16-bit and float samples (scaled below); COLOR gives 3 channels
        img = cv2.imdecode(data, cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH)
    except cv2.error as err:
        raise TemplateError(f"{p}: cannot decode image ({' '.join(err.msg.split())})") from None
    if img is None or img.size == 0:
        raise TemplateError(f"{p}: not a readable image (corrupt or truncated)")
    return np.asarray(cv2.cvtColor(to_uint8(img), cv2.COLOR_BGR2RGB))


def load_template(
    name: str | Path, width_m: float, height_m: float, cfg: PerceptionConfig
) -> PanelTemplate:
    """Read a template file (path or data-folder name) and build its features."""
    img = read_image(resolve_template_path(name), cfg.max_image_pixels)
    return build_template(img, width_m, height_m, cfg)
