"""MPC back-end configuration (CasADi)."""

from __future__ import annotations

from .base import StrictModel


class MpcConfig(StrictModel):
    """CasADi model-predictive controller."""
