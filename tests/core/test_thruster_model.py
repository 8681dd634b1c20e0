"""Thruster setpoint <-> force map shared by simulator and allocator."""

from __future__ import annotations

import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.control.thruster_model import ThrusterModel


def test_full_setpoint_gives_rated_forces() -> None:
    tm = ThrusterModel(Config().vehicle)
    assert tm.force(np.ones(5)) == pytest.approx(np.full(5, 95.0))
    assert tm.force(-np.ones(5)) == pytest.approx(np.full(5, -105.0))


def test_force_is_quadratic_in_setpoint() -> None:
    tm = ThrusterModel(Config().vehicle)
    assert tm.force(np.full(5, 0.5)) == pytest.approx(np.full(5, 95.0 / 4))


@pytest.mark.parametrize("deadband", [0.0, 0.1])
def test_setpoint_inverts_force_to_1e_9(deadband: float) -> None:
    cfg = load_config(overrides={"vehicle": {"thruster_model": {"deadband": deadband}}})
    tm = ThrusterModel(cfg.vehicle)
    f = np.array([-100.0, -3.0, 0.0, 2.5, 90.0])
    assert tm.force(tm.setpoint(f)) == pytest.approx(f, abs=1e-9)


def test_setpoint_saturates_beyond_limits() -> None:
    tm = ThrusterModel(Config().vehicle)
    s = tm.setpoint(np.array([500.0, -500.0, 0.0, 0.0, 0.0]))
    assert s[:2] == pytest.approx([1.0, -1.0])


def test_wrong_shape_and_nan_are_rejected() -> None:
    tm = ThrusterModel(Config().vehicle)
    with pytest.raises(ValueError, match=r"shape \(5,\)"):
        tm.force(np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        tm.setpoint(np.array([0, 0, np.nan, 0, 0]))
