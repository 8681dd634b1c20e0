"""A conservative collision broad phase: is MuJoCo's collision pass needed this tick?

Collision detection is switched off during ticks in which the vehicle's bounding sphere is
clear of every collidable world geom's bounding box by more than the distance it can travel in
the tick plus a margin; contacts are computed normally near the walls and the panel.
``tests/sim/test_simulator.py`` checks that a run with the broad phase equals one with
collision detection at every step.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Extra clearance of the conservative collision broad phase [m] (beyond travel in a tick).
BROADPHASE_MARGIN_M = 0.1


class CollisionBroadPhase:
    """World boxes of the collidable static geoms and the vehicle's bounding radius.

    Parameters
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The model and a data whose kinematics place the static geoms (``mj_forward`` is run).
    vehicle_body : int
        Body id of the vehicle (its geoms are the moving ones).
    tick_s : float
        Duration of a force tick [s] (the broad phase answers per tick).

    Notes
    -----
    The boxes are computed once: if anything but the vehicle can move (a joint on another
    body), the broad phase is switched off (:attr:`ok` is False) and MuJoCo collides at every step.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, vehicle_body: int, tick_s: float
    ) -> None:
        m, d = model, data
        self.tick_s = float(tick_s)
        self.ok = bool(np.all(m.jnt_bodyid == vehicle_body))
        mujoco.mj_forward(m, d)
        veh = m.geom_bodyid == vehicle_body
        world_coll = (~veh) & ((m.geom_contype != 0) | (m.geom_conaffinity != 0))
        lo, hi = [], []
        for g in np.flatnonzero(world_coll):
            c_loc, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            R = d.geom_xmat[g].reshape(3, 3)
            c = d.geom_xpos[g] + R @ c_loc
            ext = np.abs(R) @ half + m.geom_margin[g]
            lo.append(c - ext)
            hi.append(c + ext)
        self.aabb_lo = np.array(lo).reshape(-1, 3)
        self.aabb_hi = np.array(hi).reshape(-1, 3)
        # geom_pos is relative to the body origin; rbound bounds the geom around its centre
        vg = np.flatnonzero(veh)
        reach = np.linalg.norm(m.geom_pos[vg], axis=1) + m.geom_rbound[vg] + m.geom_margin[vg]
        self.vehicle_radius_m = float(np.max(reach)) if vg.size else 0.0
        self.clear_m = -math.inf

    def reset(self) -> None:
        """Forget the free space: the next question runs a full check."""
        self.clear_m = -math.inf

    def contacts_needed(self, p_mj: FloatArray, speed_m_s: float) -> bool:
        """Conservative advancement: can the vehicle touch a world geom during this tick?

        ``p_mj`` is the vehicle origin in MuJoCo's world frame [m] and ``speed_m_s`` bounds
        the speed of every vehicle point [m/s]. :attr:`clear_m` is a lower bound of the free
        space around the vehicle's bounding sphere; it shrinks by the largest distance any
        vehicle point can travel per tick and is recomputed from the world boxes only when it
        runs low.
        """
        if not self.ok:
            return True
        travel = speed_m_s * self.tick_s + BROADPHASE_MARGIN_M
        self.clear_m -= speed_m_s * self.tick_s
        if self.clear_m > travel:
            return False
        if self.aabb_lo.shape[0] == 0:
            self.clear_m = math.inf
            return False
        gap = np.maximum(np.maximum(self.aabb_lo - p_mj, p_mj - self.aabb_hi), 0.0)
        dmin = math.sqrt(float(np.min(np.einsum("ij,ij->i", gap, gap))))
        self.clear_m = dmin - self.vehicle_radius_m
        return self.clear_m <= travel


__all__ = ["BROADPHASE_MARGIN_M", "CollisionBroadPhase"]
