"""Multi-axis PID (paper eq. 16) with derivative on the measurement and back-calculation anti-windup.

The math is a pure function, :func:`pid_update`, over a :class:`PidState`; :class:`Pid` is the
thin stateful shell with the three calls of the Girona control software: ``reset()``,
``compute(time_s, setpoint, feedback)`` and ``set_parameters(...)``. All axes are computed
at once (1-D arrays, one element per axis), so a 4-DoF loop is one call.

Per axis, with ``e = setpoint - feedback`` (wrapped to [-pi, pi) on angular axes)::

    P = kp * e
    D = -kp * td * d(feedback)/dt                 # derivative on the measurement
    v = P + I + D + feedforward
    u = clip(v, out_min, out_max)
    I <- clip(I + dt * (kp / ti * e + (u - v) / tt), -integral_limit, integral_limit)

The last line is the integral of eq. 16 with back-calculation anti-windup (tracking time
``tt``, by default ``ti``). The integral term ``I`` is kept in output units. A time step longer
than ``max_dt_s`` or going backwards resets the integral and the derivative memory (a stalled
loop must not act on stale state).

Cost: the gains that do not change between calls (``kp / ti``, ``1 / tt``, ``-kp td``, the
bounds) are derived once per :class:`PidParameters` (:attr:`PidParameters.derived`). The pure
:func:`pid_update` is the numpy reference; :class:`Pid` does the same operations per axis in
Python floats (:meth:`Pid.update`), which for a handful of axes is several times faster than
some twenty numpy calls, and builds its ``state`` / ``terms`` arrays only when they are read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_TWO_PI = 2.0 * math.pi


def _wrap_axes(a: FloatArray, axes: tuple[int, ...]) -> None:
    """Wrap ``a[axes]`` to [-pi, pi) in place (the arithmetic of ``wrap_angle``, per element)."""
    for k in axes:
        a[k] = (float(a[k]) + math.pi) % _TWO_PI - math.pi


def _vec(values: ArrayLike, n: int, name: str) -> FloatArray:
    a = np.array(values, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), has {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, is {a.tolist()}")
    return a


@dataclass(frozen=True)
class PidParameters:
    """Gains and limits of an ``n``-axis PID (arrays of shape (n,)).

    Attributes
    ----------
    kp : (n,) proportional gain [output unit / error unit]
    ti_s : (n,) integral time [s]; 0 disables the integral
    td_s : (n,) derivative time [s]
    integral_limit : (n,) bound on abs(integral term) [output unit]
    tracking_time_s : (n,) anti-windup tracking time [s]; 0 = use ``ti_s``
    out_min, out_max : (n,) output bounds [output unit] (may be +-inf)
    wrap : (n,) bool, the axis is an angle (error and measurement differences wrapped)
    derivative_filter_s : first-order filter time constant on finite-differenced rates [s]
    max_dt_s : a longer (or negative) time step resets the state [s]
    """

    kp: FloatArray
    ti_s: FloatArray
    td_s: FloatArray
    integral_limit: FloatArray
    tracking_time_s: FloatArray
    out_min: FloatArray
    out_max: FloatArray
    wrap: BoolArray
    derivative_filter_s: float = 0.0
    max_dt_s: float = 0.2

    @property
    def n(self) -> int:
        """Number of axes."""
        return int(self.kp.shape[0])

    @cached_property
    def derived(self) -> _Derived:
        """Per-axis constants of :func:`pid_update` (computed once; the parameters are frozen)."""
        has_i = self.ti_s > 0.0
        tt = np.where(self.tracking_time_s > 0.0, self.tracking_time_s, self.ti_s)
        return _Derived(
            neg_kd=-self.kp * self.td_s,
            has_i=has_i,
            ki=np.where(has_i, self.kp / np.where(has_i, self.ti_s, 1.0), 0.0),
            kt=np.where(has_i, 1.0 / np.where(tt > 0.0, tt, 1.0), 0.0),
            neg_integral_limit=-self.integral_limit,
            wrap_axes=tuple(int(k) for k in np.flatnonzero(self.wrap)),
            ones=np.ones(self.n, dtype=bool),
        )

    @staticmethod
    def create(
        kp: ArrayLike,
        ti_s: ArrayLike = 0.0,
        td_s: ArrayLike = 0.0,
        integral_limit: ArrayLike = 0.0,
        tracking_time_s: ArrayLike = 0.0,
        out_min: ArrayLike = -np.inf,
        out_max: ArrayLike = np.inf,
        wrap: ArrayLike = False,
        derivative_filter_s: float = 0.0,
        max_dt_s: float = 0.2,
    ) -> PidParameters:
        """Validated parameters; scalars are broadcast to the number of axes of ``kp``."""
        kp_a = np.atleast_1d(np.asarray(kp, dtype=np.float64))
        if kp_a.ndim != 1:
            raise ValueError(f"kp must be 1-D, has shape {kp_a.shape}")
        n = kp_a.shape[0]
        kp_a = _vec(kp_a, n, "kp")
        p = PidParameters(
            kp=kp_a,
            ti_s=_vec(ti_s, n, "ti_s"),
            td_s=_vec(td_s, n, "td_s"),
            integral_limit=_vec(integral_limit, n, "integral_limit"),
            tracking_time_s=_vec(tracking_time_s, n, "tracking_time_s"),
            out_min=_bounds(out_min, n, "out_min"),
            out_max=_bounds(out_max, n, "out_max"),
            wrap=np.broadcast_to(np.asarray(wrap, dtype=bool), (n,)).copy(),
            derivative_filter_s=float(derivative_filter_s),
            max_dt_s=float(max_dt_s),
        )
        for name in ("kp", "ti_s", "td_s", "integral_limit", "tracking_time_s"):
            if np.any(getattr(p, name) < 0):
                raise ValueError(f"{name} must be >= 0, is {getattr(p, name).tolist()}")
        if np.any(p.out_min > p.out_max):
            raise ValueError(
                f"out_min must not exceed out_max: {p.out_min.tolist()} > {p.out_max.tolist()}"
            )
        if p.derivative_filter_s < 0 or not p.max_dt_s > 0:
            raise ValueError("derivative_filter_s must be >= 0 and max_dt_s > 0")
        return p


@dataclass(frozen=True)
class _Derived:
    """Constants derived from :class:`PidParameters` (see :attr:`PidParameters.derived`)."""

    neg_kd: FloatArray
    """-kp * td (derivative gain on the measured rate)."""
    has_i: BoolArray
    ki: FloatArray
    """kp / ti where the integral is on, else 0."""
    kt: FloatArray
    """1 / tt (back-calculation) where the integral is on, else 0."""
    neg_integral_limit: FloatArray
    wrap_axes: tuple[int, ...]
    ones: BoolArray
    """Read-only use: copied into ``PidState.has_last``."""


def _bounds(values: ArrayLike, n: int, name: str) -> FloatArray:
    a = np.array(values, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,) or np.any(np.isnan(a)):
        raise ValueError(f"{name} must have shape ({n},) and no NaN, is {a.tolist()}")
    return a


@dataclass(frozen=True)
class PidState:
    """Memory of a PID between calls (arrays of shape (n,))."""

    integral: FloatArray
    """Integral term [output unit]."""
    last_feedback: FloatArray
    """Measurement at the last call (for finite-differenced rates)."""
    rate: FloatArray
    """Filtered measurement rate [feedback unit / s]."""
    has_last: BoolArray
    """Axes with a valid ``last_feedback``."""
    last_time_s: float | None = None
    """Time of the last call [s]; None after a reset."""

    @staticmethod
    def zero(n: int) -> PidState:
        """A freshly reset state."""
        return PidState(
            integral=np.zeros(n),
            last_feedback=np.zeros(n),
            rate=np.zeros(n),
            has_last=np.zeros(n, dtype=bool),
        )


@dataclass(frozen=True)
class PidTerms:
    """The intermediates of one PID evaluation, for inspection and logging."""

    dt_s: float
    error: FloatArray = field(repr=False)
    p: FloatArray = field(repr=False)
    i: FloatArray = field(repr=False)
    d: FloatArray = field(repr=False)
    feedforward: FloatArray = field(repr=False)
    unsaturated: FloatArray = field(repr=False)
    output: FloatArray = field(repr=False)
    saturated: BoolArray = field(repr=False)
    reset: bool = False
    """The state was reset before this evaluation (first call or a time-step jump)."""


def pid_update(
    params: PidParameters,
    state: PidState,
    time_s: float,
    setpoint: FloatArray,
    feedback: FloatArray,
    feedback_rate: FloatArray | None = None,
    feedforward: FloatArray | None = None,
) -> tuple[FloatArray, PidState, PidTerms]:
    """One PID evaluation (eq. 16), pure: returns (output, new state, terms).

    Parameters
    ----------
    params : PidParameters
    state : PidState
        Memory from the previous call (``PidState.zero(n)`` to start).
    time_s : float
        Time of this evaluation [s] (from the measurement stamp, never the wall clock).
    setpoint, feedback : (n,) arrays
        Desired and measured value per axis.
    feedback_rate : (n,) array, optional
        Measured rate of ``feedback`` [unit/s] for the derivative term; when omitted it is
        finite-differenced from successive ``feedback`` values and low-pass filtered.
    feedforward : (n,) array, optional
        Added before saturation, so anti-windup accounts for it [output unit].
    """
    n = params.n
    c = params.derived
    ff = np.zeros(n) if feedforward is None else feedforward
    reset = state.last_time_s is None
    dt = 0.0 if state.last_time_s is None else time_s - state.last_time_s
    if dt < 0.0 or dt > params.max_dt_s:
        state, dt, reset = PidState.zero(n), 0.0, True

    err = setpoint - feedback
    _wrap_axes(err, c.wrap_axes)  # e wrapped to [-pi, pi) on angular axes

    if feedback_rate is not None:
        rate = feedback_rate
    elif dt > 0.0:
        diff = feedback - state.last_feedback
        _wrap_axes(diff, c.wrap_axes)
        raw = np.where(state.has_last, diff / dt, 0.0)
        alpha = dt / (params.derivative_filter_s + dt)
        rate = np.where(state.has_last, state.rate + alpha * (raw - state.rate), 0.0)
    else:
        rate = state.rate

    p = params.kp * err
    d = c.neg_kd * rate  # derivative on the measurement: -kp td d(feedback)/dt
    i = state.integral
    v = p + i + d + ff
    u = np.minimum(np.maximum(v, params.out_min), params.out_max)  # clip (np.clip is slower)

    if dt > 0.0:
        # integral of eq. (16) with back-calculation: dI/dt = kp/ti e + (u - v)/tt
        i_new = i + dt * (c.ki * err + c.kt * (u - v))
        i_new = np.minimum(np.maximum(i_new, c.neg_integral_limit), params.integral_limit)
        i_new = np.where(c.has_i, i_new, 0.0)
    else:
        i_new = i

    new_state = PidState(
        integral=i_new,
        last_feedback=feedback.copy(),
        rate=rate.copy(),
        has_last=c.ones.copy(),
        last_time_s=float(time_s),
    )
    terms = PidTerms(
        dt_s=dt,
        error=err,
        p=p,
        i=i,
        d=d,
        feedforward=ff,
        unsaturated=v,
        output=u,
        saturated=v != u,
        reset=reset,
    )
    return u, new_state, terms


AxisConstants = tuple[float, float, float, float, float, float, float, float, bool, bool]
"""Per axis: kp, -kp td, ki, kt, out_min, out_max, -integral_limit, integral_limit, has_i, wrap."""


def axis_constants(params: PidParameters) -> tuple[AxisConstants, ...]:
    """:attr:`PidParameters.derived` as one tuple of Python numbers per axis (for :class:`Pid`)."""
    c = params.derived
    return tuple(
        zip(
            params.kp.tolist(),
            c.neg_kd.tolist(),
            c.ki.tolist(),
            c.kt.tolist(),
            params.out_min.tolist(),
            params.out_max.tolist(),
            c.neg_integral_limit.tolist(),
            params.integral_limit.tolist(),
            c.has_i.tolist(),
            params.wrap.tolist(),
            strict=True,
        )
    )


class Pid:
    """Stateful ``n``-axis PID: ``reset()``, ``compute(time_s, setpoint, feedback)``, ``set_parameters(...)``.

    Parameters
    ----------
    params : PidParameters
        Gains and limits; ``Pid(PidParameters.create(kp=[...], ...))``.

    Attributes
    ----------
    state : PidState
        Memory between calls (may be replaced, e.g. for a bumpless transfer).
    terms : PidTerms or None
        Intermediates of the last ``compute`` (P, I, D, feed-forward, saturation).
    dt_resets : int
        How many times a time-step jump (or time going backwards) reset the state.

    Notes
    -----
    The arithmetic is :func:`pid_update`'s, operation for operation, written per axis in Python
    floats (:meth:`update`): for a handful of axes each numpy call (~0.5-1 us) costs more than
    the float operation it does. ``state`` and ``terms`` are built as arrays only when read.
    A test checks this shell against :func:`pid_update` to 1e-12.
    """

    def __init__(self, params: PidParameters) -> None:
        self.params = params
        self.dt_resets = 0
        # the state as Python numbers (PidState's fields), its PidState once built
        self._integral: Sequence[float] = ()
        self._last_feedback: Sequence[float] = ()
        self._rate: Sequence[float] = ()
        self._has_last: Sequence[bool] = ()
        self._last_time_s: float | None = None
        self._state: PidState | None = None
        self._pristine = True
        self._zero()
        # the last evaluation: (dt, per axis (e, P, D, feed-forward, v, u), I, reset), its terms
        self._terms_raw: tuple[float, list[tuple[float, ...]], Sequence[float], bool] | None = None
        self._terms: PidTerms | None = None

    # ------------------------------------------------------------------ attributes
    @property
    def params(self) -> PidParameters:
        """Gains and limits (see :meth:`set_parameters`)."""
        return self._params

    @params.setter
    def params(self, params: PidParameters) -> None:
        self._params = params
        self._axes = axis_constants(params)
        self._n = params.n
        self._wrap = params.wrap.tolist()
        self._filter_s = params.derivative_filter_s
        self._max_dt_s = params.max_dt_s
        self._zeros = (0.0,) * self._n
        self._ones = (True,) * self._n

    @property
    def n(self) -> int:
        """Number of axes."""
        return self._n

    @property
    def state(self) -> PidState:
        """The memory between calls as a :class:`PidState` (built on first read after a change)."""
        s = self._state
        if s is None:
            block = np.array((self._integral, self._last_feedback, self._rate), dtype=np.float64)
            block.flags.writeable = False  # a copy: change the state by assigning a new one
            s = self._state = PidState(
                integral=block[0],
                last_feedback=block[1],
                rate=block[2],
                has_last=np.array(self._has_last, dtype=bool),
                last_time_s=self._last_time_s,
            )
        return s

    @state.setter
    def state(self, s: PidState) -> None:
        n = self._n
        for name in ("integral", "last_feedback", "rate", "has_last"):
            shape = np.shape(getattr(s, name))
            if shape != (n,):
                raise ValueError(f"state.{name} must have shape ({n},), has {shape}")
        self._integral = np.asarray(s.integral, dtype=np.float64).tolist()
        self._last_feedback = np.asarray(s.last_feedback, dtype=np.float64).tolist()
        self._rate = np.asarray(s.rate, dtype=np.float64).tolist()
        self._has_last = np.asarray(s.has_last, dtype=bool).tolist()
        self._last_time_s = None if s.last_time_s is None else float(s.last_time_s)
        self._state = s
        self._pristine = False

    @property
    def terms(self) -> PidTerms | None:
        """Intermediates of the last evaluation (built on first read), None before the first."""
        t = self._terms
        if t is None and self._terms_raw is not None:
            dt, rows, integral, reset = self._terms_raw
            # one (6, n) block per evaluation: rows e, P, D, feed-forward, v, u
            e, p, d, ff, v, u = np.array(rows, dtype=np.float64).T.copy()
            t = self._terms = PidTerms(
                dt_s=dt,
                error=e,
                p=p,
                i=np.array(integral),
                d=d,
                feedforward=ff,
                unsaturated=v,
                output=u,
                saturated=v != u,
                reset=reset,
            )
        return t

    def last_error(self) -> list[float]:
        """``terms.error`` of the last evaluation as a list (without building ``terms``)."""
        if self._terms_raw is None:
            raise RuntimeError("last_error: no evaluation yet")
        return [row[0] for row in self._terms_raw[1]]

    # ------------------------------------------------------------------ the three calls
    def _zero(self) -> None:
        n = self._n
        self._integral = self._last_feedback = self._rate = self._zeros
        self._has_last = (False,) * n
        self._last_time_s = None
        self._state = None
        self._pristine = True  # nothing since the last full reset

    def reset(self, axes: ArrayLike | None = None) -> None:
        """Forget integral and derivative memory, of all axes or of the boolean mask ``axes``."""
        if axes is None:
            if not self._pristine:  # (a reset of a reset PID changes nothing)
                self._zero()
            return
        m = np.asarray(axes, dtype=bool)
        if m.shape != (self.n,):
            raise ValueError(f"axes mask must have shape ({self.n},), has {m.shape}")
        self.reset_axes(m.tolist())

    def reset_axes(self, mask: Sequence[bool]) -> None:
        """:meth:`reset` of the axes where the checked length-``n`` ``mask`` is true."""
        self._integral = [0.0 if m else x for m, x in zip(mask, self._integral, strict=True)]
        self._rate = [0.0 if m else x for m, x in zip(mask, self._rate, strict=True)]
        self._has_last = [h and not m for m, h in zip(mask, self._has_last, strict=True)]
        self._state = None
        self._pristine = False

    def integral_list(self) -> list[float]:
        """``state.integral`` as a list of Python floats (without building ``state``)."""
        return list(self._integral)

    def set_integral_axes(self, mask: Sequence[bool], values: Sequence[float]) -> None:
        """Set the integral of the axes where the length-``n`` ``mask`` is true to ``values``
        (one per axis; the others' are kept): an integral held at a value, e.g. frozen."""
        self._integral = [
            float(v) if m else x for m, v, x in zip(mask, values, self._integral, strict=True)
        ]
        self._state = None
        self._pristine = False

    def set_parameters(self, **changes: ArrayLike | float) -> None:
        """Change gains or limits in place (same names as :meth:`PidParameters.create`); the
        state is kept, the integral is re-clamped to the new limit."""
        p = self.params
        current = {
            "kp": p.kp,
            "ti_s": p.ti_s,
            "td_s": p.td_s,
            "integral_limit": p.integral_limit,
            "tracking_time_s": p.tracking_time_s,
            "out_min": p.out_min,
            "out_max": p.out_max,
            "wrap": p.wrap,
            "derivative_filter_s": p.derivative_filter_s,
            "max_dt_s": p.max_dt_s,
        }
        unknown = sorted(set(changes) - set(current))
        if unknown:
            raise TypeError(f"unknown PID parameter(s) {unknown}; known: {sorted(current)}")
        current.update(changes)
        kp = np.broadcast_to(np.asarray(current.pop("kp"), dtype=np.float64), (self.n,))
        new = PidParameters.create(kp, **current)  # type: ignore[arg-type]
        self.params = new
        self.state = replace(
            self.state,
            integral=np.clip(self.state.integral, -new.integral_limit, new.integral_limit),
        )

    def compute(
        self,
        time_s: float,
        setpoint: ArrayLike,
        feedback: ArrayLike,
        feedback_rate: ArrayLike | None = None,
        feedforward: ArrayLike | None = None,
    ) -> FloatArray:
        """Output (n,) for ``setpoint`` and ``feedback`` at ``time_s`` (see :func:`pid_update`).

        Raises
        ------
        ValueError
            Wrong shape or non-finite input (the state is left unchanged).
        """
        n = self.n
        if not np.isfinite(time_s):
            raise ValueError(f"time_s must be finite, is {time_s}")
        sp = _vec(setpoint, n, "setpoint")
        fb = _vec(feedback, n, "feedback")
        fr = None if feedback_rate is None else _vec(feedback_rate, n, "feedback_rate")
        ff = None if feedforward is None else _vec(feedforward, n, "feedforward")
        return self.compute_checked(time_s, sp, fb, fr, ff)

    def compute_checked(
        self,
        time_s: float,
        setpoint: FloatArray,
        feedback: FloatArray,
        feedback_rate: FloatArray | None = None,
        feedforward: FloatArray | None = None,
    ) -> FloatArray:
        """:meth:`compute` for inputs the caller has already checked: finite (n,) float64
        arrays. No conversion or check is repeated."""
        return np.array(
            self.update(
                float(time_s),
                setpoint.tolist(),
                feedback.tolist(),
                None if feedback_rate is None else feedback_rate.tolist(),
                None if feedforward is None else feedforward.tolist(),
            )
        )

    def update(
        self,
        time_s: float,
        setpoint: Sequence[float],
        feedback: Sequence[float],
        feedback_rate: Sequence[float] | None = None,
        feedforward: Sequence[float] | None = None,
    ) -> list[float]:
        """:meth:`compute_checked` on checked finite Python floats (length-``n`` sequences the
        caller does not modify afterwards): the output as a list.

        The same operations, in the same order, as :func:`pid_update`.
        """
        last_t = self._last_time_s
        reset = last_t is None
        dt = 0.0 if last_t is None else time_s - last_t
        if dt < 0.0 or dt > self._max_dt_s:  # a stalled or restarted clock: start clean
            self.dt_resets += 1
            self._zero()
            dt, reset = 0.0, True
        if feedback_rate is not None:
            rate: Sequence[float] = feedback_rate
        elif dt > 0.0:
            # finite difference of the measurement (wrapped on angles), low-pass filtered
            alpha = dt / (self._filter_s + dt)
            rate = [
                (r + alpha * (_wrapped(f - f0, w) / dt - r)) if h else 0.0
                for f, f0, r, h, w in zip(
                    feedback,
                    self._last_feedback,
                    self._rate,
                    self._has_last,
                    self._wrap,
                    strict=True,
                )
            ]
        else:
            rate = self._rate
        integral = self._integral
        ff = self._zeros if feedforward is None else feedforward
        rows: list[tuple[float, ...]] = []
        out: list[float] = []
        new_integral: list[float] = []
        for (kp, neg_kd, ki, kt, lo, hi, neg_ilim, ilim, has_i, wrap), s, f, r, i, w in zip(
            self._axes, setpoint, feedback, rate, integral, ff, strict=True
        ):
            e = s - f
            if wrap:  # e wrapped to [-pi, pi) on angular axes
                e = (e + math.pi) % _TWO_PI - math.pi
            p = kp * e
            d = neg_kd * r  # derivative on the measurement: -kp td d(feedback)/dt
            v = p + i + d + w
            u = lo if v < lo else v  # clip to [out_min, out_max]
            if u > hi:
                u = hi
            if dt > 0.0:
                # integral of eq. (16) with back-calculation: dI/dt = kp/ti e + (u - v)/tt
                j = i + dt * (ki * e + kt * (u - v))
                j = neg_ilim if j < neg_ilim else j
                if j > ilim:
                    j = ilim
                if not has_i:
                    j = 0.0
            else:
                j = i
            rows.append((e, p, d, w, v, u))
            out.append(u)
            new_integral.append(j)
        self._integral = new_integral
        self._last_feedback = feedback
        self._rate = rate
        self._has_last = self._ones
        self._last_time_s = time_s
        self._state = None
        self._pristine = False
        self._terms = None
        self._terms_raw = (dt, rows, integral, reset)
        return out


def _wrapped(x: float, wrap: bool) -> float:
    """``x`` wrapped to [-pi, pi) if ``wrap`` (an angle difference), else ``x``."""
    return (x + math.pi) % _TWO_PI - math.pi if wrap else x
