"""Hydrodynamic and hydrostatic forces on the vehicle (Fossen 2011), as pure functions.

All wrenches are body-frame (FRD) 6-vectors ``[X, Y, Z, K, M, N]`` about the centre of
gravity (the body origin); velocities are body twists ``[u, v, w, p, q, r]``.

What the simulator does with them (see :class:`sim.simulator.Simulator`):

* **Added mass.** The translational added mass is folded into MuJoCo's body mass as its
  mean ``a = mean(M_A[0:3])`` and the rotational added mass into the principal inertia
  (:func:`split_added_mass`). For an isotropic translational part (the default 49 kg) and a
  current that is constant in NED this is *exact*, added-mass Coriolis included: with
  ``nu_r = nu - nu_c``, Fossen's ``M_A nu_r' + C_A(nu_r) nu_r`` reduces to
  ``a (v' + w x v)`` (the Munk moment ``-S(a v_r) v_r`` vanishes), which is exactly what a
  rigid body of mass ``m + a`` integrates; likewise ``-S((I + A_rot) w) w`` for the rotation.
  The anisotropic remainder ``M_A[0:3] - a`` (zero by default) is applied explicitly by
  :func:`added_mass_residual_wrench` from a finite-difference acceleration of the previous
  control tick. Neglected: the added-mass term of a *time-varying* current (``a nu_c'``,
  tiny for the slow current model), off-diagonal added mass, and added mass coupling
  translation with rotation.
* **Gravity and buoyancy act on the physical mass only**: MuJoCo's gravity is switched off,
  the weight ``m g`` is applied at the CG and the buoyancy at the centre of buoyancy
  (:func:`restoring_wrench`), so the restoring moment keeps roll and pitch level.
* **Damping** ``-D(nu_r) nu_r`` with ``D = diag(d_lin + d_quad |nu_r|)`` acts on the velocity
  relative to the water (current plus the perturbation jet) (:func:`damping_wrench`).
  The linear rotational part is given to MuJoCo as joint damping, so ``implicitfast``
  integrates it implicitly every step (rotation is the stiffest term: 130 / 8 = 16 s^-1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def _vec(a: ArrayLike, n: int, name: str) -> FloatArray:
    if type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (n,):
        return a  # fast path: the simulator calls these every tick
    v = np.asarray(a, dtype=np.float64)
    if v.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), has {v.shape}")
    return v


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b for 3-vectors (np.cross costs ten times more for one pair)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


@dataclass(frozen=True)
class AddedMassSplit:
    """How the added mass is shared between MuJoCo's body inertia and explicit forces."""

    body_mass_kg: float
    """Mass given to MuJoCo: dry mass + mean translational added mass [kg]."""
    body_inertia_kg_m2: FloatArray
    """Principal inertia given to MuJoCo: rigid-body + rotational added mass (3,) [kg m^2]."""
    residual_translational_kg: FloatArray
    """Translational added mass not folded in, applied explicitly (3,) [kg]."""


def split_added_mass(
    mass_kg: float, inertia_kg_m2: ArrayLike, added_mass: ArrayLike
) -> AddedMassSplit:
    """Fold the added mass into the rigid body as far as MuJoCo's scalar mass allows.

    Parameters
    ----------
    mass_kg : float
        Dry (rigid-body) mass [kg].
    inertia_kg_m2 : array (3,)
        Principal moments of inertia about the CG, body axes [kg m^2].
    added_mass : array (6,)
        Added-mass diagonal [kg, kg, kg, kg m^2, kg m^2, kg m^2].

    Raises
    ------
    ValueError
        If the anisotropic remainder is so large (> half the folded mass on some axis) that
        its explicit application could destabilise the integration.
    """
    I = _vec(inertia_kg_m2, 3, "inertia_kg_m2")
    ma = _vec(added_mass, 6, "added_mass")
    mean_t = float(np.mean(ma[:3]))
    body_mass = mass_kg + mean_t
    residual = ma[:3] - mean_t
    if np.any(np.abs(residual) > 0.5 * body_mass):
        raise ValueError(
            f"added_mass translational part {ma[:3].tolist()} is too anisotropic for this "
            f"simulator (remainder {residual.tolist()} kg exceeds half of {body_mass:.1f} kg)"
        )
    return AddedMassSplit(body_mass, I + ma[3:], residual)


def relative_twist(nu: ArrayLike, water_velocity_body: ArrayLike) -> FloatArray:
    """Body twist relative to the water: ``nu_r = nu - [v_c, 0, 0, 0]`` (irrotational water).

    Parameters
    ----------
    nu : array (6,)
        Body twist over ground [m/s, rad/s].
    water_velocity_body : array (3,)
        Water velocity at the vehicle in the body frame [m/s].
    """
    nu_r = _vec(nu, 6, "nu").copy()
    nu_r[:3] -= _vec(water_velocity_body, 3, "water_velocity_body")
    return nu_r


def damping_wrench(nu_r: ArrayLike, d_lin: ArrayLike, d_quad: ArrayLike) -> FloatArray:
    """Damping wrench ``-D(nu_r) nu_r``, ``D = diag(d_lin + d_quad |nu_r|)`` [N, N m].

    Parameters
    ----------
    nu_r : array (6,)
        Body twist relative to the water [m/s, rad/s].
    d_lin, d_quad : array (6,)
        Linear [N s/m, N m s/rad] and quadratic [N s^2/m^2, N m s^2/rad^2] coefficients.
    """
    v = _vec(nu_r, 6, "nu_r")
    return -(_vec(d_lin, 6, "d_lin") + _vec(d_quad, 6, "d_quad") * np.abs(v)) * v


