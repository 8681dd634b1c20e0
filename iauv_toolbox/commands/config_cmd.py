"""``iauv config``: print the default configuration or its reference, or check a file."""

from __future__ import annotations

import argparse
import sys

from ..config import ConfigError, dump_config_yaml, load_config
from ..config.root import config_reference_markdown


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "config", help="print the default configuration or its reference, or validate a file"
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument(
        "--dump", action="store_true", help="print the full default configuration (YAML)"
    )
    g.add_argument(
        "--reference",
        action="store_true",
        help="print the configuration reference (Markdown: every key with type, unit, default "
        "and meaning; docs/configuration.md)",
    )
    g.add_argument("--check", metavar="FILE", help="validate FILE and print what is wrong")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.dump:
        sys.stdout.write(dump_config_yaml())
        return 0
    if args.reference:
        sys.stdout.write(config_reference_markdown())
        return 0
    try:
        load_config(args.check)
    except ConfigError as err:
        print(f"iauv config: {err}", file=sys.stderr)
        return 2
    print(f"{args.check}: valid")
    return 0
