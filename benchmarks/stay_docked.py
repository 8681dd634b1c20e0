"""Staying docked (issue: fixed-base manipulation): seat, then hold 40 N for 60 s with the §7
perturbation on and an intervention wrench (30 N lateral, 10 N m yaw at the CG, ramped in over
5 s), and measure from ground truth how much of the hold the probes stayed seated.

Prints one JSON object: per seed the outcome, the seated fraction of the hold's control ticks
and the worst probe retraction from its throat (seated = within 1 cm); plus the fraction over
all seeds. The wrench's sign alternates from seed to seed (+y/+yaw, then -y/-yaw).

    python benchmarks/stay_docked.py [--seeds 4 5] [--hold-s 60] [--controller pid|mpc]
        [--first-sign 1|-1]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from iauv_toolbox.config import load_config  # noqa: E402
from iauv_toolbox.types import BodyWrench, NedPose  # noqa: E402
from sim.trial import TrialOptions, run_trial  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[4, 5])
    ap.add_argument("--hold-s", type=float, default=60.0)
    ap.add_argument("--controller", choices=["pid", "mpc"], default="pid")
    ap.add_argument(
        "--first-sign",
        type=int,
        choices=[1, -1],
        default=1,
        help="wrench sign of the first seed; it alternates from there (run seeds one per "
        "process with an explicit sign to reproduce a row of a multi-seed run)",
    )
    args = ap.parse_args()
    cfg = load_config(
        overrides={"mission": {"hold_s": args.hold_s}, "control": {"backend": args.controller}}
    )
    yaw_p = math.radians(cfg.panel.pose.yaw_deg)
    h = yaw_p + math.radians(15.0)
    start = NedPose(
        cfg.panel.pose.north_m - 4.0 * math.cos(h),
        cfg.panel.pose.east_m - 4.0 * math.sin(h),
        cfg.panel.pose.down_m - 0.5,
        0.0,
        0.0,
        yaw_p + 0.3,
    )
    rows = []
    for i, seed in enumerate(args.seeds):
        sign = float(args.first_sign) * (1.0 if i % 2 == 0 else -1.0)
        r = run_trial(
            cfg,
            TrialOptions(
                seed=seed,
                perturbation=True,
                start=start,
                intervention_wrench=BodyWrench(y_n=sign * 30.0, n_nm=sign * 10.0),
            ),
        )
        rows.append(
            {
                "seed": seed,
                "outcome": r["outcome"],
                "seated_at_end": r["docked"],
                "wrench_sign": sign,
                "seated_fraction_while_holding": r["seated_fraction_while_holding"],
                "worst_retraction_m": r["hold_worst_retraction_m"],
                "collisions": r["collisions"],
                "mpc_fallback_fraction": r["mpc_fallback_fraction"],
            }
        )
    fr = [
        x["seated_fraction_while_holding"]
        for x in rows
        if x["seated_fraction_while_holding"] is not None
    ]
    print(
        json.dumps(
            {
                "hold_s": args.hold_s,
                "controller": args.controller,
                "intervention_wrench": {
                    "y_n": "+-30.0 (wrench_sign)",
                    "n_nm": "+-10.0",
                    "ramp_s": 5.0,
                },
                "perturbation": True,
                "trials": rows,
                "mean_seated_fraction": float(np.mean(fr)) if fr else None,
                "all_docked_at_end": all(x["seated_at_end"] for x in rows),
            }
        )
    )


if __name__ == "__main__":
    main()
