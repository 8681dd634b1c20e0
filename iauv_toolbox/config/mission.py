"""Mission and runtime configuration: the docking state machine of paper §6 / Fig. 3."""

from __future__ import annotations

from pydantic import Field, model_validator

from .base import StrictModel


class LayoutCheckConfig(StrictModel):
    """Thresholds of the load-time docking-layout check (``iauv_toolbox.geometry.layout``)."""

    min_mouth_gap_m: float = Field(0.01, ge=0)
    """At the pre-docking point the probe tips must be at least this far from the mouths [m]."""
    max_mouth_gap_m: float = Field(0.10, gt=0)
    """... and at most this far ("just short of the funnel mouths") [m]."""
    min_visible_fraction_predock: float = Field(0.6, gt=0, le=1)
    """Fraction of the target the camera must see at the pre-docking point [-]."""
    clearance_m: float = Field(0.01, ge=0)
    """Minimum clearance between vehicle (hulls, frame) and structure, pre-docking and docked [m]."""


class MissionConfig(StrictModel):
    """Docking mission (paper §6)."""

    approach_distance_m: float = Field(2.0, gt=0)
    """Recovery / approach waypoint: centre-to-target distance in front of the panel [m] (§7: 2.0 m)."""
    predock_distance_m: float = Field(0.7, gt=0)
    """Pre-docking waypoint: probes almost touching the funnels [m] (§7: 0.7 m)."""
    push_force_n: float = Field(40.0, gt=0)
    """Forward force of the final push, held while docked [N] (§6: 40 N)."""
    layout: LayoutCheckConfig = LayoutCheckConfig()
    """Load-time layout check thresholds."""

    @model_validator(mode="after")
    def _order(self) -> MissionConfig:
        if self.predock_distance_m >= self.approach_distance_m:
            raise ValueError(
                "mission.predock_distance_m must be smaller than mission.approach_distance_m"
            )
        return self
