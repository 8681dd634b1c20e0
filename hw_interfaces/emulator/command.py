"""``iauv boards``: the simulator acting as the vehicle's boards over MAVLink 2.

Registered with the core CLI through the ``iauv_toolbox.commands`` entry point; MuJoCo and
pymavlink are imported only when the command runs.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import traceback
from pathlib import Path
from types import FrameType
from typing import Any

#: Exit code of a run that could not start or stopped on an error (one line on stderr).
EXIT_ERROR = 2


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``boards`` sub-command to the ``iauv`` parser."""
    from iauv_toolbox.commands._common import add_perturbation_args

    p = sub.add_parser(
        "boards",
        help="emulate the vehicle's boards over MAVLink with the simulator behind them",
        description="Run the MuJoCo simulator as the vehicle's thruster and sensor boards on a "
        "MAVLink 2 link (one component per board), with the camera as an MJPEG stream, in real "
        "time or in lockstep with the companion's commands. Writes report.json (ground truth the "
        "companion never sees) and ground_truth.json to --out at the end, also on Ctrl-C or "
        "SIGTERM.",
    )
    p.add_argument(
        "--config", metavar="FILE", help="configuration YAML (default: the shipped defaults)"
    )
    p.add_argument(
        "--connect",
        metavar="URL",
        help="pymavlink connection string the boards send from (overrides "
        "mavlink.emulator.connect, e.g. udpout:127.0.0.1:14550)",
    )
    p.add_argument(
        "--timing",
        choices=("realtime", "lockstep"),
        help="simulated time follows the wall clock, or advances one mavlink.lockstep_step_s "
        "per actuator command (overrides mavlink.timing)",
    )
    p.add_argument(
        "--board-profile",
        dest="profile",
        choices=("plain", "ardusub"),
        help="board behaviour: 'ardusub' takes RC overrides only from mavlink.gcs_system_id "
        "(overrides mavlink.emulator.profile)",
    )
    p.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="seed of the start pose, sensors, perturbation (a whole number >= 0)",
    )
    p.add_argument(
        "--start",
        nargs=4,
        type=float,
        metavar=("N", "E", "D", "YAW_DEG"),
        help="start pose: north, east, down [m] and yaw [deg] (default: the seeded random "
        "start of iauv dock)",
    )
    add_perturbation_args(p)
    p.add_argument(
        "--no-camera", action="store_true", help="render no camera frames, serve no stream"
    )
    p.add_argument(
        "--video-port",
        type=int,
        metavar="PORT",
        help="TCP port of the MJPEG camera stream, 0 = any free port (overrides "
        "mavlink.emulator.video_port)",
    )
    p.add_argument(
        "--max-sim-s",
        type=float,
        metavar="S",
        help="end after this much simulated time [s] (overrides mavlink.emulator.max_sim_s)",
    )
    p.add_argument(
        "--wait-for-companion-s",
        type=float,
        metavar="S",
        help="give up (exit 2) when no companion heartbeat arrives for this long (wall) [s] "
        "(overrides mavlink.emulator.wait_for_companion_s)",
    )
    p.add_argument(
        "--exit-after-companion-lost-s",
        type=float,
        metavar="S",
        help="end once the companion, after having been heard, is silent this long (wall) [s]",
    )
    p.add_argument(
        "--reboot",
        action="append",
        default=[],
        metavar="BOARD:AT_S[:DOWN_S]",
        help="at simulated time AT_S the board falls silent for DOWN_S (default 0.5 s), then "
        "its clock restarts from the reboot; repeatable",
    )
    p.add_argument(
        "--key-file",
        metavar="FILE",
        help="sign the link with the 32-byte key in FILE (iauv keygen makes one; overrides "
        "mavlink.signing.key_file and switches signing on)",
    )
    p.add_argument(
        "--tlog",
        metavar="FILE",
        help="telemetry log of the whole link (default: link.tlog in --out; 'none' for none); "
        "an existing file is refused before anything starts unless --force",
    )
    p.add_argument(
        "--out",
        default="runs/boards",
        help="output folder (default: runs/boards); created, and checked to be writable before "
        "anything starts. A folder that already holds a run's outputs (report.json, "
        "ground_truth.json, link.tlog) is refused unless --force",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the outputs of an earlier run in --out and an existing --tlog file "
        "(the telemetry log is written anew, never appended to)",
    )
    p.set_defaults(func=run)


def _seed(text: str) -> int:
    """``--seed``: a whole number >= 0 (argparse names the flag when this raises)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} is negative; a seed is >= 0")
    return v


class UsageError(ValueError):
    """A flag's value is unusable (one line, names the flag)."""


def parse_reboot(text: str, board_names: list[str]) -> tuple[str, float, float]:
    """``BOARD:AT_S[:DOWN_S]`` -> (board, at_s, down_s).

    Raises
    ------
    UsageError
        Malformed text, an unknown board, or a negative / non-finite time.
    """
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise UsageError(f"--reboot {text!r}: expected BOARD:AT_S[:DOWN_S]")
    name = parts[0]
    if name not in board_names:
        raise UsageError(f"--reboot {text!r}: unknown board {name!r}; boards: {board_names}")
    try:
        at_s = float(parts[1])
        down_s = float(parts[2]) if len(parts) == 3 else 0.5
    except ValueError:
        raise UsageError(f"--reboot {text!r}: AT_S and DOWN_S must be numbers") from None
    if not (math.isfinite(at_s) and at_s >= 0 and math.isfinite(down_s) and down_s > 0):
        raise UsageError(f"--reboot {text!r}: need AT_S >= 0 and DOWN_S > 0 [s]")
    return name, at_s, down_s


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    emu: dict[str, Any] = {}
    for flag, key in (
        ("connect", "connect"),
        ("profile", "profile"),
        ("video_port", "video_port"),
        ("max_sim_s", "max_sim_s"),
        ("wait_for_companion_s", "wait_for_companion_s"),
    ):
        v = getattr(args, flag)
        if v is not None:
            emu[key] = v
    mav: dict[str, Any] = {}
    if emu:
        mav["emulator"] = emu
    if args.timing is not None:
        mav["timing"] = args.timing
    if args.key_file is not None:
        mav["signing"] = {"enabled": True, "key_file": args.key_file}
    return {"mavlink": mav} if mav else {}


