"""Thruster allocation: TAM from geometry, pseudo-inverse, priority scaling, thruster model."""

from __future__ import annotations

import numpy as np
import pytest

from iauv_toolbox.config import load_config
from iauv_toolbox.control.allocation import Allocator, max_step
from iauv_toolbox.types import BodyWrench


@pytest.fixture(scope="module")
def alloc() -> Allocator:
    cfg = load_config()
    return Allocator(cfg.vehicle, cfg.control.allocation)


def test_tam_column_is_direction_and_moment_of_each_thruster_to_1e_12(alloc: Allocator) -> None:
    """Surge port at (-0.33, -0.259, -0.021) pushing +x: [1 0 0 0 -0.021 0.259]."""
    np.testing.assert_allclose(alloc.tam[:, 0], [1, 0, 0, 0, -0.021, 0.259], atol=1e-12)


def test_unsaturated_wrench_is_produced_exactly_to_1e_9(alloc: Allocator) -> None:
    """X 40 N, Y 10 N, Z -20 N, N 5 N m within limits: T f equals the request (K free)."""
    tau = np.array([40.0, 10.0, -20.0, 0.0, 0.0, 5.0])
    res = alloc.solve(tau)
    np.testing.assert_allclose(res.achieved[[0, 1, 2, 4, 5]], tau[[0, 1, 2, 4, 5]], atol=1e-9)
    assert not res.saturated


def test_forces_and_setpoints_map_back_through_the_thruster_model_to_1e_9(alloc: Allocator) -> None:
    res = alloc.solve(np.array([60.0, -30.0, 15.0, 0.0, 0.0, -8.0]))
    np.testing.assert_allclose(alloc.thruster_model.force(res.setpoints), res.forces_n, atol=1e-9)


def test_saturating_request_keeps_forces_within_thruster_limits(alloc: Allocator) -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        tau = rng.normal(scale=[300, 150, 300, 0, 0, 80])
        f = alloc.solve(tau).forces_n
        assert np.all(f <= alloc.force_max_n + 1e-9) and np.all(f >= alloc.force_min_n - 1e-9)


