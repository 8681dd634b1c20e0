"""``iauv campaign``: the paper's §7 protocol as a Monte-Carlo campaign."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import add_config_args, config_from_args


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "campaign",
        help="run many docking trials (random starts, some perturbed) in parallel",
        description="Random starts, a fraction with the perturbation thruster on, in parallel "
        "processes (or Ray tasks). Writes campaign.json and campaign_errors.png to --out and prints "
        "a results table beside the paper's.",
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
        "--keep-trials", action="store_true", help="also write each trial's report and plots"
    )
    p.add_argument("--out", default="runs/campaign", help="output folder")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted campaign in --out: trials already in its trials.jsonl are "
        "kept, the rest run (same configuration, seed, fraction and --trials)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    extra = {"mission": {"hold_s": args.hold_s}} if args.hold_s is not None else None
    cfg = config_from_args(args, extra)
    if cfg is None:
        return 2
    if args.trials < 1 or args.workers < 1 or not 0.0 <= args.perturbed_fraction <= 1.0:
        print("iauv campaign: --trials and --workers must be >= 1, --perturbed-fraction in [0, 1]")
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
        )
    except ValueError as err:  # e.g. --resume of a different campaign
        print(f"iauv campaign: {err}", file=sys.stderr)
        return 2
    print(results_table(res, cfg.control.backend))
    print(f"outcomes: {res['outcomes']}")
    print(f"wrote {Path(args.out) / 'campaign.json'} and campaign_errors.png")
    return 0
