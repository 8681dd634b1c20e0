"""Compensation of a known actuation delay: the state the command will act on.

A command computed at ``t`` from the state estimate of ``t`` reaches the thrusters at
``t + L`` (``control.latency_compensation_s``: the companion's compute time between a tick's
measurements and its command, plus the link). Until then the commands already given act, and
a loop closed on the state of ``t`` sees every disturbance ``L`` late: with a 100 ms delay
the cascade limit-cycles at a waypoint on a plant with 30 % less damping than its model, and
the MPC's disturbance observer reads its own late commands as a disturbance (hard profile).

The controllers are therefore given the state predicted to ``t + L`` (a Smith predictor),
integrated through the on-board model with the commands in flight, per controlled axis
``i`` (surge, sway, heave, yaw rate)::

    (m_i + a_i) dnu_i/dt = tau_i + w_i - (d_i + q_i |nu_i|) nu_i
    dtau_i/dt = (tau_cmd,i(t' - L) - tau_i) / T
    d(n, e)/dt = R(psi) (u, v),  d(down)/dt = w,  dpsi/dt = r

(explicit Euler on the velocity, the trapezoid rule on the pose, in steps of at most
``max_step_s``; ``tau`` the acting wrench, lagged by the thrusters' time constant ``T``).
``w`` is the load the model does not know (a current, a jet, the model's own error),
estimated each tick from what the model missed since the last one::

    w <- w + (1 - exp(-dt / T_w)) (m + a) (nu_meas - nu_pred) / dt

with ``T_w`` = ``control.latency_load_time_constant_s``. Without it the wrench that holds a
20 N lateral load reads as an unopposed 20 N, and the prediction moves a vehicle that stays
put (the MPC then held 7 mm off its waypoint). Roll and pitch, and the stamp, are kept. Pure
functions below; :class:`LatencyPredictor` keeps the commands in flight and the load.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import replace

from ..config import Config
from ..types import BodyTwist, NedPose, VehicleState

_AXES = (0, 1, 2, 5)  # surge, sway, heave, yaw of the 6-DoF vectors


def predict_axes(
    nu: Sequence[float],
    tau: Sequence[float],
    segments: Sequence[tuple[float, Sequence[float]]],
    inertia: Sequence[float],
    d_lin: Sequence[float],
    d_quad: Sequence[float],
    time_constant_s: float,
    yaw_rad: float,
    load: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    max_step_s: float = 0.01,
) -> tuple[list[float], list[float], list[float]]:
    """Integrate the 4-axis model over ``segments`` [(duration [s], commanded wrench (4,))].

    ``nu`` = (u, v, w, r), ``tau`` = the acting wrench (X, Y, Z, N) at the start, ``load``
    the unmodelled load ``w`` [N, N, N, N m]. Returns (displacement (north, east, down, yaw)
    [m, rad], nu at the end, tau at the end).
    """
    u = list(nu)
    f = list(tau)
    disp = [0.0, 0.0, 0.0, 0.0]
    psi = yaw_rad
    for duration, cmd in segments:
        n = max(1, math.ceil(duration / max_step_s - 1e-9))
        h = duration / n
        a = 1.0 - math.exp(-h / time_constant_s) if time_constant_s > 0.0 else 1.0
        for _ in range(n):
            u_old = u.copy()
            for i in range(4):
                damp = (d_lin[i] + d_quad[i] * abs(u[i])) * u[i]
                acc = (f[i] + load[i] - damp) / inertia[i]
                u[i] += h * acc
                f[i] += a * (cmd[i] - f[i])
            # the step's mean velocity (trapezoid: exact under a constant acceleration), in
            # the NED frame of the step's mean heading
            um = [0.5 * (x + y) for x, y in zip(u_old, u, strict=True)]
            c, s = math.cos(psi + 0.5 * h * um[3]), math.sin(psi + 0.5 * h * um[3])
            disp[0] += h * (c * um[0] - s * um[1])
            disp[1] += h * (s * um[0] + c * um[1])
            disp[2] += h * um[2]
            disp[3] += h * um[3]
            psi += h * um[3]
    return disp, u, f


class LatencyPredictor:
    """The commands in flight and the state they will have made by the time a command acts.

    Parameters
    ----------
    cfg : Config
        ``cfg.control.latency_compensation_s`` (the delay ``L``; 0 = off: :meth:`predict`
        returns the state as given) and ``cfg.vehicle`` (mass, added mass, inertia, damping,
        thruster time constants: the on-board model).
    """

    def __init__(self, cfg: Config) -> None:
        v = cfg.vehicle
        self.delay_s = float(cfg.control.latency_compensation_s)
        rb = (v.mass_kg, v.mass_kg, v.mass_kg, 0.0, 0.0, v.inertia_kg_m2[2])
        self._inertia = [rb[i] + v.added_mass[i] for i in _AXES]
        self._d_lin = [v.damping_linear[i] for i in _AXES]
        self._d_quad = [v.damping_quadratic[i] for i in _AXES]
        tcs = [t.time_constant_s for t in v.thrusters]
        self._tc = sum(tcs) / len(tcs) if tcs else 0.0
        self._load_tc = float(cfg.control.latency_load_time_constant_s)
        self.reset()

    def reset(self) -> None:
        """Forget the commands in flight and the load (a new run, or after a gap)."""
        self._cmds: deque[tuple[float, list[float]]] = deque()
        self._tau = [0.0, 0.0, 0.0, 0.0]  # acting wrench at _tau_stamp (first-order lag)
        self._tau_stamp: float | None = None
        self._nu: list[float] | None = None  # velocity measured at _tau_stamp
        self.load = [0.0, 0.0, 0.0, 0.0]
        """The estimated unmodelled load w (X, Y, Z [N], N [N m])."""

    @property
    def enabled(self) -> bool:
        """Whether a delay is compensated."""
        return self.delay_s > 0.0

    def _acting(self, t: float) -> list[float]:
        """The command acting at ``t``: the last one given at or before ``t - L``."""
        cmd = [0.0, 0.0, 0.0, 0.0]
        for s, c in self._cmds:
            if s + self.delay_s <= t + 1e-9:
                cmd = c
            else:
                break
        return cmd

    def _segments(self, t0: float, t1: float) -> list[tuple[float, list[float]]]:
        """[(duration, acting command)] covering [t0, t1]."""
        edges = [s + self.delay_s for s, _ in self._cmds if t0 < s + self.delay_s < t1]
        out = []
        a = t0
        for b in [*edges, t1]:
            if b - a > 1e-12:
                out.append((b - a, self._acting(a)))
            a = b
        return out

    def _advance(self, t: float, yaw_rad: float, nu: list[float], estimate: bool) -> None:
        """Bring the acting wrench (through the lag) and, if ``estimate``, the load estimate to
        ``t``, dropping the commands that no longer act."""
        t0, nu0 = self._tau_stamp, self._nu
        if t0 is not None and nu0 is not None and t > t0:
            dt = t - t0
            _, nu_pred, self._tau = predict_axes(
                nu0, self._tau, self._segments(t0, t), self._inertia, self._d_lin,
                self._d_quad, self._tc, yaw_rad, self.load,
            )  # fmt: skip
            if estimate:
                g = 1.0 - math.exp(-dt / self._load_tc)
                self.load = [
                    w + g * m * (a - b) / dt
                    for w, m, a, b in zip(self.load, self._inertia, nu, nu_pred, strict=True)
                ]
        self._tau_stamp, self._nu = t, nu
        # keep the command acting at t and every later one
        while len(self._cmds) > 1 and self._cmds[1][0] + self.delay_s <= t + 1e-9:
            self._cmds.popleft()

    def predict(self, state: VehicleState, load: Sequence[float] | None = None) -> VehicleState:
        """``state`` advanced by ``L`` under the commands in flight (the state itself if off).

        ``load``: the unmodelled load (X, Y, Z [N], N [N m]) from the caller's own estimate
        (the MPC's disturbance observer), used in place of this predictor's; two estimates of
        one load, each feeding the other's measurements, fought in the MPC's push (hard
        profile: jams, then a hull collision, on 3 of 28 trials).
        """
        if not self.enabled:
            return state
        p, tw = state.pose, state.twist
        t = float(state.stamp_s)
        if self._tau_stamp is not None and not 0.0 <= t - self._tau_stamp <= 1.0:
            self.reset()  # time went back or a gap: nothing known in flight
        nu = [tw.u_m_s, tw.v_m_s, tw.w_m_s, tw.r_rad_s]
        if load is not None:
            self.load = [float(x) for x in load]
        self._advance(t, p.yaw_rad, nu, estimate=load is None)
        disp, nu_end, _ = predict_axes(
            nu, self._tau, self._segments(t, t + self.delay_s), self._inertia,
            self._d_lin, self._d_quad, self._tc, p.yaw_rad, self.load,
        )  # fmt: skip
        pose = NedPose(
            p.north_m + disp[0],
            p.east_m + disp[1],
            p.down_m + disp[2],
            p.roll_rad,
            p.pitch_rad,
            math.remainder(p.yaw_rad + disp[3], math.tau),
        )
        twist = BodyTwist(nu_end[0], nu_end[1], nu_end[2], tw.p_rad_s, tw.q_rad_s, nu_end[3])
        return replace(state, pose=pose, twist=twist)

    def record(self, stamp_s: float, wrench: Sequence[float]) -> None:
        """The command (X, Y, Z, N) given at ``stamp_s`` (it acts from ``stamp_s + L``)."""
        if not self.enabled:
            return
        if self._cmds and stamp_s < self._cmds[-1][0]:
            self.reset()
        self._cmds.append((float(stamp_s), [float(x) for x in wrench]))
