"""The world model: tank, docking structure and funnels where the configuration puts them.

Geometry is probed in the compiled MuJoCo model with ``mj_ray`` (what a probe would meet),
so these tests check the built model, not the XML strings.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.geometry.layout import panel_frame, structure_boxes
from sim import build_model_xml
from sim.frames import mj_to_ned, ned_to_mj
from sim.mjcf_world import (
    ROLE_FUNNEL,
    ROLE_STRUCTURE,
    ROLE_TANK,
    funnel_max_gap_m,
    funnel_throat_radius_m,
    world_xml,
)

MjPair = tuple[mujoco.MjModel, mujoco.MjData]


@pytest.fixture(scope="module")
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="module")
def model(cfg: Config) -> MjPair:
    m = mujoco.MjModel.from_xml_string(build_model_xml(cfg))
    d = mujoco.MjData(m)
    # park the vehicle far from everything the rays look at
    d.qpos[:3] = ned_to_mj(np.array([2.0, 4.0, 1.0]))
    mujoco.mj_forward(m, d)
    return m, d


def _ray(model: MjPair, origin_ned: np.ndarray, dir_ned: np.ndarray) -> tuple[float, str]:
    """Distance [m] and geom name of the first collidable world geom along a ray."""
    m, d = model
    gid = np.zeros(1, dtype=np.int32)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "vehicle")
    group = np.array([1, 0, 0, 1, 0, 0], dtype=np.uint8)  # collision geoms (groups 0 and 3)
    dist = mujoco.mj_ray(
        m,
        d,
        ned_to_mj(origin_ned),
        ned_to_mj(dir_ned / np.linalg.norm(dir_ned)),
        group,
        1,
        body,
        gid,
    )
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(gid[0])) or ""
    return float(dist), name


def _panel_point(cfg: Config, x: float, y: float, z: float) -> np.ndarray:
    p0, R = panel_frame(cfg.panel)
    return p0 + R @ np.array([x, y, z])


def test_world_has_every_part_with_a_role(cfg: Config, model: MjPair) -> None:
    m, _ = model
    w = world_xml(cfg)
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)}
    for part in (
        "target",
        "pedestal",
        "back_plate",
        "leg_port",
        "leg_starboard",
        "tvalve_panel",
        "tvalve_handle",
        "hotstab_panel",
        "hotstab_receptacle",
        "perturbation_thruster",
        "tank_floor",
        "tank_wall_north",
    ):
        assert part in names, part
    assert set(w.funnel_geoms) == {f.name for f in cfg.panel.funnels}
    for fu, geoms in w.funnel_geoms.items():
        n = cfg.panel.funnel_geometry.wall_segments
        assert sum("_wall_" in g for g in geoms) == n
        assert f"{fu}_stop" in geoms
        assert all(w.roles[g] == ROLE_FUNNEL for g in geoms)
    assert w.roles["pedestal"] == ROLE_STRUCTURE and w.roles["tank_floor"] == ROLE_TANK
    assert "target" not in w.roles  # the texture plane is visual only


def test_tank_inner_walls_and_floor_at_configured_size_within_1mm(
    cfg: Config, model: MjPair
) -> None:
    n, e, dz = cfg.tank.size_m
    o = np.array([3.0, 2.0, 1.0])
    for direction, expected, wall in (
        ((0, 0, 1), dz - o[2], "tank_floor"),
        ((-1, 0, 0), o[0], "tank_wall_south"),
        ((0, -1, 0), o[1], "tank_wall_west"),
        ((0, 1, 0), e - o[1], "tank_wall_east"),
    ):
        dist, name = _ray(model, o, np.array(direction, float))
        assert name == wall and dist == pytest.approx(expected, abs=1e-3)
    dist, name = _ray(model, np.array([10.0, 1.0, 1.0]), np.array([1.0, 0, 0]))
    assert name == "tank_wall_north" and dist == pytest.approx(n - 10.0, abs=1e-3)


def test_structure_matches_layout_boxes_within_1mm(cfg: Config, model: MjPair) -> None:
    """Pedestal and back plate are where the load-time layout check assumes them."""
    solid, _ = structure_boxes(cfg.panel)
    boxes = {b.name: b for b in solid}
    ped, plate = boxes["pedestal"], boxes["back_plate"]
    # the pedestal face is the target plane; from 1 m in front straight at the target centre
    dist, name = _ray(
        model,
        _panel_point(cfg, -1.0, 0.0, 0.05),
        _panel_point(cfg, 1, 0, 0) - _panel_point(cfg, 0, 0, 0),
    )
    assert name == "pedestal" and dist == pytest.approx(1.0 + ped.lo[0], abs=1e-3)
    # back plate face, between pedestal and funnels
    y = 0.5 * (ped.hi[1] + cfg.panel.funnels[1].center_yz_m[0]) + 0.02
    dist, name = _ray(
        model,
        _panel_point(cfg, -1.0, y, 0.15),
        _panel_point(cfg, 1, 0, 0) - _panel_point(cfg, 0, 0, 0),
    )
    assert name == "back_plate" and dist == pytest.approx(1.0 + plate.lo[0], abs=1e-3)


@pytest.mark.parametrize("index", [0, 1, 2])
def test_funnel_axis_is_open_to_the_back_stop_at_the_throat_within_0p5mm(
    cfg: Config,
    model: MjPair,
    index: int,
) -> None:
    """Along each funnel's axis the first thing met is its back stop, at mouth + length."""
    f = cfg.panel.funnels[index]
    g = cfg.panel.funnel_geometry
    x_axis = _panel_point(cfg, 1, 0, 0) - _panel_point(cfg, 0, 0, 0)
    o = _panel_point(cfg, g.mouth_setback_m - 0.5, *f.center_yz_m)
    dist, name = _ray(model, o, x_axis)
    assert name == f"{f.name}_stop"
    assert dist == pytest.approx(0.5 + g.length_m, abs=5e-4)


