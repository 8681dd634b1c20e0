"""Water current: constant NED velocity plus a slow, seeded random variation.

The variation is an Ornstein-Uhlenbeck process per NED axis, sampled exactly
(``x_{k+1} = a x_k + s sqrt(1 - a^2) n_k``, ``a = exp(-dt / T)``, ``n_k ~ N(0, 1)``), started from
its stationary distribution. The current is uniform in space and irrotational.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iauv_toolbox.config.simulation import CurrentConfig
from iauv_toolbox.types import vector

FloatArray = NDArray[np.float64]

_BLOCK = 1024
"""Normal draws fetched from the generator at a time."""


def ou_step(
    x: ArrayLike, dt_s: float, std: ArrayLike, time_constant_s: float, noise: ArrayLike
) -> FloatArray:
    """Exact step of a zero-mean OU process with stationary std ``std`` [same unit as x]."""
    a = np.exp(-dt_s / time_constant_s)
    return a * np.asarray(x, dtype=np.float64) + np.asarray(std) * np.sqrt(1.0 - a * a) * (
        np.asarray(noise, dtype=np.float64)
    )


class WaterCurrent:
    """Current velocity in NED [m/s] as a seeded random process.

    Parameters
    ----------
    cfg : CurrentConfig
        Constant part and variation statistics.
    rng : numpy.random.Generator
        Source of the variation (seed it for reproducible runs).
    """

    def __init__(self, cfg: CurrentConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.std = np.array(cfg.variation_std_m_s, dtype=np.float64)
        self.constant_ned_m_s = np.array(cfg.constant_ned_m_s, dtype=np.float64)
        self.variation_ned_m_s = self.std * rng.standard_normal(3)
        self._dt_cache = (-1.0, 0.0, np.zeros(3))
        self._noise = np.empty((0, 3))
        self._noise_i = 0

    def set_constant(self, ned_m_s: ArrayLike) -> None:
        """Override the constant part [m/s] NED."""
        self.constant_ned_m_s = vector(ned_m_s, 3, "current ned_m_s")

    def step(self, dt_s: float) -> FloatArray:
        """Advance the variation by ``dt_s`` and return the current velocity [m/s] NED."""
        if self._dt_cache[0] != dt_s:  # ou_step with its constants kept
            a = float(np.exp(-dt_s / self.cfg.variation_time_constant_s))
            self._dt_cache = (dt_s, a, self.std * np.sqrt(1.0 - a * a))
        _, a, b = self._dt_cache
        if self._noise_i >= len(self._noise):  # draws in blocks: same stream, less overhead
            self._noise = self.rng.standard_normal((_BLOCK, 3))
            self._noise_i = 0
        n = self._noise[self._noise_i]
        self._noise_i += 1
        self.variation_ned_m_s = a * self.variation_ned_m_s + b * n
        return self.velocity_ned_m_s

    @property
    def velocity_ned_m_s(self) -> FloatArray:
        """Current velocity now [m/s] NED."""
        return self.constant_ned_m_s + self.variation_ned_m_s
