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
) -> tuple[list[Delivered], Callable[[float], Truth]]:
    """White-noise readings with the sensors config's sigmas, in delivery order."""
    s = cfg.sensors
    out: list[Delivered] = []
    panel_p, panel_rpy = panel_pose(cfg)
    mount = np.array(cfg.vehicle.dvl_position_m)
    out.append(Delivered(0.0, usbl_fix(rng, cfg, truth_at(0.0, path))))
    sig_att = np.radians([s.ahrs.roll_pitch_noise_std_deg] * 2 + [s.ahrs.heading_noise_std_deg])
    sig_rate = math.radians(s.ahrs.rate_noise_std_deg_s)

    def grid(rate: float) -> np.ndarray:
        return np.arange(0.0, duration_s, 1.0 / rate)

    for t in grid(s.ahrs.rate_hz):
        tr = truth_at(float(t), path)
        rpy = tr.rpy + rng.normal(0.0, sig_att) + np.array([0.0, 0.0, heading_bias_rad])
        rates = tr.nu[3:] + rng.normal(0.0, sig_rate, 3)
        out.append(Delivered(float(t), AhrsMeasurement(float(t), rpy, rates)))
    for t in grid(s.dvl.rate_hz)[1:]:
        tr = truth_at(float(t), path)
        v = tr.nu[:3] + np.cross(tr.nu[3:], mount)
        v = v + rng.normal(0.0, s.dvl.velocity_noise_std_m_s, 3)
        out.append(Delivered(float(t), DvlMeasurement(float(t), v, True, mount)))
    for t in grid(s.depth.rate_hz)[1:]:
        tr = truth_at(float(t), path)
        out.append(
            Delivered(
                float(t), DepthMeasurement(float(t), tr.p[2] + rng.normal(0.0, s.depth.noise_std_m))
            )
        )
    if detections:
        for t in grid(detection_rate_hz)[1:]:
            tr = truth_at(float(t), path)
            rel, _ = true_detection(tr, panel_p, panel_rpy)
            if visible(cfg, rel):
                out.append(
                    Delivered(float(t) + latency_s, make_detection(rng, tr, panel_p, panel_rpy))
                )
    out.sort(key=lambda d: d.deliver_s)
    return out, lambda t: truth_at(t, path)


def filter_config_matching_model(cfg: Config) -> Config:
    """The estimation section with R set to the sensors' white-noise sigmas (no inflation)."""
    s = cfg.sensors
    est = cfg.estimation.model_copy(
        update={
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
