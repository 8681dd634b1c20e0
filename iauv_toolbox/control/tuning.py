"""Linearised per-axis models of the PID cascade, for tuning with python-control.

Per controlled axis (surge, sway, heave, yaw) the plant from commanded force to velocity,
linearised at a velocity ``v0``, is::

    G(s) = exp(-s T_d) / ((tau_t s + 1) (M s + d))
    M = rigid-body mass + added mass (inertia + added inertia for yaw)
    d = d_lin + 2 d_quad abs(v0)                      (slope of (d_lin + d_quad |v|) v)
    tau_t = thruster lag, T_d = half a control period (zero-order hold), Pade-approximated

The cascade around it: velocity PI(D) ``C_v``, the feed-forward's slope ``D_ff`` (its
linearisation at ``v0``) on the desired velocity, pose PID ``C_p``, and an integrator from
velocity to position. Disturbance force ``w`` enters at the plant input::

    velocity loop:  L_v = C_v G                          (margins of the inner loop)
    inner closed:   T_v = (C_v + D_ff) G / (1 + C_v G)   (v / v')
    pose loop:      L_p = C_p T_v / s                    (margins of the outer loop)
    step:           x / x' = L_p / (1 + L_p)
    disturbance:    x / w = G / (s (1 + C_v G) + C_p (C_v + D_ff) G)

The models ignore saturation (velocity limits, max wrench) and the cross-coupling between
axes; the MuJoCo closed-loop tests check the real thing.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from ..config.control import PidGains
from ..config.root import Config
from .feedforward import feedforward_coefficients

AXES = ("surge", "sway", "heave", "yaw")


def _axis_index(axis: str) -> int:
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, is {axis!r}")
    return AXES.index(axis)


def axis_inertia(cfg: Config, axis: str) -> float:
    """Mass [kg] (inertia [kg m^2] for yaw) including added mass."""
    i = _axis_index(axis)
    v = cfg.vehicle
    if i < 3:
        return v.mass_kg + v.added_mass[i]
    return v.inertia_kg_m2[2] + v.added_mass[5]


def axis_damping(cfg: Config, axis: str, v0: float = 0.0) -> float:
    """Linearised damping d_lin + 2 d_quad abs(v0) [N s/m or N m s/rad]."""
    i = _axis_index(axis)
    j = (0, 1, 2, 5)[i]
    v = cfg.vehicle
    return v.damping_linear[j] + 2.0 * v.damping_quadratic[j] * abs(v0)


def thruster_lag_s(cfg: Config) -> float:
    """The largest configured thruster time constant [s]."""
    return max(t.time_constant_s for t in cfg.vehicle.thrusters)


def control_delay_s(cfg: Config) -> float:
    """Effective delay of the sampled loop: half a control period (zero-order hold) [s]."""
    return 0.5 / cfg.control.rate_hz


def _pade(delay_s: float) -> ct.TransferFunction:
    num, den = ct.pade(delay_s, 2)
    return ct.tf(num, den)


def axis_plant(cfg: Config, axis: str, v0: float = 0.0) -> ct.TransferFunction:
    """G(s): commanded force [N] (moment [N m]) -> velocity [m/s] ([rad/s]), at velocity v0."""
    M, d = axis_inertia(cfg, axis), axis_damping(cfg, axis, v0)
    lag = ct.tf([1.0], [thruster_lag_s(cfg), 1.0])
    return ct.tf([1.0], [M, d]) * lag * _pade(control_delay_s(cfg))


def pid_tf(g: PidGains, derivative_filter_s: float = 0.0) -> ct.TransferFunction:
    """kp (1 + 1/(ti s) + td s / (tf s + 1)) of eq. (16) (integral omitted when ti = 0)."""
    s = ct.tf("s")
    c = ct.tf([g.kp], [1.0])
    if g.ti_s > 0:
        c = c + g.kp / (g.ti_s * s)
    if g.td_s > 0:
        c = c + g.kp * g.td_s * s / (derivative_filter_s * s + 1.0)
    return ct.minreal(c, verbose=False) if g.ti_s > 0 or g.td_s > 0 else c


def _gains(cfg: Config, loop: str, axis: str) -> PidGains:
    lp = cfg.control.pose if loop == "pose" else cfg.control.velocity
    return getattr(lp.gains, axis)  # type: ignore[no-any-return]


def feedforward_slope(cfg: Config, axis: str, v0: float = 0.0) -> float:
    """d Model(v)/dv at v0 (B + 2 C abs(v0)) [N s/m or N m s/rad]."""
    ff = cfg.control.feedforward
    if not ff.enabled:
        return 0.0
    a_b_c = feedforward_coefficients(cfg.vehicle, ff)[_axis_index(axis)]
    return float(a_b_c[1] + 2.0 * a_b_c[2] * abs(v0))


@dataclass(frozen=True)
class AxisLoops:
    """The linearised loops of one axis (python-control transfer functions)."""

    axis: str
    plant: ct.TransferFunction
    velocity_controller: ct.TransferFunction
    pose_controller: ct.TransferFunction
    velocity_open_loop: ct.TransferFunction
    velocity_closed_loop: ct.TransferFunction
    pose_open_loop: ct.TransferFunction
    position_step: ct.TransferFunction
    disturbance_to_position: ct.TransferFunction


def axis_loops(cfg: Config, axis: str, v0: float = 0.0) -> AxisLoops:
    """All loops of ``axis`` with the configured gains, linearised at ``v0``."""
    G = axis_plant(cfg, axis, v0)
    Cv = pid_tf(_gains(cfg, "velocity", axis), cfg.control.velocity.derivative_filter_s)
    Cp = pid_tf(_gains(cfg, "pose", axis), cfg.control.pose.derivative_filter_s)
    return cascade_loops(axis, G, Cv, Cp, feedforward_slope(cfg, axis, v0))


def cascade_loops(
    axis: str,
    G: ct.TransferFunction,
    Cv: ct.TransferFunction,
    Cp: ct.TransferFunction,
    dff: float,
) -> AxisLoops:
    """The loops of the module docstring for any plant ``G``, velocity controller ``Cv``, pose
    controller ``Cp`` and feed-forward slope ``dff`` (e.g. an identified plant,
    :mod:`iauv_toolbox.tuning.design`)."""
    s = ct.tf("s")
    Lv = Cv * G
    Tv = (Cv + dff) * G / (1 + Lv)
    Lp = Cp * Tv / s
    return AxisLoops(
        axis=axis,
        plant=G,
        velocity_controller=Cv,
        pose_controller=Cp,
        velocity_open_loop=Lv,
        velocity_closed_loop=ct.minreal(Tv, verbose=False),
        pose_open_loop=Lp,
        position_step=ct.minreal(ct.feedback(Lp, 1), verbose=False),
        disturbance_to_position=ct.minreal(G / (s * (1 + Lv) + Cp * (Cv + dff) * G), verbose=False),
    )


@dataclass(frozen=True)
class Margins:
    """Gain margin [-], phase margin [deg] and their crossover frequencies [rad/s]."""

    gain_margin: float
    phase_margin_deg: float
    phase_crossover_rad_s: float
    gain_crossover_rad_s: float


def margins(open_loop: ct.TransferFunction) -> Margins:
    """Stability margins of an open loop (python-control ``margin``)."""
    gm, pm, wpc, wgc = ct.margin(open_loop)
    return Margins(float(gm), float(pm), float(wpc), float(wgc))


def step_metrics_from_samples(
    t: np.ndarray, y: np.ndarray, amplitude: float, band: float
) -> dict[str, float]:
    """Overshoot [%] and settling time [s] into ``band`` (absolute) of sampled step response ``y``."""
    outside = np.nonzero(np.abs(y - amplitude) > band)[0]
    if outside.size == 0:
        settle = float(t[0])
    elif outside[-1] + 1 >= t.size:
        settle = float("inf")
    else:
        settle = float(t[outside[-1] + 1])
    return {
        "overshoot_pct": float(max(0.0, (np.max(y) - amplitude) / amplitude * 100.0)),
        "settling_time_s": settle,
    }


def step_metrics(
    sys: ct.TransferFunction, amplitude: float, t_end_s: float, band: float
) -> dict[str, float]:
    """Overshoot [%] and settling time [s] into ``band`` (absolute) of a step of ``amplitude``."""
    t = np.linspace(0.0, t_end_s, 4001)
    y = np.asarray(ct.step_response(sys * amplitude, T=t).outputs).ravel()
    return step_metrics_from_samples(t, y, amplitude, band)


def peak_disturbance_error(
    sys: ct.TransferFunction, force: float, t_end_s: float
) -> dict[str, float]:
    """Peak and final position error [m] after a step disturbance ``force`` [N]."""
    t = np.linspace(0.0, t_end_s, 4001)
    y = np.asarray(ct.step_response(sys * force, T=t).outputs).ravel()
    return {"peak_m": float(np.max(np.abs(y))), "final_m": float(abs(y[-1]))}
