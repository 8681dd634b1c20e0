"""Known ground-truth trajectories and sensor data for the EKF tests.

Two data sources:
- :func:`model_measurements`: white-noise readings drawn from the filter's own model
  (checks the math is consistent);
- :func:`suite_measurements`: the simulator's sensor models, ``sim.sensors.SensorSuite``
  (AHRS noise and heading bias, DVL scale factor and dropouts, depth offset ...).
Detections are synthetic: the true relative pose plus noise drawn from the detection covariance,
stamped at exposure and delivered ``latency_s`` later.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from iauv_toolbox.config import Config
from iauv_toolbox.estimation.ekf_math import euler_rate_matrix
from iauv_toolbox.geometry.rotations import matrix_to_rpy, rpy_to_matrix
from iauv_toolbox.interfaces import (
    AhrsMeasurement,
    DepthMeasurement,
    DvlMeasurement,
    PanelDetection,
    UsblMeasurement,
)

PANEL_ID = "panel"


@dataclass(frozen=True)
class Truth:
    """Ground truth at ``t``: NED position, rpy, body twist [u v w p q r]."""

    t: float
    p: np.ndarray
    rpy: np.ndarray
    nu: np.ndarray


def wandering_pose(t: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth 3-D path 2.5-5.5 m south of the default panel, facing it, yawing +-0.25 rad."""
    w = 2.0 * math.pi
    p = np.array(
        [
            10.8 + 1.5 * math.sin(w * t / 40.0),
            4.0 + 0.8 * math.sin(w * t / 27.0),
            3.0 + 0.3 * math.sin(w * t / 33.0),
        ]
    )
    rpy = np.array(
        [0.02 * math.sin(t / 3.0), 0.02 * math.sin(t / 5.0), 0.25 * math.sin(w * t / 23.0)]
    )
    return p, rpy


def dead_reckoning_pose(t: float) -> tuple[np.ndarray, np.ndarray]:
    """A survey-like lap: 0.4 m/s forward, slow turns, staying in the tank for ~120 s."""
    w = 2.0 * math.pi
    yaw = 0.6 * math.sin(w * t / 60.0)
    p = np.array(
        [
            8.0 + 4.5 * math.sin(w * t / 70.0),
            4.0 + 2.5 * math.sin(w * t / 45.0),
            2.5 + 0.5 * math.sin(w * t / 50.0),
        ]
    )
    return p, np.array([0.01 * math.sin(t / 4.0), 0.01 * math.sin(t / 6.0), yaw])


