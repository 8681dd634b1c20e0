"""The ``iauv`` command line.

Each sub-command lives in its own module under ``iauv_toolbox.commands`` and exposes
``register(subparsers)``; the module is imported only when the CLI starts, and heavy
dependencies (MuJoCo, OpenCV) only when its command runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points

#: sub-command modules, in the order ``iauv --help`` lists them
COMMANDS = ("dock", "campaign", "detect", "sim_demo", "config_cmd")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="iauv",
        description="I-AUV docking toolbox (Girona 500): simulate, detect, dock, run campaigns.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"iauv_toolbox.commands.{name}")
        except ModuleNotFoundError as err:
            if err.name == f"iauv_toolbox.commands.{name}":
                continue  # command not built yet
            raise
        mod.register(sub)
    # commands of packages built on the core (e.g. ``iauv boards`` of hw_interfaces) register
    # themselves in this entry-point group: the core never imports them by name
    for ep in sorted(entry_points(group="iauv_toolbox.commands"), key=lambda e: e.name):
        try:
            ep.load().register(sub)
        except ModuleNotFoundError as err:
            if err.name is not None and ep.value.startswith(err.name):
                continue  # the package's command is not built yet
            raise
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``iauv`` console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
