"""Options shared by the mission commands."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..config import Config, ConfigError, load_config


def add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config", metavar="FILE", help="configuration YAML (default: the shipped defaults)"
    )
    p.add_argument(
        "--controller", choices=("pid", "mpc"), help="controller back end (overrides the config)"
    )


def config_from_args(
    args: argparse.Namespace, extra: dict[str, Any] | None = None
) -> Config | None:
    """Load the configuration named by ``--config`` with ``--controller`` applied; None on error."""
    overrides: dict[str, Any] = dict(extra or {})
    if getattr(args, "controller", None):
        overrides.setdefault("control", {})["backend"] = args.controller
    try:
        return load_config(args.config, overrides=overrides or None)
    except ConfigError as err:
        print(f"iauv: {err}", file=sys.stderr)
        return None
