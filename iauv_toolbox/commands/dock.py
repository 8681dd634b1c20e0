"""``iauv dock``: one docking mission in the simulator from a seeded random start."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ._common import add_config_args, config_from_args


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "dock",
        help="run one docking mission in the simulator (the main job)",
        description="Find the panel, map it, home in, dock and hold, in the MuJoCo simulator with "
        "the rendered camera and the ORB detector in the loop. Writes report.json, trajectory.png "
        "and camera_keypoints.png to --out.",
    )
    add_config_args(p)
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
    p.add_argument("--out", default="runs/dock", help="output folder (default: runs/dock)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    extra = {"mission": {"hold_s": args.hold_s}} if args.hold_s is not None else None
    cfg = config_from_args(args, extra)
    if cfg is None:
        return 2
    from ..runtime.backends import load_backend

    be = load_backend("sim")
    print(
        f"docking mission: controller {cfg.control.backend}, seed {args.seed}, "
        f"perturbation {'config' if args.perturbation is None else args.perturbation}",
        flush=True,
    )
    report = be.run_trial(
        cfg, be.TrialOptions(seed=args.seed, perturbation=args.perturbation), args.out
    )
    print(summary_text(report))
    print(f"wrote {Path(args.out) / 'report.json'}, trajectory.png, camera_keypoints.png")
    return 0 if report["outcome"] == "DOCKED" else 1


def summary_text(r: dict) -> str:  # type: ignore[type-arg]
    def f(v: float | None, unit: str, scale: float = 1.0, nd: int = 1) -> str:
        return "-" if v is None else f"{v * scale:.{nd}f} {unit}"

    lines = [
        f"outcome              {r['outcome']}  (ground truth seated: {r['docked']})",
        f"time to dock         {f(r.get('time_to_dock_s'), 's')}   phase 2: {f(r.get('phase2_time_s'), 's')}",
        f"recoveries           {r.get('recoveries')}   collisions: {r.get('collisions')}",
        f"localization RMSE    {f(r.get('localization_rmse_m'), 'cm', 100)}",
        f"MPC fallback         {f(r.get('mpc_fallback_fraction'), '%', 100, 2)}",
    ]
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
