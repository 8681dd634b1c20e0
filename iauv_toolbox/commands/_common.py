"""Options shared by the mission commands."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..config import Config, ConfigError, config_from_dict, load_config, read_yaml
from ..config.root import _deep_merge
from ..runtime.outputs import folder_problem


def add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        metavar="FILE",
        action="append",
        help="configuration YAML (default: the shipped defaults); repeat it to layer files, "
        "each later file's keys overriding the earlier ones' (e.g. --config base.yaml "
        "--config tuned.yaml, the overlay iauv tune writes)",
    )
    p.add_argument(
        "--controller", choices=("pid", "mpc"), help="controller back end (overrides the config)"
    )


def add_perturbation_args(p: argparse.ArgumentParser) -> None:
    """``--perturbation`` / ``--no-perturbation`` (default: the configuration's)."""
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


def config_from_args(
    args: argparse.Namespace, extra: dict[str, Any] | None = None, flags: str = ""
) -> Config | None:
    """Load the configuration named by ``--config`` with ``--controller`` and ``extra``
    (values of other flags, named in ``flags`` for the message) applied; None after printing
    one line on stderr naming the file, or the flags and the key they set."""
    overrides: dict[str, Any] = dict(extra or {})
    if getattr(args, "controller", None):
        overrides.setdefault("control", {})["backend"] = args.controller
    prog = f"iauv {getattr(args, 'command', '')}".rstrip()
    paths = args.config or []
    if isinstance(paths, str | Path):
        paths = [paths]
    try:
        data: dict[str, Any] = {}
        for path in paths:  # each file on its own first, so an error names its file
            load_config(path)
            data = _deep_merge(data, read_yaml(path))
        if not overrides:
            return config_from_dict(data, " + ".join(map(str, paths)) or "<defaults>")
        return config_from_dict(_deep_merge(data, overrides), flags or "the command-line options")
    except ConfigError as err:
        print(f"{prog}: {err}", file=sys.stderr)
        return None


def check_out_dir(
    out: Path, outputs: tuple[str, ...], force: bool, flag: str = "--out"
) -> str | None:
    """Why the output folder ``out`` cannot take a run's ``outputs``, or None.

    Checked before the run starts: ``out`` must be a folder (it is created with its parents)
    in which a file can be created (a probe file is written and removed), and it must not
    already hold any of ``outputs`` from an earlier run, unless ``force`` (then they are
    replaced at the end of the run). A folder this check created is removed again when it
    fails.
    """
    if out.exists() and not out.is_dir():
        return f"{flag} {str(out)!r}: exists and is not a folder"
    existing = [name for name in outputs if (out / name).exists()]
    if existing and not force:
        return (
            f"{flag} {str(out)!r} already holds {', '.join(existing)} of an earlier run; "
            "choose another folder or pass --force to replace them"
        )
    problem = folder_problem(out)
    return None if problem is None else f"{flag} {str(out)!r}: {problem}"
