"""One simulated docking trial (paper §7 protocol) and its ground-truth evaluation.

A trial starts the vehicle at a seeded random pose in the tank (clear of walls and structure),
gives the mission a rough panel fix (the operator's ``mission.panel_fix`` when configured, else
the true panel pose plus a seeded error standing in for the future acoustic fix), optionally
switches the §7 perturbation thruster on, runs the whole stack of the core (EKF-SLAM, ORB
detector on rendered frames, mission, controller, allocator) on the
:class:`~sim.simulator.Simulator`, and evaluates the run against ground truth — which the mission
itself never sees. The report is the core's :func:`~iauv_toolbox.runtime.report.mission_report`
(what the vehicle knows) with the ground-truth fields added on top.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from iauv_toolbox.config import Config
from iauv_toolbox.geometry.layout import panel_frame, pose_in_front, structure_boxes
from iauv_toolbox.geometry.rotations import wrap_angle
from iauv_toolbox.interfaces.vehicle import VehicleInterface
from iauv_toolbox.mission.outcomes import Outcome, Phase
from iauv_toolbox.runtime.assembly import build_runner, operator_panel_fix
from iauv_toolbox.runtime.faults import FaultyDetector, FaultyVehicle
from iauv_toolbox.runtime.loop import MissionRunner, RunResult
from iauv_toolbox.runtime.provenance import provenance
from iauv_toolbox.runtime.recording import check_record_path, record_run
from iauv_toolbox.runtime.report import estimator_stats as _estimator_stats  # noqa: F401 (re-export)
from iauv_toolbox.runtime.report import front_of as _front
from iauv_toolbox.runtime.report import jsonable as _jsonable
from iauv_toolbox.runtime.report import mission_report, pose_dict, run_summary
from iauv_toolbox.runtime.report import pose_error as _pose_error
from iauv_toolbox.types import BodyWrench, NedPose

from .profiles import apply_profile
from .simulator import Simulator


@dataclass(frozen=True)
class TrialOptions:
    """Knobs of one trial beyond the configuration."""

    seed: int = 0
    perturbation: bool | None = None
    """Perturbation thruster on/off; None = configuration."""
    profile: str = "nominal"
    """Plant profile: ``nominal`` (``sim.plant`` as configured), ``realistic`` or ``hard``
    (a plant drawn from ``sim.profiles`` with the trial's seed; see :mod:`sim.profiles`)."""
    camera: bool = True
    intervention_wrench: BodyWrench | None = None
    """Extra body wrench applied while docked (the manipulation task's reaction)."""
    intervention_ramp_s: float = 5.0
    """The intervention wrench builds up linearly over this time after DOCKED [s] (an arm
    loads the vehicle progressively; a step would also be a shock no real task applies)."""
    start: NedPose | None = None
    """Start pose; None = seeded random start."""
    rough_panel: NedPose | None = None
    """Rough panel fix; None = the operator's ``mission.panel_fix`` when configured, else the
    true pose plus the configured seeded error (``mission.rough_fix``)."""
    raise_on_stop: bool = True
    """When the run was STOPPED, raise after the report is written, so a caller running many
    trials stops too or records the trial as failed: KeyboardInterrupt for Ctrl-C,
    ``SystemExit(143)`` for SIGTERM, :class:`TrialStopped` for an exception in the stack.
    False: return the report (``iauv dock`` reports the stop itself)."""
    progress: Callable[[ProgressInfo], None] | None = None
    """Called with the run's progress about every :data:`PROGRESS_EVERY_S` of wall time
    (``iauv dock`` draws its progress line from it). None in campaigns: the options are
    pickled to the worker processes, and a callable may not pickle."""
    record: str | None = None
    """Record the run into this new MCAP file (:func:`iauv_toolbox.runtime.recording.record_run`:
    every measurement, frame, detection, estimate, phase, request and command; it opens in
    Foxglove and ``iauv replay`` replays it). An existing file is never overwritten: the trial
    refuses it before it starts. None: no recording."""


#: Wall time between two calls of ``TrialOptions.progress`` [s].
PROGRESS_EVERY_S = 0.25


@dataclass(frozen=True)
class ProgressInfo:
    """A running trial's progress, as ``TrialOptions.progress`` receives it."""

    phase: str
    """Mission phase (``Phase`` value)."""
    sim_time_s: float
    """Simulated time since the run started [s]."""
    range_to_panel_m: float | None
    """Distance from the estimated vehicle position to the panel [m]; None before the
    estimator is initialised."""
    range_from: str
    """What the panel position is: ``"mapped"`` (the EKF's panel landmark) or ``"rough fix"``."""
    realtime_factor: float | None
    """Simulated seconds per wall-clock second since the run started [-]."""


def progress_info(runner: MissionRunner, t_s: float, t0_s: float, wall_s: float) -> ProgressInfo:
    """The progress of ``runner`` at vehicle time ``t_s`` (run started at ``t0_s``, ``wall_s``
    wall seconds ago): range from the estimated vehicle position to the mapped panel, or to
    the rough fix while the panel is not mapped."""
    est = runner.estimator
    panel = est.landmark(runner.panel_id)
    target = panel.pose if panel is not None else runner.rough_panel
    rng_m: float | None = None
    if target is not None and est.initialised:
        p = est.vehicle_state().pose.position
        rng_m = float(np.linalg.norm(np.asarray(target.position) - np.asarray(p)))
    sim_s = t_s - t0_s
    return ProgressInfo(
        phase=runner.mission.status.phase.value,
        sim_time_s=sim_s,
        range_to_panel_m=rng_m,
        range_from="mapped" if panel is not None else "rough fix",
        realtime_factor=sim_s / wall_s if wall_s > 0 else None,
    )


class TrialStopped(RuntimeError):
    """A trial's run was STOPPED by an exception in the stack; :attr:`report` holds its report
    (with the traceback in ``report["stop"]``)."""

    def __init__(self, report: dict[str, Any]) -> None:
        super().__init__(f"trial stopped in {report['stop']['where']}: {report['stop']['message']}")
        self.report = report


def _raise_stop(report: dict[str, Any]) -> None:
    kind = report["stop"]["kind"]
    if kind == "interrupt":
        raise KeyboardInterrupt
    if kind == "sigterm":
        raise SystemExit(143)
    raise TrialStopped(report)


def sample_start(cfg: Config, rng: np.random.Generator) -> NedPose:
    """A random start pose clear of the walls, the floor and the docking structure."""
    ts = cfg.runtime.trial_start
    size = np.array(cfg.tank.size_m)
    margin = ts.wall_clearance_m + ts.vehicle_radius_m
    p_panel, R = panel_frame(cfg.panel)
    solid, funnels = structure_boxes(cfg.panel)
    lo = np.min([b.lo for b in solid + funnels], axis=0)
    hi = np.max([b.hi for b in solid + funnels], axis=0)
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    world = p_panel + corners @ R.T
    s_lo, s_hi = world.min(axis=0), world.max(axis=0)
    keep_out = ts.structure_clearance_m + ts.vehicle_radius_m
    for _ in range(10_000):
        n = rng.uniform(margin, size[0] - margin)
        e = rng.uniform(margin, size[1] - margin)
        # distance from the structure's horizontal bounding box
        dx = max(s_lo[0] - n, 0.0, n - s_hi[0])
        dy = max(s_lo[1] - e, 0.0, e - s_hi[1])
        if math.hypot(dx, dy) < keep_out:
            continue
        d = rng.uniform(*ts.depth_range_m)
        yaw = rng.uniform(-math.pi, math.pi)
        return NedPose(n, e, d, 0.0, 0.0, yaw)
    raise RuntimeError("no start pose satisfies the trial_start clearances in this tank")


def rough_panel_fix(cfg: Config, true_panel: NedPose, rng: np.random.Generator) -> NedPose:
    """The true panel pose plus the configured seeded error (distance, depth, yaw)."""
    rf = cfg.mission.rough_fix
    ang = rng.uniform(-math.pi, math.pi)
    dn, de = rf.position_error_m * math.cos(ang), rf.position_error_m * math.sin(ang)
    dd = rng.normal(0.0, rf.depth_error_m)
    dyaw = math.radians(rng.uniform(-rf.yaw_error_deg, rf.yaw_error_deg))
    return NedPose(
        true_panel.north_m + dn,
        true_panel.east_m + de,
        true_panel.down_m + dd,
        0.0,
        0.0,
        float(wrap_angle(true_panel.yaw_rad + dyaw)),
    )


def evaluate(
    cfg: Config,
    result: RunResult,
    sim: Simulator,
    controller: object,
    runner: MissionRunner | None = None,
    vehicle: VehicleInterface | None = None,
) -> dict[str, Any]:
    """The run's report: :func:`~iauv_toolbox.runtime.report.mission_report` (what the vehicle
    knows; :func:`~iauv_toolbox.runtime.report.run_summary` when no ``runner`` is given) plus
    the ground-truth scoring from the simulator: ``docked``, ``false_docked``,
    ``seated_at_declare``, ``seated_fraction_while_holding``, ``prewaypoint_error``,
    ``localization_rmse_m`` and ``collisions``.

    ``vehicle`` is the vehicle the runner drove (default: ``sim``).
    """
    if runner is not None:
        out = mission_report(cfg, result, runner, vehicle if vehicle is not None else sim)
    else:
        out = run_summary(cfg, result, controller)
        out.update(recoveries=0, vehicle=sim.diagnostics())
    first = {ph: ts for ts, ph, _ in reversed(result.recorder.phase_changes)}
    push_s = first.get(Phase.PUSH.value)
    docked_s = first.get(Phase.DOCKED.value)
    a = result.recorder.arrays()
    t = a["t_s"]

    true_panel = sim.true_panel_pose()
    pre_err: dict[str, float] | None = None
    if push_s is not None:
        win = (t >= push_s - 1.0) & (t < push_s)
        if win.any():
            p_true, yaw_true = _front(true_panel, cfg.mission.predock_distance_m)
            e = _pose_error(a["true_pose"][win], p_true, yaw_true).mean(axis=0)
            pre_err = dict(
                zip(("north_m", "east_m", "down_m", "yaw_rad"), map(float, e), strict=True)
            )
    ok = np.all(np.isfinite(a["est_pose"][:, :3]), axis=1) & np.all(
        np.isfinite(a["true_pose"][:, :3]), axis=1
    )
    rmse = (
        float(
            np.sqrt(np.mean(np.sum((a["est_pose"][ok, :3] - a["true_pose"][ok, :3]) ** 2, axis=1)))
        )
        if ok.any()
        else math.nan
    )
    seated_now = bool(sim.contact_report().all_seated)
    seated_series = np.asarray(result.recorder.seated, dtype=bool)
    phases = np.asarray(result.recorder.phase)
    hold_mask = phases == Phase.DOCKED.value
    seated_at_declare = None
    if docked_s is not None and len(seated_series) == len(t) and len(t):
        k = int(np.searchsorted(t, docked_s))
        seated_at_declare = bool(seated_series[min(k, len(t) - 1)])
    declared = docked_s is not None
    # a DOCKED declaration is false if the probes were not seated when it was made, or if the
    # mission ended DOCKED with the probes out of the funnels
    false_docked = bool(
        declared
        and (seated_at_declare is False or (result.outcome is Outcome.DOCKED and not seated_now))
    )
    out.update(
        docked=seated_now,
        false_docked=false_docked,
        seated_at_declare=seated_at_declare,
        seated_fraction_while_holding=(
            float(np.mean(seated_series[hold_mask]))
            if hold_mask.any() and len(seated_series) == len(t)
            else None
        ),
        prewaypoint_error=pre_err,
        localization_rmse_m=rmse,
        collisions=int(sim.contact_report().collision_events),
    )
    return out


def run_trial(cfg: Config, opts: TrialOptions, out_dir: str | Path | None = None) -> dict[str, Any]:
    """Run one docking trial in the simulator; returns the report (and writes it to ``out_dir``)."""
    wall0 = time.perf_counter()
    if opts.record is not None:
        check_record_path(opts.record)  # before anything runs; RecordingError names the file
    cfg, drawn = apply_profile(cfg, opts.profile, opts.seed)
    rng = np.random.default_rng(opts.seed)
    start = opts.start if opts.start is not None else sample_start(cfg, rng)
    sim = Simulator(cfg, seed=opts.seed, camera=opts.camera, perturbation=opts.perturbation)
    try:
        sim.reset(start)
        true_panel = sim.true_panel_pose()
        operator_fix = operator_panel_fix(cfg)
        if opts.rough_panel is not None:
            rough, rough_source = opts.rough_panel, "options"
        elif operator_fix is not None:
            rough, rough_source = operator_fix, "operator"
        else:
            rough, rough_source = rough_panel_fix(cfg, true_panel, rng), "seeded_error"
        holder: dict[str, Any] = {}
        vehicle = FaultyVehicle(
            sim,
            cfg.runtime.faults,
            np.random.default_rng(opts.seed + 1),
            phase=lambda: holder["runner"].mission.status.phase.value,
        )
        docked_at: list[float | None] = [None]
        hold_retraction: list[float] = []

        def truth() -> NedPose:
            return sim.true_state().pose

        progress_cb = opts.progress
        progress_t0: list[float] = []  # vehicle time and wall time of the first tick
        progress_last = -math.inf

        def report_progress(t_s: float) -> None:
            nonlocal progress_cb, progress_last
            now = time.perf_counter()
            if not progress_t0:
                progress_t0.extend((t_s, now))
            if progress_cb is None or now - progress_last < PROGRESS_EVERY_S:
                return
            progress_last = now
            try:
                progress_cb(
                    progress_info(holder["runner"], t_s, progress_t0[0], now - progress_t0[1])
                )
            except Exception as err:  # a progress display never stops a mission
                logging.getLogger(__name__).warning("progress callback disabled: %s", err)
                progress_cb = None

        def on_tick(_t: float) -> None:
            if opts.progress is not None:
                report_progress(_t)
            r = holder["runner"]
            rep = sim.contact_report()
            r.recorder.seated.append(bool(rep.all_seated))
            if r.mission.status.phase is Phase.DOCKED:
                # how far the worst probe has backed out of its throat (axial offset < 0)
                hold_retraction.append(max(-p.axial_offset_m for p in rep.probes))
            if opts.intervention_wrench is not None:
                docked = r.mission.status.phase is Phase.DOCKED
                if docked and docked_at[0] is None:
                    docked_at[0] = _t
                if not docked:
                    if docked_at[0] is not None:
                        sim.set_external_wrench(BodyWrench())
                    docked_at[0] = None
                    return
                t0 = docked_at[0] if docked_at[0] is not None else _t
                k = min(1.0, (_t - t0) / max(opts.intervention_ramp_s, 1e-9))
                sim.set_external_wrench(
                    BodyWrench.from_array(k * opts.intervention_wrench.as_array())
                )

        judged: list[float] = []

        def safety_judge() -> bool:
            # the simulator as the tank's safety officer: a hull collision (ground truth, a
            # signal no vehicle has) stops the trial; the mission never sees it
            hit = bool(sim.contact_report().hull_collision)
            if hit:
                judged.append(sim.clock_s())
            return hit

        runner = build_runner(cfg, vehicle, truth=truth, collision=safety_judge, on_tick=on_tick)
        runner.detector = FaultyDetector(
            runner.detector, cfg.runtime.faults, np.random.default_rng(opts.seed + 2)
        )
        holder["runner"] = runner
        result = record_run(
            runner,
            rough,
            opts.record,
            source="sim",
            info={"seed": opts.seed, "start": pose_dict(start)},
        )
        report = evaluate(cfg, result, sim, runner.controller, runner=runner, vehicle=vehicle)
        if judged and result.outcome is Outcome.COLLISION:
            stopped_by = "simulator"
        elif result.outcome in (Outcome.STOPPED, Outcome.LINK_LOST):
            stopped_by = "runtime"
        else:
            stopped_by = "mission"
        report.update(
            seed=opts.seed,
            perturbation=bool(sim.perturbation_enabled),
            stopped_by=stopped_by,
            docked_source=runner.mission.status.docked_source,
            profile=opts.profile,
            plant=drawn.get("sim", {}).get("plant") if drawn else cfg.sim.plant.model_dump(),
            profile_draw=drawn or None,
            start_pose=pose_dict(start),
            rough_panel_source=rough_source,
            true_panel=pose_dict(true_panel),
            faults={
                "camera_frames_blacked_out": vehicle.blacked_out_frames,
                "dvl_readings_dropped": vehicle.dropped_dvl,
                "false_detections_injected": runner.detector.injected,
            },
            hold_worst_retraction_m=max(hold_retraction) if hold_retraction else None,
            provenance=provenance(cfg, opts.profile),
        )
        # throughput: simulated seconds (the clock starts at 0 at the reset) per wall second
        wall_s = time.perf_counter() - wall0
        report.update(
            sim_time_s=float(result.end_s),
            wall_time_s=wall_s,
            realtime_factor=float(result.end_s) / wall_s if wall_s > 0 else None,
        )
        if out_dir is not None:
            write_outputs(cfg, report, result, out_dir, runner)
        if result.stop is not None and opts.raise_on_stop:
            _raise_stop(report)
        return report
    finally:
        sim.close()


def write_outputs(
    cfg: Config, report: dict[str, Any], result: RunResult, out_dir: str | Path, runner: Any
) -> None:
    """report.json, trajectory.png and a camera frame with the matched keypoints drawn."""
    from iauv_toolbox.runtime.plots import plot_trajectory

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(_jsonable(report), indent=2))
    plot_trajectory(
        result.recorder,
        out / "trajectory.png",
        title=f"{report['controller']} — seed {report['seed']} — {report['outcome']}",
    )
    frame = result.last_detection_frame or result.last_frame
    if frame is not None:
        import cv2

        det = runner.detector.inner if hasattr(runner.detector, "inner") else runner.detector
        from iauv_toolbox.perception.orb_detector import draw_debug

        det.detect(frame)  # re-run on the kept frame so the debug drawing belongs to it
        img = draw_debug(frame.image, det.last_debug)
        cv2.imwrite(str(out / "camera_keypoints.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


__all__ = [
    "PROGRESS_EVERY_S",
    "ProgressInfo",
    "TrialOptions",
    "TrialStopped",
    "evaluate",
    "pose_in_front",
    "rough_panel_fix",
    "run_trial",
    "sample_start",
]


def make_vehicle(
    cfg: Config,
    seed: int = 0,
    start: NedPose | None = None,
    profile: str = "nominal",
    perturbation: bool = False,
) -> Simulator:
    """A simulated vehicle (``VehicleInterface``) for experiments other than a docking trial
    (``iauv tune``'s step tests): no camera, the plant of ``profile`` drawn with ``seed``, at
    ``start`` (default: the simulator's own), clock at 0."""
    cfg, _ = apply_profile(cfg, profile, seed)
    sim = Simulator(cfg, seed=seed, camera=False, perturbation=perturbation)
    if start is not None:
        sim.reset(start)
    return sim
