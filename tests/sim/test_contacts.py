"""Contact classification: seated test, probe-in-funnel contacts, hull/frame collisions."""

from __future__ import annotations

import logging

import mujoco
import numpy as np
import pytest

from iauv_toolbox.config import Config
from iauv_toolbox.geometry.layout import docked_distance_m, panel_frame, pose_in_front
from iauv_toolbox.types import BodyWrench, NedPose
from sim import Simulator
from sim.contacts import ContactMonitor


def _pose_at(cfg: Config, distance_m: float, dy_m: float = 0.0, dz_m: float = 0.0) -> NedPose:
    _, Rp = panel_frame(cfg.panel)
    p, yaw = pose_in_front(cfg.panel, distance_m)
    p = p + dy_m * Rp[:, 1] + dz_m * Rp[:, 2]
    return NedPose(*(float(v) for v in p), 0.0, 0.0, yaw)


def _report_at(sim: Simulator, pose: NedPose):  # type: ignore[no-untyped-def]
    sim.reset(pose)
    mon = ContactMonitor(sim.model, sim.cfg)
    mujoco.mj_forward(sim.model, sim.data)
    return mon.report(sim.data)


def test_seated_flags_follow_tip_geometry_with_1cm_tolerance(sim: Simulator, cfg: Config) -> None:
    """At the docked distance all probes are seated; 2 cm short (beyond the 1 cm axial
    tolerance) or 1.5 cm sideways (beyond the 1 cm radial tolerance) none is."""
    d = docked_distance_m(cfg.vehicle, cfg.panel)
    g = cfg.panel.funnel_geometry
    assert _report_at(sim, _pose_at(cfg, d)).all_seated
    near = _report_at(sim, _pose_at(cfg, d + 0.5 * g.seat_axial_tolerance_m))
    assert near.all_seated
    short = _report_at(sim, _pose_at(cfg, d + 2.0 * g.seat_axial_tolerance_m))
    assert not any(short.seated.values())
    aside = _report_at(sim, _pose_at(cfg, d, dy_m=1.5 * g.seat_radial_tolerance_m))
    assert not any(aside.seated.values())
    assert short.probes[0].axial_offset_m == pytest.approx(
        -2.0 * g.seat_axial_tolerance_m, abs=1e-6
    )


def test_pushed_probes_touch_their_own_funnels_only(sim: Simulator, cfg: Config) -> None:
    """Pushed in from the pre-docking point: three probe-in-funnel contacts, no strikes."""
    sim.reset(_pose_at(cfg, cfg.mission.predock_distance_m, dy_m=0.03))
    sim.set_external_wrench(BodyWrench(x_n=40.0))
    sim.advance(4.0)
    rep = sim.contact_report()
    assert rep.probes_in_funnel_contact == 3
    assert [p.funnel for p in rep.probes] == [f.name for f in cfg.panel.funnels]
    assert rep.probe_strikes == 0 and rep.collision_events == 0


def test_hull_driven_into_pedestal_is_a_logged_collision(
    sim: Simulator, cfg: Config, caplog: pytest.LogCaptureFixture
) -> None:
    """15 cm sideways at 0.85 m (hull nose 10 cm short of the pedestal face), pushed in: the port hull hits the pedestal; the event is
    counted, logged with its time (> 0) and geom names, and hull_collision is set."""
    sim.reset(_pose_at(cfg, 0.85, dy_m=0.15))
    sim.set_external_wrench(BodyWrench(x_n=40.0))
    with caplog.at_level(logging.WARNING, logger="sim.contacts"):
        sim.advance(3.0)
    rep = sim.contact_report()
    assert rep.collision_events >= 1
    ev = [e for e in rep.events if e.kind == "collision"]
    assert ev[0].world_geom == "pedestal" and ev[0].vehicle_geom == "port"
    assert 0.0 < ev[0].stamp_s < 3.0
    assert ev[0].normal_force_n > 0.0
    assert rep.hull_collision
    assert any("COLLISION" in r.message and "pedestal" in r.message for r in caplog.records)


def test_hull_on_tank_floor_is_a_collision_and_clears_when_lifted(
    sim: Simulator, cfg: Config
) -> None:
    """Pushed down 100 N onto the floor: a collision with tank_floor; lifted off, the current
    flag clears while the count keeps the event."""
    floor = cfg.tank.size_m[2]
    sim.reset(NedPose(5.0, 4.0, floor - 0.55, 0.0, 0.0, 0.0))
    sim.set_external_wrench(BodyWrench(z_n=100.0))
    sim.advance(3.0)
    rep = sim.contact_report()
    assert rep.hull_collision
    assert any(e.world_geom == "tank_floor" for e in rep.events)
    n = rep.collision_events
    sim.set_external_wrench(BodyWrench(z_n=-100.0))
    sim.advance(6.0)
    rep2 = sim.contact_report()
    assert not rep2.hull_collision
    assert rep2.collision_events == n


def test_reset_clears_events(sim: Simulator, cfg: Config) -> None:
    sim.reset(NedPose(5.0, 4.0, cfg.tank.size_m[2] - 0.55, 0.0, 0.0, 0.0))
    sim.set_external_wrench(BodyWrench(z_n=100.0))
    sim.advance(2.0)
    assert sim.contact_report().collision_events >= 1
    sim.reset(NedPose(5.0, 4.0, 2.0, 0.0, 0.0, 0.0))
    sim.advance(0.1)
    rep = sim.contact_report()
    assert rep.collision_events == 0 and rep.events == ()
    assert np.isfinite([p.axial_offset_m for p in rep.probes]).all()
