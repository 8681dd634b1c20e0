"""``iauv dock``: one docking mission, in the simulator from a seeded random start (the main
job) or on the vehicle's boards over MAVLink (``--vehicle mavlink``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..config import Config
from ._common import add_config_args, config_from_args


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
        "--seed", type=int, default=0, help="seed of the start pose, sensors, perturbation"
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--perturbation",
        dest="perturbation",
        action="store_true",
        default=None,
        help="switch the §7 perturbation thruster on",
    )
    g.add_argument(
        "--no-perturbation", dest="perturbation", action="store_false", help="switch it off"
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
    p.add_argument("--out", default="runs/dock", help="output folder (default: runs/dock)")
    p.set_defaults(func=run)


#: Exit codes of a STOPPED run by kind of stop (the shell's 128 + signal number).
STOP_EXIT_CODES = {"interrupt": 130, "sigterm": 143}


def run(args: argparse.Namespace) -> int:
    mission: dict[str, object] = {}
    if args.hold_s is not None:
        mission["hold_s"] = args.hold_s
    if args.panel_fix is not None:
        n, e, d, yaw = args.panel_fix
        mission["panel_fix"] = {"north_m": n, "east_m": e, "down_m": d, "yaw_deg": yaw}
    extra: dict[str, object] = {"mission": mission} if mission else {}
    if args.vehicle == "sim" and (args.connect or args.timing):
        flag = "--connect" if args.connect else "--timing"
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
            extra["mavlink"] = {"timing": args.timing}
    cfg = config_from_args(args, extra or None)
    if cfg is None:
        return 2
    from ..runtime.backends import load_backend

    if args.vehicle == "mavlink":
        return _run_mavlink(cfg, args)
    be = load_backend("sim")
    print(
        f"docking mission: controller {cfg.control.backend}, seed {args.seed}, "
        f"perturbation {'config' if args.perturbation is None else args.perturbation}",
        flush=True,
    )
    report = be.run_trial(
        cfg,
        be.TrialOptions(seed=args.seed, perturbation=args.perturbation, raise_on_stop=False),
        args.out,
    )
    print(summary_text(report))
    print(f"wrote {Path(args.out) / 'report.json'}, trajectory.png, camera_keypoints.png")
    return _exit_code(report)


def _run_mavlink(cfg: Config, args: argparse.Namespace) -> int:
    from ..runtime.backends import load_backend

    be = load_backend("mavlink")
    m = cfg.mavlink
    print(
        f"docking mission over MAVLink: {args.connect or m.connect}, timing {m.timing}, "
        f"controller {cfg.control.backend}",
        flush=True,
    )
    try:
        report = be.run_trial(cfg, be.TrialOptions(seed=args.seed, connect=args.connect), args.out)
    except (ValueError, RuntimeError) as err:  # TrialSetupError, LinkError: one line each
        print(f"iauv dock: {err}", file=sys.stderr)
        return 2
    print(summary_text(report))
    print(f"wrote {Path(args.out) / 'report.json'}, trajectory.png, link.tlog")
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
    return 0 if report["outcome"] == "DOCKED" else 1


def summary_text(r: dict) -> str:  # type: ignore[type-arg]
    def f(v: float | None, unit: str, scale: float = 1.0, nd: int = 1) -> str:
        return "-" if v is None else f"{v * scale:.{nd}f} {unit}"

    changes = r.get("phase_changes") or []
    why = changes[-1]["reason"] if changes and r["outcome"] in ("LINK_LOST", "STOPPED") else ""
    lines = [
        f"outcome              {r['outcome']}"
        + (f"  (ground truth seated: {r['docked']})" if "docked" in r else "  (no ground truth)"),
        f"time to dock         {f(r.get('time_to_dock_s'), 's')}   phase 2: {f(r.get('phase2_time_s'), 's')}",
        f"recoveries           {r.get('recoveries')}   collisions: {r.get('collisions')}",
        f"localization RMSE    {f(r.get('localization_rmse_m'), 'cm', 100)}",
        f"MPC fallback         {f(r.get('mpc_fallback_fraction'), '%', 100, 2)}",
    ]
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
