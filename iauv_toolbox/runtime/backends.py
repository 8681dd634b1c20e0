"""Trial back ends, found through the ``iauv_toolbox.backends`` entry-point group.

The core never imports a back end: a package that can run trials (the MuJoCo simulator,
``sim``) registers ``run_trial(cfg, options, out_dir) -> report`` under a name in its
``pyproject.toml``, and the core looks it up by that name. Dependencies point into the core.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any, Protocol


class TrialBackend(Protocol):
    """``run_trial(cfg, options, out_dir)`` and ``TrialOptions`` of a back end."""

    TrialOptions: Any

    def run_trial(self, cfg: Any, opts: Any, out_dir: Any = None) -> dict[str, Any]: ...


def load_backend(name: str = "sim") -> TrialBackend:
    """The trial back end registered as ``name``; a clear error if none is installed."""
    eps = entry_points(group="iauv_toolbox.backends")
    for ep in eps:
        if ep.name == name:
            mod: TrialBackend = ep.load()
            return mod
    known = sorted(ep.name for ep in eps)
    raise LookupError(
        f"no trial back end named {name!r} is installed (known: {known or 'none'}); "
        "install the project (pip install -e .) so its entry points are registered"
    )
