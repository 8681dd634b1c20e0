"""One docking mission on the vehicle's boards over MAVLink (the ``mavlink`` trial back end).

``iauv dock --vehicle mavlink --connect udpin:127.0.0.1:14550 --panel-fix N E D YAW_DEG``
comes here through the ``iauv_toolbox.backends`` entry point. The same stack as in the
simulator (EKF-SLAM, ORB detector, mission, controller, allocator) runs against
:class:`~hw_interfaces.vehicle.MavlinkVehicle`. There is no ground truth on this path: the
report holds what the vehicle itself knows, and the rough panel fix comes from the operator.
When the boards are the emulator (``iauv boards``), the emulator writes the ground-truth
evaluation to its own report.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from iauv_toolbox.config import Config
from iauv_toolbox.runtime.assembly import build_runner
from iauv_toolbox.runtime.provenance import provenance
from iauv_toolbox.runtime.recording import check_record_path, record_run
from iauv_toolbox.runtime.report import jsonable, mission_report
from iauv_toolbox.types import NedPose

from .link import LinkError
from .vehicle import MavlinkVehicle


class TrialSetupError(ValueError):
    """A mission over the link that cannot start (one line: what is missing)."""


@dataclass(frozen=True)
class TrialOptions:
    """Knobs of one mission over the link beyond the configuration."""

    seed: int = 0
    """Recorded in the report only (the vehicle's randomness is the world's)."""
    perturbation: bool | None = None
    """The perturbation thruster belongs to the tank (``iauv boards --perturbation``); must be None."""
    rough_panel: NedPose | None = None
    """The operator's rough panel fix; None = ``mission.panel_fix`` of the configuration."""
    connect: str | None = None
    """pymavlink connection string; None = ``mavlink.connect``."""
    tlog: str | Path | None = None
    """Telemetry log of the link; None = ``link.tlog`` in the output folder (if any)."""
    camera: bool | None = None
    """Read the camera stream; None = ``mavlink.camera.enabled``."""
    record: str | None = None
    """Record the run into this new MCAP file (``iauv replay`` replays it); None: no recording."""


def _rough_fix(cfg: Config, opts: TrialOptions) -> NedPose:
    if opts.rough_panel is not None:
        return opts.rough_panel
    fix = getattr(cfg.mission, "panel_fix", None)
    if fix is None:
        raise TrialSetupError(
            "the vehicle has no ground truth to find the panel from: give the rough panel fix "
            "with --panel-fix N E D YAW_DEG or mission.panel_fix in the configuration"
        )
    return NedPose(fix.north_m, fix.east_m, fix.down_m, 0.0, 0.0, math.radians(fix.yaw_deg))


def run_trial(cfg: Config, opts: TrialOptions, out_dir: str | Path | None = None) -> dict[str, Any]:
    """Dock over the link; returns the report (and writes it, the plot and the .tlog to
    ``out_dir``).

    Raises
    ------
    TrialSetupError
        No rough panel fix, or a perturbation switch given (it belongs to the tank).
    LinkError
        The link cannot be opened, or the boards do not answer / arm in time.
    """
    if opts.perturbation is not None:
        raise TrialSetupError(
            "--perturbation is the tank's (iauv boards --perturbation), not the vehicle's"
        )
    rough = _rough_fix(cfg, opts)
    if opts.record is not None:
        check_record_path(opts.record)  # before the link opens, not after the mission
    wall0 = time.perf_counter()
    tlog = opts.tlog
    if tlog is None and out_dir is not None:
        tlog = Path(out_dir) / "link.tlog"
    vehicle = MavlinkVehicle(cfg, connect=opts.connect, tlog=tlog, camera=opts.camera)
    try:
        # the whole on-board stack before the link opens: its one-time costs (the EKF's
        # compiled kernels, ~8 s on a fresh install; the MPC's solver build) must not pass
        # while the boards' readings wait and go stale (a fresh clone once began LINK_LOST)
        runner = build_runner(cfg, vehicle)
        vehicle.connect()
        mission = runner.mission

        def on_tick(_t: float) -> None:
            vehicle.set_mission_phase(mission.status.phase.value)

        runner.on_tick = on_tick
        result = record_run(
            runner, rough, opts.record, source="mavlink", info={"connect": vehicle.link.url}
        )
        vehicle.set_mission_phase(mission.status.phase.value)
        vehicle.announce_outcome(result.outcome.value)
        report = mission_report(cfg, result, runner, vehicle)
        report.update(
            provenance=provenance(cfg),
            docked_source=getattr(mission.status, "docked_source", None),
            seed=opts.seed,
            vehicle_backend="mavlink",
            rough_panel={
                "north_m": rough.north_m,
                "east_m": rough.east_m,
                "down_m": rough.down_m,
                "yaw_rad": rough.yaw_rad,
            },
            wall_time_s=time.perf_counter() - wall0,
        )
        vehicle.close()
        report["vehicle"] = vehicle.diagnostics()
        if out_dir is not None:
            write_outputs(report, result, out_dir)
        return report
    finally:
        vehicle.close()


def write_outputs(report: dict[str, Any], result: Any, out_dir: str | Path) -> None:
    """report.json and trajectory.png (estimates only: the vehicle has no ground truth)."""
    from iauv_toolbox.runtime.plots import plot_trajectory

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(jsonable(report), indent=2))
    plot_trajectory(
        result.recorder,
        out / "trajectory.png",
        title=f"{report.get('controller', '?')} over MAVLink — {report['outcome']}",
    )


__all__ = ["LinkError", "TrialOptions", "TrialSetupError", "run_trial"]
