"""Perception: the ORB panel detector (§4.1).

``PanelDetector.from_config(cfg).detect(frame) -> PanelDetection | None`` is what the
mission calls. ``orb_detector`` is the stateful shell that chains the pipeline stages, each in
a module named for it: ``features`` (ORB, matching, ratio test), ``guided`` (matching
predicted by a rough homography), ``homography`` (RANSAC and degeneracy checks),
``tracking`` (prior region, zoomed second look), ``refine`` (ECC refinement and
verification) and ``pose`` (planar PnP, frames, covariance); ``template`` builds the
target's features (and its motion-blurred views, with ``blur``), ``debug`` draws an attempt,
``synthetic`` and ``scenes`` render views with a known truth.
"""

from .orb_detector import CameraPanelPose, DetectionDebug, PanelDetector, draw_debug
from .template import PanelTemplate, TemplateError, build_template, load_template, read_image

__all__ = [
    "CameraPanelPose",
    "DetectionDebug",
    "PanelDetector",
    "PanelTemplate",
    "TemplateError",
    "build_template",
    "draw_debug",
    "load_template",
    "read_image",
]
