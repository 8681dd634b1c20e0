"""The Simulator as a VehicleInterface: reset, clock, measurements, determinism, contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.interfaces.measurements import (
    AhrsMeasurement,
    CameraFrame,
    DepthMeasurement,
    DvlMeasurement,
    ThrusterCommand,
)
from iauv_toolbox.interfaces.vehicle import VehicleInterface
from iauv_toolbox.types import BodyTwist, BodyWrench, NedPose
from sim import Simulator


@pytest.fixture(scope="module")
def sim() -> Simulator:
    return Simulator(load_config(), seed=0, camera=False)


def test_simulator_is_a_vehicle_interface(sim: Simulator) -> None:
    assert isinstance(sim, VehicleInterface)
    assert sim.n_thrusters == 5


def test_reset_pose_and_twist_round_trip_through_mujoco_to_1e_9(sim: Simulator) -> None:
    """NED pose and body twist in, the same out (frames converted both ways)."""
    pose = NedPose(3.0, 5.0, 2.0, 0.1, -0.2, 2.5)
    tw = BodyTwist(0.3, -0.1, 0.05, 0.02, -0.03, 0.1)
    sim.reset(pose, tw)
    st = sim.true_state()
    assert st.stamp_s == 0.0
    assert st.pose.position == pytest.approx(pose.position, abs=1e-9)
    assert st.pose.rpy == pytest.approx(pose.rpy, abs=1e-9)
    assert st.twist.as_array() == pytest.approx(tw.as_array(), abs=1e-9)


def test_surge_along_heading_east_coasts_as_quadratic_drag_predicts_within_1pc() -> None:
    """Heading east (yaw 90 deg) at 0.2 m/s surge in still water, no thrust: east grows by
    ln(1 + k u0 t) / k, k = d_quad / (m + m_A); north does not change (< 1 mm)."""
    cfg = load_config(overrides={"sim": {"current": {"variation_std_m_s": [0.0, 0.0, 0.0]}}})
    s = Simulator(cfg, seed=0, camera=False)
    s.reset(NedPose(6.0, 2.0, 2.5, 0.0, 0.0, math.pi / 2), BodyTwist(u_m_s=0.2))
    t = 3.0
    s.advance(t)
    p = s.true_state().pose
    k = cfg.vehicle.damping_quadratic[0] / (cfg.vehicle.mass_kg + cfg.vehicle.added_mass[0])
    assert p.east_m - 2.0 == pytest.approx(math.log(1 + k * 0.2 * t) / k, rel=0.01)
    assert abs(p.north_m - 6.0) < 1e-3


def test_clock_follows_advance_and_rejects_the_past_and_nan(sim: Simulator) -> None:
    sim.reset(NedPose(6.0, 4.0, 2.5))
    sim.advance(0.5)
    assert sim.clock_s() == pytest.approx(0.5, abs=1e-12)
    with pytest.raises(ValueError, match="already at"):
        sim.advance(0.2)
    with pytest.raises(ValueError, match="finite"):
        sim.advance(float("nan"))
    sim.advance(0.6)  # still usable
    assert sim.clock_s() == pytest.approx(0.6, abs=1e-12)


def _run(seed: int, chunks: list[float], perturbation: bool = True) -> tuple[np.ndarray, list]:
    s = Simulator(load_config(), seed=seed, camera=False, perturbation=perturbation)
    s.reset(NedPose(12.0, 3.5, 3.0, 0.0, 0.0, 0.2))
    s.command(ThrusterCommand(0.0, np.array([0.3, 0.2, 0.1, 0.1, -0.2])))
    meas = []
    for t in chunks:
        meas.extend(s.advance(t))
    st = s.true_state()
    return np.concatenate([st.pose.position, st.pose.rpy, st.twist.as_array()]), meas


def test_same_seed_gives_an_identical_trajectory_and_readings() -> None:
    """Seeded current, perturbation schedule and sensor noise: bit-identical reruns; another
    seed differs."""
    chunks = [0.1 * k for k in range(1, 101)]
    a, ma = _run(7, chunks)
    b, mb = _run(7, chunks)
    c, _ = _run(8, chunks)
    assert np.array_equal(a, b)
    assert len(ma) == len(mb)
    for x, y in zip(ma, mb, strict=True):
        assert type(x) is type(y) and x.stamp_s == y.stamp_s
    assert not np.array_equal(a, c)


def test_splitting_advance_differently_gives_the_same_run() -> None:
    """The hydro tick grid is fixed in time: 0.1 s chunks or odd 0.037 s chunks agree to 1e-12."""
    a, _ = _run(3, [0.1 * k for k in range(1, 101)])
    odd = [0.037 * k for k in range(1, int(10.0 / 0.037) + 1)] + [10.0]
    b, _ = _run(3, odd)
    assert a == pytest.approx(b, abs=1e-12)


def test_sensor_readings_arrive_in_delivery_order_and_not_from_the_future(sim: Simulator) -> None:
    """Over 5 s: AHRS, DVL and depth readings arrive, stamps never exceed the clock, and
    stamps within one advance are non-decreasing per sensor type."""
    sim.reset(NedPose(6.0, 4.0, 2.5))
    got: list = []
    for k in range(1, 51):
        out = sim.advance(0.1 * k)
        assert all(m.stamp_s <= sim.clock_s() + 1e-9 for m in out)
        got.extend(out)
    kinds = {type(m) for m in got}
    assert {AhrsMeasurement, DvlMeasurement, DepthMeasurement} <= kinds
    for kind in (AhrsMeasurement, DvlMeasurement, DepthMeasurement):
        stamps = [m.stamp_s for m in got if isinstance(m, kind)]
        assert stamps == sorted(stamps)
    depths = [m.depth_m for m in got if isinstance(m, DepthMeasurement)]
    assert np.mean(depths) == pytest.approx(2.5, abs=0.05)


def test_vehicle_pushed_into_the_tank_wall_stops_at_it_within_2cm(sim: Simulator) -> None:
    """Contact with the world: 60 N towards the west wall (north = 0) for 15 s; the foremost
    point (the probe tips at x = 0.90 m) ends at the wall, penetrating less than 2 cm."""
    sim.reset(NedPose(2.0, 4.0, 2.5, 0.0, 0.0, math.pi))
    sim.set_external_wrench(BodyWrench(x_n=60.0))
    sim.advance(15.0)
    st = sim.true_state()
    v = sim.cfg.vehicle
    front = max([h.center_m[0] + h.length_m / 2 for h in v.hulls] + [p.tip_m[0] for p in v.probes])
    assert st.pose.north_m == pytest.approx(front, abs=0.02)
    assert abs(st.twist.u_m_s) < 0.01


def test_camera_frames_arrive_at_rate_latency_after_their_stamps() -> None:
    """camera=True: 10 Hz frames, each delivered by the advance that reaches stamp + 50 ms."""
    cfg = load_config()
    with Simulator(cfg, seed=0, camera=True) as s:
        s.reset(NedPose(12.0, 4.0, 3.0))
        frames: list[tuple[float, float]] = []
        for k in range(1, 41):
            for m in s.advance(0.025 * k):
                if isinstance(m, CameraFrame):
                    frames.append((m.stamp_s, s.clock_s()))
        stamps = [f[0] for f in frames]
        assert stamps == pytest.approx([0.1 * i for i in range(len(stamps))], abs=1e-9)
        assert len(stamps) == 10  # stamps 0.0 .. 0.9; 0.95 + latency is past 1.0 s
        lat = cfg.vehicle.camera.latency_s
        for stamp, delivered in frames:
            assert stamp + lat - 1e-9 <= delivered < stamp + lat + 0.025 + 1e-9
        img = s.render_camera().image
        assert img.shape == (cfg.vehicle.camera.height_px, cfg.vehicle.camera.width_px, 3)


def test_true_panel_pose_is_the_configured_target_centre(sim: Simulator) -> None:
    pp = sim.cfg.panel.pose
    p = sim.true_panel_pose()
    assert (p.north_m, p.east_m, p.down_m) == (pp.north_m, pp.east_m, pp.down_m)
    assert p.yaw_rad == pytest.approx(math.radians(pp.yaw_deg))


def test_collision_broad_phase_changes_nothing_against_always_on_contacts() -> None:
    """Pushed 40 N from 1.6 m in front of the panel into the funnels (passing from open water,
    where the broad phase switches collision detection off, into contact) for 10 s: the run with the simulator's conservative broad phase equals one
    with MuJoCo collision detection on at every step (to 1e-9 m / rad)."""
    from iauv_toolbox.geometry.layout import pose_in_front

    def run(always_on: bool) -> np.ndarray:
        cfg = load_config()
        s = Simulator(cfg, seed=2, camera=False)
        if always_on:
            s._contacts_needed = lambda p, v: True  # type: ignore[method-assign]
        p, yaw = pose_in_front(cfg.panel, 1.6)
        s.reset(NedPose(float(p[0]), float(p[1]) + 0.02, float(p[2]), 0.0, 0.0, yaw))
        s.set_external_wrench(BodyWrench(x_n=40.0))
        s.advance(0.1)
        assert s._collide is always_on  # open water: off unless forced on
        s.advance(10.0)
        st = s.true_state()
        assert s.contact_report().probes_in_funnel_contact == 3  # it did reach the funnels
        return np.concatenate([st.pose.position, st.pose.rpy])

    assert run(False) == pytest.approx(run(True), abs=1e-9)