def submerged_fraction(cb_depth_m: float, transition_m: float) -> float:
    """Share of the buoyancy acting when the centre of buoyancy is at ``cb_depth_m`` [-].

    1 when the CB is deeper than ``transition_m``, 0 when it is ``transition_m`` above the
    surface, linear in between (a crude stand-in for the hull breaking the surface).
    """
    return min(1.0, max(0.0, 0.5 + 0.5 * cb_depth_m / transition_m))


def restoring_wrench(
    R_ned_body: ArrayLike,
    weight_n: float,
    buoyancy_n: float,
    cb_body_m: ArrayLike,
) -> FloatArray:
    """Weight at the CG and buoyancy at the CB as a body wrench about the CG, ``-g(eta)``.

    Parameters
    ----------
    R_ned_body : array (3, 3)
        Body-to-NED rotation.
    weight_n : float
        Weight of the dry mass ``m g`` [N] (acts down at the CG).
    buoyancy_n : float
        Buoyancy [N] (acts up at the centre of buoyancy).
    cb_body_m : array (3,)
        Centre of buoyancy relative to the CG, body frame [m].
    """
    R = np.asarray(R_ned_body, dtype=np.float64)
    down_body = R[2, :]  # R^T [0, 0, 1]: NED down in body coordinates
    f_w = weight_n * down_body
    f_b = -buoyancy_n * down_body
    out = np.empty(6)
    out[:3] = f_w + f_b
    out[3:] = _cross(_vec(cb_body_m, 3, "cb_body_m"), f_b)
    return out


def added_mass_residual_wrench(
    residual_kg: ArrayLike, nu_r: ArrayLike, nu_r_dot: ArrayLike
) -> FloatArray:
    """Wrench of the translational added mass not folded into MuJoCo's body mass.

    ``-(A nu_r' + C_A(nu_r) nu_r)`` for ``A = diag(residual, 0, 0, 0)``: force
    ``-A v_r' - w x (A v_r)`` and Munk moment ``-v_r x (A v_r)`` (Fossen 2011, eq. 6.43).

    Parameters
    ----------
    residual_kg : array (3,)
        Translational added mass not in the body mass [kg].
    nu_r : array (6,)
        Body twist relative to the water [m/s, rad/s].
    nu_r_dot : array (6,)
        Its body-frame time derivative (only the first three are used) [m/s^2].
    """
    a = _vec(residual_kg, 3, "residual_kg")
    nr = _vec(nu_r, 6, "nu_r")
    nd = _vec(nu_r_dot, 6, "nu_r_dot")
    av = a * nr[:3]
    out = np.empty(6)
    out[:3] = -a * nd[:3] - _cross(nr[3:], av)
    out[3:] = -_cross(nr[:3], av)
    return out


def tick_wrench(
    R: tuple[float, ...] | list[float],
    nu: tuple[float, ...] | list[float],
    water_ned: tuple[float, ...] | list[float],
    d_lin: tuple[float, ...] | list[float],
    d_quad: tuple[float, ...] | list[float],
    weight_n: float,
    buoyancy_n: float,
    cb: tuple[float, ...] | list[float],
) -> tuple[list[float], list[float], list[float]]:
    """Damping + restoring body wrench in plain floats, the simulator's per-tick hot path.

    Same result as :func:`relative_twist` -> :func:`damping_wrench` plus
    :func:`restoring_wrench` (``tests/sim/test_hydrodynamics.py`` checks they agree to 1e-12),
    without numpy's per-call overhead on 3- and 6-vectors.

    Parameters
    ----------
    R : 9 floats
        Body-to-NED rotation, row-major.
    nu : 6 floats
        Body twist over ground [m/s, rad/s].
    water_ned : 3 floats
        Water velocity at the vehicle, NED [m/s].
    d_lin, d_quad : 6 floats
        Damping coefficients (see :func:`damping_wrench`).
    weight_n, buoyancy_n : float
        Weight at the CG and buoyancy at the CB [N].
    cb : 3 floats
        Centre of buoyancy, body frame [m].

    Returns
    -------
    (total, damping, restoring) : three lists of 6 floats [N, N m]
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    wn, we, wd = water_ned
    # water velocity in the body frame: R^T w
    wb0 = r00 * wn + r10 * we + r20 * wd
    wb1 = r01 * wn + r11 * we + r21 * wd
    wb2 = r02 * wn + r12 * we + r22 * wd
    rel = (nu[0] - wb0, nu[1] - wb1, nu[2] - wb2, nu[3], nu[4], nu[5])
    damp = [-(d_lin[i] + d_quad[i] * abs(rel[i])) * rel[i] for i in range(6)]
    # -g(eta): weight down at the CG, buoyancy up at the CB; NED down in body = row 2 of R
    net = weight_n - buoyancy_n
    fb0, fb1, fb2 = -buoyancy_n * r20, -buoyancy_n * r21, -buoyancy_n * r22
    c0, c1, c2 = cb
    rest = [
        net * r20,
        net * r21,
        net * r22,
        c1 * fb2 - c2 * fb1,
        c2 * fb0 - c0 * fb2,
        c0 * fb1 - c1 * fb0,
    ]
    total = [damp[i] + rest[i] for i in range(6)]
    return total, damp, rest
