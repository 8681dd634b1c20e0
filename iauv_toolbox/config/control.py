"""Control configuration (paper §5): back end choice, PID cascade, MPC, guidance, allocation."""

from __future__ import annotations

from typing import Literal

from .base import StrictModel
from .mpc import MpcConfig


class ControlConfig(StrictModel):
    """Controllers."""

    backend: Literal["pid", "mpc"] = "pid"
    """Controller back end: the paper's PID cascade or the CasADi MPC."""
    mpc: MpcConfig = MpcConfig()
    """The MPC back end."""
