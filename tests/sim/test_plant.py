"""The simulated plant's deviations from the on-board model (``sim.plant``) act as physics says."""

from __future__ import annotations

import math
import os

import numpy as np

from iauv_toolbox.config import load_config
from iauv_toolbox.config.plant import PlantConfig
from iauv_toolbox.interfaces.measurements import ThrusterCommand
from iauv_toolbox.types import NedPose
from sim.plant import dvl_misalignment, heading_bias_near_panel_rad, plant_vehicle
from sim.profiles import apply_profile, draw_profile
from sim.sensors import Dvl, Truth
from sim.simulator import Simulator

START = NedPose(8.0, 4.0, 2.5, 0.0, 0.0, 0.0)


def _sim(plant: dict) -> Simulator:  # type: ignore[type-arg]
    cfg = load_config(
        None, overrides={"sim": {"plant": plant, "current": {"variation_std_m_s": [0, 0, 0]}}}
    )
    sim = Simulator(cfg, seed=1, camera=False, perturbation=False)
    sim.reset(START)
    return sim


def test_nominal_plant_is_the_model_itself() -> None:
    cfg = load_config(None)
    assert plant_vehicle(cfg.vehicle, cfg.sim.plant) is cfg.vehicle


def test_weak_thruster_produces_its_gain_times_the_modelled_force() -> None:
    """Gain 0.7 on the port surge thruster: its steady force is 0.7 x the curve's (to 1e-12)."""
    with _sim({"thrusters": {"gain": [0.7, 1.0, 1.0, 1.0, 1.0]}}) as sim:
        sim.command(ThrusterCommand(0.0, np.array([0.5, 0.5, 0.0, 0.0, 0.0])))
        f = sim.thruster_commanded_forces_n()
        assert math.isclose(f[0], 0.7 * f[1], rel_tol=1e-12)


def test_compute_latency_delays_the_command_by_exactly_the_latency() -> None:
    """With 60 ms of latency the thrusters see nothing until 60 ms after the command, then
    follow their lag as without latency shifted by 60 ms (to 1e-9 N)."""
    with _sim({}) as ref, _sim({"compute_latency_s": 0.06}) as late:
        cmd = ThrusterCommand(0.0, np.array([0.6, 0.6, 0.0, 0.0, 0.0]))
        ref.command(cmd)
        late.command(cmd)
        late.advance(0.058)
        assert np.all(late.thruster_forces_n() == 0.0)
        ref.advance(0.04)
        late.advance(0.10)
        assert np.allclose(late.thruster_forces_n(), ref.thruster_forces_n(), atol=1e-9)


def test_positive_net_buoyancy_makes_the_idle_vehicle_rise() -> None:
    """+5 N on a 147 kg (dry + added) vehicle: z(t) = -F t^2 / (2 m) while damping is small;
    after 2 s it has risen 6.8 cm, within 10 % (quadratic damping at 0.07 m/s costs < 1 %)."""
    with _sim({"net_buoyancy_offset_n": 5.0}) as sim:
        sim.advance(2.0)
        rise = START.down_m - sim.true_state().pose.down_m
        expected = 5.0 * 2.0**2 / (2 * 147.0)
        assert abs(rise - expected) <= 0.1 * expected


def test_dvl_misalignment_rotates_the_measured_velocity() -> None:
    """A DVL yawed 1 deg measures forward motion of 0.5 m/s with -0.5 sin(1 deg) across (to 1e-12
    without noise)."""
    cfg = load_config(
        None,
        overrides={"sensors": {"dvl": {"velocity_noise_std_m_s": 0.0, "scale_factor_std": 0.0}}},
    )
    plant = PlantConfig(dvl_misalignment_rpy_deg=(0.0, 0.0, 1.0))
    dvl = Dvl(cfg, np.random.default_rng(0), plant)
    m = dvl.measure(
        Truth(np.array([8.0, 4.0, 2.5]), np.zeros(3), np.array([0.5, 0, 0, 0, 0, 0]), 0.0)
    )
    assert m is not None and m.valid
    assert math.isclose(m.velocity_m_s[1], -0.5 * math.sin(math.radians(1.0)), abs_tol=1e-12)
    assert dvl_misalignment(PlantConfig()) is None


def test_compass_bias_grows_near_the_panel() -> None:
    """Full bias at the target, half at the half distance, under 4 % of it at 3 half distances."""
    p = PlantConfig(ahrs_heading_bias_near_panel_deg=2.0, ahrs_heading_bias_half_distance_m=1.5)
    b0 = math.radians(2.0)
    assert math.isclose(heading_bias_near_panel_rad(p, 0.0), b0)
    assert math.isclose(heading_bias_near_panel_rad(p, 1.5), b0 / 2)
    assert heading_bias_near_panel_rad(p, 4.5) < 0.04 * b0


def test_principal_point_error_shifts_the_image_by_that_many_pixels() -> None:
    """The detector's K is the calibrated one; the real principal point 4 px right moves the
    image content 4 px right (phase correlation, to 0.3 px)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import cv2

    imgs = []
    for pp in ((0.0, 0.0), (4.0, 0.0)):
        cfg = load_config(
            None,
            overrides={
                "sim": {
                    "plant": {"camera": {"principal_point_offset_px": list(pp)}},
                    "optics": {"pixel_noise_std": 0.0},
                }
            },
        )
        with Simulator(cfg, seed=1, camera=True) as sim:
            frame = sim.render_camera()
            imgs.append(cv2.cvtColor(frame.image, cv2.COLOR_RGB2GRAY).astype(np.float64))
            K0 = frame.K
    (dx, dy), _ = cv2.phaseCorrelate(imgs[0], imgs[1])
    assert abs(dx - 4.0) < 0.3 and abs(dy) < 0.3
    assert K0[0, 2] == 320.0  # the frame carries the calibration, not the real camera


def test_profile_draws_are_seeded_in_range_and_valid() -> None:
    cfg = load_config(None)
    assert draw_profile(cfg, "nominal", 3) == {}
    a, b = draw_profile(cfg, "hard", 3), draw_profile(cfg, "hard", 3)
    assert a == b and a != draw_profile(cfg, "hard", 4)
    plant = a["sim"]["plant"]
    assert 0.0 <= plant["net_buoyancy_offset_n"] <= 5.0
    assert all(abs(f) <= 0.35 for f in plant["damping_quadratic_frac"])
    assert plant["compute_latency_s"] == 0.1
    assert 0.6 * 0.93 <= min(plant["thrusters"]["gain"]) <= 0.8 * 1.07
    trial_cfg, drawn = apply_profile(cfg, "realistic", 7)
    assert (
        not trial_cfg.sim.plant.is_nominal() and drawn["sim"]["plant"]["compute_latency_s"] == 0.06
    )
    assert math.hypot(*trial_cfg.sim.current.constant_ned_m_s[:2]) <= 0.05
