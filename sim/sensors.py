"""Navigation sensors from ground truth: AHRS, DVL, depth, GPS, USBL (REFERENCE §2).

Each sensor is a pure measurement function (truth + noise draws -> reading) and a small
stateful shell keeping its schedule, its per-run biases and its random generator. Rates,
noise, biases and dropout come from ``cfg.sensors`` (see :mod:`iauv_toolbox.config.sensors`
for the defaults and their sources).

Determinism: :class:`SensorSuite` spawns one independent generator per sensor from the
generator it is given, so the same seed gives the same readings, and enabling the USBL does not
change the other sensors' noise.

Schedule: a sensor with rate f produces at most one reading per poll, on the grid
``k / f`` (a poll at or after a due time produces the reading, stamped with the poll's truth
time). A dropped reading is simply not delivered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iauv_toolbox.config.plant import PlantConfig
from iauv_toolbox.config.root import Config
from iauv_toolbox.geometry.rotations import rpy_to_matrix, wrap_angle
from iauv_toolbox.interfaces.measurements import (
    AhrsMeasurement,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    Measurement,
    UsblMeasurement,
)
from iauv_toolbox.types import BodyTwist, vector

from .plant import dvl_misalignment, heading_bias_near_panel_rad

FloatArray = NDArray[np.float64]

_EPS_S = 1e-9


@dataclass(frozen=True)
class Truth:
    """Ground truth the sensors measure.

    ``position_ned`` [m] of the vehicle centre, ``rpy`` [rad] (body to NED, ZYX),
    ``body_twist`` relative to the ground (u, v, w [m/s], p, q, r [rad/s]; a
    :class:`~iauv_toolbox.types.BodyTwist` or a (6,) array), ``stamp_s`` [s].
    """

    position_ned: FloatArray
    rpy: FloatArray
    body_twist: BodyTwist | FloatArray
    stamp_s: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_ned", vector(self.position_ned, 3, "position_ned"))
        object.__setattr__(self, "rpy", vector(self.rpy, 3, "rpy"))
        tw = self.body_twist
        nu = tw.as_array() if isinstance(tw, BodyTwist) else vector(tw, 6, "body_twist")
        object.__setattr__(self, "body_twist", vector(nu, 6, "body_twist"))
        if not math.isfinite(self.stamp_s):
            raise ValueError(f"stamp_s must be finite, is {self.stamp_s}")

    @property
    def nu(self) -> FloatArray:
        """Body twist as a (6,) array [u v w p q r]."""
        tw = self.body_twist
        return tw if isinstance(tw, np.ndarray) else tw.as_array()


# ---------------------------------------------------------------------------------------------
# pure measurement functions


def dvl_mount_velocity(nu: ArrayLike, mount_m: ArrayLike) -> FloatArray:
    """Velocity of a point rigidly attached to the body, in the body frame [m/s].

    v_point = v + omega x r  (rigid-body kinematics; ``nu`` = [u v w p q r], ``mount_m`` = r).
    """
    n = vector(nu, 6, "nu")
    r = vector(mount_m, 3, "mount_m")
    return n[:3] + np.cross(n[3:], r)


def usbl_noise_std_m(slant_range_m: float, fraction: float, min_std_m: float) -> float:
    """Per-axis USBL noise std: a fraction of slant range, not below ``min_std_m`` [m]."""
    return max(min_std_m, fraction * slant_range_m)


def gauss_markov_step(x: float, dt_s: float, tau_s: float, std: float, w: float) -> float:
    """Exact discretisation of a first-order Gauss-Markov process with stationary ``std``.

    x_k+1 = a x_k + std sqrt(1 - a^2) w,  a = exp(-dt / tau),  w ~ N(0, 1).
    """
    a = math.exp(-dt_s / tau_s)
    return a * x + std * math.sqrt(max(0.0, 1.0 - a * a)) * w


# ---------------------------------------------------------------------------------------------
# stateful shells


class _Scheduled:
    """A fixed-rate schedule and a generator."""

    def __init__(self, rate_hz: float, rng: np.random.Generator) -> None:
        self.period_s = 1.0 / rate_hz
        self.rng = rng
        self._k = 0  # index of the next due sample on the grid k * period
        self.produced = 0
        self.dropped = 0

    def due(self, t_s: float) -> bool:
        if t_s + _EPS_S < self._k * self.period_s:
            return False
        # skip grid points missed by a coarse poll (one reading per poll at most)
        self._k = int(math.floor((t_s + _EPS_S) / self.period_s)) + 1
        return True

    def lost(self, p: float) -> bool:
        if p > 0.0 and self.rng.random() < p:
            self.dropped += 1
            return True
        self.produced += 1
        return False


class Ahrs(_Scheduled):
    """AHRS: attitude with white noise and a Gauss-Markov heading bias; rates with bias.

    With ``plant.ahrs_heading_bias_near_panel_deg`` the heading also carries the steel
    structure's disturbance, growing as the vehicle nears the target
    (:func:`sim.plant.heading_bias_near_panel_rad`).
    """

    def __init__(
        self, cfg: Config, rng: np.random.Generator, plant: PlantConfig | None = None
    ) -> None:
        c = cfg.sensors.ahrs
        super().__init__(c.rate_hz, rng)
        self.cfg = c
        self._plant = plant if plant is not None else PlantConfig()
        pp = cfg.panel.pose
        self._panel_ned = np.array([pp.north_m, pp.east_m, pp.down_m])
        self.heading_bias_rad = math.radians(c.heading_bias_std_deg) * float(rng.standard_normal())
        self.rate_bias_rad_s = math.radians(c.rate_bias_std_deg_s) * rng.standard_normal(3)
        self._last_t: float | None = None

    def measure(self, truth: Truth) -> AhrsMeasurement | None:
        c, rng = self.cfg, self.rng
        t = truth.stamp_s
        if self._last_t is not None:
            self.heading_bias_rad = gauss_markov_step(
                self.heading_bias_rad,
                t - self._last_t,
                c.heading_bias_time_constant_s,
                math.radians(c.heading_bias_std_deg),
                float(rng.standard_normal()),
            )
        self._last_t = t
        if self.lost(c.dropout_probability):
            return None
        rp_std = math.radians(c.roll_pitch_noise_std_deg)
        noise = rng.standard_normal(3) * np.array(
            [rp_std, rp_std, math.radians(c.heading_noise_std_deg)]
        )
        rpy = truth.rpy + noise + np.array([0.0, 0.0, self.heading_bias_rad])
        if self._plant.ahrs_heading_bias_near_panel_deg != 0.0:
            d = float(np.linalg.norm(truth.position_ned - self._panel_ned))
            rpy[2] += heading_bias_near_panel_rad(self._plant, d)
        rpy[2] = float(wrap_angle(rpy[2]))
        rates = (
            truth.nu[3:]
            + self.rate_bias_rad_s
            + math.radians(c.rate_noise_std_deg_s) * rng.standard_normal(3)
        )
        return AhrsMeasurement(stamp_s=t, rpy_rad=rpy, rates_rad_s=rates)


class Dvl(_Scheduled):
    """DVL: velocity of its mount point over the ground, body frame, with noise and scale error.

    Bottom lock needs the mount's altitude over the tank floor within [min, max]; without it
    the reading is delivered with ``valid=False`` (and zero velocity), as real DVLs report.
    A mounting misalignment (``plant.dvl_misalignment_rpy_deg``) rotates the measured velocity.
    """

    def __init__(
        self, cfg: Config, rng: np.random.Generator, plant: PlantConfig | None = None
    ) -> None:
        c = cfg.sensors.dvl
        super().__init__(c.rate_hz, rng)
        self.cfg = c
        self._R_mis = dvl_misalignment(plant) if plant is not None else None
        self.mount_m = np.asarray(cfg.vehicle.dvl_position_m, dtype=np.float64)
        self.floor_depth_m = float(cfg.tank.size_m[2])
        self.scale = 1.0 + c.scale_factor_std * float(rng.standard_normal())

    def measure(self, truth: Truth) -> DvlMeasurement | None:
        c, rng = self.cfg, self.rng
        if self.lost(c.dropout_probability):
            return None
        R = rpy_to_matrix(*truth.rpy)
        mount_depth = truth.position_ned[2] + (R @ self.mount_m)[2]
        altitude = self.floor_depth_m - mount_depth
        if not c.min_altitude_m <= altitude <= c.max_altitude_m:
            return DvlMeasurement(truth.stamp_s, np.zeros(3), valid=False, mount_m=self.mount_m)
        v = self.scale * dvl_mount_velocity(truth.nu, self.mount_m)  # v + omega x r
        if self._R_mis is not None:
            v = self._R_mis.T @ v  # in the DVL's own (misaligned) axes
        v = v + c.velocity_noise_std_m_s * rng.standard_normal(3)
        return DvlMeasurement(truth.stamp_s, v, valid=True, mount_m=self.mount_m)


class DepthSensor(_Scheduled):
    """Pressure sensor read as the depth of the vehicle centre, with offset and noise."""

    def __init__(self, cfg: Config, rng: np.random.Generator) -> None:
        c = cfg.sensors.depth
        super().__init__(c.rate_hz, rng)
        self.cfg = c
        self.offset_m = c.offset_std_m * float(rng.standard_normal())

    def measure(self, truth: Truth) -> DepthMeasurement | None:
        c = self.cfg
        if self.lost(c.dropout_probability):
            return None
        z = (
            truth.position_ned[2]
            + self.offset_m
            + c.noise_std_m * float(self.rng.standard_normal())
        )
        return DepthMeasurement(truth.stamp_s, z)


class Gps(_Scheduled):
    """GPS: horizontal fixes, only while the vehicle is at the surface."""

    def __init__(self, cfg: Config, rng: np.random.Generator) -> None:
        c = cfg.sensors.gps
        super().__init__(c.rate_hz, rng)
        self.cfg = c

    def measure(self, truth: Truth) -> GpsMeasurement | None:
        c = self.cfg
        if truth.position_ned[2] > c.max_depth_m:
            return None  # the antenna is under water
        if self.lost(c.dropout_probability):
            return None
        n = c.noise_std_m * self.rng.standard_normal(2)
        return GpsMeasurement(
            truth.stamp_s, truth.position_ned[0] + n[0], truth.position_ned[1] + n[1]
        )


class Usbl(_Scheduled):
    """USBL: 3-D fixes with noise growing with slant range, delivered ``latency_s`` late."""

    def __init__(self, cfg: Config, rng: np.random.Generator) -> None:
        c = cfg.sensors.usbl
        super().__init__(c.rate_hz, rng)
        self.cfg = c
        self.transceiver = np.asarray(c.transceiver_ned_m, dtype=np.float64)
        self._pending: list[tuple[float, UsblMeasurement]] = []

    def measure(self, truth: Truth) -> UsblMeasurement | None:
        c = self.cfg
        if self.lost(c.dropout_probability):
            return None
        slant = float(np.linalg.norm(truth.position_ned - self.transceiver))
        std = usbl_noise_std_m(slant, c.noise_fraction_of_range, c.min_noise_std_m)
        p = truth.position_ned + std * self.rng.standard_normal(3)
        return UsblMeasurement(truth.stamp_s, p)

    def queue(self, m: UsblMeasurement) -> None:
        self._pending.append((m.stamp_s + self.cfg.latency_s, m))

    def ready(self, t_s: float) -> list[UsblMeasurement]:
        out = [m for due, m in self._pending if due <= t_s + _EPS_S]
        self._pending = [(due, m) for due, m in self._pending if due > t_s + _EPS_S]
        return out


class SensorSuite:
    """All navigation sensors of the vehicle.

    Parameters
    ----------
    cfg : Config
        ``cfg.sensors`` (rates, noise, bias, dropout), ``cfg.vehicle.dvl_position_m``,
        ``cfg.tank.size_m`` (floor depth for DVL bottom lock).
    rng : numpy.random.Generator
        Parent generator; one child per sensor is spawned from it.
    plant : PlantConfig, optional
        The plant's sensor deviations (DVL misalignment, compass disturbance near the panel);
        None = none.
    """

    def __init__(
        self, cfg: Config, rng: np.random.Generator, plant: PlantConfig | None = None
    ) -> None:
        self.cfg = cfg
        self.plant = plant
        self.reset(rng)

    def reset(self, rng: np.random.Generator) -> None:
        """Re-seed every sensor, redraw per-run biases and restart the schedules."""
        r_ahrs, r_dvl, r_depth, r_gps, r_usbl = rng.spawn(5)
        self.ahrs = Ahrs(self.cfg, r_ahrs, self.plant)
        self.dvl = Dvl(self.cfg, r_dvl, self.plant)
        self.depth = DepthSensor(self.cfg, r_depth)
        self.gps = Gps(self.cfg, r_gps)
        self.usbl = Usbl(self.cfg, r_usbl) if self.cfg.sensors.usbl.enabled else None

    def poll(self, t_s: float, truth: Truth) -> list[Measurement]:
        """Readings due at ``t_s`` (AHRS, DVL, depth, GPS, then USBL), from ``truth``.

        ``truth.stamp_s`` should equal ``t_s``; readings are stamped with ``truth.stamp_s``
        except USBL fixes, which keep their ping time and arrive ``latency_s`` later.
        """
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, is {t_s}")
        out: list[Measurement] = []
        for s in (self.ahrs, self.dvl, self.depth, self.gps):
            if s.due(t_s):
                m = s.measure(truth)
                if m is not None:
                    out.append(m)
        if self.usbl is not None:
            if self.usbl.due(t_s):
                u = self.usbl.measure(truth)
                if u is not None:
                    self.usbl.queue(u)
            out.extend(self.usbl.ready(t_s))
        return out

    def counts(self) -> dict[str, tuple[int, int]]:
        """(produced, dropped) readings per sensor since the last reset."""
        sensors = {"ahrs": self.ahrs, "dvl": self.dvl, "depth": self.depth, "gps": self.gps}
        if self.usbl is not None:
            sensors["usbl"] = self.usbl
        return {k: (s.produced, s.dropped) for k, s in sensors.items()}


__all__ = [
    "Ahrs",
    "DepthSensor",
    "Dvl",
    "Gps",
    "SensorSuite",
    "Truth",
    "Usbl",
    "dvl_mount_velocity",
    "gauss_markov_step",
    "usbl_noise_std_m",
]
