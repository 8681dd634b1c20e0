"""``iauv replay``: feed a recorded run through a fresh stack and say where it decides otherwise.

The recording (``iauv dock --record FILE.mcap``) holds every measurement the stack received,
the configuration and the rough panel fix. The replay rebuilds the estimator, the detector,
the mission and the controller from that configuration (with ``--config`` keys and
``--controller`` on top), plays the measurements back at the ticks they were delivered, and
computes the commands without applying them (open loop). It then compares phases and their
times, every thruster command and every estimate with the recorded ones.

Exit status: 0 when the replay reproduces the recording exactly, 1 when it differs, 2 when
the recording, the configuration or the output folder is unusable.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..config import ConfigError
from ..runtime.outputs import folder_problem


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "replay",
        help="replay a recorded run (iauv dock --record) through a fresh stack, open loop",
        description="Play the measurements of FILE.mcap back through a fresh estimator, "
        "detector, mission and controller built from the recorded configuration (keys of "
        "--config and --controller on top), compute the commands without applying them, and "
        "report where the phases, the thruster commands and the estimates differ from the "
        "recorded ones. Exit 0: identical; 1: different; 2: unusable input.",
    )
    p.add_argument("recording", metavar="FILE.mcap", help="a recording of iauv dock --record")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="YAML whose keys replace the recorded configuration's (e.g. one changed gain)",
    )
    p.add_argument(
        "--controller", choices=("pid", "mpc"), help="controller back end (overrides the recorded)"
    )
    p.add_argument(
        "--out", metavar="DIR", help="write the comparison to DIR/replay.json (never overwritten)"
    )
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.add_argument(
        "--dump-config",
        action="store_true",
        help="print the recorded configuration (YAML) and exit",
    )
    p.set_defaults(func=run)


def _fail(msg: str) -> int:
    print(f"iauv replay: {msg}", file=sys.stderr)
    return 2


def _check_out(out: str) -> Path | str:
    """DIR/replay.json if it can be written, else the one-line reason."""
    d = Path(out)
    target = d / "replay.json"
    if d.exists() and not d.is_dir():
        return f"--out {d}: exists and is not a directory"
    if target.exists():
        return f"--out {d}: {target} already exists (never overwritten)"
    problem = folder_problem(d)  # created and probed now, not found after the replay
    return target if problem is None else f"--out {d}: {problem}"


def run(args: argparse.Namespace) -> int:
    from ..runtime.recording import RecordingError, read_recording, replay_config

    target: Path | None = None
    if args.out is not None:  # checked before the long work
        chk = _check_out(args.out)
        if isinstance(chk, str):
            return _fail(chk)
        target = chk
    if Path(args.recording).is_dir():
        return _fail(
            f"{args.recording}: is a folder, not a recording (the .mcap file iauv dock "
            "--record writes)"
        )
    try:
        rec = read_recording(args.recording)
    except RecordingError as err:
        return _fail(str(err))
    if args.dump_config:
        sys.stdout.write(rec.config_yaml)
        return 0
    try:
        cfg = replay_config(rec, args.config, args.controller)
    except ConfigError as err:
        return _fail(str(err))
    if rec.ticks["t_s"].size == 0:
        return _fail(f"{rec.path}: the recording holds no control tick")
    from ..runtime.recording import compare_replay, replay_recording

    print(
        f"replaying {rec.path}: {rec.source}, {rec.ticks['t_s'].size - 1} ticks over "
        f"{rec.duration_s:.2f} s, controller {cfg.control.backend}",
        file=sys.stderr,
        flush=True,
    )
    report = compare_replay(replay_recording(rec, cfg))
    report["config_overlay"] = args.config
    report["controller"] = cfg.control.backend
    if target is not None:
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            with target.open("x") as fh:
                json.dump(report, fh, indent=2)
        except OSError as err:
            return _fail(f"--out {args.out}: cannot write {target} ({err.strerror or err})")
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        print()
    else:
        print(summary_text(report))
        if target is not None:
            print(f"wrote {target}")
    return 0 if report["identical"] else 1


def _g(v: float | None) -> str:
    return "-" if v is None else f"{v:.3g}"


def summary_text(r: dict[str, Any]) -> str:
    """The comparison of :func:`~iauv_toolbox.runtime.recording.compare_replay` as lines."""
    ph, cm, es = r["phases"], r["commands"], r["estimates"]
    if ph["same"]:
        phases = f"same ({len(ph['recorded'])} changes)"
    else:
        f = ph["first_difference"]

        def at(x: Any) -> str:
            return "none" if x is None else f"{x[1]} at {x[0]:.3f} s"

        phases = f"differ at change {f['index']}: recorded {at(f['recorded'])}, replayed {at(f['replayed'])}"
    fc = cm["first_difference"]
    if fc is None:
        cmds = f"identical ({cm['compared']} commands)"
    elif fc.get("count_differs"):
        cmds = f"the first {cm['compared']} agree; recorded {cm['recorded']}, replayed {cm['replayed']}"
    else:
        cmds = (
            f"first differs at tick {fc['tick']} (t {fc['t_s']:.3f} s) by {_g(fc['max_abs'])}; "
            f"max difference {_g(cm['max_abs_difference'])}"
        )
    md = es["max_abs_difference"]
    ests = ", ".join(f"{k} {_g(v)}" for k, v in md.items())
    if es["first_difference_t_s"] is not None:
        ests += f" (first at {es['first_difference_t_s']:.3f} s)"
    lines = [
        f"outcome            recorded {r['outcome']['recorded']}, replayed {r['outcome']['replayed']}",
        f"phases             {phases}",
        f"thruster commands  {cmds}",
        f"estimates max |d|  {ests}",
        f"detections         recorded {r['detections']['recorded']}, replayed {r['detections']['replayed']}",
        f"ticks              recorded {r['ticks']['recorded']}, replayed {r['ticks']['replayed']}",
        f"identical          {'yes' if r['identical'] else 'no'}",
    ]
    return "\n".join(lines)
