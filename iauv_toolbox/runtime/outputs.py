"""Output folders, checked before long work starts."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def folder_problem(out: Path) -> str | None:
    """Why ``out`` cannot hold a run's files, or None once it exists and takes a file.

    The folder is created with its parents and a probe file is written and removed in it; a
    folder this check created is removed again when it fails. The reason is one phrase
    ("exists and is not a folder", "not writable (...)") for the caller to put after the
    flag or name it concerns.
    """
    if out.exists() and not out.is_dir():
        return "exists and is not a folder"
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".iauv-write-test-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()
        return f"not writable ({err.strerror or err})"
    return None


__all__ = ["folder_problem"]
