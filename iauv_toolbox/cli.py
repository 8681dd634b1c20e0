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
