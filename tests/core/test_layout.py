"""The docking layout check that runs when a configuration loads (paper §3, §7 geometry)."""

from __future__ import annotations

import numpy as np
import pytest

from iauv_toolbox.config import Config, ConfigError, load_config
from iauv_toolbox.geometry.layout import (
    docked_distance_m,
    mouth_gap_m,
    pose_in_front,
    visible_fraction,
)


def test_default_layout_sees_whole_target_at_approach_point() -> None:
    cfg = Config()
    assert visible_fraction(cfg.vehicle, cfg.panel, cfg.mission.approach_distance_m) == 1.0


def test_default_layout_probes_just_short_of_mouths_at_predock() -> None:
    """At 0.7 m the probe tips are 1-10 cm short of the funnel mouths (default 4 cm)."""
    cfg = Config()
    gap = mouth_gap_m(cfg.vehicle, cfg.panel, cfg.mission.predock_distance_m)
    assert 0.01 <= gap <= 0.10
    assert gap == pytest.approx(0.04, abs=1e-9)


def test_seated_distance_is_tip_to_throat() -> None:
    cfg = Config()
    assert docked_distance_m(cfg.vehicle, cfg.panel) == pytest.approx(0.56, abs=1e-9)


def test_pose_in_front_follows_panel_heading() -> None:
    cfg = load_config(overrides={"panel": {"pose": {"yaw_deg": 90.0}}})
    p, yaw = pose_in_front(cfg.panel, 2.0)
    assert yaw == pytest.approx(np.pi / 2)
    # facing east: 2 m west of the target
    assert p == pytest.approx([cfg.panel.pose.north_m, cfg.panel.pose.east_m - 2.0, 3.0])


def test_narrow_lens_that_misses_target_at_two_metres_is_rejected() -> None:
    """11 deg x 4 deg (a 640 x 240 px sensor) sees 0.35 x 0.13 m at 1.8 m: not the 0.24 m height."""
    with pytest.raises(ConfigError, match="approach point the camera sees only"):
        load_config(overrides={"vehicle": {"camera": {"hfov_deg": 11.0, "height_px": 240}}})


def test_probes_touching_funnels_at_predock_are_rejected() -> None:
    with pytest.raises(ConfigError, match="probe tips are"):
        load_config(overrides={"panel": {"funnel_geometry": {"mouth_setback_m": 0.20}}})


def test_misaligned_probe_is_rejected() -> None:
    funnels = [f.model_dump() for f in Config().panel.funnels]
    funnels[2]["center_yz_m"] = [0.05, 0.5]
    with pytest.raises(ConfigError, match="off the axis of funnel_bottom"):
        load_config(overrides={"panel": {"funnels": funnels}})


def test_hull_hitting_pedestal_is_rejected() -> None:
    with pytest.raises(ConfigError, match="touches pedestal"):
        load_config(overrides={"panel": {"target": {"width_m": 0.6}}})


def test_camera_too_close_to_see_target_at_predock_is_rejected() -> None:
    with pytest.raises(ConfigError, match="pre-docking point the camera sees"):
        load_config(overrides={"vehicle": {"camera": {"position_m": [0.6, 0.0, 0.0]}}})


def test_target_wide_enough_for_a_hull_to_steer_the_capture_is_rejected() -> None:
    """The earlier 0.40 x 0.30 m target left the upper hulls 7.5 cm of lateral clearance: a
    vehicle 1.25 x the mouth radius off sideways would have hit the pedestal with a hull and
    slid in along it, so the structure, not the funnels, decided the capture."""
    with pytest.raises(ConfigError, match="port touches pedestal"):
        load_config(overrides={"panel": {"target": {"width_m": 0.40, "height_m": 0.30}}})


def test_capture_envelope_is_checked_in_every_direction() -> None:
    """A narrower, taller target (0.28 x 0.30 m) clears the upper hulls sideways, but its lower
    edge is 0.15 m below the centre line: moved up by 1.25 x the mouth radius (10 cm), the
    bottom hull (its top 0.245 m below the centre line) reaches it."""
    with pytest.raises(ConfigError, match="bottom touches pedestal"):
        load_config(overrides={"panel": {"target": {"width_m": 0.28, "height_m": 0.30}}})
