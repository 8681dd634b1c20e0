"""Choose the controller back end from the configuration (``control.backend``).

The command line's ``--controller pid|mpc`` is passed through as the configuration override
``{"control": {"backend": ...}}`` (see :func:`backend_override`), so the mission and the
runtime loop only ever see a :class:`~iauv_toolbox.interfaces.controller.Controller`.
"""

from __future__ import annotations

from typing import Any

from ..config.root import Config
from ..interfaces.controller import Controller
from .allocation import Allocator

BACKENDS = ("pid", "mpc")


def make_allocator(cfg: Config) -> Allocator:
    """The thruster allocator of the configured vehicle."""
    return Allocator(cfg.vehicle, cfg.control.allocation)


def make_controller(cfg: Config, allocator: Allocator | None = None) -> Controller:
    """The controller back end named by ``cfg.control.backend``.

    Parameters
    ----------
    cfg : Config
    allocator : Allocator, optional
        Shared allocator (its max wrench bounds the PID output); built from ``cfg`` if omitted.

    Raises
    ------
    ValueError
        Unknown back end.
    """
    backend = cfg.control.backend
    if backend == "pid":
        from .cascade import PidCascadeController

        return PidCascadeController(cfg, allocator=allocator)
    if backend == "mpc":
        from .mpc import MpcController  # lazy: CasADi is heavy and the MPC optional

        return MpcController(cfg, allocator=allocator)
    raise ValueError(f"control.backend: unknown back end {backend!r}; known: {list(BACKENDS)}")


def backend_override(backend: str | None) -> dict[str, Any]:
    """Configuration override for a ``--controller`` command-line value (empty for None)."""
    if backend is None:
        return {}
    if backend not in BACKENDS:
        raise ValueError(f"--controller: unknown back end {backend!r}; known: {list(BACKENDS)}")
    return {"control": {"backend": backend}}
