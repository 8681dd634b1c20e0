"""The perturbation thruster of paper §7: a jet beside the panel that pushes the vehicle.

The paper mounted a Seaeye MCT 1 thruster next to its panel and redrew its setpoint every
20 s uniformly between 30 % and 70 % of its 14 kgf; the vehicle felt 3-20 N. Here:

* the thrust target is redrawn every ``redraw_period_s`` (first draw at t = 0) and the jet
  follows it with a first-order lag ``response_time_s`` (spin-up, jet development);
* the thrust ``T`` makes a round turbulent jet (Pope, *Turbulent Flows*, ch. 5): exit speed
  ``U0 = sqrt(4 T / (rho pi d^2))`` from momentum flux ``T = rho U0^2 pi d^2 / 4``; a core of
  length ``x_c = B d`` at ``U0``, then the centre-line speed ``U_c = U0 x_c / x``; radial profile
  ``U_c exp(-ln 2 (r / r_half)^2)`` with ``r_half = S max(x, x_c)`` (:func:`jet_velocity`);
* the jet speed is sampled on a grid of points spanning the vehicle's bounding box; its
  root-mean-square (so a quadratic drag sees the mean of ``u^2``, the jet's momentum over the
  vehicle) along the jet direction is added to the water velocity the vehicle's damping sees, so the force it causes comes from the same
  relative-velocity damping as everything else (and drops as the vehicle drifts with it).
  Neglected: the moment from the jet's non-uniformity over the hull, blockage by the panel,
  entrainment flow outside the jet.

Calibration (defaults, checked by ``tests/sim/test_perturbation.py``): nozzle 0.15 m, 2.5 m
to the side of the 0.7 m pre-docking point, blowing across it, 5 x 5 x 5 sample grid; a
stationary vehicle there feels 5.3 N at 30 % and 12.5 N at 70 % of 14 kgf (41-96 N of
thrust), inside the paper's 3-20 N.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iauv_toolbox.config.simulation import PerturbationConfig
from iauv_toolbox.config.vehicle import VehicleConfig
from iauv_toolbox.config.world import PanelConfig
from iauv_toolbox.geometry.layout import panel_frame, vehicle_boxes

FloatArray = NDArray[np.float64]

KGF_N = 9.80665
"""One kilogram-force [N]."""


def jet_exit_speed_m_s(thrust_n: float, rho_kg_m3: float, nozzle_diameter_m: float) -> float:
    """Exit speed of the jet from its momentum flux, ``U0 = sqrt(4 T / (rho pi d^2))`` [m/s]."""
    return math.sqrt(4.0 * max(thrust_n, 0.0) / (rho_kg_m3 * math.pi * nozzle_diameter_m**2))


def jet_velocity(
    points: ArrayLike,
    origin: ArrayLike,
    direction: ArrayLike,
    thrust_n: float,
    rho_kg_m3: float,
    nozzle_diameter_m: float,
    decay_constant: float,
    spread_rate: float,
) -> FloatArray:
    """Velocity of a round turbulent jet at ``points`` (N, 3) [m/s], same frame as ``origin``.

    Parameters
    ----------
    points : array (N, 3)
        Where to evaluate [m].
    origin : array (3,)
        Nozzle position [m].
    direction : array (3,)
        Unit jet direction.
    thrust_n : float
        Thrust (momentum flux of the jet) [N].
    rho_kg_m3 : float
        Water density [kg/m^3].
    nozzle_diameter_m : float
        Jet exit diameter [m].
    decay_constant : float
        B in ``U_c = B U0 d / x`` [-].
    spread_rate : float
        Half-speed radius per unit distance [-].
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), is {P.shape}")
    d = np.asarray(direction, dtype=np.float64)
    u0 = jet_exit_speed_m_s(thrust_n, rho_kg_m3, nozzle_diameter_m)
    rel = P - np.asarray(origin, dtype=np.float64)
    x = rel @ d
    r2 = np.einsum("ij,ij->i", rel, rel) - x * x
    x_core = decay_constant * nozzle_diameter_m
    xe = np.maximum(x, x_core)
    uc = u0 * x_core / xe
    r_half = spread_rate * xe
    speed = np.where(x > 0.0, uc * np.exp(-math.log(2.0) * np.maximum(r2, 0.0) / r_half**2), 0.0)
    return speed[:, None] * d[None, :]


