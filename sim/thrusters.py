"""The vehicle's thrusters: setpoint -> force curve, saturation and first-order lag.

The steady-state curve and its saturation are those of
:class:`iauv_toolbox.control.thruster_model.ThrusterModel` (shared with the allocator, so the
controller's model of its thrusters is the simulator's). The produced force follows the
commanded one with a first-order lag ``f' = (f_cmd - f) / tau`` per thruster; the simulator
realises the lag with MuJoCo's ``filterexact`` actuator dynamics, i.e. the exact
discretisation :func:`lag_step`, integrated every physics step, and applies each force at
the thruster's site along its direction (so the body wrench follows from the geometry).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iauv_toolbox.config.vehicle import VehicleConfig
from iauv_toolbox.control.thruster_model import ThrusterModel

FloatArray = NDArray[np.float64]


def lag_step(
    force_n: ArrayLike, commanded_n: ArrayLike, dt_s: float, tau_s: ArrayLike
) -> FloatArray:
    """One exact step of the first-order lag: ``f + (1 - exp(-dt / tau)) (f_cmd - f)`` [N]."""
    f = np.asarray(force_n, dtype=np.float64)
    return f + (1.0 - np.exp(-dt_s / np.asarray(tau_s, dtype=np.float64))) * (
        np.asarray(commanded_n, dtype=np.float64) - f
    )


def allocation_matrix(vehicle: VehicleConfig) -> FloatArray:
    """Thruster configuration matrix B (6, n): body wrench = B @ forces.

    Column i is ``[d_i, r_i x d_i]`` for thruster position ``r_i`` and direction ``d_i``
    (body frame, about the CG = body origin).
    """
    cols = []
    for t in vehicle.thrusters:
        d = np.array(t.direction, dtype=np.float64)
        r = np.array(t.position_m, dtype=np.float64)
        cols.append(np.concatenate([d, np.cross(r, d)]))
    return np.column_stack(cols)


class ThrusterBank:
    """Setpoints in, commanded forces out; validates commands.

    Parameters
    ----------
    vehicle : VehicleConfig
        Thruster geometry, limits and time constants.
    gains : array (n,), optional
        Produced / modelled force of each real thruster (``sim.plant.thrusters.gain``: gain
        errors, a weak or failed thruster); None = exactly the model's curve [-].
    """

    def __init__(self, vehicle: VehicleConfig, gains: ArrayLike | None = None) -> None:
        self.model = ThrusterModel(vehicle)
        self.n = self.model.n
        self.names = tuple(t.name for t in vehicle.thrusters)
        self.time_constant_s = self.model.time_constant_s.copy()
        self.B = allocation_matrix(vehicle)
        self.gains: FloatArray | None = None
        if gains is not None:
            g = np.asarray(gains, dtype=np.float64)
            if g.shape != (self.n,) or not np.all((g >= 0.0) & (g <= 2.0)):
                raise ValueError(f"thruster gains must be ({self.n},) in [0, 2], are {g.tolist()}")
            self.gains = g
        self.setpoints = np.zeros(self.n)
        self.rejected = 0
        """Number of commands refused (wrong length, non-finite, out of range)."""

    def check_setpoints(self, setpoints: ArrayLike) -> FloatArray:
        """``setpoints`` as a (n,) array in [-1, 1]; ValueError naming the problem otherwise."""
        s = np.asarray(setpoints, dtype=np.float64)
        if s.shape != (self.n,):
            raise ValueError(f"thruster setpoints must have shape ({self.n},), have {s.shape}")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"thruster setpoints must be finite, are {s.tolist()}")
        if np.any(np.abs(s) > 1.0 + 1e-9):
            raise ValueError(f"thruster setpoints must lie in [-1, 1], are {s.tolist()}")
        return np.clip(s, -1.0, 1.0)

    def set(self, setpoints: ArrayLike) -> FloatArray:
        """Hold new setpoints; returns the commanded (steady-state, saturated) forces [N].

        Bad input raises ValueError, is counted in :attr:`rejected`, and leaves the previous
        setpoints in force.
        """
        try:
            s = self.check_setpoints(setpoints)
        except ValueError:
            self.rejected += 1
            raise
        self.setpoints = s
        return self.commanded_forces()

    def commanded_forces(self) -> FloatArray:
        """Steady-state forces of the held setpoints [N] (curve + saturation, times the real
        thrusters' gains)."""
        f = self.model.clip_forces(self.model.force(self.setpoints))
        return f if self.gains is None else f * self.gains

    def reset(self) -> None:
        """Idle: all setpoints zero."""
        self.setpoints = np.zeros(self.n)
