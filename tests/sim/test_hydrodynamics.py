"""Pure hydrodynamic functions and the frame conversions they rely on."""

from __future__ import annotations

import numpy as np
import pytest

from iauv_toolbox.geometry.rotations import rpy_to_matrix
from sim.frames import (
    matrix_to_quat,
    mj_to_ned,
    ned_to_mj,
    quat_mj_to_ned,
    quat_ned_to_mj,
    quat_to_matrix,
    rot_mj_to_ned,
    rot_ned_to_mj,
)
from sim.hydrodynamics import (
    added_mass_residual_wrench,
    damping_wrench,
    relative_twist,
    restoring_wrench,
    split_added_mass,
    submerged_fraction,
    tick_wrench,
)


def test_fast_tick_wrench_equals_the_composed_pure_functions_to_1e_12() -> None:
    """1000 random states: tick_wrench == damping_wrench(relative_twist) + restoring_wrench."""
    rng = np.random.default_rng(0)
    d_lin = np.array([1.0, 2.0, 3.0, 130.0, 130.0, 130.0])
    d_quad = np.array([148.0, 148.0, 148.0, 180.0, 180.0, 180.0])
    cb = np.array([0.01, -0.02, -0.05])
    for _ in range(1000):
        R = rpy_to_matrix(*rng.uniform(-np.pi, np.pi, 3))
        nu = rng.normal(0, 0.5, 6)
        water = rng.normal(0, 0.3, 3)
        B = rng.uniform(900, 1000)
        total, damp, rest = tick_wrench(
            R.ravel().tolist(),
            nu.tolist(),
            water.tolist(),
            d_lin.tolist(),
            d_quad.tolist(),
            961.0,
            B,
            cb.tolist(),
        )
        ref_d = damping_wrench(relative_twist(nu, R.T @ water), d_lin, d_quad)
        ref_r = restoring_wrench(R, 961.0, B, cb)
        assert damp == pytest.approx(ref_d, abs=1e-12, rel=1e-12)
        assert rest == pytest.approx(ref_r, abs=1e-12, rel=1e-12)
        assert total == pytest.approx(ref_d + ref_r, abs=1e-12, rel=1e-12)


def test_restoring_moment_rights_a_rolled_vehicle() -> None:
    """Rolled +0.3 rad (starboard down): buoyancy above the CG gives a negative roll moment."""
    w = restoring_wrench(rpy_to_matrix(0.3, 0.0, 0.0), 961.0, 961.0, np.array([0, 0, -0.05]))
    assert w[3] == pytest.approx(-961.0 * 0.05 * np.sin(0.3), rel=1e-12)
    assert w[:3] == pytest.approx(np.zeros(3), abs=1e-12)


def test_isotropic_added_mass_folds_into_the_body_without_remainder() -> None:
    s = split_added_mass(98.0, [8.0, 8.0, 8.0], [49.0, 49.0, 49.0, 0.0, 0.0, 0.0])
    assert s.body_mass_kg == 147.0
    assert s.body_inertia_kg_m2 == pytest.approx([8.0, 8.0, 8.0])
    assert np.all(s.residual_translational_kg == 0.0)
    aniso = split_added_mass(98.0, [8.0, 8.0, 8.0], [30.0, 60.0, 90.0, 1.0, 2.0, 3.0])
    assert aniso.body_mass_kg == pytest.approx(158.0)
    assert aniso.residual_translational_kg == pytest.approx([-30.0, 0.0, 30.0])
    assert aniso.body_inertia_kg_m2 == pytest.approx([9.0, 10.0, 11.0])


def test_too_anisotropic_added_mass_is_rejected() -> None:
    with pytest.raises(ValueError, match="anisotropic"):
        split_added_mass(10.0, [1, 1, 1], [0.0, 0.0, 300.0, 0, 0, 0])


def test_residual_added_mass_wrench_is_minus_a_times_acceleration_plus_coriolis() -> None:
    a = np.array([10.0, 0.0, -5.0])
    nu = np.array([0.2, 0.1, -0.1, 0.0, 0.0, 0.3])
    nd = np.array([0.5, 0.0, 0.1, 0, 0, 0])
    w = added_mass_residual_wrench(a, nu, nd)
    av = a * nu[:3]
    assert w[:3] == pytest.approx(-a * nd[:3] - np.cross(nu[3:], av))
    assert w[3:] == pytest.approx(-np.cross(nu[:3], av))


def test_submerged_fraction_ramps_through_the_surface() -> None:
    assert submerged_fraction(1.0, 0.3) == 1.0
    assert submerged_fraction(0.0, 0.3) == 0.5
    assert submerged_fraction(-0.3, 0.3) == 0.0


def test_frames_round_trip_and_agree_between_matrix_and_quaternion_to_1e_12() -> None:
    rng = np.random.default_rng(1)
    for _ in range(100):
        R = rpy_to_matrix(*rng.uniform(-3, 3, 3))
        v = rng.normal(size=3)
        assert mj_to_ned(ned_to_mj(v)) == pytest.approx(v, abs=1e-12)
        Rm = rot_ned_to_mj(R)
        assert rot_mj_to_ned(Rm) == pytest.approx(R, abs=1e-12)
        # rotating in MuJoCo then converting == converting then rotating
        assert ned_to_mj(R @ v) == pytest.approx(Rm @ ned_to_mj(v), abs=1e-12)
        q = matrix_to_quat(R)
        assert quat_to_matrix(quat_ned_to_mj(q)) == pytest.approx(Rm, abs=1e-12)
        assert quat_mj_to_ned(quat_ned_to_mj(q)) == pytest.approx(q, abs=1e-12)


def test_ned_down_is_mujoco_minus_z_and_east_is_minus_y() -> None:
    assert ned_to_mj([0.0, 0.0, 1.0]) == pytest.approx([0.0, 0.0, -1.0])
    assert ned_to_mj([0.0, 1.0, 0.0]) == pytest.approx([0.0, -1.0, 0.0])