#: Files a run writes into --out (``link.tlog`` only when --tlog is not given).
OUTPUTS = ("report.json", "ground_truth.json")


def _check_outputs(out: Path, tlog: str | None, force: bool) -> None:
    """Raise UsageError unless the run's outputs can be written without replacing an earlier
    run's: ``out`` must be a folder that takes files and holds none of its outputs, and an
    explicit ``tlog`` must not exist, unless ``force`` (then they are replaced)."""
    from iauv_toolbox.commands._common import check_out_dir
    from iauv_toolbox.runtime.outputs import folder_problem

    outputs = OUTPUTS + (("link.tlog",) if tlog is None else ())
    problem = check_out_dir(out, outputs, force)
    if problem is not None:
        raise UsageError(problem)
    if tlog is None or tlog == "none":
        return
    p = Path(tlog)
    if p.is_dir():
        raise UsageError(f"--tlog {tlog!r}: is a folder; give the path of a telemetry log file")
    if (p.exists() or p.is_symlink()) and not force:
        raise UsageError(
            f"--tlog {tlog!r} already exists; choose another file or pass --force to replace it"
        )
    parent = p.parent if str(p.parent) else Path(".")
    problem = folder_problem(parent)
    if problem is not None:
        raise UsageError(f"--tlog {tlog!r}: folder {str(parent)!r} {problem}")


def _fail(msg: str) -> int:
    print(f"iauv boards: {msg}", file=sys.stderr, flush=True)
    return EXIT_ERROR


def run(args: argparse.Namespace) -> int:
    """Run the board emulator; returns the exit code (0 on an orderly end, 2 on an error)."""
    from iauv_toolbox.config import ConfigError, load_config

    if args.exit_after_companion_lost_s is not None and not (
        math.isfinite(args.exit_after_companion_lost_s) and args.exit_after_companion_lost_s > 0
    ):
        return _fail("--exit-after-companion-lost-s must be a positive number of seconds")
    if args.start is not None and not all(math.isfinite(v) for v in args.start):
        return _fail("--start values must be finite")
    try:
        cfg = load_config(args.config, overrides=_overrides(args) or None)
    except ConfigError as err:  # one line: the keys after the file, separated by ";"
        return _fail("; ".join(x.strip() for x in str(err).splitlines() if x.strip()))
    except OSError as err:
        return _fail(f"--config {args.config!r}: {err.strerror or err}")
    try:
        names = [b.name for b in cfg.mavlink.boards]
        reboots = [parse_reboot(r, names) for r in args.reboot]
        out = Path(args.out)
        _check_outputs(out, args.tlog, args.force)
    except UsageError as err:
        return _fail(str(err))

    os.environ.setdefault("MUJOCO_GL", "egl")
    from iauv_toolbox.types import NedPose

    from .boards import BoardEmulator, EmulatorOptions, EmulatorStartError, Reboot

    start = None
    if args.start is not None:
        n, e, d, yaw_deg = args.start
        start = NedPose(n, e, d, 0.0, 0.0, math.radians(yaw_deg))
    opts = EmulatorOptions(
        seed=args.seed,
        camera=not args.no_camera,
        perturbation=args.perturbation,
        start=start,
        reboots=tuple(Reboot(b, at, down) for b, at, down in reboots),
        exit_after_companion_lost_s=args.exit_after_companion_lost_s,
        tlog=None
        if args.tlog == "none"
        else (args.tlog if args.tlog is not None else out / "link.tlog"),
    )
    emu: BoardEmulator | None = None
    old: dict[signal.Signals, Any] = {}

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        if emu is not None:
            emu.request_stop("sigint" if signum == signal.SIGINT else "sigterm")
        else:
            raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        old[sig] = signal.signal(sig, on_signal)
    try:
        try:
            emu = BoardEmulator(cfg, opts)
        except EmulatorStartError as err:
            return _fail(str(err))
        except Exception as err:  # noqa: BLE001 - never a traceback to the user
            return _fail(f"cannot start the simulator: {type(err).__name__}: {err}")
        print(emu.start_line(), flush=True)
        try:
            reason = emu.run()
        except Exception as err:  # noqa: BLE001 - one line to the user, the rest in the report
            emu.note_error(f"{type(err).__name__}: {err}", traceback.format_exc())
            emu.close()
            try:
                emu.write(out)
            except Exception:  # noqa: BLE001 - the one line below is what matters
                pass
            return _fail(
                f"stopped on an internal error: {type(err).__name__}: {err} "
                f"(traceback in {out / 'report.json'})"
            )
        emu.close()
        paths = emu.write(out)
        print(
            f"iauv boards: ended ({reason}); wrote {', '.join(str(x) for x in paths)}", flush=True
        )
        if reason == "no_companion":
            return _fail(
                f"no companion heartbeat within {cfg.mavlink.emulator.wait_for_companion_s:g} s "
                f"(wall) on {cfg.mavlink.emulator.connect} (mavlink.emulator.wait_for_companion_s)"
            )
        return 0
    except KeyboardInterrupt:
        return _fail("interrupted before the emulator started")
    finally:
        if emu is not None:
            emu.close()
        for sig, h in old.items():
            signal.signal(sig, h)


__all__ = ["parse_reboot", "register", "run"]
