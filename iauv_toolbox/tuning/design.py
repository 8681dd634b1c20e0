"""Design the velocity PI + feed-forward and the pose P of one axis from an identified model.

Plant (linearised at rest, the least damped operating point)::

    G(s) = e^{-s T} / ((tau_a s + 1) (M s + d_lin)),   T = T_d + h/2 + T_latency

with the identified delay ``T_d``, half a control period ``h/2`` for the zero-order hold and a
stated latency allowance ``T_latency`` (compute time on the companion computer, the EKF's
velocity lag), the delay as a Pade approximant.

Feed-forward: the identified damping, ``tau_ff = sign(v') (d_lin |v'| + d_quad v'^2)``; its slope
at rest ``d_lin`` enters the inner closed loop as in :mod:`iauv_toolbox.control.tuning`.

Velocity PI by loop shaping to a crossover ``w_v``::

    C_v(s) = kp (1 + 1 / (ti s)),  ti = n_i / w_v,   kp = 1 / |G(j w_v) (1 + 1/(j w_v ti))|

(the integral's zero a factor ``n_i`` below crossover). Pose P at ``w_p = w_v / n_p``::

    T_v = (C_v + d_lin) G / (1 + C_v G),   L_p = kp_p T_v / s,   kp_p = 1 / |T_v(j w_p) / (j w_p)|

Each loop is checked for phase margin >= 60 deg, gain margin >= 6 dB and stable closed-loop
poles; while it fails, its crossover is lowered by ``backoff`` (then the pose loop is re-done
on the new inner loop). Step info of both closed loops comes from ``control.step_info``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

from ..config.control import PidGains
from ..control.tuning import Margins, cascade_loops, margins, pid_tf
from .identification import AxisModel


class DesignError(ValueError):
    """No crossover down to the minimum bandwidth meets the margins."""


@dataclass(frozen=True)
class DesignSpec:
    """What a design must meet, and its knobs."""

    velocity_bandwidth_rad_s: float = 2.0
    """Requested velocity-loop crossover w_v [rad/s] (lowered until the margins hold)."""
    pose_factor: float = 3.0
    """Pose-loop crossover = velocity-loop crossover / this factor [-]."""
    integral_factor: float = 5.0
    """n_i: the PI's zero sits this factor below the crossover (ti = n_i / w_v) [-]."""
    latency_s: float = 0.1
    """Latency allowance on top of the identified delay and the zero-order hold [s]
    (the default gains were checked for 60-100 ms of compute latency)."""
    min_phase_margin_deg: float = 60.0
    """Required phase margin of both loops [deg]."""
    min_gain_margin_db: float = 6.0
    """Required gain margin of both loops [dB]."""
    backoff: float = 0.9
    """Factor on the crossover after each failed check [-]."""
    min_bandwidth_rad_s: float = 0.02
    """Give up below this crossover [rad/s]."""

    def __post_init__(self) -> None:
        for name in ("velocity_bandwidth_rad_s", "pose_factor", "integral_factor"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DesignSpec.{name} must be > 0, is {getattr(self, name)}")
        if not 0 < self.backoff < 1:
            raise ValueError(f"DesignSpec.backoff must lie in (0, 1), is {self.backoff}")
        if self.latency_s < 0:
            raise ValueError(f"DesignSpec.latency_s must be >= 0, is {self.latency_s}")


@dataclass(frozen=True)
class LoopReport:
    """One designed loop: crossover, margins and closed-loop step info."""

    requested_bandwidth_rad_s: float
    bandwidth_rad_s: float
    """Crossover the design settled on [rad/s]."""
    margins: Margins
    gain_margin_db: float
    step_info: dict[str, float]
    """``control.step_info`` of the closed loop (RiseTime, SettlingTime [s], Overshoot [%], ...)."""
    backoffs: int
    """How many times the crossover was lowered."""


@dataclass(frozen=True)
class AxisDesign:
    """Gains of one axis and how they were found."""

    axis: str
    model: AxisModel
    spec: DesignSpec
    control_period_s: float
    design_delay_s: float
    """T used in the design [s]: identified delay + half a period + latency allowance."""
    velocity_gains: PidGains
    """kp [N s/m or N m s/rad], ti_s [s] (integral_limit left to the base configuration: 0 here)."""
    pose_gains: PidGains
    """kp [1/s]."""
    feedforward: tuple[float, float, float]
    """(a, b, c) of ``sign(v)(a + b|v| + c v^2)``: (0, d_lin, d_quad)."""
    velocity: LoopReport
    pose: LoopReport
    loops: Any = field(repr=False, default=None)
    """The :class:`~iauv_toolbox.control.tuning.AxisLoops` of the design."""

    def meets(self) -> bool:
        """Both loops meet the spec's phase and gain margins."""
        return all(
            r.margins.phase_margin_deg >= self.spec.min_phase_margin_deg
            and r.gain_margin_db >= self.spec.min_gain_margin_db
            for r in (self.velocity, self.pose)
        )


def _db(gm: float) -> float:
    return math.inf if not math.isfinite(gm) or gm <= 0 else 20.0 * math.log10(gm)


def _eval(sys: Any, w: float) -> complex:
    return complex(np.asarray(ct.evalfr(sys, 1j * w)).squeeze())


def _stable(open_loop: Any) -> bool:
    return bool(np.all(np.real(ct.poles(ct.feedback(open_loop, 1))) < 0))


def _ok(open_loop: Any, spec: DesignSpec) -> tuple[bool, Margins]:
    m = margins(open_loop)
    good = (
        _stable(open_loop)
        and m.phase_margin_deg >= spec.min_phase_margin_deg
        and _db(m.gain_margin) >= spec.min_gain_margin_db
    )
    return good, m


def _step_info(sys: Any, w: float) -> dict[str, float]:
    t = np.linspace(0.0, max(40.0 / w, 5.0), 4000)
    info = ct.step_info(sys, T=t)
    return {k: float(v) for k, v in info.items()}


def velocity_pi(G: Any, w: float, integral_factor: float) -> PidGains:
    """PI with crossover ``w`` on ``G``: ti = n_i / w, kp = 1 / |G(jw)(1 + 1/(jw ti))|."""
    ti = integral_factor / w
    kp = 1.0 / abs(_eval(G, w) * (1.0 + 1.0 / (1j * w * ti)))
    return PidGains(kp=kp, ti_s=ti)


def pose_p(Tv: Any, w: float) -> PidGains:
    """P with crossover ``w`` on ``T_v / s``: kp = 1 / |T_v(jw) / (jw)|."""
    return PidGains(kp=1.0 / abs(_eval(Tv, w) / (1j * w)))


def design_axis(model: AxisModel, spec: DesignSpec, control_period_s: float) -> AxisDesign:
    """Velocity PI, feed-forward and pose P of ``model.axis`` (module docstring).

    Parameters
    ----------
    model : AxisModel
        From :func:`~iauv_toolbox.tuning.identification.identify_axis`.
    spec : DesignSpec
        Bandwidth, factors, latency allowance and the margins to meet.
    control_period_s : float
        ``1 / control.rate_hz`` [s].

    Raises
    ------
    DesignError
        No crossover above ``spec.min_bandwidth_rad_s`` meets the margins.
    """
    T = model.delay_s + 0.5 * control_period_s + spec.latency_s
    G = model.plant(0.0, extra_delay_s=T - model.delay_s)
    dff = model.linear_damping(0.0)
    w_v, nb_v = spec.velocity_bandwidth_rad_s, 0
    while True:
        if w_v < spec.min_bandwidth_rad_s:
            raise DesignError(
                f"{model.axis}: no velocity-loop crossover down to {spec.min_bandwidth_rad_s} "
                f"rad/s meets PM >= {spec.min_phase_margin_deg} deg, GM >= "
                f"{spec.min_gain_margin_db} dB with a {T * 1e3:.0f} ms delay"
            )
        gv = velocity_pi(G, w_v, spec.integral_factor)
        Cv = pid_tf(gv)
        ok_v, m_v = _ok(Cv * G, spec)
        if ok_v:
            break
        w_v *= spec.backoff
        nb_v += 1
    loops0 = cascade_loops(model.axis, G, Cv, ct.tf([1.0], [1.0]), dff)
    Tv = loops0.velocity_closed_loop
    w_p0 = w_v / spec.pose_factor
    w_p, nb_p = w_p0, 0
    while True:
        if w_p < spec.min_bandwidth_rad_s / spec.pose_factor:
            raise DesignError(
                f"{model.axis}: no pose-loop crossover meets the margins on the designed "
                f"velocity loop (crossover {w_v:.3g} rad/s)"
            )
        gp = pose_p(Tv, w_p)
        ok_p, m_p = _ok(gp.kp * Tv * ct.tf([1.0], [1.0, 0.0]), spec)
        if ok_p:
            break
        w_p *= spec.backoff
        nb_p += 1
    loops = cascade_loops(model.axis, G, Cv, pid_tf(gp), dff)
    return AxisDesign(
        axis=model.axis,
        model=model,
        spec=spec,
        control_period_s=control_period_s,
        design_delay_s=T,
        velocity_gains=gv,
        pose_gains=gp,
        feedforward=(0.0, model.d_lin, model.d_quad),
        velocity=LoopReport(
            spec.velocity_bandwidth_rad_s,
            w_v,
            m_v,
            _db(m_v.gain_margin),
            _step_info(loops.velocity_closed_loop, w_v),
            nb_v,
        ),
        pose=LoopReport(
            w_p0, w_p, m_p, _db(m_p.gain_margin), _step_info(loops.position_step, w_p), nb_p
        ),
        loops=loops,
    )


def design_table(designs: dict[str, AxisDesign]) -> str:
    """A fixed-width text table of the designs (what ``iauv tune`` prints)."""
    head = (
        f"{'axis':6} {'loop':8} {'w_req':>7} {'w_c':>7} {'PM':>6} {'GM':>6} {'kp':>9} "
        f"{'ti_s':>6} {'rise':>6} {'OS':>6} {'settle':>7}"
    )
    units = (
        f"{'':6} {'':8} {'rad/s':>7} {'rad/s':>7} {'deg':>6} {'dB':>6} {'':>9} "
        f"{'s':>6} {'s':>6} {'%':>6} {'s':>7}"
    )
    lines = [head, units]
    for axis, d in designs.items():
        for name, rep, g in (
            ("velocity", d.velocity, d.velocity_gains),
            ("pose", d.pose, d.pose_gains),
        ):
            si = rep.step_info
            lines.append(
                f"{axis:6} {name:8} {rep.requested_bandwidth_rad_s:7.3f} "
                f"{rep.bandwidth_rad_s:7.3f} {rep.margins.phase_margin_deg:6.1f} "
                f"{rep.gain_margin_db:6.1f} {g.kp:9.3f} {g.ti_s:6.2f} {si['RiseTime']:6.2f} "
                f"{si['Overshoot']:6.1f} {si['SettlingTime']:7.2f}"
            )
    return "\n".join(lines)
