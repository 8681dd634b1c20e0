"""MuJoCo simulator of the Girona 500 I-AUV, its tank and the docking panel.

``from sim import Simulator``; see ``sim/simulator.py`` for the time stepping and the layout
(physics in ``sim/physics.py``, sensor delivery in ``sim/sensor_delivery.py``, rendering in
``sim/rendering.py`` and ``sim/camera.py``).
"""

from __future__ import annotations

import os

# offscreen rendering without a display: must be chosen before mujoco is first imported
os.environ.setdefault("MUJOCO_GL", "egl")

from .contacts import ContactReport
from .mjcf import build_model_xml
from .simulator import Simulator, WrenchBreakdown

__all__ = ["ContactReport", "Simulator", "WrenchBreakdown", "build_model_xml"]
