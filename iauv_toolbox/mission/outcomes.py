"""Mission phases, outcomes and the goals the mission hands to guidance."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Phase(StrEnum):
    """States of the docking state machine (paper Fig. 3)."""

    INIT = "init"  # waiting for the EKF to initialise
    TRANSIT = "transit"  # phase 1: LOS to the rough panel position
    SEARCH = "search"  # phase 1: viewpoints around it until the panel is mapped
    APPROACH = "approach"  # phase 2: LOS to the 2.0 m waypoint of the mapped panel
    ALIGN = "align"  # phase 2: holonomic to the 2.0 m (recovery) waypoint, facing the panel
    HOMING = "homing"  # phase 2: holonomic homing to the 0.7 m pre-docking waypoint
    PREDOCK = "predock"  # settle at the pre-docking waypoint
    PUSH = "push"  # final forward push (force request)
    BACKOFF = "backoff"  # after a jam: back to the pre-docking waypoint
    RECOVERY = "recovery"  # detection lost: back to the recovery waypoint
    DOCKED = "docked"  # seated: hold the push for the intervention
    DONE = "done"


class Outcome(StrEnum):
    """How a mission ended."""

    DOCKED = "DOCKED"  # seated and held for the whole hold time
    ABORTED_NO_PANEL = "ABORTED_NO_PANEL"  # no detection after all search waypoints
    ABORTED_RETRIES = "ABORTED_RETRIES"  # recoveries (lost detection, jams) exhausted
    LOST_DOCK = "LOST_DOCK"  # seated, then the vehicle measured itself out of the funnels
    TIMEOUT = "TIMEOUT"  # mission time limit
    ESTIMATOR_FAILURE = "ESTIMATOR_FAILURE"  # EKF never initialised or attitude went stale
    COLLISION = "COLLISION"  # the back end reported a hull collision (safety stop)
    # the vehicle reported itself unfit to fly (a board's heartbeat lost, attitude or depth
    # stale, thrusters disarmed): thrusters neutral, mission over
    LINK_LOST = "LINK_LOST"
    # the run was stopped from outside the mission: an exception in the stack, Ctrl-C or
    # SIGTERM; thrusters neutral first, the details in the run's ``stop`` record
    STOPPED = "STOPPED"


@dataclass(frozen=True)
class LosGoal:
    """Go to a point with line-of-sight guidance (paper eq. 19-20) at a depth."""

    north_m: float
    east_m: float
    down_m: float
    tolerance_m: float
