"""Perception: the ORB panel detector (§4.1).

``PanelDetector.from_config(cfg).detect(frame) -> PanelDetection | None`` is what the
mission calls; the template, pose geometry and synthetic views are in their own modules.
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
