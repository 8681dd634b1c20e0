"""Passive accommodation in MuJoCo: probes pushed with 40 N seat in the capsule funnels from
inside the capture range and do not from outside it (paper §3, §6; REFERENCE §3).

The vehicle starts at the 0.7 m pre-docking point, its probe tips displaced in the mouth plane
by a fraction of the mouth radius (every tip by the same amount) and yawed 1 deg about the
tips' centroid; then only a constant 40 N surge force acts (no controller). Neutral buoyancy
and the CG below the CB keep depth, roll and pitch.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.geometry.layout import docked_distance_m, panel_frame, pose_in_front
from iauv_toolbox.geometry.rotations import rot_z
from iauv_toolbox.types import BodyWrench, NedPose
from sim import Simulator

PUSH_N = 40.0
SETTLE_S = 6.0  # seating took < 3.5 s in every case measured


def tip_offset_pose(cfg: Config, offset_yz_m: tuple[float, float], yaw_error_deg: float) -> NedPose:
    """Pre-docking pose with the probe tips' centroid moved by ``offset_yz_m`` (panel y, z)
    and the vehicle yawed by ``yaw_error_deg`` about that centroid."""
    _, Rp = panel_frame(cfg.panel)
    pv, yaw = pose_in_front(cfg.panel, cfg.mission.predock_distance_m)
    c = np.mean([p.tip_m for p in cfg.vehicle.probes], axis=0)
    psi = math.radians(yaw_error_deg)
    p = pv + rot_z(yaw) @ c - rot_z(yaw + psi) @ c
    p = p + offset_yz_m[0] * Rp[:, 1] + offset_yz_m[1] * Rp[:, 2]
    return NedPose(*(float(v) for v in p), 0.0, 0.0, yaw + psi)


#: the tip offset's direction in the mouth plane (panel y, z)
IN_EACH_DIRECTION = pytest.mark.parametrize(
    "direction",
    [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)],
    ids=["stbd", "port", "down", "up"],
)


def push(sim: Simulator, pose: NedPose, duration_s: float = SETTLE_S) -> None:
    sim.reset(pose)
    sim.set_external_wrench(BodyWrench(x_n=PUSH_N))
    sim.advance(duration_s)


@IN_EACH_DIRECTION
def test_probes_seat_from_0p8_mouth_radius_offset_and_1deg_yaw(
    sim: Simulator, cfg: Config, direction: tuple[float, float]
) -> None:
    """All three tips end within 1 cm of their throats (axial and radial) in 6 s."""
    r = 0.8 * cfg.panel.funnel_geometry.mouth_radius_m
    push(sim, tip_offset_pose(cfg, (r * direction[0], r * direction[1]), 1.0))
    rep = sim.contact_report()
    assert rep.all_seated, [(p.probe, p.axial_offset_m, p.radial_offset_m) for p in rep.probes]
    assert rep.probes_in_funnel_contact == 3
    assert not rep.hull_collision and rep.collision_events == 0


@IN_EACH_DIRECTION
def test_probes_do_not_seat_from_1p2_mouth_radius_offset(
    sim: Simulator, cfg: Config, direction: tuple[float, float]
) -> None:
    """1.2 x mouth radius in each direction: the probes reach the funnel rims before any hull
    reaches the structure (the layout check's capture envelope), so only the funnels decide.
    The rims deflect the tips outward: no tip ever comes within the mouth radius of its funnel
    axis, none seats, and every tip ends > 5 cm off its axis (one may rest on a funnel's
    outer wall). Deflected outward, a hull may
    afterwards be pressed against the pedestal's side: a reported collision, not a capture."""
    g = cfg.panel.funnel_geometry
    r = 1.2 * g.mouth_radius_m
    sim.reset(tip_offset_pose(cfg, (r * direction[0], r * direction[1]), 1.0))
    sim.set_external_wrench(BodyWrench(x_n=PUSH_N))
    first_rim_s = math.inf
    closest_m = math.inf
    t = 0.0
    while t < SETTLE_S - 1e-9:
        t += 0.01
        sim.advance(t)
        rep = sim.contact_report()
        closest_m = min(closest_m, *(p.radial_offset_m for p in rep.probes))
        assert not any(p.seated for p in rep.probes), f"a probe seated at t={t:.2f} s"
        if rep.probes_in_funnel_contact and math.isinf(first_rim_s):
            first_rim_s = t
    first_hull_s = min((e.stamp_s for e in rep.events if e.kind == "collision"), default=math.inf)
    assert first_rim_s < first_hull_s, (first_rim_s, first_hull_s)
    assert closest_m > g.mouth_radius_m, closest_m
    assert all(p.radial_offset_m > 0.05 for p in rep.probes)


def test_seated_vehicle_sits_at_docked_distance_within_5mm_and_panel_yaw_within_0p2deg(
    sim: Simulator, cfg: Config
) -> None:
    """The funnels remove the 1 deg yaw error and stop the vehicle at the layout's docked
    distance (0.56 m centre-to-target)."""
    r = 0.5 * cfg.panel.funnel_geometry.mouth_radius_m
    push(sim, tip_offset_pose(cfg, (r, 0.0), 1.0))
    st = sim.true_state()
    p0, Rp = panel_frame(cfg.panel)
    rel = Rp.T @ (st.pose.position - p0)
    assert -rel[0] == pytest.approx(docked_distance_m(cfg.vehicle, cfg.panel), abs=0.005)
    assert math.degrees(abs(st.pose.yaw_rad - math.radians(cfg.panel.pose.yaw_deg))) < 0.2


def test_seated_probes_stay_seated_against_a_10N_lateral_push(sim: Simulator, cfg: Config) -> None:
    """Docked with 40 N forward and no yaw control, a 10 N sway force at the CG does not
    unseat the probes (tips stay within the 1 cm seat tolerance for 3 s).

    (A sway force F at the CG makes a yaw moment of about 0.9 F about the tips that only the
    push can balance, through the port/starboard back stops 0.5 m off the centre line: with
    40 N that is about 20 N; the mission also holds yaw, this test does not.)
    """
    push(sim, tip_offset_pose(cfg, (0.0, 0.0), 0.0), 3.0)
    sim.set_external_wrench(BodyWrench(x_n=PUSH_N, y_n=10.0))
    sim.advance(sim.clock_s() + 3.0)
    assert sim.contact_report().all_seated


def test_probes_jam_when_friction_exceeds_cot_of_wall_angle_by_30pct() -> None:
    """Friction 1.3 x cot(half-angle) (REFERENCE §3: a probe slides only while mu < cot of the
    wall angle): from the same 0.8 x mouth radius start the tips stick on the cone walls,
    more than 2 cm short of the throats."""
    base = Config()
    alpha = base.panel.funnel_geometry.half_angle_rad(base.vehicle.probes[0].radius_m)
    mu = 1.3 / math.tan(alpha)
    cfg = load_config(overrides={"panel": {"funnel_geometry": {"friction": mu}}})
    with Simulator(cfg, seed=0, camera=False) as s:
        push(s, tip_offset_pose(cfg, (0.8 * cfg.panel.funnel_geometry.mouth_radius_m, 0.0), 1.0))
        rep = s.contact_report()
    assert not rep.all_seated
    assert all(p.axial_offset_m < -0.02 for p in rep.probes)