@pytest.mark.parametrize("index", [0, 2])
def test_funnel_inner_surface_follows_cone_and_bore_within_1mm(
    cfg: Config,
    model: MjPair,
    index: int,
) -> None:
    """Rays from the axis towards a wall capsule meet it at the cone radius (mid-cone) and
    towards a bore capsule at the throat radius (probe radius + clearance)."""
    f = cfg.panel.funnels[index]
    g = cfg.panel.funnel_geometry
    r_t = funnel_throat_radius_m(cfg, index)
    x_cone_end = g.mouth_setback_m + g.length_m - g.throat_length_m
    x_mid = 0.5 * (g.mouth_setback_m + x_cone_end)
    r_mid = 0.5 * (g.mouth_radius_m + r_t)
    _, R = panel_frame(cfg.panel)
    for x, phi, r_expected, part in (
        (x_mid, 0.0, r_mid, "_wall_"),  # toward wall capsule 0
        (
            x_cone_end + 0.5 * g.throat_length_m,
            math.pi / g.wall_segments,
            r_t,
            "_bore_",
        ),  # bore capsule 0
    ):
        o = _panel_point(cfg, x, *f.center_yz_m)
        d = R @ np.array([0.0, math.cos(phi), math.sin(phi)])
        dist, name = _ray(model, o, d)
        assert name.startswith(f.name) and part in name, name
        # a wall capsule's inner surface contains the cone's generator line, so the radial
        # ray meets it at the cone's radius; a bore capsule's at the throat radius
        assert dist == pytest.approx(r_expected, abs=1e-3)


def test_funnel_wall_gaps_smaller_than_probe_diameter(cfg: Config) -> None:
    """Default wall: the largest gap between capsules (at the mouth) is under the probe's
    diameter, so a probe cannot slip between them."""
    for i, pr in enumerate(cfg.vehicle.probes):
        assert funnel_max_gap_m(cfg.panel, funnel_throat_radius_m(cfg, i)) < 2.0 * pr.radius_m


def test_open_funnel_wall_is_rejected_with_a_clear_message() -> None:
    c = load_config(overrides={"panel": {"funnel_geometry": {"wall_segments": 8}}})
    with pytest.raises(ValueError, match="slip through"):
        world_xml(c)


def test_perturbation_thruster_nozzle_at_configured_panel_position_within_1mm(
    cfg: Config,
    model: MjPair,
) -> None:
    m, d = model
    p = cfg.sim.perturbation
    gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "perturbation_thruster")
    dirn = np.array(p.direction_panel) / np.linalg.norm(p.direction_panel)
    centre = mj_to_ned(d.geom_xpos[gid])
    nozzle = _panel_point(cfg, *p.position_panel_m)
    axis = mj_to_ned(d.geom_xmat[gid].reshape(3, 3)[:, 2])
    half = m.geom_size[gid, 1]
    _, R = panel_frame(cfg.panel)
    ends = [centre + half * axis, centre - half * axis]
    assert min(np.linalg.norm(e - nozzle) for e in ends) < 1e-3
    assert abs(abs(axis @ (R @ dirn)) - 1.0) < 1e-6


def test_the_default_tank_fixture_encloses_the_perturbation_thruster(
    cfg: Config, model: MjPair
) -> None:
    """``tank.fixtures`` (what the mission keeps its viewpoints clear of) holds the
    perturbation thruster the simulator builds at the default panel pose: in plan view every
    point of its duct and post (cylinders: axis end points plus radius) lies within the
    fixture's radius of its centre."""
    m, d = model
    (fixture,) = cfg.tank.fixtures
    centre = np.array([fixture.north_m, fixture.east_m])
    names = ("perturbation_thruster", "perturbation_thruster_post")
    for name in names:
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert g >= 0, name
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
        radius, half_length = m.geom_size[g][:2]
        axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
        for end in (d.geom_xpos[g] + half_length * axis, d.geom_xpos[g] - half_length * axis):
            ned = mj_to_ned(end)
            assert np.linalg.norm(ned[:2] - centre) + radius <= fixture.radius_m, name
