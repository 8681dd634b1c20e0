"""``iauv campaign``: the paper's §7 protocol as a Monte-Carlo campaign."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..config.plant import PROFILE_NAMES
from ._common import add_config_args, config_from_args


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "campaign",
        help="run many docking trials (random starts, some perturbed) in parallel",
        description="Random starts, a fraction with the perturbation thruster on, in parallel "
        "processes (or Ray tasks). Writes campaign.json and campaign_errors.png to --out and prints "
        "a results table beside the paper's and the throughput (simulated seconds per wall "
        "second per worker, also in campaign.json).",
    )
    add_config_args(p)
    p.add_argument("--trials", type=int, required=True, help="number of trials")
    p.add_argument("--seed", type=int, default=0, help="trial i uses seed + i")
    p.add_argument("--perturbed-fraction", type=float, default=0.5, help="fraction perturbed (0-1)")
    p.add_argument("--workers", type=int, default=2, help="parallel worker processes")
    p.add_argument(
        "--engine", choices=("local", "ray"), default="local", help="process pool or Ray"
    )
    p.add_argument("--hold-s", type=float, help="how long each trial holds docked [s]")
    p.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        default="nominal",
        help="the simulated plant against the on-board model: nominal, realistic or hard (each "
        "trial draws its deviations from sim.profiles with its own seed)",
    )
    p.add_argument(
        "--keep-trials", action="store_true", help="also write each trial's report and plots"
    )
    p.add_argument(
        "--out",
        default="runs/campaign",
        help="output folder (default: runs/campaign); checked before any trial runs. A folder "
        "that already holds a campaign is refused unless --resume or --force",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted campaign in --out: trials already in its trials.jsonl are "
        "kept, the rest run and are appended (same configuration, seed, fraction and "
        "--trials; the folder must hold its campaign_plan.json)",
    )
    g.add_argument(
        "--force",
        action="store_true",
        help="start afresh in an --out that holds a campaign (its trials.jsonl is replaced)",
    )
    p.set_defaults(func=run)


def _argument_errors(args: argparse.Namespace) -> list[str]:
    """One message per unusable argument, each naming it."""
    errors = []
    if args.trials < 1:
        errors.append(f"--trials must be >= 1, is {args.trials}")
    if args.workers < 1:
        errors.append(f"--workers must be >= 1, is {args.workers}")
    if not 0.0 <= args.perturbed_fraction <= 1.0:  # also false for NaN
        errors.append(f"--perturbed-fraction must be in [0, 1], is {args.perturbed_fraction}")
    if args.seed < 0:
        errors.append(f"--seed must be >= 0, is {args.seed}")
    return errors


def throughput_line(tp: dict[str, Any]) -> str:
    """One line: simulated seconds per wall second per worker (``campaign.json``'s
    ``throughput``)."""

    def x(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}x"

    return (
        f"throughput: {x(tp['realtime_factor_per_worker'])} real time per worker "
        f"({tp['sim_time_s']:.0f} simulated s in {tp['trial_wall_time_s']:.0f} wall s over "
        f"{tp['timed_trials']} trials); whole campaign "
        f"{x(tp['realtime_factor_campaign_per_worker'])} per worker on {tp['workers']}"
    )


def run(args: argparse.Namespace) -> int:
    errors = _argument_errors(args)
    for msg in errors:
        print(f"iauv campaign: {msg}", file=sys.stderr)
    if errors:
        return 2
    extra = {"mission": {"hold_s": args.hold_s}} if args.hold_s is not None else None
    cfg = config_from_args(args, extra, flags="--hold-s")
    if cfg is None:
        return 2
    from ..runtime.campaign import results_table, run_campaign

    try:
        res = run_campaign(
            cfg,
            trials=args.trials,
            seed=args.seed,
            perturbed_fraction=args.perturbed_fraction,
            workers=args.workers,
            engine=args.engine,
            out_dir=args.out,
            keep_trial_outputs=args.keep_trials,
            resume=args.resume,
            force=args.force,
            profile=args.profile,
        )
    except (ValueError, RuntimeError) as err:  # the --out folder; --engine ray without Ray
        print(f"iauv campaign: {err}", file=sys.stderr)
        return 2
    print(results_table(res, cfg.control.backend))
    print(f"outcomes: {res['outcomes']}")
    print(throughput_line(res["throughput"]))
    print(f"wrote {Path(args.out) / 'campaign.json'} and campaign_errors.png")
    return 0
