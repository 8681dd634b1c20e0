"""``iauv dock``: one docking mission, in the simulator from a seeded random start (the main
job) or on the vehicle's boards over MAVLink (``--vehicle mavlink``)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from ..config import Config
from ..config.plant import PROFILE_NAMES
from ._common import add_config_args, add_perturbation_args, check_out_dir, config_from_args
from ._progress import ProgressLine


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "dock",
        help="run one docking mission in the simulator (the main job) or on the vehicle",
        description="Find the panel, map it, home in, dock and hold, in the MuJoCo simulator with "
        "the rendered camera and the ORB detector in the loop (--vehicle sim), or on the "
        "vehicle's boards over MAVLink (--vehicle mavlink; the board emulator `iauv boards` "
        "stands in for them). Writes report.json, trajectory.png and, in the simulator, "
        "camera_keypoints.png to --out (over MAVLink also link.tlog).",
    )
    add_config_args(p)
    p.add_argument(
        "--vehicle",
        choices=("sim", "mavlink"),
        default="sim",
        help="the simulator in this process, or the vehicle's boards over MAVLink (default: sim)",
    )
    p.add_argument(
        "--connect",
        metavar="URL",
        help="--vehicle mavlink: pymavlink connection string (overrides mavlink.connect, e.g. "
        "udpin:127.0.0.1:14550)",
    )
    p.add_argument(
        "--timing",
        choices=("realtime", "lockstep"),
        help="--vehicle mavlink: the boards' timing mode (overrides mavlink.timing)",
    )
    p.add_argument(
        "--key-file",
        metavar="FILE",
        help="--vehicle mavlink: sign the link with the 32-byte key in FILE (iauv keygen makes "
        "one; overrides mavlink.signing.key_file and switches signing on)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the start pose, sensors, perturbation"
    )
    add_perturbation_args(p)
    p.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        default="nominal",
        help="--vehicle sim: the simulated plant against the on-board model: nominal (exactly "
        "the model), realistic or hard (deviations drawn from sim.profiles with --seed)",
    )
    p.add_argument(
        "--hold-s", type=float, help="how long to hold docked [s] (overrides the config)"
    )
    p.add_argument(
        "--panel-fix",
        nargs=4,
        type=float,
        metavar=("N", "E", "D", "YAW_DEG"),
        help="the operator's rough panel fix: north, east, down [m] and docking heading [deg] "
        "(overrides mission.panel_fix; default: the true pose plus the seeded rough-fix error)",
    )
    p.add_argument(
        "--out",
        default="runs/dock",
        help="output folder (default: runs/dock); created, and checked to be writable before "
        "the mission starts. A folder that already holds a run's outputs (report.json, "
        "trajectory.png, ...) is refused unless --force",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the outputs of an earlier run in --out (at the end of this run)",
    )
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress line (it is shown only on a terminal: phase, simulated time, range "
        "to the panel, speed relative to real time)",
    )
    p.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="record the run into this new MCAP file (every measurement, camera frame, "
        "detection, estimate, phase, request and command; opens in Foxglove, iauv replay "
        "replays it); an existing file is refused before the mission starts",
    )
    p.set_defaults(func=run)


#: Files a run writes into --out, by vehicle (what --force allows to be replaced).
OUTPUTS = {
    "sim": ("report.json", "trajectory.png", "camera_keypoints.png"),
    "mavlink": ("report.json", "trajectory.png", "link.tlog"),
}


#: Exit codes of a STOPPED run by kind of stop (the shell's 128 + signal number).
STOP_EXIT_CODES = {"interrupt": 130, "sigterm": 143}


def run(args: argparse.Namespace) -> int:
    if args.seed < 0:
        print(f"iauv dock: --seed must be >= 0, is {args.seed}", file=sys.stderr)
        return 2
    mission: dict[str, object] = {}
    if args.hold_s is not None:
        mission["hold_s"] = args.hold_s
    if args.panel_fix is not None:
        n, e, d, yaw = args.panel_fix
        mission["panel_fix"] = {"north_m": n, "east_m": e, "down_m": d, "yaw_deg": yaw}
    extra: dict[str, object] = {"mission": mission} if mission else {}
    if args.vehicle == "sim" and (args.connect or args.timing or args.key_file):
        flag = "--connect" if args.connect else "--timing" if args.timing else "--key-file"
        print(f"iauv dock: {flag} needs --vehicle mavlink", file=sys.stderr)
        return 2
    if args.vehicle == "mavlink":
        if args.perturbation is not None:
            print(
                "iauv dock: --perturbation belongs to the tank (iauv boards --perturbation), "
                "not to --vehicle mavlink",
                file=sys.stderr,
            )
            return 2
        if args.timing:
            extra.setdefault("mavlink", {})["timing"] = args.timing  # type: ignore[index]
        if args.key_file:
            extra.setdefault("mavlink", {})["signing"] = {  # type: ignore[index]
                "enabled": True,
                "key_file": args.key_file,
            }
    flags = [
        f for f, v in (("--hold-s", args.hold_s), ("--panel-fix", args.panel_fix)) if v is not None
    ]
    if args.timing:
        flags.append("--timing")
    if args.key_file:
        flags.append("--key-file")
    cfg = config_from_args(args, extra or None, flags=", ".join(flags))
    if cfg is None:
        return 2
    problem = check_out_dir(Path(args.out), OUTPUTS[args.vehicle], args.force)
    if problem is not None:
        print(f"iauv dock: {problem}", file=sys.stderr)
        return 2
    if args.record is not None:
        from ..runtime.recording import RecordingError, check_record_path

        if Path(args.record).is_dir():
            print(
                f"iauv dock: --record {args.record}: is a folder; give the path of a new "
                ".mcap file",
                file=sys.stderr,
            )
            return 2
        try:
            check_record_path(args.record)
        except RecordingError as err:
            print(f"iauv dock: --record {err}", file=sys.stderr)
            return 2
    from ..runtime.backends import load_backend

    if args.vehicle == "mavlink":
        if args.profile != "nominal":
            print(
                "iauv dock: --profile belongs to the simulated plant, not to --vehicle mavlink",
                file=sys.stderr,
            )
            return 2
        return _run_mavlink(cfg, args)
    be = load_backend("sim")
    print(
        f"docking mission: controller {cfg.control.backend}, seed {args.seed}, "
        f"perturbation {'config' if args.perturbation is None else args.perturbation}, "
        f"plant profile {args.profile}",
        flush=True,
    )
    with ProgressLine(enabled=False if args.quiet else None) as line:
        report = be.run_trial(
            cfg,
            be.TrialOptions(
                seed=args.seed,
                perturbation=args.perturbation,
                profile=args.profile,
                raise_on_stop=False,
                progress=line if line.enabled else None,
                record=args.record,
            ),
            args.out,
        )
    print(summary_text(report))
    print(f"wrote {Path(args.out) / 'report.json'}, trajectory.png, camera_keypoints.png")
    if args.record is not None:
        print(f"recorded the run in {args.record} (iauv replay {args.record})")
    return _exit_code(report)


def _run_mavlink(cfg: Config, args: argparse.Namespace) -> int:
    from ..runtime.backends import load_backend

    be = load_backend("mavlink")
    m = cfg.mavlink
    rec_kw: dict[str, str] = {}
    if args.record is not None:
        if "record" not in {f.name for f in dataclasses.fields(be.TrialOptions)}:
            print("iauv dock: --record is not wired for --vehicle mavlink yet", file=sys.stderr)
            return 2
        rec_kw["record"] = args.record
    print(
        f"docking mission over MAVLink: {args.connect or m.connect}, timing {m.timing}, "
        f"controller {cfg.control.backend}",
        flush=True,
    )
    try:
        report = be.run_trial(
            cfg, be.TrialOptions(seed=args.seed, connect=args.connect, **rec_kw), args.out
        )
    except (ValueError, RuntimeError) as err:  # TrialSetupError, LinkError: one line each
        print(f"iauv dock: {err}", file=sys.stderr)
        return 2
    print(summary_text(report))
    print(f"wrote {Path(args.out) / 'report.json'}, trajectory.png, link.tlog")
    if args.record is not None:
        print(f"recorded the run in {args.record} (iauv replay {args.record})")
    return _exit_code(report)


def _exit_code(report: dict) -> int:  # type: ignore[type-arg]
    stop = report.get("stop")
    if stop:
        print(
            f"iauv dock: run stopped ({stop['kind']}) in {stop['where']}: {stop['message']} "
            "(traceback in report.json)",
            file=sys.stderr,
        )
        return STOP_EXIT_CODES.get(stop["kind"], 1)
    # a DOCKED that ground truth contradicts is a failure, never a success
    return 0 if report["outcome"] == "DOCKED" and not report.get("false_docked") else 1


def summary_text(r: dict) -> str:  # type: ignore[type-arg]
    def f(v: float | None, unit: str, scale: float = 1.0, nd: int = 1) -> str:
        return "-" if v is None else f"{v * scale:.{nd}f} {unit}"

    changes = r.get("phase_changes") or []
    why = changes[-1]["reason"] if changes and r["outcome"] in ("LINK_LOST", "STOPPED") else ""
    false_docked = bool(r.get("false_docked"))
    outcome = r["outcome"]
    if false_docked:
        outcome = f"{outcome} IS FALSE: the probes were not seated (ground truth) — a failure"
    lines = [
        f"outcome              {outcome}" + ("" if "docked" in r else "  (no ground truth)"),
        f"time to dock         {f(r.get('time_to_dock_s'), 's')}   phase 2: {f(r.get('phase2_time_s'), 's')}",
        f"recoveries           {r.get('recoveries')}   collisions: {r.get('collisions')}",
        f"localization RMSE    {f(r.get('localization_rmse_m'), 'cm', 100)}",
        f"MPC fallback         {f(r.get('mpc_fallback_fraction'), '%', 100, 2)}",
    ]
    if "docked" in r:
        lines.insert(
            1,
            f"ground truth         false_docked: {r.get('false_docked')}   "
            f"seated_at_declare: {r.get('seated_at_declare')}   seated at the end: {r['docked']}",
        )
    if r.get("docked_source"):
        lines.insert(1, f"DOCKED decided from  {r['docked_source']}")
    if r.get("stopped_by") == "simulator":
        why = why or "the simulator's safety judge (ground truth), not the vehicle"
        lines.insert(1, "stopped by           the simulator (safety judge), not the vehicle")
    if why:
        lines.insert(1, f"ended by             {why}")
    lp = r.get("loop") or {}
    if lp:
        tc = lp.get("tick_compute_ms") or {}
        lines.append(
            f"control loop         {lp.get('ticks')} ticks of {f(lp.get('period_ms'), 'ms')}, "
            f"{lp.get('deadline_misses')} over the period, {lp.get('skipped_ticks')} skipped; "
            f"compute mean {f(tc.get('mean'), 'ms', 1, 2)}, worst {f(tc.get('worst'), 'ms', 1, 2)}"
        )
    e = r.get("prewaypoint_error")
    if e:
        lines.append(
            "pre-dock error       "
            f"N {e['north_m'] * 100:+.2f} cm  E {e['east_m'] * 100:+.2f} cm  "
            f"D {e['down_m'] * 100:+.2f} cm  yaw {e['yaw_rad'] * 57.29578:+.2f} deg"
        )
    return "\n".join(lines)


def print_json(report: dict) -> None:  # type: ignore[type-arg]
    json.dump(report, sys.stdout, indent=2)
