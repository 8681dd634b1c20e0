"""Tuning as a library: identify per-axis velocity dynamics, design the PID cascade, write it.

Identify (:mod:`.identification`) from :class:`StepTestData` built by step tests on any
vehicle (:mod:`.step_tests`) or from a recording (:func:`step_data_from_recording`); design
the velocity PI + feed-forward and the pose P with python-control (:mod:`.design`); write
them as a ``--config`` overlay (:mod:`.overlay`); check a design with pose steps in closed
loop, the EKF in the loop (:mod:`.closed_loop`). ``iauv tune`` runs it from the command line.
"""

from __future__ import annotations

from collections.abc import Mapping

from .closed_loop import PoseStepTrace, run_pose_step
from .data import (
    CONTACT_PHASES,
    Segment,
    StepTestData,
    file_sha256,
    free_flight_spans,
    step_data_from_recording,
)
from .design import AxisDesign, DesignError, DesignSpec, LoopReport, design_axis, design_table
from .identification import AxisModel, identify_axis
from .overlay import overlay_dict, overlay_text, write_overlay
from .step_tests import DEFAULT_PLANS, StepPlan, run_step_tests

#: Default requested velocity-loop crossover per axis [rad/s]; the design lowers it until
#: the margins hold (yaw's plant is nearly static below ~16 rad/s, so it can go higher).
DEFAULT_BANDWIDTH_RAD_S = {"surge": 2.0, "sway": 2.0, "heave": 2.0, "yaw": 4.0}


def identify(data: Mapping[str, StepTestData]) -> dict[str, AxisModel]:
    """:func:`identify_axis` of every axis' data."""
    return {axis: identify_axis(d) for axis, d in data.items()}


def design(
    models: Mapping[str, AxisModel],
    control_period_s: float,
    spec: DesignSpec | Mapping[str, DesignSpec] | None = None,
) -> dict[str, AxisDesign]:
    """:func:`design_axis` of every model; ``spec`` one for all axes or one per axis (default:
    :class:`DesignSpec` with :data:`DEFAULT_BANDWIDTH_RAD_S`)."""
    out = {}
    for axis, m in models.items():
        if spec is None:
            s = DesignSpec(velocity_bandwidth_rad_s=DEFAULT_BANDWIDTH_RAD_S[axis])
        elif isinstance(spec, DesignSpec):
            s = spec
        else:
            s = spec[axis]
        out[axis] = design_axis(m, s, control_period_s)
    return out


__all__ = [
    "CONTACT_PHASES",
    "DEFAULT_BANDWIDTH_RAD_S",
    "DEFAULT_PLANS",
    "AxisDesign",
    "AxisModel",
    "DesignError",
    "DesignSpec",
    "LoopReport",
    "PoseStepTrace",
    "Segment",
    "StepPlan",
    "StepTestData",
    "design",
    "design_axis",
    "design_table",
    "file_sha256",
    "free_flight_spans",
    "identify",
    "identify_axis",
    "overlay_dict",
    "overlay_text",
    "run_pose_step",
    "run_step_tests",
    "step_data_from_recording",
    "write_overlay",
]
