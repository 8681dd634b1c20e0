"""The run report a vehicle can write about itself, without any ground truth.

:func:`mission_report` holds what the vehicle knows of its own run: the outcome and why the run
stopped, the mission's times and counters, the detections, the controller, the estimator's
counters, the loop's tick statistics, the vehicle's diagnostics, and the pre-docking error *as
estimated* (the EKF's pose against the EKF's mapped panel). The simulator's trial
(``sim.trial.evaluate``) builds on it and adds the ground-truth scoring on top; the hardware
path writes it as it is.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..config import Config
from ..geometry.rotations import wrap_angle
from ..interfaces.vehicle import VehicleInterface
from ..mission.docking import pose_in_front_of
from ..mission.outcomes import Phase
from ..types import FloatArray, NedPose
from .loop import MissionRunner, RunResult

__all__ = [
    "estimator_stats",
    "front_of",
    "jsonable",
    "mission_report",
    "pose_dict",
    "pose_error",
    "run_summary",
]


def pose_error(pose: FloatArray, ref_p: FloatArray, ref_yaw: float) -> FloatArray:
    """[north, east, down, yaw] error of (n, e, d, roll, pitch, yaw) rows against a reference.

    Parameters
    ----------
    pose : ndarray, shape (n, 6)
        Poses [m, m, m, rad, rad, rad].
    ref_p : ndarray, shape (3,)
        Reference position, NED [m].
    ref_yaw : float
        Reference yaw [rad].

    Returns
    -------
    ndarray, shape (n, 4)
        Position error [m] and wrapped yaw error [rad] per row.
    """
    e = np.empty((pose.shape[0], 4))
    e[:, :3] = pose[:, :3] - ref_p
    e[:, 3] = wrap_angle(pose[:, 5] - ref_yaw)
    return e


def front_of(panel: NedPose, distance_m: float) -> tuple[FloatArray, float]:
    """Position [m] and yaw [rad] of the vehicle ``distance_m`` in front of a panel pose."""
    p, yaw = pose_in_front_of(panel, distance_m)
    return np.asarray(p, dtype=np.float64), float(yaw)


def pose_dict(p: NedPose) -> dict[str, float]:
    """``north_m``, ``east_m``, ``down_m``, ``yaw_rad`` of a pose (the report's pose form)."""
    return {
        "north_m": float(p.north_m),
        "east_m": float(p.east_m),
        "down_m": float(p.down_m),
        "yaw_rad": float(p.yaw_rad),
    }


def estimator_stats(est: object) -> dict[str, Any]:
    """The estimator's counters (``est.stats``) as a plain dict; empty when it has none."""
    stats = getattr(est, "stats", None)
    if stats is None:
        return {}
    if hasattr(stats, "as_dict"):
        return dict(stats.as_dict())
    if isinstance(stats, dict):
        return {k: (v if isinstance(v, int | float | str) else str(v)) for k, v in stats.items()}
    return {"summary": str(stats)}


def jsonable(x: Any) -> Any:
    """``x`` with numpy scalars made Python scalars, tuples lists and non-finite floats None."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _estimated_predock_error(cfg: Config, result: RunResult) -> dict[str, float] | None:
    """Mean estimated pose error at the pre-docking waypoint in the last second before the
    first push: the EKF's vehicle pose against the point in front of the EKF's mapped panel."""
    first = {ph: ts for ts, ph, _ in reversed(result.recorder.phase_changes)}
    push_s = first.get(Phase.PUSH.value)
    if push_s is None:
        return None
    a = result.recorder.arrays()
    t = a["t_s"]
    win = (t >= push_s - 1.0) & (t < push_s)
    rows = []
    for pose, lm in zip(a["est_pose"][win], a["est_panel"][win], strict=True):
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(lm))):
            continue
        pe, ye = front_of(NedPose.from_arrays(lm[:3], lm[3:]), cfg.mission.predock_distance_m)
        rows.append(pose_error(pose[None, :], pe, ye)[0])
    if not rows:
        return None
    ee = np.mean(rows, axis=0)
    return {
        "north_m": float(ee[0]),
        "east_m": float(ee[1]),
        "down_m": float(ee[2]),
        "yaw_rad": float(ee[3]),
    }


def run_summary(cfg: Config, result: RunResult, controller: object) -> dict[str, Any]:
    """The part of :func:`mission_report` that follows from the run result and the controller.

    Parameters
    ----------
    cfg : Config
        The configuration the run used.
    result : RunResult
        What :meth:`MissionRunner.run` returned.
    controller : object
        The controller back end (its ``name`` and ``fallback_fraction``, when it has them).

    Returns
    -------
    dict
        ``outcome``, ``end_s``, ``time_to_dock_s`` (first DOCKED after the mission start [s]),
        ``phase2_time_s`` (first DOCKED after the first APPROACH [s]),
        ``prewaypoint_error_estimated``, ``controller``, ``mpc_fallback_fraction``,
        ``detections``, ``frames``, ``phase_changes``, ``loop`` and ``stop``.
    """
    changes = result.recorder.phase_changes
    first = {ph: ts for ts, ph, _ in reversed(changes)}
    docked_s = first.get(Phase.DOCKED.value)
    start_s = changes[0][0] if changes else 0.0
    phase2_s = first.get(Phase.APPROACH.value)
    fb = getattr(controller, "fallback_fraction", 0.0)
    return {
        "outcome": result.outcome.value,
        "end_s": result.end_s,
        "time_to_dock_s": (docked_s - start_s) if docked_s is not None else None,
        "phase2_time_s": (
            (docked_s - phase2_s) if docked_s is not None and phase2_s is not None else None
        ),
        "prewaypoint_error_estimated": _estimated_predock_error(cfg, result),
        "controller": getattr(controller, "name", "?"),
        "mpc_fallback_fraction": float(fb() if callable(fb) else fb),
        "detections": result.detections,
        "frames": result.frames,
        "phase_changes": [{"t_s": ts, "phase": ph, "reason": r} for ts, ph, r in changes],
        "loop": dict(result.loop),
        "stop": None if result.stop is None else dict(result.stop),
    }


def mission_report(
    cfg: Config, result: RunResult, runner: MissionRunner, vehicle: VehicleInterface
) -> dict[str, Any]:
    """Everything the vehicle itself knows about a finished run; no ground truth.

    Parameters
    ----------
    cfg : Config
        The configuration the run used.
    result : RunResult
        What ``runner.run`` returned.
    runner : MissionRunner
        The runner (its mission status, controller, estimator and rough panel fix).
    vehicle : VehicleInterface
        The vehicle the run drove (its :meth:`~VehicleInterface.diagnostics`).

    Returns
    -------
    dict
        :func:`run_summary`'s keys plus ``recoveries``, ``jams``, ``search_waypoints``,
        ``rough_panel`` (the fix the mission started from), ``mapped_panel`` (the EKF's panel at
        the end, None if never mapped), ``estimator`` (its counters) and ``vehicle`` (the
        vehicle's diagnostics). Poses are ``north_m, east_m, down_m, yaw_rad`` dicts.
    """
    out = run_summary(cfg, result, runner.controller)
    st = runner.mission.status
    lm = runner.estimator.landmark(runner.panel_id)
    out.update(
        recoveries=st.recoveries,
        jams=st.jams,
        search_waypoints=st.search_waypoints,
        rough_panel=None if runner.rough_panel is None else pose_dict(runner.rough_panel),
        mapped_panel=None if lm is None else pose_dict(lm.pose),
        estimator=estimator_stats(runner.estimator),
        vehicle=dict(vehicle.diagnostics()),
    )
    return out
