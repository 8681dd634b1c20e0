"""The simulator's physics: MuJoCo model and data, the held hydrodynamic wrench, stepping.

:class:`VehiclePhysics` integrates with ``implicitfast`` at ``cfg.sim.physics_step_s``. Every
``cfg.sim.hydro_substeps`` physics steps (a *tick*) it reads the state, advances the water
current and the perturbation jet, computes the body wrench of damping on the water-relative
velocity, weight at the CG, buoyancy at the CB, the external wrench and the added-mass
remainder (:mod:`sim.hydrodynamics`) and writes it to ``xfrc_applied``, where it is held for
the tick. Thrust is not held: each thruster is a MuJoCo actuator whose ``filterexact``
dynamics integrate the first-order lag every physics step; the linear rotational damping is
MuJoCo joint damping, integrated implicitly. Collision detection runs only in ticks where the
broad phase (:mod:`sim.broadphase`) says a contact is possible.

The class is the physics alone: sensors, the camera and the contact monitor are driven by
:class:`sim.simulator.Simulator` from the tick callback of :meth:`VehiclePhysics.step_to`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from iauv_toolbox.config import Config
from iauv_toolbox.config.plant import PlantConfig
from iauv_toolbox.config.vehicle import VehicleConfig
from iauv_toolbox.geometry.rotations import rpy_to_matrix
from iauv_toolbox.types import BodyTwist, NedPose

from .broadphase import CollisionBroadPhase
from .frames import F, matrix_to_quat
from .hydrodynamics import (
    added_mass_residual_wrench,
    split_added_mass,
    submerged_fraction,
    tick_wrench,
)
from .mjcf import build_model_xml
from .mjcf_vehicle import FREE_JOINT, VEHICLE_BODY
from .perturbation import PerturbationThruster
from .plant import thruster_gains
from .thrusters import ThrusterBank
from .water_current import WaterCurrent

FloatArray = NDArray[np.float64]

#: F v for a vector and F M F for a matrix, as element-wise sign patterns (see sim.frames)
_FLIP = np.diag(F).copy()
_FLIP_RF = np.outer(_FLIP, _FLIP)

StateFloats = tuple[list[float], list[float], list[float]]


class VehiclePhysics:
    """MuJoCo model of the vehicle in its tank, the held tick wrench and the stepping loop.

    Parameters
    ----------
    plant_cfg : Config
        The configuration with ``vehicle`` replaced by the simulated plant's parameters.
    plant : PlantConfig
        ``sim.plant`` (thruster gains and compute latency are used here).
    """

    def __init__(self, plant_cfg: Config, plant: PlantConfig) -> None:
        cfg = plant_cfg
        v: VehicleConfig = cfg.vehicle
        self.cfg = cfg
        self.model = mujoco.MjModel.from_xml_string(build_model_xml(cfg))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, VEHICLE_BODY)
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, FREE_JOINT)
        self.qadr = int(m.jnt_qposadr[jid])
        self.vadr = int(m.jnt_dofadr[jid])

        # views into MjData (its arrays are never reallocated): no wrapper per access
        self._qpos_view = self.data.qpos[self.qadr : self.qadr + 7]
        self._qvel_view = self.data.qvel[self.vadr : self.vadr + 6]
        self._xfrc_view = self.data.xfrc_applied[self.body]
        self._state_cache: tuple[int, Any] = (-1, None)
        self.dt = float(m.opt.timestep)
        self.k = int(cfg.sim.hydro_substeps)
        self.tick_s = self.k * self.dt

        # --- hydrodynamic parameters -----------------------------------------------------
        split = split_added_mass(v.mass_kg, v.inertia_kg_m2, v.added_mass)
        self._am_residual = split.residual_translational_kg
        self._has_am_residual = bool(np.any(self._am_residual != 0.0))
        self.d_lin_all = np.array(v.damping_linear, dtype=np.float64)
        d_lin = self.d_lin_all.copy()
        d_lin[3:] = 0.0  # rotational linear damping: MuJoCo joint damping (implicit)
        m.dof_damping[self.vadr + 3 : self.vadr + 6] = self.d_lin_all[3:]
        d_quad = np.array(v.damping_quadratic, dtype=np.float64)
        self._weight_n = v.mass_kg * v.gravity_m_s2
        self._buoyancy_full_n = self._weight_n + v.net_buoyancy_n
        self._surface_m = cfg.sim.surface_transition_m
        self.rho = cfg.tank.water_density_kg_m3
        self._d_lin_l = d_lin.tolist()
        self._d_quad_l = d_quad.tolist()
        self._r_cb_l = np.array(v.center_of_buoyancy_m, dtype=np.float64).tolist()

        self.thrusters = ThrusterBank(v, gains=thruster_gains(plant, len(v.thrusters)))
        # compute latency: a command takes effect this many physics steps after it is given
        self._latency_steps = int(round(plant.compute_latency_s / self.dt))
        self._cmd_queue: deque[tuple[int, FloatArray]] = deque()
        self._zero6 = np.zeros(6)
        self._mat9 = np.zeros(9)
        self._contact_bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.broadphase = CollisionBroadPhase(m, self.data, self.body, self.tick_s)
        self.contacts_needed: Callable[[FloatArray, float], bool] = self.broadphase.contacts_needed
        """Whether collision detection runs in a tick (``(p_mj, speed) -> bool``)."""
        self.collide = True
        self.collide_prev = True
        self.current: WaterCurrent | None = None
        self.perturbation: PerturbationThruster | None = None
        self.step = 0

    # ------------------------------------------------------------------------------- reset
    def reset(
        self,
        pose: NedPose,
        twist: BodyTwist | None,
        current: WaterCurrent,
        perturbation: PerturbationThruster | None,
    ) -> None:
        """Put the vehicle at ``pose`` with body ``twist`` (over ground), clock to 0, thrusters
        idle, external wrench cleared; ``current`` and ``perturbation`` act from now on."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        tw = twist if twist is not None else BodyTwist()
        R = rpy_to_matrix(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
        q = self.qadr
        d.qpos[q : q + 3] = F @ pose.position
        d.qpos[q + 3 : q + 7] = matrix_to_quat(F @ R @ F)
        nu = tw.as_array()
        w = self.vadr
        d.qvel[w : w + 3] = F @ (R @ nu[:3])
        d.qvel[w + 3 : w + 6] = F @ nu[3:]
        mujoco.mj_forward(m, d)
        self._state_cache = (-1, None)
        self.current = current
        self.perturbation = perturbation
        self.thrusters.reset()
        self._cmd_queue.clear()
        d.ctrl[:] = 0.0
        self.external = np.zeros(6)
        self._external_l = [0.0] * 6
        self.step = 0
        self._forces_t_s = -1.0
        self.broadphase.reset()  # forces a full broad-phase check at the first tick
        self.collide = True
        self.collide_prev = True
        self.model.opt.disableflags &= ~self._contact_bit
        self.pert_force_body = np.zeros(6)
        z = np.zeros(6)
        self.last_raw: tuple[Any, ...] = (z, z, z, z, z, z)
        self._prev_nu_r: FloatArray | None = None
        self.water_ned = current.velocity_ned_m_s

    # -------------------------------------------------------------------------- actuation
    def command(self, setpoints: ArrayLike) -> None:
        """New thruster setpoints; they reach the actuators after the compute latency.

        Raises
        ------
        ValueError
            Wrong number of setpoints or non-finite values (nothing changes).
        """
        forces = self.thrusters.set(setpoints)
        if self._latency_steps == 0:
            self.data.ctrl[:] = forces
        else:
            self._cmd_queue.append((self.step + self._latency_steps, forces))

    def neutral(self) -> None:
        """All setpoints to zero at once, not delayed by the compute latency."""
        self.thrusters.reset()
        self._cmd_queue.clear()
        self.data.ctrl[:] = 0.0

    def set_external_wrench(self, wrench: FloatArray) -> None:
        """Persistent extra body-frame wrench at the CG, from the next tick [N, N m]."""
        self.external = wrench
        self._external_l = wrench.tolist()

    # --------------------------------------------------------------------------- stepping
    def step_to(self, target_step: int, on_tick: Callable[[], None]) -> None:
        """Step to physics step ``target_step``; ``on_tick()`` after every completed tick."""
        m, d, k = self.model, self.data, self.k
        q = self._cmd_queue
        while self.step < target_step:
            while q and q[0][0] <= self.step:
                d.ctrl[:] = q.popleft()[1]  # a delayed command takes effect
            into = self.step % k
            if into == 0:
                self.update_forces()
            n = min(k - into, target_step - self.step)
            if q:
                n = min(n, q[0][0] - self.step)
            mujoco.mj_step(m, d, n)
            self.step += n
            if self.step % k == 0:
                on_tick()

    def state_floats(self) -> StateFloats:
        """(position NED, R body->NED row-major, body twist over ground) as plain floats."""
        if self._state_cache[0] == self.step:
            return self._state_cache[1]  # type: ignore[no-any-return]
        x, y, z, qw, qx, qy, qz = self._qpos_view.tolist()
        vx, vy, vz, wx, wy, wz = self._qvel_view.tolist()
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw * n, qx * n, qy * n, qz * n
        # MuJoCo rotation of the quaternion, then F R F (flip the signs of row/col 1 and 2 once)
        m00 = 1 - 2 * (qy * qy + qz * qz)
        m01 = 2 * (qx * qy - qw * qz)
        m02 = 2 * (qx * qz + qw * qy)
        m10 = 2 * (qx * qy + qw * qz)
        m11 = 1 - 2 * (qx * qx + qz * qz)
        m12 = 2 * (qy * qz - qw * qx)
        m20 = 2 * (qx * qz - qw * qy)
        m21 = 2 * (qy * qz + qw * qx)
        m22 = 1 - 2 * (qx * qx + qy * qy)
        R = [m00, -m01, -m02, -m10, m11, m12, -m20, m21, m22]
        # world velocity NED = F v_mj; body velocity = R^T v_ned
        vn, ve, vd = vx, -vy, -vz
        u = R[0] * vn + R[3] * ve + R[6] * vd
        v = R[1] * vn + R[4] * ve + R[7] * vd
        ww = R[2] * vn + R[5] * ve + R[8] * vd
        out = ([x, -y, -z], R, [u, v, ww, wx, -wy, -wz])
        self._state_cache = (self.step, out)
        return out

    def pose_twist(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(position NED, R body->NED, body twist over ground) as arrays."""
        d, q, w = self.data, self.qadr, self.vadr
        p = _FLIP * d.qpos[q : q + 3]
        mujoco.mju_quat2Mat(self._mat9, d.qpos[q + 3 : q + 7])
        R = self._mat9.reshape(3, 3) * _FLIP_RF  # F R_mj F
        nu = np.empty(6)
        nu[:3] = R.T @ (_FLIP * d.qvel[w : w + 3])
        nu[3:] = _FLIP * d.qvel[w + 3 : w + 6]
        return p, R, nu

    def update_forces(self) -> None:
        """Recompute the held wrench at a tick start (see the module docstring)."""
        assert self.current is not None, "reset() first"
        t = self.step * self.dt
        first = self._forces_t_s < 0.0
        if not first:
            self.current.step(self.tick_s)
        p, R, nu = self.state_floats()
        water = self.current.velocity_ned_m_s.tolist()
        current = water
        if self.perturbation is not None:
            self.perturbation.step(t, 0.0 if first else self.tick_s)
            jet = self.perturbation.water_velocity_ned(np.array(p), np.array(R).reshape(3, 3))
            water = [current[i] + float(jet[i]) for i in range(3)]
        self.water_ned = np.array(water)
        # cb depth: down of the vehicle centre + (R r_cb)_down
        cb = self._r_cb_l
        cb_depth = p[2] + R[6] * cb[0] + R[7] * cb[1] + R[8] * cb[2]
        buoy = self._buoyancy_full_n * submerged_fraction(cb_depth, self._surface_m)
        # damping on the water-relative velocity and -g(eta) (Fossen 2011, eq. 4.6)
        total, damp, rest = tick_wrench(
            R, nu, water, self._d_lin_l, self._d_quad_l, self._weight_n, buoy, cb
        )
        ext = self._external_l
        total = [total[i] + ext[i] for i in range(6)]
        pert = self._zero6
        if self.perturbation is not None:
            _, damp0, _ = tick_wrench(
                R, nu, current, self._d_lin_l, self._d_quad_l, self._weight_n, buoy, cb
            )
            pert = np.array(damp) - np.array(damp0)
        self.pert_force_body = pert
        am = self._zero6
        if self._has_am_residual:
            nu_r = np.array(nu)
            nu_r[:3] -= np.array(R).reshape(3, 3).T @ np.array(water)
            if self._prev_nu_r is not None:
                nu_r_dot = (nu_r - self._prev_nu_r) / self.tick_s
                am = added_mass_residual_wrench(self._am_residual, nu_r, nu_r_dot)
                total = [total[i] + float(am[i]) for i in range(6)]
            self._prev_nu_r = nu_r
        # body wrench -> MuJoCo world: F R tau (force at the CoM, torque), held for the tick
        fx, fy, fz, tx, ty, tz = total
        self._xfrc_view[:] = (
            R[0] * fx + R[1] * fy + R[2] * fz,
            -(R[3] * fx + R[4] * fy + R[5] * fz),
            -(R[6] * fx + R[7] * fy + R[8] * fz),
            R[0] * tx + R[1] * ty + R[2] * tz,
            -(R[3] * tx + R[4] * ty + R[5] * tz),
            -(R[6] * tx + R[7] * ty + R[8] * tz),
        )
        # collision detection only where contact can happen this tick
        speed = math.sqrt(
            nu[0] ** 2 + nu[1] ** 2 + nu[2] ** 2
        ) + self.broadphase.vehicle_radius_m * (math.sqrt(nu[3] ** 2 + nu[4] ** 2 + nu[5] ** 2))
        self.collide_prev = self.collide
        self.collide = self.contacts_needed(np.array([p[0], -p[1], -p[2]]), speed)
        if self.collide != self.collide_prev:
            if self.collide:
                self.model.opt.disableflags &= ~self._contact_bit
            else:
                self.model.opt.disableflags |= self._contact_bit
        self._forces_t_s = t
        self.last_raw = (nu, damp, rest, ext, pert, am)


__all__ = ["StateFloats", "VehiclePhysics"]
