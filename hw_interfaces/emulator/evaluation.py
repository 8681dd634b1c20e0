"""Ground truth of an emulated run: what the companion never sees, scored as ``sim/trial.py``
scores an in-process trial.

The board emulator logs the true vehicle pose at about 20 Hz (:class:`TruthLog`) and hears the
companion's mission phase from its HEARTBEAT ``custom_mode``; :func:`evaluate` turns these and
the simulator's contact report into ``docked``, ``seated_at_declare``, ``false_docked``,
``prewaypoint_error``, ``collisions`` and the worst probe retraction while DOCKED, with the
definitions of :func:`sim.trial.evaluate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from iauv_toolbox.config import Config
from iauv_toolbox.mission.outcomes import Phase
from iauv_toolbox.types import FloatArray, NedPose
from sim.trial import _front, _pose_error

#: Columns of the ground-truth log (``ground_truth.json``).
TRUTH_COLUMNS = (
    "t_s",
    "north_m",
    "east_m",
    "down_m",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "seated",
    "armed",
)


@dataclass
class TruthLog:
    """The true pose (and seated / armed flags) at most every ``period_s`` of simulated time.

    Parameters
    ----------
    period_s : float
        Logging period [s] (0.05: 20 Hz).
    """

    period_s: float = 0.05
    rows: list[tuple[float, ...]] = field(default_factory=list)
    _next_s: float = 0.0

    def due(self, t_s: float) -> bool:
        """True when a row should be logged at ``t_s``."""
        return t_s + 1e-9 >= self._next_s

    def append(self, t_s: float, pose: NedPose, seated: bool, armed: bool) -> None:
        """Log one row at ``t_s`` [s] and schedule the next one."""
        self.rows.append(
            (
                float(t_s),
                float(pose.north_m),
                float(pose.east_m),
                float(pose.down_m),
                float(pose.roll_rad),
                float(pose.pitch_rad),
                float(pose.yaw_rad),
                float(bool(seated)),
                float(bool(armed)),
            )
        )
        while self._next_s <= t_s + 1e-9:
            self._next_s += self.period_s

    def arrays(self) -> tuple[FloatArray, FloatArray]:
        """``(t_s (n,), pose (n, 6))``: stamps [s] and (n, e, d, roll, pitch, yaw) [m, rad]."""
        if not self.rows:
            return np.zeros(0), np.zeros((0, 6))
        a = np.asarray(self.rows, dtype=np.float64)
        return a[:, 0], a[:, 1:7]

    def as_dict(self) -> dict[str, Any]:
        """JSON form: ``columns`` and ``rows``."""
        return {"columns": list(TRUTH_COLUMNS), "rows": [list(r) for r in self.rows]}


@dataclass(frozen=True)
class PhaseChange:
    """The companion announced ``phase`` in a HEARTBEAT that arrived at simulated ``t_s``."""

    t_s: float
    phase: str
    wall_s: float

    def as_dict(self) -> dict[str, Any]:
        return {"t_s": self.t_s, "phase": self.phase, "wall_s": self.wall_s}


def first_times(changes: list[PhaseChange]) -> dict[str, float]:
    """Simulated time [s] at which each phase was first announced."""
    out: dict[str, float] = {}
    for c in changes:
        out.setdefault(c.phase, c.t_s)
    return out


def prewaypoint_error(
    cfg: Config, t_s: FloatArray, pose: FloatArray, true_panel: NedPose, push_s: float | None
) -> dict[str, float] | None:
    """Mean true pose minus the true pre-docking pose over the second before the push.

    As :func:`sim.trial.evaluate`: the reference is ``mission.predock_distance_m`` (0.7 m) in
    front of the true panel; the window is ``[push_s - 1, push_s)`` of the truth log.

    Returns
    -------
    dict or None
        ``north_m``, ``east_m``, ``down_m``, ``yaw_rad``; None without a push or a logged row
        in the window.
    """
    if push_s is None or len(t_s) == 0:
        return None
    win = (t_s >= push_s - 1.0) & (t_s < push_s)
    if not win.any():
        return None
    p_true, yaw_true = _front(true_panel, cfg.mission.predock_distance_m)
    e = _pose_error(pose[win], p_true, yaw_true).mean(axis=0)
    return {
        "north_m": float(e[0]),
        "east_m": float(e[1]),
        "down_m": float(e[2]),
        "yaw_rad": float(e[3]),
    }


def false_docked(
    declared: bool, seated_at_declare: bool | None, outcome: str | None, seated_now: bool
) -> bool:
    """A DOCKED declaration is false if the probes were not seated when it was made, or if the
    mission ended DOCKED with the probes out of the funnels (``sim.trial.evaluate``)."""
    return bool(
        declared and (seated_at_declare is False or (outcome == "DOCKED" and not seated_now))
    )


def evaluate(
    cfg: Config,
    truth: TruthLog,
    changes: list[PhaseChange],
    *,
    outcome: str | None,
    seated_now: bool,
    seated_at_declare: bool | None,
    collisions: int,
    worst_retraction_m: float | None,
    true_panel: NedPose,
) -> dict[str, Any]:
    """The ground-truth scoring of an emulated run.

    Parameters
    ----------
    cfg : Config
        Uses ``mission.predock_distance_m``.
    truth : TruthLog
        True poses logged during the run.
    changes : list of PhaseChange
        The companion's phase announcements, in order of arrival.
    outcome : str or None
        What the companion's ``iauv outcome <OUTCOME>`` STATUSTEXT said (None: nothing).
    seated_now : bool
        Every probe seated at the end (``sim.contact_report().all_seated``).
    seated_at_declare : bool or None
        Seated when the DOCKED phase arrived (None: never declared).
    collisions : int
        Hull / frame collision events (``sim.contact_report().collision_events``).
    worst_retraction_m : float or None
        Largest backing-out of any probe from its throat while the companion was DOCKED [m].
    true_panel : NedPose
        True pose of the target.

    Returns
    -------
    dict
        ``docked``, ``seated_at_declare``, ``false_docked``, ``prewaypoint_error``,
        ``collisions``, ``hold_worst_retraction_m``, ``phase_changes``, ``first_phase_s``,
        ``time_to_dock_s``.
    """
    first = first_times(changes)
    t, pose = truth.arrays()
    declared = Phase.DOCKED.value in first
    # a mission that never said its outcome but last announced DOCKED claims DOCKED
    claimed = outcome
    if claimed is None and changes and changes[-1].phase == Phase.DOCKED.value:
        claimed = Phase.DOCKED.value
    retraction = worst_retraction_m
    if retraction is not None and not math.isfinite(retraction):
        retraction = None
    return {
        "docked": bool(seated_now),
        "seated_at_declare": seated_at_declare,
        "false_docked": false_docked(declared, seated_at_declare, claimed, seated_now),
        "prewaypoint_error": prewaypoint_error(
            cfg, t, pose, true_panel, first.get(Phase.PUSH.value)
        ),
        "collisions": int(collisions),
        "hold_worst_retraction_m": retraction,
        "phase_changes": [c.as_dict() for c in changes],
        "first_phase_s": first,
        "time_to_dock_s": first.get(Phase.DOCKED.value),
    }


__all__ = [
    "TRUTH_COLUMNS",
    "PhaseChange",
    "TruthLog",
    "evaluate",
    "false_docked",
    "first_times",
    "prewaypoint_error",
]
