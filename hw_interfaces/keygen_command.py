"""``iauv keygen FILE``: a new 32-byte MAVLink 2 signing key, written as 64 hex characters.

Give the same file to both ends (``--key-file`` of ``iauv dock --vehicle mavlink`` and of
``iauv boards``, or ``mavlink.signing.key_file``). The file is created with mode 0600 and
never overwritten; the key is never printed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``keygen`` sub-command to the ``iauv`` parser."""
    p = sub.add_parser(
        "keygen",
        help="make a new MAVLink 2 signing key file (32 random bytes, mode 0600)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", metavar="FILE", help="the key file to create (must not exist)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .signing import SigningError, write_key

    path = Path(args.file)
    try:
        write_key(path)
    except FileExistsError:
        print(f"iauv keygen: {path} already exists; not overwritten", file=sys.stderr)
        return 2
    except (OSError, SigningError) as err:
        msg = getattr(err, "strerror", None) or str(err)
        print(f"iauv keygen: cannot write {path}: {msg}", file=sys.stderr)
        return 2
    print(f"wrote a new signing key to {path} (mode 0600); give it to both ends with --key-file")
    return 0
