"""The ``iauv`` command line.

Each sub-command lives in its own module under ``iauv_toolbox.commands`` and exposes
``register(subparsers)``; the module is imported only when the CLI starts, and heavy
dependencies (MuJoCo, OpenCV) only when its command runs.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import tempfile
import traceback
from collections.abc import Sequence
from importlib.metadata import entry_points
from typing import NoReturn

#: sub-command modules, in the order ``iauv --help`` lists them
COMMANDS = ("dock", "replay", "campaign", "detect", "tune", "sim_demo", "config_cmd")

#: Exit code of every error a user can fix (bad flag, file, key) and of an internal error.
EXIT_USAGE = 2

#: Set to 1 to see the traceback of an unexpected error on stderr instead of one line.
DEBUG_ENV = "IAUV_DEBUG"


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr naming the argument, exit 2."""

    def error(self, message: str) -> NoReturn:
        msg = " ".join(message.split())
        self.exit(EXIT_USAGE, f"{self.prog}: error: {msg} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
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


def _internal_error(command: str, err: BaseException) -> int:
    """One line on stderr for an error no command expected; the traceback goes to a file."""
    tb = traceback.format_exc()
    if os.environ.get(DEBUG_ENV, "") not in ("", "0"):
        sys.stderr.write(tb)
        where = "above"
    else:
        try:
            fd, name = tempfile.mkstemp(prefix="iauv-traceback-", suffix=".txt")
            with os.fdopen(fd, "w") as f:
                f.write(tb)
            where = f"in {name}; {DEBUG_ENV}=1 prints it"
        except OSError:
            where = f"{DEBUG_ENV}=1 prints it"
    msg = " ".join(str(err).split())
    print(
        f"iauv {command}: internal error: {type(err).__name__}"
        + (f": {msg}" if msg else "")
        + f" (traceback {where})",
        file=sys.stderr,
    )
    return EXIT_USAGE


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``iauv`` console script; returns the process exit code.

    Exit codes are the commands' own (e.g. ``iauv dock``: 0 docked, 1 not docked, 130 / 143
    stopped by Ctrl-C / SIGTERM); 2 for any error, always as one line on stderr: a bad flag,
    file or key, and also an exception no command expected (its traceback is written to a
    temporary file, or to stderr with ``IAUV_DEBUG=1``).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"iauv {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `iauv config --reference | head`: the reader has gone
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - no flush error at exit
        except OSError:
            pass
        return 141
    except Exception as err:  # noqa: BLE001 - no traceback ever reaches a user
        return _internal_error(args.command, err)


if __name__ == "__main__":
    sys.exit(main())
