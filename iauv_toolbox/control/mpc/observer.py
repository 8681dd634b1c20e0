"""Disturbance observer of the MPC (pure functions; :class:`.MpcController` keeps the state).

The thruster forces actually acting over a control interval are a first-order lag of the
commanded ones (:func:`lagged_mean_force`); the body-frame disturbance [X, Y, Z, N] is what
the prediction model missed over that interval, filtered (:func:`disturbance_update`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .model import MpcModelParams, step_np

FloatArray = NDArray[np.float64]


def lagged_mean_force(
    f_start: FloatArray, f_cmd: FloatArray, time_constant_s: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Mean and end value of a first-order lag driven by ``f_cmd`` over ``dt`` [s].

    ``f(t) = f_cmd + (f_start - f_cmd) exp(-t / T)``; returns (mean over [0, dt], f(dt)).
    """
    a = np.exp(-dt / time_constant_s)
    mean = f_cmd + (f_start - f_cmd) * time_constant_s / dt * (1.0 - a)
    return mean, f_cmd + (f_start - f_cmd) * a


def disturbance_update(
    d_hat: FloatArray,
    x_prev: FloatArray,
    f_applied: FloatArray,
    nu_meas: FloatArray,
    dt: float,
    params: MpcModelParams,
    time_constant_s: FloatArray,
    limit: FloatArray,
    substeps: int = 1,
    step: Callable[..., Any] | None = None,
) -> FloatArray:
    """One step of the disturbance observer (body frame [X, Y, Z, N]).

    The model predicts the body velocity after ``dt`` from ``x_prev`` with the forces
    ``f_applied`` and the estimate ``d_hat``; what it missed, ``M (nu_meas - nu_pred) / dt``, is
    added to ``d_hat`` through a first-order filter of time constant ``time_constant_s``::

        d <- clip(d + (1 - exp(-dt / T)) M (nu_meas - nu_pred) / dt, -limit, limit)

    ``step(x, f, d, dt)`` integrates the model (default: the numpy twin :func:`step_np`; the
    controller passes the compiled CasADi twin, :func:`discrete_dynamics_dt`, which is faster).
    """
    if step is None:
        x_pred = step_np(x_prev, f_applied, d_hat, params, dt, substeps)
    else:
        x_pred = np.asarray(step(x_prev, f_applied, d_hat, dt), dtype=np.float64).ravel()
    residual = nu_meas - x_pred[4:8]
    implied = params.inertia * residual / dt
    gain = 1.0 - np.exp(-dt / time_constant_s)
    return np.clip(d_hat + gain * implied, -limit, limit)