def test_saturation_scales_axes_so_each_keeps_its_sign_never_distorts(alloc: Allocator) -> None:
    """Every produced axis is a fraction in [0, 1] of its request (1e-9): no sign flips and no
    cross-talk, unlike per-thruster clipping."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        tau = rng.normal(scale=[300, 150, 300, 0, 0, 80])
        res = alloc.solve(tau)
        for i in (0, 1, 2, 5):
            frac = res.achieved[i] / tau[i]
            assert -1e-9 <= frac <= 1.0 + 1e-9
            np.testing.assert_allclose(res.achieved[i], res.axis_scale[i] * tau[i], atol=1e-9)


def _strict() -> Allocator:
    strict = {"reserve": {"x": 0.0, "y": 0.0}}
    cfg = load_config(overrides={"control": {"allocation": strict}})
    return Allocator(cfg.vehicle, cfg.control.allocation)


def test_yaw_has_priority_over_surge_when_both_saturate() -> None:
    """Strict priority (no reserve): X 300 N (above the 190 N limit) with N 40 N m: yaw is met
    in full, X is reduced."""
    res = _strict().solve(np.array([300.0, 0.0, 0.0, 0.0, 0.0, 40.0]))
    np.testing.assert_allclose(res.achieved[5], 40.0, atol=1e-9)
    assert 0.0 < res.achieved[0] < 190.0


def test_surge_keeps_its_reserve_when_yaw_saturates(alloc: Allocator) -> None:
    """Turning at full yaw moment while X is asked for (the default 25 % surge reserve): X
    gets 25 % of each surge thruster's range (2 x 0.25 x 95 N = 47.5 N forward, 52.5 N back)
    and yaw what is left, in its direction; strict priority gives X nothing."""
    lo, hi = alloc.max_wrench()
    for x in (300.0, -300.0):
        tau = np.array([x, 0.0, 0.0, 0.0, 0.0, hi[5]])
        res = alloc.solve(tau)
        want = 47.5 if x > 0 else -52.5
        np.testing.assert_allclose(res.achieved[0], want, atol=1e-6)
        assert 0.5 * hi[5] < res.achieved[5] < hi[5]  # yaw keeps most, never flips
        f = res.forces_n
        assert np.all(f <= alloc.force_max_n + 1e-9) and np.all(f >= alloc.force_min_n - 1e-9)
        strict = _strict().solve(tau)
        # strict: yaw takes the pair; X only the 10 N between a thruster's 95 N forward and
        # 105 N reverse limit, never the sign that yaw already pins at its limit
        assert abs(strict.achieved[0]) <= 20.0 + 1e-6 and abs(strict.achieved[5] - hi[5]) < 1e-6


def test_sway_is_met_in_full_while_yaw_saturates(alloc: Allocator) -> None:
    """Turning at full yaw moment while sway is asked for (the default sway reserve, 100 %):
    Y is produced in full and yaw loses at most the sway thruster's own moment (0.063 m arm,
    6.6 N m at 105 N) with the surge pair's share that cancels it. Strict priority gives Y
    nothing when the sway thruster's moment opposes the saturated yaw (starboard force with
    yaw to starboard, port with port), as any such force moves N off its limit (seeds 7014, 7044:
    sway dropped for seconds while turning at a search viewpoint, the vehicle drifted 0.6 m
    past it into the tank wall)."""
    lo, hi = alloc.max_wrench()
    for y, n in ((80.0, hi[5]), (-80.0, hi[5]), (80.0, lo[5]), (-80.0, lo[5])):
        tau = np.array([0.0, y, 0.0, 0.0, 0.0, n])
        res = alloc.solve(tau)
        np.testing.assert_allclose(res.achieved[1], y, atol=1e-6)
        assert 0.75 * abs(n) < abs(res.achieved[5]) <= abs(n) + 1e-9
        assert np.sign(res.achieved[5]) == np.sign(n)
        f = res.forces_n
        assert np.all(f <= alloc.force_max_n + 1e-9) and np.all(f >= alloc.force_min_n - 1e-9)
        strict = _strict().solve(tau)
        arm = alloc.tam[5, 4]  # the sway thruster's N per N of thrust: -0.063 m
        if np.sign(arm * y) != np.sign(n):
            assert abs(strict.achieved[1]) < 1e-6 and abs(strict.achieved[5] - n) < 1e-6


def test_priority_order_is_configurable() -> None:
    """With X first, the same request keeps X at its full 190 N and cuts yaw."""
    cfg = load_config(overrides={"control": {"allocation": {"priority": ["x", "n", "y", "z"]}}})
    a = Allocator(cfg.vehicle, cfg.control.allocation)
    res = a.solve(np.array([190.0, 0.0, 0.0, 0.0, 0.0, 40.0]))
    np.testing.assert_allclose(res.achieved[0], 190.0, atol=1e-9)
    assert res.achieved[5] < 1.0


def test_max_wrench_comes_from_the_thruster_limits_to_1e_6(alloc: Allocator) -> None:
    """Two 95 N / 105 N surge thrusters: X in [-210, 190] N; one sway thruster: Y in [-105, 95]."""
    lo, hi = alloc.max_wrench()
    np.testing.assert_allclose([lo[0], hi[0], lo[1], hi[1]], [-210, 190, -105, 95], atol=1e-6)
    assert 40.0 < hi[5] < 55.0  # REFERENCE §2: yaw authority about 46 N m


def test_max_step_stops_at_the_first_thruster_limit_to_1e_12() -> None:
    a = max_step(
        np.array([50.0, 0.0]), np.array([100.0, -10.0]), -np.full(2, 100.0), np.full(2, 100.0)
    )
    assert abs(a - 0.5) < 1e-12


def test_allocate_returns_a_stamped_thruster_command(alloc: Allocator) -> None:
    cmd = alloc.allocate(BodyWrench(x_n=40.0), stamp_s=3.5)
    assert cmd.stamp_s == 3.5 and cmd.setpoints.shape == (alloc.n_thrusters,)


def test_non_finite_wrench_is_rejected_and_counted(alloc: Allocator) -> None:
    before = alloc.rejected_inputs
    with pytest.raises(ValueError, match="wrench"):
        alloc.solve(np.array([np.nan, 0, 0, 0, 0, 0]))
    assert alloc.rejected_inputs == before + 1
