"""Thruster allocation (§5): body wrench -> thruster forces -> setpoints.

The thruster allocation matrix (TAM) ``T`` (6 x n) maps thruster forces ``f`` to the body
wrench ``tau = T f``; column j is ``[d_j ; r_j x d_j]`` for thruster j at ``r_j`` pushing along
the unit vector ``d_j``. Forces come from the pseudo-inverse of the allocated rows of ``T``.

Saturation: instead of clipping each thruster on its own (which changes the direction of the
produced wrench), the wrench is built axis by axis in a priority order (yaw, X, Y, Z by
default). Each axis's contribution ``pinv[:, i] * tau_i`` is scaled by the largest factor in
[0, 1] that keeps every thruster within its limits given the axes already placed; so each axis
keeps its sign and direction and higher-priority axes keep their full request. A reserve
(``control.allocation.reserve``) first places each axis's request within a fraction ``r_i`` of
the limits, in the same order, so a saturating first axis cannot leave a later one nothing::

    pass 1:  f += a_i g_i,  a_i = max a in [0, 1] with r_i f_min <= f + a g_i <= r_i f_max
    pass 2:  f += b_i (1 - a_i) g_i,  b_i = max b in [0, 1] within f_min .. f_max
    scale_i = a_i + (1 - a_i) b_i

Forces become setpoints through the same :class:`ThrusterModel` the simulator's thrusters use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..config.control import AllocationConfig
from ..config.vehicle import VehicleConfig
from ..interfaces.measurements import ThrusterCommand
from ..types import BodyWrench
from .thruster_model import ThrusterModel

FloatArray = NDArray[np.float64]

#: wrench axis names in the order of a 6-vector [X Y Z K M N]
WRENCH_AXES = ("x", "y", "z", "k", "m", "n")


def thruster_allocation_matrix(vehicle: VehicleConfig) -> FloatArray:
    """(6, n) TAM of the configured thrusters: column j = [d_j ; r_j x d_j] (body frame)."""
    cols = []
    for t in vehicle.thrusters:
        d = np.asarray(t.direction, dtype=np.float64)
        r = np.asarray(t.position_m, dtype=np.float64)
        cols.append(np.concatenate([d, np.cross(r, d)]))
    return np.column_stack(cols)


def allocation_pinv(tam: FloatArray, rows: NDArray[np.intp]) -> FloatArray:
    """(n, 6) pseudo-inverse of the ``rows`` of ``tam``, with zero columns for other rows."""
    pinv = np.zeros((tam.shape[1], 6))
    pinv[:, rows] = np.linalg.pinv(tam[rows, :])
    return pinv


def max_step(f: FloatArray, g: FloatArray, f_min: FloatArray, f_max: FloatArray) -> float:
    """Largest ``a`` in [0, 1] with ``f_min <= f + a g <= f_max`` (``f`` within limits)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(g > 0.0, (f_max - f) / g, np.inf)
        dn = np.where(g < 0.0, (f_min - f) / g, np.inf)
    a = min(float(np.min(up)), float(np.min(dn)), 1.0)
    return max(a, 0.0)


