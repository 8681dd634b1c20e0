"""Navigation sensors from ground truth: rates, noise statistics, bias, lever arm, availability.

Noise statistics use N = 2000 readings: the sample std of a Gaussian is then within 10 % of
the true one with probability > 0.999 (its relative std is 1/sqrt(2N) = 1.6 %), and the
sample mean within 4 sigma/sqrt(N) of zero.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.interfaces.measurements import (
    AhrsMeasurement,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    UsblMeasurement,
)
from iauv_toolbox.types import BodyTwist
from sim.sensors import SensorSuite, Truth, dvl_mount_velocity

N = 2000
STD_TOL = 0.10  # relative


def _cfg(**sensors: dict[str, Any]) -> Config:
    return load_config(overrides={"sensors": sensors})


def _truth(t: float, pos=(5.0, 4.0, 3.0), rpy=(0.05, -0.03, 1.0), nu=(0.2, 0.0, 0.0, 0, 0, 0)):
    return Truth(
        position_ned=np.array(pos), rpy=np.array(rpy), body_twist=np.array(nu, float), stamp_s=t
    )


_SHELL = {
    AhrsMeasurement: "ahrs",
    DvlMeasurement: "dvl",
    DepthMeasurement: "depth",
    GpsMeasurement: "gps",
    UsblMeasurement: "usbl",
}


def _collect(suite: SensorSuite, kind: type, n: int, rate_hz: float, **truth: Any) -> list[Any]:
    """``n`` readings of one sensor sampled at ``rate_hz`` (its measurement function directly;
    scheduling through ``poll`` is tested on its own)."""
    sensor = getattr(suite, _SHELL[kind])
    out: list[Any] = []
    k = 0
    while len(out) < n:
        t = k / rate_hz
        m = sensor.measure(_truth(t, **truth))
        if m is not None:
            out.append(m)
        k += 1
        assert k < 100 * n, "sensor produced too few readings"
    return out


def _check_std(x: np.ndarray, std: float) -> None:
    assert abs(np.mean(x)) < 4.0 * std / math.sqrt(len(x))
    assert np.std(x, ddof=1) == pytest.approx(std, rel=STD_TOL)


def test_ahrs_attitude_and_rate_noise_std_within_10pct() -> None:
    cfg = _cfg(ahrs={"heading_bias_std_deg": 0.0, "rate_bias_std_deg_s": 0.0})
    c = cfg.sensors.ahrs
    suite = SensorSuite(cfg, np.random.default_rng(1))
    ms = _collect(suite, AhrsMeasurement, N, c.rate_hz)
    rpy = np.array([m.rpy_rad for m in ms]) - np.array([0.05, -0.03, 1.0])
    rates = np.array([m.rates_rad_s for m in ms])
    _check_std(rpy[:, 0], math.radians(c.roll_pitch_noise_std_deg))
    _check_std(rpy[:, 1], math.radians(c.roll_pitch_noise_std_deg))
    _check_std(rpy[:, 2], math.radians(c.heading_noise_std_deg))
    _check_std(rates[:, 2], math.radians(c.rate_noise_std_deg_s))


def test_ahrs_defaults_no_better_than_datasheets() -> None:
    """Heading noise >= 0.5 deg with a bias >= 0.5 deg; DVL >= 1 cm/s; depth >= 1 cm."""
    s = Config().sensors
    assert s.ahrs.heading_noise_std_deg >= 0.5 and s.ahrs.heading_bias_std_deg >= 0.5
    assert s.dvl.velocity_noise_std_m_s >= 0.01
    assert s.depth.noise_std_m >= 0.01
    assert s.ahrs.rate_hz == 20.0 and s.dvl.rate_hz == 5.0


def test_heading_bias_is_slowly_varying_gauss_markov_within_15pct() -> None:
    """Bias std across 400 runs matches config (15 %); one run's bias moves as
    std * sqrt(2 dt / tau) per step (15 %) — slow, not white."""
    cfg = _cfg(
        ahrs={
            "heading_noise_std_deg": 0.0,
            "heading_bias_std_deg": 1.0,
            "heading_bias_time_constant_s": 300.0,
        }
    )
    c = cfg.sensors.ahrs
    yaw0 = [
        SensorSuite(cfg, np.random.default_rng(s)).poll(0.0, _truth(0.0))[0].rpy_rad[2] - 1.0
        for s in range(400)
    ]
    assert np.std(yaw0) == pytest.approx(math.radians(1.0), rel=0.15)
    suite = SensorSuite(cfg, np.random.default_rng(3))
    ms = _collect(suite, AhrsMeasurement, N, c.rate_hz)
    bias = np.array([m.rpy_rad[2] for m in ms]) - 1.0
    dt = 1.0 / c.rate_hz
    expected = math.radians(1.0) * math.sqrt(1.0 - math.exp(-2.0 * dt / 300.0))
    assert np.std(np.diff(bias)) == pytest.approx(expected, rel=0.15)


def test_dvl_noise_std_within_10pct_and_unbiased() -> None:
    cfg = _cfg(dvl={"scale_factor_std": 0.0, "dropout_probability": 0.0})
    suite = SensorSuite(cfg, np.random.default_rng(2))
    ms = _collect(suite, DvlMeasurement, N, cfg.sensors.dvl.rate_hz)
    v = np.array([m.velocity_m_s for m in ms]) - np.array([0.2, 0.0, 0.0])
    for k in range(3):
        _check_std(v[:, k], cfg.sensors.dvl.velocity_noise_std_m_s)


def test_dvl_measures_mount_velocity_v_plus_omega_cross_r_within_1e9() -> None:
    """Turning at 0.3 rad/s while surging: the aft-low mount sees v + omega x r exactly."""
    cfg = _cfg(
        dvl={"velocity_noise_std_m_s": 0.0, "scale_factor_std": 0.0, "dropout_probability": 0.0}
    )
    suite = SensorSuite(cfg, np.random.default_rng(0))
    nu = (0.3, 0.05, 0.0, 0.02, -0.01, 0.3)
    m = _collect(suite, DvlMeasurement, 1, 5.0, nu=nu)[0]
    r = np.array(cfg.vehicle.dvl_position_m)
    expected = np.array(nu[:3]) + np.cross(nu[3:], r)
    assert np.allclose(m.velocity_m_s, expected, atol=1e-9)
    assert np.allclose(m.mount_m, r)
    # the lever arm is not negligible: yaw rate 0.3 rad/s at x = -0.35 m gives 0.105 m/s sway
    assert abs(m.velocity_m_s[1] - nu[1]) > 0.1
    assert np.allclose(dvl_mount_velocity(nu, r), expected)


def test_dvl_scale_factor_error_is_drawn_per_run_within_15pct() -> None:
    cfg = _cfg(dvl={"velocity_noise_std_m_s": 0.0, "dropout_probability": 0.0})
    ratios = []
    for s in range(300):
        m = _collect(SensorSuite(cfg, np.random.default_rng(s)), DvlMeasurement, 1, 5.0)[0]
        ratios.append(m.velocity_m_s[0] / 0.2 - 1.0)
    assert np.std(ratios) == pytest.approx(cfg.sensors.dvl.scale_factor_std, rel=0.15)


def test_dvl_invalid_without_bottom_lock_near_floor() -> None:
    """Mount 0.3 m above the floor (< 0.5 m min altitude): readings flagged invalid."""
    cfg = _cfg(dvl={"dropout_probability": 0.0})
    floor = cfg.tank.size_m[2]
    z = floor - 0.3 - cfg.vehicle.dvl_position_m[2]
    suite = SensorSuite(cfg, np.random.default_rng(0))
    ms = _collect(suite, DvlMeasurement, 10, 5.0, pos=(5.0, 4.0, z), rpy=(0, 0, 0))
    assert not any(m.valid for m in ms)


def test_depth_noise_std_within_10pct() -> None:
    cfg = _cfg(depth={"offset_std_m": 0.0})
    suite = SensorSuite(cfg, np.random.default_rng(4))
    ms = _collect(suite, DepthMeasurement, N, cfg.sensors.depth.rate_hz)
    _check_std(np.array([m.depth_m for m in ms]) - 3.0, cfg.sensors.depth.noise_std_m)


def test_gps_absent_below_surface_present_at_surface_with_std_within_10pct() -> None:
    cfg = _cfg(gps={"dropout_probability": 0.0})
    suite = SensorSuite(cfg, np.random.default_rng(5))
    for k in range(200):  # 200 s at 1 m depth: no fix at all
        t = float(k)
        assert not any(
            isinstance(m, GpsMeasurement) for m in suite.poll(t, _truth(t, pos=(5, 4, 1.0)))
        )
    ms = _collect(suite, GpsMeasurement, N, 1.0, pos=(5.0, 4.0, 0.0))
    _check_std(np.array([m.north_m for m in ms]) - 5.0, cfg.sensors.gps.noise_std_m)


def test_usbl_noise_grows_with_slant_range_within_10pct() -> None:
    """Per-axis std = max(min, 1 % of slant range): 0.05 m at 2 m, 0.15 m at 15 m."""
    cfg = _cfg(usbl={"enabled": True, "dropout_probability": 0.0})
    c = cfg.sensors.usbl
    tr = np.array(c.transceiver_ned_m)
    for rng_m in (2.0, 15.0):
        pos = tr + rng_m * np.array([1.0, 0.0, 0.0])
        suite = SensorSuite(cfg, np.random.default_rng(6))
        ms = _collect(suite, UsblMeasurement, N, c.rate_hz, pos=tuple(pos))
        err = np.array([m.position_m for m in ms]) - pos
        expected = max(c.min_noise_std_m, c.noise_fraction_of_range * rng_m)
        for k in range(3):
            _check_std(err[:, k], expected)


def test_usbl_absent_when_disabled_and_delivered_after_latency() -> None:
    suite = SensorSuite(_cfg(usbl={"enabled": False}), np.random.default_rng(0))
    assert not any(
        isinstance(m, UsblMeasurement)
        for k in range(50)
        for m in suite.poll(k * 0.1, _truth(k * 0.1))
    )
    cfg = _cfg(usbl={"enabled": True, "dropout_probability": 0.0, "latency_s": 0.5})
    suite = SensorSuite(cfg, np.random.default_rng(0))
    got: list[tuple[float, float]] = []
    for k in range(31):
        t = k * 0.1
        got += [(t, m.stamp_s) for m in suite.poll(t, _truth(t)) if isinstance(m, UsblMeasurement)]
    # pings at 0, 1, 2 s arrive at 0.5, 1.5, 2.5 s, stamped with the ping time
    assert [(round(a, 6), round(b, 6)) for a, b in got] == [(0.5, 0.0), (1.5, 1.0), (2.5, 2.0)]


def test_rates_match_config_over_10_s_exactly() -> None:
    """Polled at 100 Hz for 10 s without dropout: 200 AHRS, 50 DVL, 100 depth readings."""
    cfg = _cfg(dvl={"dropout_probability": 0.0})
    suite = SensorSuite(cfg, np.random.default_rng(0))
    counts = {AhrsMeasurement: 0, DvlMeasurement: 0, DepthMeasurement: 0}
    for k in range(1000):
        t = k * 0.01
        for m in suite.poll(t, _truth(t)):
            if type(m) in counts:
                counts[type(m)] += 1
    assert counts == {AhrsMeasurement: 200, DvlMeasurement: 50, DepthMeasurement: 100}


def test_dvl_dropout_fraction_within_4_sigma() -> None:
    p = 0.2
    cfg = _cfg(dvl={"dropout_probability": p})
    suite = SensorSuite(cfg, np.random.default_rng(9))
    got = sum(
        isinstance(m, DvlMeasurement)
        for k in range(N)
        for m in suite.poll(k / 5.0, _truth(k / 5.0))
    )
    sigma = math.sqrt(N * p * (1 - p))
    assert abs((N - got) - N * p) < 4 * sigma
    assert suite.counts()["dvl"] == (got, N - got)


def test_same_seed_same_readings_different_seed_different() -> None:
    def run(seed: int) -> list[float]:
        s = SensorSuite(Config(), np.random.default_rng(seed))
        vals: list[float] = []
        for k in range(100):
            for m in s.poll(k * 0.05, _truth(k * 0.05)):
                if isinstance(m, AhrsMeasurement):
                    vals.append(float(m.rpy_rad[2]))
        return vals

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_truth_rejects_nan_with_named_field() -> None:
    with pytest.raises(ValueError, match="position_ned"):
        Truth(np.array([np.nan, 0, 0]), np.zeros(3), BodyTwist(), 0.0)
    t = Truth(np.zeros(3), np.zeros(3), BodyTwist(u_m_s=1.0), 0.0)
    assert t.nu[0] == 1.0