def vehicle_sample_points(vehicle: VehicleConfig, grid: tuple[int, int, int]) -> FloatArray:
    """Cell centres of a grid over the bounding box of hulls and frame, body frame (N, 3) [m]."""
    boxes = vehicle_boxes(vehicle)
    lo = np.min([b.lo for b in boxes], axis=0)
    hi = np.max([b.hi for b in boxes], axis=0)
    axes = [lo[i] + (np.arange(grid[i]) + 0.5) / grid[i] * (hi[i] - lo[i]) for i in range(3)]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])


class PerturbationThruster:
    """Seeded perturbation jet: thrust schedule and the water velocity it makes at the vehicle.

    Parameters
    ----------
    cfg : PerturbationConfig
        Placement, strength, schedule and jet constants.
    panel : PanelConfig
        The panel, whose frame ``position_panel_m`` and ``direction_panel`` are given in.
    vehicle : VehicleConfig
        For the sample grid over the vehicle.
    rho_kg_m3 : float
        Water density [kg/m^3].
    rng : numpy.random.Generator
        Source of the setpoint draws.
    """

    def __init__(
        self,
        cfg: PerturbationConfig,
        panel: PanelConfig,
        vehicle: VehicleConfig,
        rho_kg_m3: float,
        rng: np.random.Generator,
    ) -> None:
        self.cfg = cfg
        self.rng = rng
        self.rho = rho_kg_m3
        p0, R = panel_frame(panel)
        d = np.array(cfg.direction_panel, dtype=np.float64)
        self.origin_ned = p0 + R @ np.array(cfg.position_panel_m)
        self.direction_ned = R @ (d / np.linalg.norm(d))
        self.max_thrust_n = cfg.max_thrust_kgf * KGF_N
        self.samples_body = vehicle_sample_points(vehicle, cfg.sample_grid)
        self._next_draw_s = 0.0
        self.target_thrust_n = 0.0
        self.draws: list[tuple[float, float]] = []
        """(time [s], setpoint [-]) of every redraw so far."""
        self._redraw_if_due(0.0)
        self.thrust_n = self.target_thrust_n  # running steadily when the run starts

    def _redraw_if_due(self, t_s: float) -> None:
        while t_s + 1e-9 >= self._next_draw_s:
            s = float(self.rng.uniform(self.cfg.setpoint_min, self.cfg.setpoint_max))
            self.draws.append((self._next_draw_s, s))
            self.target_thrust_n = s * self.max_thrust_n
            self._next_draw_s += self.cfg.redraw_period_s

    def step(self, t_s: float, dt_s: float) -> float:
        """Advance to time ``t_s`` (a step of ``dt_s``); returns the jet thrust [N]."""
        self._redraw_if_due(t_s)
        a = math.exp(-dt_s / self.cfg.response_time_s)
        self.thrust_n = a * self.thrust_n + (1.0 - a) * self.target_thrust_n
        return self.thrust_n

    def water_velocity_ned(self, position_ned: ArrayLike, R_ned_body: ArrayLike) -> FloatArray:
        """RMS jet velocity over the vehicle's sample grid, along the jet [m/s] NED."""
        pts = np.asarray(position_ned) + self.samples_body @ np.asarray(R_ned_body).T
        v = jet_velocity(
            pts,
            self.origin_ned,
            self.direction_ned,
            self.thrust_n,
            self.rho,
            self.cfg.nozzle_diameter_m,
            self.cfg.decay_constant,
            self.cfg.spread_rate,
        )
        return self.direction_ned * math.sqrt(float(np.mean(np.einsum("ij,ij->i", v, v))))
