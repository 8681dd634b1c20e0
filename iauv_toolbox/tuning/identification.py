"""Identify an axis' velocity dynamics from commanded force and measured velocity.

Model per axis (surge, sway, heave [N, m/s]; yaw [N m, rad/s])::

    tau_a df/dt = u(t - T_d) - f                          thruster lag (tau_a known, from the model)
    M dv/dt + (d_lin + d_quad |v|) v = f + b              mass-damper with a constant bias b

``M`` is the mass including added mass (inertia for yaw), ``d_lin`` / ``d_quad`` the linear
and quadratic damping, ``T_d`` the pure delay from a command to its force (compute latency,
sensor stamping), ``b`` a constant force (net buoyancy in heave, a current, trim).

Two steps, both least squares:

1. *Equation error* at a given delay (the starting point of step 2): the state-variable filter ``F(s) = 1/(tau_f s + 1)^2``
   applied to both sides makes the derivative available without differentiating noise::

       M (s F v) + d_lin (F v) + d_quad (F |v| v) - b (F 1) = F f_{T_d}

   linear in ``(M, d_lin, d_quad, b)`` (``scipy.optimize.lsq_linear`` with M > 0, d >= 0).
2. *Output error* from there: simulate the model on the measured input and fit the simulated
   velocity to the measured one (``scipy.optimize.least_squares``). The delay is found on
   the output-error profile: a 50 ms grid, then halving steps around its minimum; the best
   fit is returned with R^2 and NRMSE of the simulated response.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np
from scipy.optimize import least_squares, lsq_linear
from scipy.signal import bilinear, lfilter

from ..control.tuning import AXES
from ..types import FloatArray
from .data import Segment, StepTestData

#: Integration step of the model simulation [s] (also the delay resolution).
SIM_STEP_S = 0.01


@dataclass(frozen=True)
class AxisModel:
    """Identified ``M dv/dt + (d_lin + d_quad |v|) v = f(t) + b``, ``f`` = lagged, delayed ``u``."""

    axis: str
    mass: float
    """M: mass with added mass [kg] (inertia with added inertia [kg m^2] for yaw)."""
    d_lin: float
    """Linear damping [N s/m] ([N m s/rad])."""
    d_quad: float
    """Quadratic damping [N s^2/m^2] ([N m s^2/rad^2])."""
    delay_s: float
    """Pure delay from command to force [s]."""
    bias: float
    """Constant force b [N] ([N m])."""
    actuator_lag_s: float
    """Thruster time constant assumed (not fitted) [s]."""
    r2: float
    """Coefficient of determination of the simulated velocity [-]."""
    nrmse: float
    """RMS error of the simulated velocity over the measured velocity range [-]."""
    n_samples: int
    """Velocity samples used."""
    t_span_s: tuple[float, float]
    """First and last stamp of the data [s]."""
    v_range: tuple[float, float]
    """Measured velocity range [m/s] ([rad/s])."""
    u_range: tuple[float, float]
    """Commanded force range [N] ([N m])."""
    source: str = ""
    """Where the data came from."""
    info: dict[str, Any] = field(default_factory=dict)

    def linear_damping(self, v0: float = 0.0) -> float:
        """Slope of the damping at v0: ``d_lin + 2 d_quad |v0|``."""
        return self.d_lin + 2.0 * self.d_quad * abs(v0)

    def plant(self, v0: float = 0.0, extra_delay_s: float = 0.0, pade_order: int = 2) -> Any:
        """G(s) = e^{-s T} / ((tau_a s + 1)(M s + d(v0))), T = delay + extra (Pade)."""
        g = ct.tf([1.0], [self.mass, self.linear_damping(v0)])
        if self.actuator_lag_s > 0:
            g = g * ct.tf([1.0], [self.actuator_lag_s, 1.0])
        T = self.delay_s + extra_delay_s
        if T > 0:
            num, den = ct.pade(T, pade_order)
            g = g * ct.tf(num, den)
        return g

    def as_dict(self) -> dict[str, Any]:
        """The fields as plain JSON-able values."""
        return {
            "axis": self.axis,
            "mass": self.mass,
            "d_lin": self.d_lin,
            "d_quad": self.d_quad,
            "delay_s": self.delay_s,
            "bias": self.bias,
            "actuator_lag_s": self.actuator_lag_s,
            "r2": self.r2,
            "nrmse": self.nrmse,
            "n_samples": self.n_samples,
            "t_span_s": list(self.t_span_s),
            "v_range": list(self.v_range),
            "u_range": list(self.u_range),
            "source": self.source,
        }


# --------------------------------------------------------------------------- simulation


def _grid(seg: Segment, h: float) -> tuple[FloatArray, FloatArray]:
    """Uniform time grid over the segment and the held (zero-order hold) input on it."""
    t0, t1 = max(seg.u_t_s[0], seg.v_t_s[0]), min(seg.u_t_s[-1], seg.v_t_s[-1])
    n = max(int(math.floor((t1 - t0) / h)) + 1, 2)
    tg = t0 + h * np.arange(n)
    i = np.clip(np.searchsorted(seg.u_t_s, tg, side="right") - 1, 0, seg.u.size - 1)
    return tg, seg.u[i]


def _lagged_delayed(ug: FloatArray, h: float, lag_s: float, delay_steps: int) -> FloatArray:
    """f on the grid: u delayed by ``delay_steps`` then through 1/(tau_a s + 1) (exact ZOH)."""
    ud = np.concatenate([np.full(delay_steps, ug[0]), ug[: ug.size - delay_steps]])
    if lag_s <= 0:
        return ud
    a = math.exp(-h / lag_s)
    # f[k+1] = a f[k] + (1 - a) u[k], started in steady state f[0] = u[0] (the filter's state
    # in transposed direct form is then f[0] itself)
    f, _ = lfilter([0.0, 1.0 - a], [1.0, -a], ud, zi=[ud[0]])
    return np.asarray(f, dtype=np.float64)


def simulate_velocity(
    f: FloatArray, h: float, v0: float, mass: float, d_lin: float, d_quad: float, bias: float
) -> FloatArray:
    """v on the grid from the force f: semi-implicit Euler, damping taken at the new step::

    v[k+1] = (M v[k] + h (f[k] + b)) / (M + h (d_lin + d_quad |v[k]|))
    """
    out = np.empty(f.size)
    v = float(v0)
    fl = f.tolist()
    for k in range(f.size):
        out[k] = v
        v = (mass * v + h * (fl[k] + bias)) / (mass + h * (d_lin + d_quad * abs(v)))
    return out


# --------------------------------------------------------------------------- fitting


@dataclass
class _Prepared:
    tg: FloatArray
    ug: FloatArray
    v_t: FloatArray
    v: FloatArray


def _prepare(data: StepTestData, h: float) -> list[_Prepared]:
    out = []
    for seg in data.segments:
        tg, ug = _grid(seg, h)
        k = (seg.v_t_s >= tg[0]) & (seg.v_t_s <= tg[-1])
        if np.count_nonzero(k) >= 3:
            out.append(_Prepared(tg, ug, seg.v_t_s[k], seg.v[k]))
    if not out:
        raise ValueError(f"{data.axis}: no segment with overlapping commands and velocities")
    return out


def _svf(x: FloatArray, h: float, tau_f: float) -> tuple[FloatArray, FloatArray]:
    """(F x, s F x) for F(s) = 1/(tau_f s + 1)^2, discretised with the bilinear transform."""
    b, a = bilinear([1.0], [tau_f**2, 2 * tau_f, 1.0], fs=1.0 / h)
    bd, ad = bilinear([1.0, 0.0], [tau_f**2, 2 * tau_f, 1.0], fs=1.0 / h)
    # start from rest at x[0] (removes the filter's start-up transient of a nonzero x[0])
    fx = lfilter(b, a, x - x[0]) + x[0]
    dfx = lfilter(bd, ad, x - x[0])
    return np.asarray(fx), np.asarray(dfx)


def _equation_error(
    prep: list[_Prepared], h: float, lag_s: float, delay_steps: int, tau_f: float
) -> tuple[FloatArray, float]:
    rows, rhs = [], []
    for p in prep:
        vg = np.interp(p.tg, p.v_t, p.v)
        f = _lagged_delayed(p.ug, h, lag_s, delay_steps)
        fv, dfv = _svf(vg, h, tau_f)
        fq, _ = _svf(np.abs(vg) * vg, h, tau_f)
        ff, _ = _svf(f, h, tau_f)
        skip = int(3 * tau_f / h)  # filter transient
        A = np.column_stack([dfv, fv, fq, -np.ones_like(fv)])[skip:]
        rows.append(A)
        rhs.append(ff[skip:])
    A, y = np.vstack(rows), np.concatenate(rhs)
    scale = np.maximum(np.abs(A).max(axis=0), 1e-12)
    res = lsq_linear(A / scale, y, bounds=([1e-9, 0, 0, -np.inf], [np.inf] * 4))
    x = res.x / scale
    return x, float(np.sum((A @ x - y) ** 2))


def _output_error(
    prep: list[_Prepared], h: float, lag_s: float, delay_steps: int, x0: FloatArray
) -> tuple[FloatArray, FloatArray]:
    forces = [_lagged_delayed(p.ug, h, lag_s, delay_steps) for p in prep]

    def resid(x: FloatArray) -> FloatArray:
        out = []
        for p, f in zip(prep, forces, strict=True):
            vs = simulate_velocity(f, h, p.v[0], *x)
            out.append(np.interp(p.v_t, p.tg, vs) - p.v)
        return np.concatenate(out)

    lo = np.array([1e-6, 0.0, 0.0, -np.inf])
    x0 = np.clip(x0, lo + np.array([1e-6, 0, 0, 0]), np.inf)
    sol = least_squares(resid, x0, bounds=(lo, np.inf), x_scale="jac", max_nfev=200)
    return sol.x, sol.fun


def identify_axis(
    data: StepTestData,
    max_delay_s: float = 0.4,
    filter_time_constant_s: float = 0.3,
    sim_step_s: float = SIM_STEP_S,
) -> AxisModel:
    """Fit ``M dv/dt + (d_lin + d_quad |v|) v = f + b`` to one axis' data (module docstring).

    Parameters
    ----------
    data : StepTestData
        From :func:`~iauv_toolbox.tuning.step_tests.run_step_tests` or
        :func:`~iauv_toolbox.tuning.data.step_data_from_recording`.
    max_delay_s : float
        Largest pure delay searched [s].
    filter_time_constant_s : float
        ``tau_f`` of the state-variable filter of the equation-error step [s].
    sim_step_s : float
        Model integration step and delay resolution [s].

    Raises
    ------
    ValueError
        No usable data, or an input that never moves (nothing to identify).
    """
    if data.axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, is {data.axis!r}")
    h = sim_step_s
    prep = _prepare(data, h)
    u_all = np.concatenate([p.ug for p in prep])
    v_all = np.concatenate([p.v for p in prep])
    if np.ptp(u_all) <= 0 or np.ptp(v_all) <= 0:
        raise ValueError(f"{data.axis}: the input or the velocity never changes")
    lag = data.actuator_lag_s
    n_max = int(round(max_delay_s / h))
    coarse = max(1, int(round(0.05 / h)))
    fits: dict[int, tuple[float, FloatArray]] = {}

    def fit(d: int) -> float:
        if d not in fits:
            x0, _ = _equation_error(prep, h, lag, d, filter_time_constant_s)
            x, r = _output_error(prep, h, lag, d, x0)
            fits[d] = (float(np.sum(r**2)), x)
        return fits[d][0]

    # the output-error profile over the delay: a coarse grid, then halving steps around its
    # minimum (the delay trades against M, so the profile is shallow but single-welled)
    d_best = min(range(0, n_max + 1, coarse), key=fit)
    step = coarse
    while step > 1:
        step = max(1, step // 2)
        d_best = min(
            (d for d in (d_best - step, d_best, d_best + step) if 0 <= d <= n_max), key=fit
        )
    best = (fits[d_best][0], fits[d_best][1], d_best)
    assert best is not None
    sse, x, d = best
    sst = float(np.sum((v_all - v_all.mean()) ** 2))
    rmse = math.sqrt(sse / v_all.size)
    t0 = min(float(p.tg[0]) for p in prep)
    t1 = max(float(p.tg[-1]) for p in prep)
    return AxisModel(
        axis=data.axis,
        mass=float(x[0]),
        d_lin=float(x[1]),
        d_quad=float(x[2]),
        delay_s=d * h,
        bias=float(x[3]),
        actuator_lag_s=lag,
        r2=1.0 - sse / sst if sst > 0 else float("nan"),
        nrmse=rmse / float(np.ptp(v_all)),
        n_samples=int(v_all.size),
        t_span_s=(t0, t1),
        v_range=(float(v_all.min()), float(v_all.max())),
        u_range=(float(u_all.min()), float(u_all.max())),
        source=data.source,
        info=dict(data.info) | {"control_period_s": data.control_period_s},
    )
