"""Provenance of a result: which code, configuration, command, libraries and machine made it.

:func:`provenance` is what every ``report.json`` and ``campaign.json`` records under
``provenance``, so a figure can be traced to the commit and configuration that produced it and
its wall time read against the machine's load. Nothing here decides anything in a run.
"""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import json
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

#: Distributions whose versions are recorded (the ones that shape a run's numbers).
KEY_PACKAGES = ("iauv_toolbox", "numpy", "mujoco", "casadi", "opencv-python-headless", "pymavlink")


def config_sha256(cfg: Any) -> str:
    """SHA-256 of the canonical JSON dump of a validated configuration (sorted keys)."""
    dump = cfg.model_dump(mode="json") if hasattr(cfg, "model_dump") else cfg
    return hashlib.sha256(json.dumps(dump, sort_keys=True).encode()).hexdigest()


@functools.lru_cache(maxsize=1)
def git_state() -> dict[str, Any]:
    """``commit`` (``git rev-parse HEAD`` of the package's checkout, or "unknown" outside git)
    and ``dirty`` (tracked files modified; None when unknown)."""
    root = Path(__file__).resolve().parents[2]

    def git(*args: str) -> str | None:
        try:
            r = subprocess.run(
                ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=False
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return {"commit": "unknown", "dirty": None}
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def library_versions() -> dict[str, str | None]:
    """Installed versions of :data:`KEY_PACKAGES` (None when not installed)."""
    out: dict[str, str | None] = {}
    for name in KEY_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    try:
        import cv2

        out["opencv"] = str(cv2.__version__)
    except ImportError:  # pragma: no cover - OpenCV is a dependency
        out["opencv"] = None
    return out


def machine() -> dict[str, Any]:
    """Cores, load average (1, 5, 15 min; None where the OS has none), platform, Python."""
    try:
        load: list[float] | None = [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):  # pragma: no cover - Windows
        load = None
    return {
        "cores": os.cpu_count(),
        "load_average": load,
        "platform": platform.platform(),
        "machine": platform.machine(),
        "python": platform.python_version(),
    }


def provenance(cfg: Any, profile: str | None = None) -> dict[str, Any]:
    """The provenance record of a result made now with ``cfg``.

    Parameters
    ----------
    cfg : Config
        The validated configuration the result was made with (hashed, not copied).
    profile : str, optional
        The plant profile (``nominal``, ``realistic``, ``hard``), when there is one.

    Returns
    -------
    dict
        ``commit``, ``dirty``, ``config_sha256``, ``profile``, ``command_line`` (``sys.argv``),
        ``libraries``, ``machine`` and ``created_utc``.
    """
    return {
        **git_state(),
        "config_sha256": config_sha256(cfg),
        "profile": profile,
        "command_line": list(sys.argv),
        "libraries": library_versions(),
        "machine": machine(),
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


__all__ = [
    "KEY_PACKAGES",
    "config_sha256",
    "git_state",
    "library_versions",
    "machine",
    "provenance",
]
