"""Thruster model: normalised setpoint <-> force, shared by the simulator and the allocator.

Propeller thrust grows with ``n * abs(n)`` of the propeller speed and setpoints command speed,
so with exponent ``k`` (2 by default) and dead band ``s0``::

    force(s) =  F_fwd * ((|s| - s0) / (1 - s0))**k     for s > s0
    force(s) = -F_rev * ((|s| - s0) / (1 - s0))**k     for s < -s0
    force(s) =  0                                       otherwise

``setpoint`` is its exact inverse on [-F_rev, F_fwd] and saturates outside.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config.vehicle import VehicleConfig

FloatArray = NDArray[np.float64]


class ThrusterModel:
    """Vectorised setpoint <-> force map for all thrusters of a vehicle configuration."""

    def __init__(self, vehicle: VehicleConfig) -> None:
        self.max_forward_n = np.array([t.max_forward_n for t in vehicle.thrusters])
        self.max_reverse_n = np.array([t.max_reverse_n for t in vehicle.thrusters])
        self.time_constant_s = np.array([t.time_constant_s for t in vehicle.thrusters])
        self.exponent = vehicle.thruster_model.exponent
        self.deadband = vehicle.thruster_model.deadband
        self.n = len(vehicle.thrusters)
        self._limits = list(
            zip(self.max_forward_n.tolist(), self.max_reverse_n.tolist(), strict=True)
        )

    def _check(self, a: ArrayLike, name: str) -> FloatArray:
        v = np.asarray(a, dtype=np.float64)
        if v.shape != (self.n,):
            raise ValueError(f"{name} must have shape ({self.n},), has {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite, is {v.tolist()}")
        return v

    def force(self, setpoints: ArrayLike) -> FloatArray:
        """Steady-state force [N] of each thruster for setpoints in [-1, 1] (clipped)."""
        s = np.clip(self._check(setpoints, "setpoints"), -1.0, 1.0)
        mag = (
            np.clip((np.abs(s) - self.deadband) / (1.0 - self.deadband), 0.0, 1.0) ** self.exponent
        )
        return np.where(s >= 0.0, self.max_forward_n * mag, -self.max_reverse_n * mag)

    def setpoint(self, forces_n: ArrayLike) -> FloatArray:
        """Setpoints in [-1, 1] that produce ``forces_n`` (saturating at the limits)."""
        return self.setpoint_of_forces(self._check(forces_n, "forces_n"))

    def setpoint_of_forces(self, f: FloatArray) -> FloatArray:
        """:meth:`setpoint` for a checked finite (n,) float64 array (the allocator's forces)."""
        frac = np.where(f >= 0.0, f / self.max_forward_n, -f / self.max_reverse_n)
        frac = np.minimum(np.maximum(frac, 0.0), 1.0)  # clip to [0, 1]
        mag = np.where(
            frac > 0.0, self.deadband + (1.0 - self.deadband) * frac ** (1.0 / self.exponent), 0.0
        )
        return np.where(f >= 0.0, mag, -mag)

    def setpoint_list(self, forces_n: Sequence[float]) -> list[float]:
        """:meth:`setpoint_of_forces` on checked finite Python floats, as a list (the same
        arithmetic per thruster; a fractional power may differ from numpy's in the last bit)."""
        db = self.deadband
        span = 1.0 - db
        root = 1.0 / self.exponent
        out = []
        for f, (f_fwd, f_rev) in zip(forces_n, self._limits, strict=True):
            frac = f / f_fwd if f >= 0.0 else -f / f_rev
            frac = 0.0 if frac < 0.0 else 1.0 if frac > 1.0 else frac  # clip to [0, 1]
            if frac > 0.0:
                # numpy evaluates ``** 0.5`` as sqrt: so does this, to the bit
                mag = db + span * (math.sqrt(frac) if root == 0.5 else frac**root)
            else:
                mag = 0.0
            out.append(mag if f >= 0.0 else -mag)
        return out

    def clip_forces(self, forces_n: ArrayLike) -> FloatArray:
        """Forces limited to what each thruster can produce [N]."""
        f = self._check(forces_n, "forces_n")
        return np.clip(f, -self.max_reverse_n, self.max_forward_n)