def transit_pose(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Cross the tank towards the panel: (3, 2.5, 2.5) -> (11.5, 4.5, 3.0) in 50 s (smoothstep,
    peak 0.26 m/s), gentle yaw weave, then hold 3.1 m in front of the panel."""
    a = min(max(t / 50.0, 0.0), 1.0)
    s = a * a * (3.0 - 2.0 * a)
    p0, p1 = np.array([3.0, 2.5, 2.5]), np.array([11.5, 4.5, 3.0])
    yaw = 0.15 * math.sin(2.0 * math.pi * t / 17.0)
    return p0 + s * (p1 - p0), np.array([0.0, 0.0, yaw])


def truth_at(t: float, path: Callable[[float], tuple[np.ndarray, np.ndarray]]) -> Truth:
    """Truth with the twist from central differences of ``path`` (h = 1e-4 s)."""
    h = 1e-4
    p, rpy = path(t)
    p1, a1 = path(t + h)
    p0, a0 = path(t - h)
    R = rpy_to_matrix(*rpy)
    v_body = R.T @ (p1 - p0) / (2 * h)
    omega_body = R.T @ euler_rate_matrix(rpy) @ ((a1 - a0) / (2 * h))
    return Truth(t, p, rpy, np.concatenate((v_body, omega_body)))


class ModelTrajectory:
    """A random trajectory drawn from the filter's own motion model (eq. 3): the body velocity
    is a random walk with white acceleration of spectral density ``q`` [m^2/s^3] per body axis,
    the position integrates ``R(t) v`` at ``dt`` = 5 ms, the attitude weaves smoothly (yaw
    +-0.2 rad). Starts 3.6 m in front of the default panel, at rest."""

    def __init__(self, rng: np.random.Generator, q: float, duration_s: float) -> None:
        self.dt = 0.005
        n = int(round(duration_s / self.dt)) + 2
        t = np.arange(n) * self.dt
        ph = rng.uniform(0.0, 2.0 * math.pi, 3)
        w = 2.0 * math.pi
        rpy = np.stack(
            (
                0.02 * np.sin(t / 3.0 + ph[0]),
                0.02 * np.sin(t / 5.0 + ph[1]),
                0.2 * np.sin(w * t / 23.0 + ph[2]),
            ),
            axis=1,
        )
        drpy = np.gradient(rpy, self.dt, axis=0)
        v = np.zeros((n, 3))
        acc = rng.normal(0.0, math.sqrt(q / self.dt), (n, 3))
        v[1:] = np.cumsum(acc[:-1] * self.dt, axis=0)
        p = np.zeros((n, 3))
        p[0] = [11.0, 4.0, 3.0]
        omega = np.zeros((n, 3))
        for k in range(n):
            R = rpy_to_matrix(*rpy[k])
            omega[k] = R.T @ euler_rate_matrix(rpy[k]) @ drpy[k]
            if k + 1 < n:
                p[k + 1] = p[k] + R @ v[k] * self.dt
        self.t, self.p, self.rpy, self.v, self.omega = t, p, rpy, v, omega

    def __call__(self, t: float) -> Truth:
        k = min(int(round(t / self.dt)), self.t.size - 1)
        return Truth(float(t), self.p[k], self.rpy[k], np.concatenate((self.v[k], self.omega[k])))


def panel_pose(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The configured target-centre pose (NED position, rpy)."""
    pc = cfg.panel.pose
    return np.array([pc.north_m, pc.east_m, pc.down_m]), np.array(
        [0.0, 0.0, math.radians(pc.yaw_deg)]
    )


def detection_covariance(range_m: float) -> np.ndarray:
    """A detector-like covariance: 5 mm + 1 % of range in position, 1 deg in orientation."""
    sp = 0.005 + 0.01 * range_m
    so = math.radians(1.0)
    return np.diag([sp**2] * 3 + [so**2] * 3)


def true_detection(
    tr: Truth, panel_p: np.ndarray, panel_rpy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The panel's exact pose in the body frame (position, rpy)."""
    R = rpy_to_matrix(*tr.rpy)
    rel = R.T @ (panel_p - tr.p)
    return rel, matrix_to_rpy(R.T @ rpy_to_matrix(*panel_rpy))


def visible(cfg: Config, rel_body: np.ndarray, max_range_m: float = 7.0) -> bool:
    """Panel centre inside the camera's field of view and range."""
    cam = np.array(cfg.vehicle.camera.position_m)
    d = rel_body - cam
    if d[0] <= 0.3 or np.linalg.norm(d) > max_range_m:
        return False
    half_h = math.radians(cfg.vehicle.camera.hfov_deg) / 2.0
    return abs(math.atan2(d[1], d[0])) < half_h * 0.9 and abs(math.atan2(d[2], d[0])) < 0.6 * half_h


def make_detection(
    rng: np.random.Generator,
    tr: Truth,
    panel_p: np.ndarray,
    panel_rpy: np.ndarray,
    offset_m: np.ndarray | None = None,
) -> PanelDetection:
    """Synthetic detection: true relative pose + noise drawn from its covariance (+ offset)."""
    rel, rrpy = true_detection(tr, panel_p, panel_rpy)
    C = detection_covariance(float(np.linalg.norm(rel)))
    n = rng.multivariate_normal(np.zeros(6), C)
    pos = rel + n[:3] + (offset_m if offset_m is not None else 0.0)
    R = rpy_to_matrix(*rrpy) @ rpy_to_matrix(*n[3:])
    return PanelDetection(
        stamp_s=tr.t,
        landmark_id=PANEL_ID,
        position_body_m=pos,
        rpy_body_rad=matrix_to_rpy(R),
        covariance=C,
        inliers=200,
        reprojection_error_px=0.8,
    )


@dataclass
class Delivered:
    """A reading and when it reaches the filter."""

    deliver_s: float
    item: object


def usbl_fix(rng: np.random.Generator, cfg: Config, tr: Truth) -> UsblMeasurement:
    """One USBL fix with the configured noise (floor + fraction of slant range)."""
    u = cfg.sensors.usbl
    rng_m = float(np.linalg.norm(tr.p - np.array(u.transceiver_ned_m)))
    s = max(u.min_noise_std_m, u.noise_fraction_of_range * rng_m)
    return UsblMeasurement(stamp_s=tr.t, position_m=tr.p + rng.normal(0.0, s, 3))


def model_measurements(
    rng: np.random.Generator,
    cfg: Config,
    duration_s: float,
    path: Callable[[float], tuple[np.ndarray, np.ndarray]] = wandering_pose,
    detections: bool = True,
    detection_rate_hz: float = 5.0,
    latency_s: float = 0.1,
    heading_bias_rad: float = 0.0,
    dvl_scale_error: float = 0.0,
    detection_gap_s: tuple[float, float] | None = None,
    dvl_gap_s: tuple[float, float] | None = None,
    outlier_at_s: float | None = None,
    outlier_m: tuple[float, float, float] = (0.0, 1.0, 0.0),
    truth: Callable[[float], Truth] | None = None,
) -> tuple[list[Delivered], Callable[[float], Truth]]:
    """White-noise readings with the sensors config's sigmas, in delivery order.

    Optional systematic errors: a constant AHRS heading bias [rad] and a DVL scale-factor error
    [-]; ``detection_gap_s`` = (start, end) with no detections (panel out of sight);
    ``dvl_gap_s`` = (start, end) with DVL readings flagged invalid (no bottom lock);
    ``outlier_at_s``: the detection at that stamp is off by ``outlier_m`` (body frame) [m].
    ``truth`` replaces ``path`` (e.g. a :class:`ModelTrajectory`).
    """
    s = cfg.sensors
    truth_fn = truth if truth is not None else (lambda t: truth_at(t, path))
    out: list[Delivered] = []
    panel_p, panel_rpy = panel_pose(cfg)
    mount = np.array(cfg.vehicle.dvl_position_m)
    out.append(Delivered(0.0, usbl_fix(rng, cfg, truth_fn(0.0))))
    sig_att = np.radians([s.ahrs.roll_pitch_noise_std_deg] * 2 + [s.ahrs.heading_noise_std_deg])
    sig_rate = math.radians(s.ahrs.rate_noise_std_deg_s)

    def grid(rate: float) -> np.ndarray:
        return np.arange(0.0, duration_s, 1.0 / rate)

    for t in grid(s.ahrs.rate_hz):
        tr = truth_fn(float(t))
        rpy = tr.rpy + rng.normal(0.0, sig_att) + np.array([0.0, 0.0, heading_bias_rad])
        rates = tr.nu[3:] + rng.normal(0.0, sig_rate, 3)
        out.append(Delivered(float(t), AhrsMeasurement(float(t), rpy, rates)))
    for t in grid(s.dvl.rate_hz)[1:]:
        tr = truth_fn(float(t))
        v = tr.nu[:3] + np.cross(tr.nu[3:], mount)
        v = (1.0 + dvl_scale_error) * v + rng.normal(0.0, s.dvl.velocity_noise_std_m_s, 3)
        lock = not (dvl_gap_s and dvl_gap_s[0] <= t < dvl_gap_s[1])
        out.append(Delivered(float(t), DvlMeasurement(float(t), v, lock, mount)))
    for t in grid(s.depth.rate_hz)[1:]:
        tr = truth_fn(float(t))
        out.append(
            Delivered(
                float(t), DepthMeasurement(float(t), tr.p[2] + rng.normal(0.0, s.depth.noise_std_m))
            )
        )
    if detections:
        for t in grid(detection_rate_hz)[1:]:
            tr = truth_fn(float(t))
            rel, _ = true_detection(tr, panel_p, panel_rpy)
            if detection_gap_s and detection_gap_s[0] <= t < detection_gap_s[1]:
                continue
            if visible(cfg, rel):
                off = (
                    np.array(outlier_m)
                    if outlier_at_s is not None and abs(t - outlier_at_s) < 1e-9
                    else None
                )
                det = make_detection(rng, tr, panel_p, panel_rpy, off)
                out.append(Delivered(float(t) + latency_s, det))
    out.sort(key=lambda d: d.deliver_s)
    return out, lambda t: truth_fn(t)


def filter_config_matching_model(cfg: Config, accel_psd: float = 3e-4) -> Config:
    """The estimation section with R set to the sensors' white-noise sigmas (no inflation), no
    extra position random walk, and Q at the acceleration level of the test trajectories
    (``accel_psd`` [m^2/s^3]: their accelerations are <= 0.04 m/s^2)."""
    s = cfg.sensors
    est = cfg.estimation.model_copy(
        update={
            "acceleration_noise_psd": (accel_psd,) * 3,
            "position_noise_psd": (0.0, 0.0, 0.0),
            "dvl_sigma_m_s": s.dvl.velocity_noise_std_m_s,
            "depth_sigma_m": s.depth.noise_std_m,
            "ahrs_attitude_sigma_rad": tuple(
                math.radians(v)
                for v in (
                    s.ahrs.roll_pitch_noise_std_deg,
                    s.ahrs.roll_pitch_noise_std_deg,
                    s.ahrs.heading_noise_std_deg,
                )
            ),
            "ahrs_rate_sigma_rad_s": math.radians(s.ahrs.rate_noise_std_deg_s),
            "usbl_sigma_m": s.usbl.min_noise_std_m,
            "usbl_range_fraction": s.usbl.noise_fraction_of_range,
            "usbl_transceiver_ned_m": s.usbl.transceiver_ned_m,
        }
    )
    return cfg.model_copy(update={"estimation": est})


def suite_measurements(
    rng: np.random.Generator,
    cfg: Config,
    duration_s: float,
    path: Callable[[float], tuple[np.ndarray, np.ndarray]] = wandering_pose,
    detections: bool = True,
    detection_rate_hz: float = 5.0,
    latency_s: float = 0.15,
    tick_s: float = 0.05,
    truth: Callable[[float], Truth] | None = None,
) -> tuple[list[Delivered], Callable[[float], Truth]]:
    """Readings from the simulator's own sensor models (``sim.sensors.SensorSuite``) on ``path``,
    polled every ``tick_s`` as the Simulator does, plus synthetic detections; delivery order."""
    from sim.sensors import SensorSuite
    from sim.sensors import Truth as SimTruth

    truth_fn = truth if truth is not None else (lambda t: truth_at(t, path))
    suite = SensorSuite(cfg, rng.spawn(1)[0])
    det_rng = rng.spawn(1)[0]
    panel_p, panel_rpy = panel_pose(cfg)
    out: list[Delivered] = []
    next_det = 1.0 / detection_rate_hz
    for k in range(int(round(duration_s / tick_s))):
        t = k * tick_s
        tr = truth_fn(t)
        for m in suite.poll(t, SimTruth(tr.p, tr.rpy, tr.nu, t)):
            out.append(Delivered(t, m))
        if detections and t + 1e-9 >= next_det:
            next_det += 1.0 / detection_rate_hz
            rel, _ = true_detection(tr, panel_p, panel_rpy)
            if visible(cfg, rel):
                out.append(
                    Delivered(t + latency_s, make_detection(det_rng, tr, panel_p, panel_rpy))
                )
    out.sort(key=lambda d: d.deliver_s)
    return out, lambda t: truth_fn(t)


def with_usbl(cfg: Config, enabled: bool = True) -> Config:
    """``cfg`` with the simulated USBL switched on (or off)."""
    s = cfg.sensors.model_copy(
        update={"usbl": cfg.sensors.usbl.model_copy(update={"enabled": enabled})}
    )
    return cfg.model_copy(update={"sensors": s})


@dataclass
class NeesResult:
    """Run-averaged NEES per sample time for [position, velocity] (6), position (3), velocity (3)."""

    times_s: np.ndarray
    nees: np.ndarray  # (runs, times, 3)

    def average(self) -> np.ndarray:
        return self.nees.mean(axis=0)


def monte_carlo_nees(
    make_data: Callable[[np.random.Generator], tuple[list[Delivered], Callable[[float], Truth]]],
    filter_cfg: Config,
    runs: int,
    times_s: np.ndarray,
    seed: int = 0,
) -> NeesResult:
    """Run the filter on ``runs`` independent data sets; NEES of the vehicle state at ``times_s``."""
    from iauv_toolbox.estimation import EkfSlam

    out = np.full((runs, times_s.size, 3), np.nan)
    for r in range(runs):
        data, truth = make_data(np.random.default_rng(seed + r))
        ekf = EkfSlam.from_config(filter_cfg)
        k = 0
        for d in data:
            ekf.process(d.item)
            while k < times_s.size and ekf.initialised and ekf.time_s >= times_s[k]:
                x, P = ekf.state
                tr = truth(ekf.time_s)
                e = np.concatenate((x[:3] - tr.p, x[3:6] - tr.nu[:3]))
                out[r, k, 0] = e @ np.linalg.solve(P[:6, :6], e)
                out[r, k, 1] = e[:3] @ np.linalg.solve(P[:3, :3], e[:3])
                out[r, k, 2] = e[3:] @ np.linalg.solve(P[3:6, 3:6], e[3:])
                k += 1
    return NeesResult(times_s, out)
