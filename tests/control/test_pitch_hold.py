"""Pitch levelling with the heave pair (``control.pitch_hold``), both back ends, in MuJoCo.

A centre of buoyancy 4 mm ahead of the modelled one (the hard profile's bound) tilts the
passive vehicle to atan(0.004 / 0.05) = 4.57 deg (its metacentric height is 5 cm); levelled,
it holds 0.2 deg within 5 s and still seats every probe with the 40 N push.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from closed_loop_harness import BACKENDS, ClosedLoop

from iauv_toolbox.config import ConfigError, load_config
from iauv_toolbox.control.pitch_hold import PitchHold
from iauv_toolbox.geometry.layout import pose_in_front
from iauv_toolbox.interfaces.controller import ForceRequest, WaypointRequest
from iauv_toolbox.types import BodyTwist, NedPose, VehicleState

MakeLoop = Callable[..., ClosedLoop]
COB_X_M = 0.004
TRIM_DEG = math.degrees(math.atan(COB_X_M / 0.05))  # 4.57 deg, passive


def _trimmed(enabled: bool) -> dict[str, Any]:
    return {
        "control": {"pitch_hold": {"enabled": enabled}},
        "sim": {"plant": {"center_of_buoyancy_offset_m": [COB_X_M, 0.0, 0.0]}},
    }


def _at_predock(loop: ClosedLoop) -> tuple[np.ndarray, float]:
    cfg = loop.cfg
    p, yaw = pose_in_front(cfg.panel, cfg.mission.predock_distance_m)
    loop.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))
    return p, yaw


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_trimmed_vehicle_is_held_level_and_still_seats(
    closed_loop: MakeLoop, backend: str
) -> None:
    loop = closed_loop(backend, _trimmed(True))
    p, yaw = _at_predock(loop)
    tr = loop.run(WaypointRequest(float(p[0]), float(p[1]), float(p[2]), yaw), 10.0)
    pitch = np.degrees(tr.rpy[tr.after(5.0), 1])
    assert np.abs(pitch).max() <= 0.2, f"pitch {pitch.min():.2f}..{pitch.max():.2f} deg"
    # the levelling moment is made by the heave pair, within their limits, nothing scaled
    res = [loop.allocator.solve(w) for w in tr.wrench[tr.after(5.0)]]
    assert all(not r.saturated for r in res)
    loop.run(ForceRequest(loop.cfg.mission.push_force_n, float(p[2]), yaw), 10.0)
    report = loop.sim.contact_report()
    assert all(pr.seated for pr in report.probes), report.probes
    assert report.collision_events == 0


def test_without_it_the_same_vehicle_tilts_to_its_trim(closed_loop: MakeLoop) -> None:
    """The plant's physics the test above relies on: passive, the 4 mm trim error tilts the
    vehicle to 4.57 deg (within 0.2 deg after 15 s; the pitch mode settles in ~3 s)."""
    loop = closed_loop("pid", _trimmed(False))
    p, yaw = _at_predock(loop)
    tr = loop.run(WaypointRequest(float(p[0]), float(p[1]), float(p[2]), yaw), 15.0)
    assert abs(math.degrees(tr.rpy[-1, 1]) - TRIM_DEG) <= 0.2, math.degrees(tr.rpy[-1, 1])
    assert np.allclose(tr.wrench[:, 4], 0.0)  # no levelling moment asked for


def test_the_moment_opposes_the_tilt_and_its_rate_and_is_bounded() -> None:
    cfg = load_config(overrides={"control": {"pitch_hold": {"enabled": True}}})
    ph = cfg.control.pitch_hold
    hold = PitchHold(ph, cfg.control.max_dt_s)
    nose_up = VehicleState(0.0, NedPose(0, 0, 2, 0.0, math.radians(2.0), 0.0))
    m0 = hold.moment(nose_up)
    assert m0 == pytest.approx(-ph.gains.kp * math.radians(2.0), rel=1e-12)  # P on the error
    # still tilted: the integral grows by kp / ti * e per second (used from the next step)
    assert hold.moment(VehicleState(0.1, nose_up.pose)) == pytest.approx(m0, rel=1e-12)
    m2 = hold.moment(VehicleState(0.2, nose_up.pose))
    assert m2 == pytest.approx(m0 * (1.0 + 0.1 / ph.gains.ti_s), rel=1e-9)
    big = VehicleState(0.25, NedPose(0, 0, 2, 0.0, math.radians(30.0), 0.0), BodyTwist(q_rad_s=1))
    assert hold.moment(big) == -ph.max_moment_nm
    disabled = {"control": {"pitch_hold": {"enabled": False}}}
    off = PitchHold(load_config(overrides=disabled).control.pitch_hold, 0.2)
    assert off.moment(nose_up) == 0.0


def test_levelling_without_the_pitch_row_allocated_is_refused_by_name() -> None:
    with pytest.raises(ConfigError, match="control.pitch_hold.enabled"):
        load_config(
            overrides={
                "control": {
                    "pitch_hold": {"enabled": True},
                    "allocation": {"allocated_axes": ["x", "y", "z", "n"]},
                }
            }
        )
