"""MuJoCo simulator of the Girona 500 I-AUV, its tank and the docking panel.

``from sim import Simulator``; see ``sim/simulator.py`` for the physics and time stepping.
"""

from __future__ import annotations

from typing import Any

from .mjcf import build_model_xml
from .simulator import Simulator, WrenchBreakdown

try:
    from .contacts import ContactReport
except ImportError:  # the contact monitor is built by its own helper
    ContactReport: Any = None  # type: ignore[no-redef]

__all__ = ["ContactReport", "Simulator", "WrenchBreakdown", "build_model_xml"]
