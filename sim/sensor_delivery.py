"""Sensor delivery: readings and camera frames scheduled, held for their latency, delivered.

At every tick the simulator hands :class:`SensorDelivery` the physics state of now; the sensor
suite (:class:`sim.sensors.SensorSuite`) turns it into readings that are delivered at once (a
USBL fix keeps its earlier ping stamp), and camera frames, rendered at the camera rate, are
delivered ``vehicle.camera.latency_s`` after their stamp. :meth:`SensorDelivery.deliver` returns
what is due, in order of delivery time and then of scheduling.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from iauv_toolbox.config import Config
from iauv_toolbox.interfaces.measurements import CameraFrame, Measurement

from .sensors import SensorSuite, Truth

#: Tolerance of the comparisons of simulated times [s] (a tick grid of float sums).
_EPS_S = 1e-9


def _truth_is_plain() -> bool:
    names = {f.name for f in dataclasses.fields(Truth)}
    return names == {"position_ned", "rpy", "body_twist", "stamp_s"}


def make_truth(p: list[float], rpy: tuple[float, ...], nu: list[float], t: float) -> Truth:
    """A :class:`sim.sensors.Truth`, built without re-validation when its fields are the known
    four (the values come straight from the physics state), else through its constructor."""
    if not _TRUTH_PLAIN:
        return Truth(
            position_ned=np.array(p), rpy=np.array(rpy), body_twist=np.array(nu), stamp_s=t
        )
    tr = object.__new__(Truth)
    object.__setattr__(tr, "position_ned", np.array(p))
    object.__setattr__(tr, "rpy", np.array(rpy))
    object.__setattr__(tr, "body_twist", np.array(nu))
    object.__setattr__(tr, "stamp_s", t)
    return tr


_TRUTH_PLAIN = _truth_is_plain()


def rpy_of(R: list[float]) -> tuple[float, float, float]:
    """ZYX angles of a row-major body->NED rotation (as
    :func:`iauv_toolbox.geometry.rotations.matrix_to_rpy`) [rad]."""
    return (
        math.atan2(R[7], R[8]),
        -math.asin(max(-1.0, min(1.0, R[6]))),
        math.atan2(R[3], R[0]),
    )


class SensorDelivery:
    """The measurement queue of a run: sensor readings and camera frames until they are due.

    Parameters
    ----------
    cfg : Config
        ``vehicle.camera`` (rate, latency) and what the sensor suite reads.
    sensors : SensorSuite
        The run's seeded sensor suite.
    """

    def __init__(self, cfg: Config, sensors: SensorSuite) -> None:
        self.sensors = sensors
        self._latency_s = float(cfg.vehicle.camera.latency_s)
        self._period_s = 1.0 / cfg.vehicle.camera.rate_hz
        self._pending: list[tuple[float, int, Measurement]] = []
        self._seq = 0
        self.next_frame_s = 0.0
        """Stamp of the next camera frame due [s]."""

    def push(self, deliver_s: float, meas: Measurement) -> None:
        """Hold ``meas`` until ``deliver_s`` [s]."""
        self._pending.append((deliver_s, self._seq, meas))
        self._seq += 1

    def on_tick(self, t: float, p: list[float], R: list[float], nu: list[float]) -> None:
        """Poll the sensors with the true state at ``t`` (position NED, R body->NED row-major,
        body twist over ground); their readings are delivered at once."""
        for meas in self.sensors.poll(t, make_truth(p, rpy_of(R), nu, t)):
            self.push(t, meas)  # delivered now (a USBL fix keeps its earlier ping stamp)

    def frame_due(self, t: float) -> bool:
        """Is a camera frame due at ``t``?"""
        return t + _EPS_S >= self.next_frame_s

    def push_frame(self, t: float, frame: CameraFrame) -> None:
        """Schedule the frame rendered at ``t`` for ``t + latency`` and move the camera's
        schedule past ``t``."""
        self.push(t + self._latency_s, frame)
        while self.next_frame_s <= t + _EPS_S:
            self.next_frame_s += self._period_s

    def deliver(self, now_s: float) -> list[Measurement]:
        """The measurements due at ``now_s``, in order of delivery (taken off the queue)."""
        due = [x for x in self._pending if x[0] <= now_s + _EPS_S]
        if not due:
            return []
        self._pending = [x for x in self._pending if x[0] > now_s + _EPS_S]
        due.sort(key=lambda x: (x[0], x[1]))
        return [x[2] for x in due]


__all__ = ["SensorDelivery", "make_truth", "rpy_of"]