def feasibility_bounds(f_min: FloatArray, f_max: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``f_min``, ``f_max`` widened by the round-off tolerance :func:`allocate_prioritised`
    accepts a force as within its limits with [N]."""
    tol = 1e-9 * (1.0 + np.maximum(np.abs(f_min), np.abs(f_max)))  # round-off [N]
    return f_min - tol, f_max + tol


def allocate_prioritised(
    pinv: FloatArray,
    tau: FloatArray,
    f_min: FloatArray,
    f_max: FloatArray,
    order: NDArray[np.intp],
    bounds: tuple[FloatArray, FloatArray] | None = None,
    reserve: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Thruster forces for ``tau``, axes added in ``order`` and scaled down to fit.

    Parameters
    ----------
    pinv : (n, 6) allocation pseudo-inverse
    tau : (6,) requested body wrench [N, N m]
    f_min, f_max : (n,) thruster force limits [N]
    order : axis indices in priority order
    bounds : ``feasibility_bounds(f_min, f_max)`` if the caller keeps it (computed otherwise)
    reserve : (6,) fraction of the limits each axis is first placed within (module
        docstring); None or zeros = strict priority

    Returns
    -------
    forces : (n,) thruster forces [N], within limits
    scale : (6,) factor applied to each axis's request (1 = met in full)
    """
    f = pinv @ tau
    scale = np.ones(6)
    lo, hi = feasibility_bounds(f_min, f_max) if bounds is None else bounds
    if (f >= lo).all() and (f <= hi).all():
        # feasible as asked: no axis is scaled (the partial sums below may not be)
        return np.minimum(np.maximum(f, f_min), f_max), scale  # clip
    f = np.zeros(pinv.shape[0])
    placed = np.zeros(6)
    if reserve is not None:
        for i in order:
            r = float(reserve[i])
            if r > 0.0:  # pass 1: within r of the limits
                g = pinv[:, i] * tau[i]
                placed[i] = a = max_step(f, g, r * f_min, r * f_max)
                f = f + a * g
    for i in order:
        g = pinv[:, i] * tau[i] * (1.0 - placed[i])
        a = max_step(f, g, f_min, f_max)
        f = f + a * g
        scale[i] = placed[i] + (1.0 - placed[i]) * a
    return np.clip(f, f_min, f_max), scale


def max_axis_wrench(
    pinv: FloatArray, f_min: FloatArray, f_max: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(6,) lowest and (6,) highest wrench per axis reachable alone through ``pinv`` [N, N m].

    The limit is where the first thruster saturates; axes the allocation does not solve for
    get 0.
    """
    lo, hi = np.zeros(6), np.zeros(6)
    for i in range(6):
        col = pinv[:, i]
        if not np.any(col):
            continue
        with np.errstate(divide="ignore"):
            pos = np.where(col > 0, f_max / col, np.where(col < 0, f_min / col, np.inf))
            neg = np.where(col > 0, f_min / col, np.where(col < 0, f_max / col, -np.inf))
        hi[i], lo[i] = float(np.min(pos)), float(np.max(neg))
    return lo, hi


@dataclass(frozen=True)
class AllocationResult:
    """What an allocation produced."""

    requested: FloatArray
    """(6,) requested wrench [N, N m]."""
    forces_n: FloatArray
    """(n,) thruster forces [N]."""
    setpoints: FloatArray
    """(n,) setpoints in [-1, 1]."""
    achieved: FloatArray
    """(6,) wrench the forces produce, T f [N, N m] (K includes the unactuated roll moment)."""
    axis_scale: FloatArray
    """(6,) fraction of each axis's request that was met (1 = in full)."""

    @property
    def saturated(self) -> bool:
        """Some axis was scaled down."""
        return bool(np.any(self.axis_scale < 1.0 - 1e-12))


class Allocator:
    """Body wrench -> :class:`ThrusterCommand` for the configured thrusters.

    Parameters
    ----------
    vehicle : VehicleConfig
        Thruster geometry, limits and the setpoint <-> force model.
    config : AllocationConfig
        Allocated rows and the saturation priority.

    Attributes
    ----------
    tam : (6, n) thruster allocation matrix
    pinv : (n, 6) allocation pseudo-inverse (zero columns for non-allocated axes)
    reserve : (6,) range fraction each axis is first placed within (0 on non-allocated axes)
    force_min_n, force_max_n : (n,) per-thruster force limits [N] (for the MPC)
    last : AllocationResult or None
    rejected_inputs : int
        Non-finite wrenches refused (the previous command is not changed by them).
    """

    def __init__(self, vehicle: VehicleConfig, config: AllocationConfig) -> None:
        self.thruster_model = ThrusterModel(vehicle)
        self.n_thrusters = self.thruster_model.n
        self.tam = thruster_allocation_matrix(vehicle)
        rows = np.array([WRENCH_AXES.index(a) for a in config.allocated_axes], dtype=np.intp)
        rank = np.linalg.matrix_rank(self.tam[rows, :])
        if rank < len(rows):
            raise ValueError(
                f"control.allocation.allocated_axes {list(config.allocated_axes)}: the thrusters "
                f"span only {rank} of these {len(rows)} axes"
            )
        self.allocated_rows = rows
        self.pinv = allocation_pinv(self.tam, rows)
        prio = [WRENCH_AXES.index(a) for a in config.priority]
        rest = [int(i) for i in rows if int(i) not in prio]
        self.order = np.array(prio + rest, dtype=np.intp)
        res = config.reserve
        self.reserve = np.array([getattr(res, a, 0.0) for a in WRENCH_AXES], dtype=np.float64)
        unallocated = np.ones(6, dtype=bool)
        unallocated[rows] = False
        self.reserve[unallocated] = 0.0
        self.force_min_n = -self.thruster_model.max_reverse_n.copy()
        self.force_max_n = self.thruster_model.max_forward_n.copy()
        self._bounds = feasibility_bounds(self.force_min_n, self.force_max_n)
        # the same as Python floats for solve()'s fast path
        self._bounds_lists = (self._bounds[0].tolist(), self._bounds[1].tolist())
        self._force_min = self.force_min_n.tolist()
        self._force_max = self.force_max_n.tolist()
        for a in (self.pinv, self.force_min_n, self.force_max_n, *self._bounds):
            a.flags.writeable = False  # copied as floats above
        self.last: AllocationResult | None = None
        self.rejected_inputs = 0

    def max_wrench(self) -> tuple[FloatArray, FloatArray]:
        """(6,) lowest and (6,) highest wrench per axis, each axis alone [N, N m]."""
        return max_axis_wrench(self.pinv, self.force_min_n, self.force_max_n)

    def solve(self, wrench: BodyWrench | FloatArray) -> AllocationResult:
        """Allocate a wrench (BodyWrench or (6,) array [X Y Z K M N]).

        :func:`allocate_prioritised` and :meth:`ThrusterModel.setpoint_of_forces`; when the
        pseudo-inverse's forces are within limits (no axis scaled), the per-thruster work is
        done in Python floats (numpy calls cost more than the arithmetic for five thrusters).
        """
        tau = wrench.as_array() if isinstance(wrench, BodyWrench) else np.asarray(wrench, float)
        if tau.shape != (6,) or not all(map(math.isfinite, tau.tolist())):
            self.rejected_inputs += 1
            raise ValueError(f"wrench must be finite with shape (6,), is {tau.tolist()}")
        f = (self.pinv @ tau).tolist()
        if all(lo <= x <= hi for x, lo, hi in zip(f, *self._bounds_lists, strict=True)):
            # feasible as asked: no axis is scaled; clip off the round-off tolerance
            forces = [
                lo if x < lo else hi if x > hi else x
                for x, lo, hi in zip(f, self._force_min, self._force_max, strict=True)
            ]
            scale = np.ones(6)
        else:
            f_arr, scale = allocate_prioritised(
                self.pinv,
                tau,
                self.force_min_n,
                self.force_max_n,
                self.order,
                self._bounds,
                self.reserve,
            )
            forces = f_arr.tolist()
        forces_n = np.array(forces)
        res = AllocationResult(
            requested=tau,
            forces_n=forces_n,
            setpoints=np.array(self.thruster_model.setpoint_list(forces)),
            achieved=self.tam @ forces_n,
            axis_scale=scale,
        )
        self.last = res
        return res

    def allocate(self, wrench: BodyWrench, stamp_s: float) -> ThrusterCommand:
        """Thruster setpoints for ``wrench`` stamped ``stamp_s`` [s]."""
        return ThrusterCommand(stamp_s=stamp_s, setpoints=self.solve(wrench).setpoints)

    def wrench_from_forces(self, forces_n: FloatArray) -> FloatArray:
        """(6,) body wrench ``T f`` of (n,) thruster forces [N]."""
        f = np.asarray(forces_n, dtype=np.float64)
        if f.shape != (self.n_thrusters,):
            raise ValueError(f"forces_n must have shape ({self.n_thrusters},), has {f.shape}")
        return self.tam @ f
