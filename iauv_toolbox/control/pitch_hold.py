"""Pitch levelling with the heave pair, shared by both back ends.

The surge, sway, heave and yaw loops leave roll and pitch to the vehicle's metacentric
stability: a centre of buoyancy ``h`` above the centre of gravity gives a restoring moment
``W h sin(theta)`` (961 N x 0.05 m = 48 N m/rad for the Girona 500). A trim error of a few
millimetres in x (a payload, a battery moved between dives) tilts the vehicle by degrees::

    theta_trim = atan(x_B / h)        2 mm -> 2.3 deg, 4 mm -> 4.6 deg

and the tilt places the probe tips apart along the docking axis: the bottom probe lies
0.65 m below the side ones, so each degree puts it 1.1 cm behind them, and a compliant push
cannot seat it (the hard profile's seed 3003). The heave thrusters sit 0.54 m before and
0.58 m behind the centre, so a differential of a few newtons cancels that moment; the
allocator already solves the M row (``control.allocation.allocated_axes``). This loop asks
it for the moment that holds the vehicle level::

    M = kp * (e + 1/ti * int(e)) - kp * td * d(theta)/dt,   e = theta_sp - theta   [N m]

with ``d(theta)/dt = q cos(phi) - r sin(phi)``, bounded by ``max_moment_nm``. The panel stands
level, so ``setpoint_deg`` is 0 and the funnels' axes are horizontal; seated, the funnels
hold the pitch and the integral keeps the moment the trim needs.
"""

from __future__ import annotations

import math

from ..config.control import PitchHoldConfig
from ..types import VehicleState
from .contact_hold import pid_from_gains


def pitch_rate(roll_rad: float, q_rad_s: float, r_rad_s: float) -> float:
    """Euler pitch rate ``q cos(phi) - r sin(phi)`` [rad/s] (Fossen's T(Theta), row 2)."""
    return q_rad_s * math.cos(roll_rad) - r_rad_s * math.sin(roll_rad)


class PitchHold:
    """Stateful shell around a one-axis :class:`~iauv_toolbox.control.pid.Pid` on pitch.

    Parameters
    ----------
    cfg : PitchHoldConfig
        Gains, bound, set-point and whether the loop is on.
    max_dt_s : float
        A longer control interval resets the loop [s].
    """

    def __init__(self, cfg: PitchHoldConfig, max_dt_s: float) -> None:
        self.enabled = cfg.enabled
        self.setpoint_rad = math.radians(cfg.setpoint_deg)
        self.pid = pid_from_gains(cfg.gains, cfg.max_moment_nm, max_dt_s)

    def reset(self) -> None:
        """Forget the integral and the derivative memory."""
        self.pid.reset()

    def moment(self, state: VehicleState) -> float:
        """Pitch moment M [N m] that levels the vehicle at ``state`` (0 when disabled)."""
        if not self.enabled:
            return 0.0
        p, t = state.pose, state.twist
        # setpoint = error, feedback = 0: the derivative acts on the measured pitch rate
        e = self.setpoint_rad - p.pitch_rad
        rate = pitch_rate(p.roll_rad, t.q_rad_s, t.r_rad_s)
        return self.pid.update(float(state.stamp_s), (e,), (0.0,), (rate,), None)[0]


__all__ = ["PitchHold", "pitch_rate"]
