"""Open-loop model feed-forward ``Model(nu')`` of the velocity controller (eq. 18).

The wrench that holds a constant body velocity against the damping, per controlled axis
(surge, sway, heave, yaw)::

    tau_ff = sign(v) * (A + B * abs(v) + C * v**2)

By default A = 0, B and C are the configured linear and quadratic damping, i.e. exactly the
``D(nu) nu`` the simulator integrates (REFERENCE §2: ``D(nu) = diag(d_lin + d_quad abs(nu))``),
so the velocity PID only has to correct model error, currents and disturbances. The model does
not look at the measured velocity (open loop, §5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config.control import FeedForwardConfig
from ..config.vehicle import VehicleConfig

FloatArray = NDArray[np.float64]

#: indices of surge, sway, heave, yaw in a 6-DoF body vector [X Y Z K M N] / [u v w p q r]
AXES_6DOF = np.array([0, 1, 2, 5])


def polynomial_feedforward(velocity: FloatArray, coefficients: FloatArray) -> FloatArray:
    """``sign(v) * (A + B abs(v) + C v^2)`` per axis.

    Parameters
    ----------
    velocity : (4,) desired body velocity [m/s, m/s, m/s, rad/s]
    coefficients : (4, 3) rows (A, B, C) per axis

    Returns
    -------
    (4,) wrench [N, N, N, N m]
    """
    a, b, c = coefficients[:, 0], coefficients[:, 1], coefficients[:, 2]
    s = np.abs(velocity)
    mag = np.where(s > 0.0, a + b * s + c * s * s, 0.0)
    return np.sign(velocity) * mag


def feedforward_coefficients(vehicle: VehicleConfig, ff: FeedForwardConfig) -> FloatArray:
    """(4, 3) coefficient table (A, B, C) for surge, sway, heave, yaw from the configuration."""
    if ff.source == "damping":
        lin = np.asarray(vehicle.damping_linear, dtype=np.float64)[AXES_6DOF]
        quad = np.asarray(vehicle.damping_quadratic, dtype=np.float64)[AXES_6DOF]
        table = np.column_stack([np.zeros(4), lin, quad])
    else:
        t = ff.coefficients
        table = np.array([[x.a, x.b, x.c] for x in (t.surge, t.sway, t.heave, t.yaw)])
    return ff.scale * table


def net_buoyancy_compensation(
    net_buoyancy_n: float, rotation_body_to_ned: FloatArray
) -> FloatArray:
    """(4,) body wrench [X Y Z N] cancelling a net buoyancy (buoyancy minus weight, N, >0 floats).

    The net force on the vehicle is ``-net_buoyancy_n`` along NED down; in the body frame it
    is ``R^T [0, 0, -B]``; the feed-forward is its negative.
    """
    f_body = rotation_body_to_ned[2, :] * net_buoyancy_n  # R^T [0, 0, B]
    return np.array([f_body[0], f_body[1], f_body[2], 0.0])


class FeedForward:
    """``Model(nu')`` of eq. 18 for the configured vehicle.

    Parameters
    ----------
    vehicle : VehicleConfig
        Damping (``source: damping``) and net buoyancy.
    config : FeedForwardConfig
        Source of the coefficients, scale, buoyancy compensation, on/off.
    """

    def __init__(self, vehicle: VehicleConfig, config: FeedForwardConfig) -> None:
        self.enabled = config.enabled
        self.coefficients = feedforward_coefficients(vehicle, config)
        self.net_buoyancy_n = vehicle.net_buoyancy_n if config.compensate_net_buoyancy else 0.0
        self._abc = [tuple(row) for row in self.coefficients.tolist()]  # per axis (A, B, C)

    def evaluate(
        self, desired_velocity: FloatArray, roll_rad: float = 0.0, pitch_rad: float = 0.0
    ) -> FloatArray:
        """:meth:`__call__` for a checked finite (4,) velocity, with the attitude given as roll
        and pitch [rad] (the net-buoyancy term depends on nothing else)."""
        return np.array(self.evaluate_floats(desired_velocity.tolist(), roll_rad, pitch_rad))

    def evaluate_floats(
        self, desired_velocity: Sequence[float], roll_rad: float = 0.0, pitch_rad: float = 0.0
    ) -> list[float]:
        """:meth:`evaluate` on four checked finite Python floats, as a list. Per axis, the same
        arithmetic as :func:`polynomial_feedforward` and :func:`net_buoyancy_compensation`."""
        if not self.enabled:
            return [0.0, 0.0, 0.0, 0.0]
        tau = []
        for v, (a, b, c) in zip(desired_velocity, self._abc, strict=True):
            s = abs(v)
            mag = a + b * s + c * s * s if s > 0.0 else 0.0  # eq. (18): Model(nu')
            tau.append(mag if v > 0.0 else -mag if v < 0.0 else 0.0 * mag)
        B = self.net_buoyancy_n
        if B != 0.0:
            # net_buoyancy_compensation: R^T [0, 0, B] = B * (third row of R(roll, pitch, yaw))
            sp, cp = math.sin(pitch_rad), math.cos(pitch_rad)
            sr, cr = math.sin(roll_rad), math.cos(roll_rad)
            tau[0] += -sp * B
            tau[1] += cp * sr * B
            tau[2] += cp * cr * B
            tau[3] += 0.0
        return tau

    def __call__(
        self, desired_velocity: ArrayLike, rotation_body_to_ned: FloatArray | None = None
    ) -> FloatArray:
        """(4,) feed-forward wrench [X, Y, Z, N] for the desired (4,) velocity [u, v, w, r]."""
        v = np.asarray(desired_velocity, dtype=np.float64)
        if v.shape != (4,) or not np.all(np.isfinite(v)):
            raise ValueError(f"desired velocity must be finite with shape (4,), is {v.tolist()}")
        if not self.enabled:
            return np.zeros(4)
        tau = polynomial_feedforward(v, self.coefficients)  # eq. (18): Model(nu')
        if self.net_buoyancy_n != 0.0:
            R = np.eye(3) if rotation_body_to_ned is None else rotation_body_to_ned
            tau = tau + net_buoyancy_compensation(self.net_buoyancy_n, R)
        return tau

    def steady_velocity(self, wrench: ArrayLike) -> FloatArray:
        """(4,) steady speed magnitude the model predicts for a (4,) wrench magnitude (inverse of
        the polynomial for positive arguments; inf where the model has no damping)."""
        w = np.abs(np.asarray(wrench, dtype=np.float64))
        a, b, c = self.coefficients.T
        f = np.maximum(w - a, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            quad = (-b + np.sqrt(b * b + 4.0 * c * f)) / (2.0 * c)
            lin = np.where(b > 0.0, f / b, np.inf)
        return np.where(c > 0.0, quad, lin)
