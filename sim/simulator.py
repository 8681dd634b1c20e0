"""The MuJoCo simulator of the Girona 500 in its tank: implements ``VehicleInterface``.

Time stepping
-------------
MuJoCo integrates with ``implicitfast`` at ``cfg.sim.physics_step_s`` (2 ms by default). Every
``cfg.sim.hydro_substeps`` physics steps (a *tick*, 10 ms by default) the simulator

1. reads the state, advances the water current and the perturbation jet,
2. computes the body wrench of quadratic + linear translational damping on the water-relative
   velocity, weight at the CG, buoyancy at the CB, the external test wrench and the
   added-mass remainder (:mod:`sim.hydrodynamics`), and writes it to ``xfrc_applied``, where
   it is held for the tick (``mujoco.mj_step(m, d, nstep)``),
3. after the tick, polls the sensors (:class:`sim.sensors.SensorSuite`), the contact monitor
   and, at the camera rate, renders a frame that is delivered ``latency_s`` after its stamp.

Thrust is not held: each thruster is a MuJoCo actuator whose ``filterexact`` dynamics integrate
the first-order lag every physics step, and the linear rotational damping is MuJoCo joint
damping, integrated implicitly every step. ``tests/sim/test_dynamics.py`` checks that holding
the rest over a tick changes a manoeuvre by less than its stated tolerance against
``hydro_substeps = 1``. The tick grid is fixed in simulated time, so a run does not depend on
how callers split their ``advance`` calls.

Collision detection is switched off during ticks in which the vehicle's bounding sphere is
clear of every collidable world geom's bounding box by more than the distance it can travel in
the tick plus a margin (a conservative broad phase in Python that saves MuJoCo's per-step
collision pass in open water); contacts are computed normally near the walls and the panel.

Physics model (details and what is neglected in :mod:`sim.hydrodynamics`): MuJoCo's gravity
is off; the body carries the dry mass plus the (mean) translational added mass and the rotational
added inertia, and the simulator applies the weight ``m g`` of the dry mass at the CG and the
buoyancy at the centre of buoyancy itself, so hydrostatics see the physical mass only. Damping
acts on the velocity relative to the water: the current (:mod:`sim.water_current`) plus, when
enabled, the perturbation jet (:mod:`sim.perturbation`). Contacts with the tank and the docking
structure are MuJoCo contacts (vehicle geoms collide with world geoms only); the contact
monitor (:mod:`sim.contacts`) classifies them at each tick while collision detection runs.

Determinism: every random source (current, perturbation, sensors, camera noise) is a child of
``numpy.random.SeedSequence(seed)``; the same seed and the same commands give the same run.
"""

from __future__ import annotations

import math
import os
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from iauv_toolbox.config import Config  # noqa: E402
from iauv_toolbox.geometry.layout import pose_in_front  # noqa: E402
from iauv_toolbox.geometry.rotations import matrix_to_rpy, rpy_to_matrix  # noqa: E402
from iauv_toolbox.interfaces.measurements import (  # noqa: E402
    CameraFrame,
    Measurement,
    ThrusterCommand,
)
from iauv_toolbox.interfaces.vehicle import VehicleHealth  # noqa: E402
from iauv_toolbox.types import BodyTwist, BodyWrench, NedPose, VehicleState  # noqa: E402

from .contacts import ContactMonitor, ContactReport  # noqa: E402
from .frames import F, matrix_to_quat  # noqa: E402
from .hydrodynamics import (  # noqa: E402
    added_mass_residual_wrench,
    split_added_mass,
    submerged_fraction,
    tick_wrench,
)
from .mjcf import build_model_xml  # noqa: E402
from .mjcf_vehicle import FREE_JOINT, VEHICLE_BODY  # noqa: E402
from .perturbation import PerturbationThruster  # noqa: E402
from .plant import plant_vehicle, thruster_gains  # noqa: E402
from .sensors import SensorSuite, Truth  # noqa: E402
from .thrusters import ThrusterBank  # noqa: E402
from .water_current import WaterCurrent  # noqa: E402

FloatArray = NDArray[np.float64]

#: Extra clearance of the conservative collision broad phase [m] (beyond travel in a tick).
_BROADPHASE_MARGIN_M = 0.1
#: F v for a vector and F M F for a matrix, as element-wise sign patterns (see sim.frames)
_FLIP = np.diag(F).copy()
_FLIP_RF = np.outer(_FLIP, _FLIP)


@dataclass(frozen=True)
class WrenchBreakdown:
    """Body-frame wrenches acting at the last tick, about the CG [N, N m]."""

    thrusters: BodyWrench
    damping: BodyWrench
    """All damping, including the implicitly integrated linear rotational part."""
    restoring: BodyWrench
    """Weight at the CG plus buoyancy at the CB."""
    external: BodyWrench
    perturbation: BodyWrench
    """The part of the damping caused by the perturbation jet."""
    added_mass_residual: BodyWrench


class Simulator:
    """Simulated Girona 500 in the tank with the docking panel (a ``VehicleInterface``).

    Parameters
    ----------
    cfg : Config
        The whole configuration.
    seed : int
        Seed of every random process (current, perturbation schedule, sensor noise).
    camera : bool
        Render camera frames at ``cfg.vehicle.camera.rate_hz`` and deliver them from
        :meth:`advance`.
    perturbation : bool, optional
        Run the §7 perturbation thruster; ``None`` takes ``cfg.sim.perturbation.enabled``.
    """

    def __init__(
        self,
        cfg: Config,
        seed: int = 0,
        camera: bool = True,
        perturbation: bool | None = None,
    ) -> None:
        self.cfg = cfg
        self.seed = int(seed)
        self.camera_enabled = bool(camera)
        self.perturbation_enabled = (
            cfg.sim.perturbation.enabled if perturbation is None else bool(perturbation)
        )
        # the plant: the on-board model ``cfg.vehicle`` with the deviations of ``cfg.sim.plant``
        # (the very same objects when there are none)
        self.plant = cfg.sim.plant
        v = plant_vehicle(cfg.vehicle, self.plant)
        self.plant_vehicle = v
        """The simulated vehicle's physical parameters (``cfg.vehicle`` when nominal)."""
        self._plant_cfg = cfg if v is cfg.vehicle else cfg.model_copy(update={"vehicle": v})
        self.model = mujoco.MjModel.from_xml_string(build_model_xml(self._plant_cfg))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, VEHICLE_BODY)
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, FREE_JOINT)
        self._qadr = int(m.jnt_qposadr[jid])
        self._vadr = int(m.jnt_dofadr[jid])

        # views into MjData (its arrays are never reallocated): no wrapper per access
        self._qpos_view = self.data.qpos[self._qadr : self._qadr + 7]
        self._qvel_view = self.data.qvel[self._vadr : self._vadr + 6]
        self._xfrc_view = self.data.xfrc_applied[self._body]
        self._state_cache: tuple[int, Any] = (-1, None)
        self._dt = float(m.opt.timestep)
        self._k = int(cfg.sim.hydro_substeps)
        self._tick_s = self._k * self._dt

        # --- hydrodynamic parameters -----------------------------------------------------
        split = split_added_mass(v.mass_kg, v.inertia_kg_m2, v.added_mass)
        self._am_residual = split.residual_translational_kg
        self._has_am_residual = bool(np.any(self._am_residual != 0.0))
        self._d_lin_all = np.array(v.damping_linear, dtype=np.float64)
        self._d_lin = self._d_lin_all.copy()
        self._d_lin[3:] = 0.0  # rotational linear damping: MuJoCo joint damping (implicit)
        m.dof_damping[self._vadr + 3 : self._vadr + 6] = self._d_lin_all[3:]
        self._d_quad = np.array(v.damping_quadratic, dtype=np.float64)
        self._weight_n = v.mass_kg * v.gravity_m_s2
        self._buoyancy_full_n = self._weight_n + v.net_buoyancy_n
        self._r_cb = np.array(v.center_of_buoyancy_m, dtype=np.float64)
        self._rho = cfg.tank.water_density_kg_m3
        self._d_lin_l = self._d_lin.tolist()
        self._d_quad_l = self._d_quad.tolist()
        self._r_cb_l = self._r_cb.tolist()

        self.thrusters = ThrusterBank(v, gains=thruster_gains(self.plant, len(v.thrusters)))
        # compute latency: a command takes effect this many physics steps after it is given
        self._latency_steps = int(round(self.plant.compute_latency_s / self._dt))
        self._cmd_queue: deque[tuple[int, FloatArray]] = deque()
        self._mat9 = np.zeros(9)
        self._zero6 = np.zeros(6)
        self._contact_bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self._clear_m: float = -math.inf
        self._collide = True
        self._collide_prev = True
        self._broadphase_setup()

        # --- optional parts built by the world helpers -------------------------------------
        self._renderer: Any = None
        self._truth_fast: bool | None = None
        self._current_override: FloatArray | None = None
        self._contacts = ContactMonitor(self.model, self.cfg)
        self.rejected_commands = 0
        """Commands refused by :meth:`command` (wrong type or length)."""
        self._closed = False
        p, yaw = pose_in_front(cfg.panel, cfg.mission.approach_distance_m)
        self.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))

    # ------------------------------------------------------------------ construction helpers

    def _make_renderer(self) -> Any:
        if self._renderer is None:
            from .camera import CameraRenderer

            self._renderer = CameraRenderer(
                self.model, self.cfg, rng=self._camera_rng, plant=self.plant.camera
            )
        return self._renderer

    def _broadphase_setup(self) -> None:
        """World AABBs of collidable static geoms and the vehicle's bounding radius.

        The boxes are computed once: if anything but the vehicle can move (a joint on another
        body), the broad phase is switched off and MuJoCo collides at every step.
        """
        m, d = self.model, self.data
        self._broadphase_ok = bool(np.all(m.jnt_bodyid == self._body))
        mujoco.mj_forward(m, d)
        veh = m.geom_bodyid == self._body
        world_coll = (~veh) & ((m.geom_contype != 0) | (m.geom_conaffinity != 0))
        lo, hi = [], []
        for g in np.flatnonzero(world_coll):
            c_loc, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            R = d.geom_xmat[g].reshape(3, 3)
            c = d.geom_xpos[g] + R @ c_loc
            ext = np.abs(R) @ half + m.geom_margin[g]
            lo.append(c - ext)
            hi.append(c + ext)
        self._aabb_lo = np.array(lo).reshape(-1, 3)
        self._aabb_hi = np.array(hi).reshape(-1, 3)
        # geom_pos is relative to the body origin; rbound bounds the geom around its centre
        vg = np.flatnonzero(veh)
        reach = np.linalg.norm(m.geom_pos[vg], axis=1) + m.geom_rbound[vg] + m.geom_margin[vg]
        self._vehicle_radius_m = float(np.max(reach)) if vg.size else 0.0

    def _contacts_needed(self, p_mj: FloatArray, speed_m_s: float) -> bool:
        """Conservative advancement: can the vehicle touch a world geom during this tick?

        ``self._clear_m`` is a lower bound of the free space around the vehicle's bounding
        sphere; it shrinks by the largest distance any vehicle point can travel per tick and is
        recomputed from the world boxes only when it runs low.
        """
        if not self._broadphase_ok:
            return True
        travel = speed_m_s * self._tick_s + _BROADPHASE_MARGIN_M
        self._clear_m -= speed_m_s * self._tick_s
        if self._clear_m > travel:
            return False
        if self._aabb_lo.shape[0] == 0:
            self._clear_m = math.inf
            return False
        gap = np.maximum(np.maximum(self._aabb_lo - p_mj, p_mj - self._aabb_hi), 0.0)
        dmin = math.sqrt(float(np.min(np.einsum("ij,ij->i", gap, gap))))
        self._clear_m = dmin - self._vehicle_radius_m
        return self._clear_m <= travel

    # ----------------------------------------------------------------------- VehicleInterface
    @property
    def n_thrusters(self) -> int:
        """Number of thrusters (5 on the Girona 500)."""
        return self.thrusters.n

    def clock_s(self) -> float:
        """Simulated time since the last :meth:`reset` [s]."""
        return self._step * self._dt

    def reset(self, pose: NedPose, twist: BodyTwist | None = None, seed: int | None = None) -> None:
        """Put the vehicle at ``pose`` with body ``twist`` (over ground), clock to 0.

        Thrusters idle, external wrench cleared, current, perturbation and sensors re-seeded
        from ``seed`` (default: the constructor's seed), so a reset run is reproducible.
        """
        if seed is not None:
            self.seed = int(seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        tw = twist if twist is not None else BodyTwist()
        R = rpy_to_matrix(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
        q = self._qadr
        d.qpos[q : q + 3] = F @ pose.position
        d.qpos[q + 3 : q + 7] = matrix_to_quat(F @ R @ F)
        nu = tw.as_array()
        w = self._vadr
        d.qvel[w : w + 3] = F @ (R @ nu[:3])
        d.qvel[w + 3 : w + 6] = F @ nu[3:]
        mujoco.mj_forward(m, d)
        self._state_cache = (-1, None)

        ss = np.random.SeedSequence(self.seed)
        s_current, s_pert, s_sensors, s_camera = ss.spawn(4)
        self._camera_rng = np.random.default_rng(s_camera)
        if self._renderer is not None and hasattr(self._renderer, "_rng"):
            self._renderer._rng = self._camera_rng  # pixel noise re-seeded with the run
        self.current = WaterCurrent(self.cfg.sim.current, np.random.default_rng(s_current))
        if self._current_override is not None:
            self.current.set_constant(self._current_override)
        self.perturbation: PerturbationThruster | None = None
        if self.perturbation_enabled:
            self.perturbation = PerturbationThruster(
                self.cfg.sim.perturbation,
                self.cfg.panel,
                self.plant_vehicle,
                self._rho,
                np.random.default_rng(s_pert),
            )
        self._sensors = SensorSuite(self.cfg, np.random.default_rng(s_sensors), plant=self.plant)
        self._contacts.reset()
        self.thrusters.reset()
        self._cmd_queue.clear()
        d.ctrl[:] = 0.0
        self._external = np.zeros(6)
        self._external_l = [0.0] * 6
        self._step = 0
        self._forces_t_s = -1.0
        self._clear_m = -math.inf  # forces a full broad-phase check at the first tick
        self._collide = True
        self._collide_prev = True
        self.model.opt.disableflags &= ~self._contact_bit
        self._pert_force_body = np.zeros(6)
        z = np.zeros(6)
        self._last_raw: tuple[Any, ...] = (z, z, z, z, z, z)
        self._prev_nu_r: FloatArray | None = None
        self._water_ned = self.current.velocity_ned_m_s
        self._pending: list[tuple[float, int, Measurement]] = []
        self._seq = 0
        self._next_frame_s = 0.0
        self._on_tick()  # readings (and the first frame) at t = 0

    def command(self, cmd: ThrusterCommand) -> None:
        """Hold new thruster setpoints (in [-1, 1]) until the next command.

        With ``sim.plant.compute_latency_s`` > 0 the setpoints reach the thrusters that much
        simulated time after this call (rounded to the physics step): the time a companion
        computer spends between the measurements of a tick and its command. Deterministic, so
        runs stay reproducible.

        Raises
        ------
        TypeError
            ``cmd`` is not a ThrusterCommand.
        ValueError
            Wrong number of setpoints or non-finite values. The previous setpoints stay in
            force and the rejection is counted in :attr:`rejected_commands`.
        """
        if not isinstance(cmd, ThrusterCommand):
            self.rejected_commands += 1
            raise TypeError(f"command() takes a ThrusterCommand, got {type(cmd).__name__}")
        try:
            forces = self.thrusters.set(cmd.setpoints)
        except ValueError:
            self.rejected_commands += 1
            raise
        if self._latency_steps == 0:
            self.data.ctrl[:] = forces
        else:
            self._cmd_queue.append((self._step + self._latency_steps, forces))

    def neutral(self) -> None:
        """All thruster setpoints to zero at once (the produced forces then decay with the
        thrusters' lag); never raises."""
        self.thrusters.reset()
        self._cmd_queue.clear()  # a safe stop is not delayed by the compute latency
        self.data.ctrl[:] = 0.0

    def health(self) -> VehicleHealth:
        """Always healthy: the simulated boards never go silent."""
        return VehicleHealth()

    def diagnostics(self) -> dict[str, Any]:
        """``rejected_commands``: commands refused by :meth:`command`."""
        return {"rejected_commands": int(self.rejected_commands)}

    def advance(self, until_s: float) -> list[Measurement]:
        """Run the physics to ``until_s`` (rounded to the nearest physics step) and return the
        measurements delivered meanwhile, in order of delivery.

        Raises
        ------
        ValueError
            ``until_s`` is not finite or lies in the past.
        """
        if not math.isfinite(until_s):
            raise ValueError(f"advance(until_s): until_s must be finite, is {until_s}")
        target = int(round(until_s / self._dt))
        if target < self._step:
            raise ValueError(
                f"advance(until_s={until_s}): the clock is already at {self.clock_s():.6f} s"
            )
        m, d, k = self.model, self.data, self._k
        q = self._cmd_queue
        while self._step < target:
            while q and q[0][0] <= self._step:
                self.data.ctrl[:] = q.popleft()[1]  # a delayed command takes effect
            into = self._step % k
            if into == 0:
                self._update_forces()
            n = min(k - into, target - self._step)
            if q:
                n = min(n, q[0][0] - self._step)
            mujoco.mj_step(m, d, n)
            self._step += n
            if self._step % k == 0:
                self._on_tick()
        return self._deliver(self.clock_s())

    def close(self) -> None:
        """Release the renderer; safe to call twice."""
        if self._renderer is not None and hasattr(self._renderer, "close"):
            self._renderer.close()
        self._renderer = None
        self._closed = True

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- ground truth and hooks
    def _pose_twist(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(position NED, R body->NED, body twist over ground)."""
        d, q, w = self.data, self._qadr, self._vadr
        p = _FLIP * d.qpos[q : q + 3]
        mujoco.mju_quat2Mat(self._mat9, d.qpos[q + 3 : q + 7])
        R = self._mat9.reshape(3, 3) * _FLIP_RF  # F R_mj F
        nu = np.empty(6)
        nu[:3] = R.T @ (_FLIP * d.qvel[w : w + 3])
        nu[3:] = _FLIP * d.qvel[w + 3 : w + 6]
        return p, R, nu

    def true_state(self) -> VehicleState:
        """Ground-truth pose (NED) and body twist over ground (not relative to the water)."""
        p, R, nu = self._pose_twist()
        return VehicleState(
            stamp_s=self.clock_s(),
            pose=NedPose.from_arrays(p, matrix_to_rpy(R)),
            twist=BodyTwist.from_array(nu),
        )

    def true_panel_pose(self) -> NedPose:
        """Pose of the target centre in NED (roll = pitch = 0, yaw = docking heading)."""
        pp = self.cfg.panel.pose
        return NedPose(pp.north_m, pp.east_m, pp.down_m, 0.0, 0.0, math.radians(pp.yaw_deg))

    def set_external_wrench(self, wrench: BodyWrench) -> None:
        """Persistent extra body-frame wrench at the CG (tests, manipulation loads).

        Takes effect at the next tick.
        """
        if not isinstance(wrench, BodyWrench):
            raise TypeError(f"set_external_wrench takes a BodyWrench, got {type(wrench).__name__}")
        self._external = wrench.as_array()
        self._external_l = self._external.tolist()

    def set_current(self, ned_m_s: ArrayLike | None) -> None:
        """Override the constant part of the water current [m/s] NED, from the next tick and
        across resets; ``None`` returns to ``cfg.sim.current.constant_ned_m_s``."""
        if ned_m_s is None:
            self._current_override = None
            self.current.set_constant(self.cfg.sim.current.constant_ned_m_s)
            return
        v = np.array(ned_m_s, dtype=np.float64)
        self.current.set_constant(v)  # validates shape and finiteness
        self._current_override = v

    def water_velocity_ned_m_s(self) -> FloatArray:
        """Current plus perturbation jet at the vehicle, as used at the last tick [m/s] NED."""
        return self._water_ned.copy()

    def thruster_forces_n(self) -> FloatArray:
        """Produced (lagged) force of each thruster [N]."""
        return np.array(self.data.act[: self.thrusters.n], dtype=np.float64)

    def thruster_commanded_forces_n(self) -> FloatArray:
        """Steady-state force each thruster is commanded to [N] (curve and saturation)."""
        return np.array(self.data.ctrl[: self.thrusters.n], dtype=np.float64)

    def perturbation_force_on_vehicle_n(self) -> FloatArray:
        """Body-frame force the perturbation jet causes now (through the damping) [N]."""
        return self._pert_force_body[:3].copy()

    def wrench_breakdown(self) -> WrenchBreakdown:
        """The body wrenches that acted in the last tick, by cause (thrusters: now)."""
        nu, damp, restoring, external, pert, am = (np.asarray(x, float) for x in self._last_raw)
        rot_damp = np.zeros(6)
        rot_damp[3:] = -self._d_lin_all[3:] * nu[3:]
        return WrenchBreakdown(
            thrusters=BodyWrench.from_array(self.thrusters.B @ self.thruster_forces_n()),
            damping=BodyWrench.from_array(damp + rot_damp),
            restoring=BodyWrench.from_array(restoring),
            external=BodyWrench.from_array(external),
            perturbation=BodyWrench.from_array(pert),
            added_mass_residual=BodyWrench.from_array(am),
        )

    def render_camera(self) -> CameraFrame:
        """Render a frame now from the true pose (no latency), e.g. for detector tests."""
        self._kinematics_for_render()
        frame: CameraFrame = self._make_renderer().render(self.data, self.clock_s())
        return frame

    def contact_report(self) -> ContactReport:
        """The contact monitor's report (seated probes, hull collisions, event log)."""
        mujoco.mj_kinematics(self.model, self.data)  # probe tips of the current state
        return self._contacts.report(self.data)

    # ---------------------------------------------------------------------------- internals
    def _state_floats(self) -> tuple[list[float], list[float], list[float]]:
        """(position NED, R body->NED row-major, body twist over ground) as plain floats."""
        if self._state_cache[0] == self._step:
            return self._state_cache[1]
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
        self._state_cache = (self._step, out)
        return out

    def _update_forces(self) -> None:
        """Recompute the held wrench at a tick start (see the module docstring)."""
        t = self._step * self._dt
        first = self._forces_t_s < 0.0
        if not first:
            self.current.step(self._tick_s)
        p, R, nu = self._state_floats()
        water = self.current.velocity_ned_m_s.tolist()
        current = water
        if self.perturbation is not None:
            self.perturbation.step(t, 0.0 if first else self._tick_s)
            jet = self.perturbation.water_velocity_ned(np.array(p), np.array(R).reshape(3, 3))
            water = [current[i] + float(jet[i]) for i in range(3)]
        self._water_ned = np.array(water)
        # cb depth: down of the vehicle centre + (R r_cb)_down
        cb = self._r_cb_l
        cb_depth = p[2] + R[6] * cb[0] + R[7] * cb[1] + R[8] * cb[2]
        buoy = self._buoyancy_full_n * submerged_fraction(
            cb_depth, self.cfg.sim.surface_transition_m
        )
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
        self._pert_force_body = pert
        am = self._zero6
        if self._has_am_residual:
            nu_r = np.array(nu)
            nu_r[:3] -= np.array(R).reshape(3, 3).T @ np.array(water)
            if self._prev_nu_r is not None:
                nu_r_dot = (nu_r - self._prev_nu_r) / self._tick_s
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
        speed = math.sqrt(nu[0] ** 2 + nu[1] ** 2 + nu[2] ** 2) + self._vehicle_radius_m * (
            math.sqrt(nu[3] ** 2 + nu[4] ** 2 + nu[5] ** 2)
        )
        self._collide_prev = self._collide
        self._collide = self._contacts_needed(np.array([p[0], -p[1], -p[2]]), speed)
        if self._collide != self._collide_prev:
            if self._collide:
                self.model.opt.disableflags &= ~self._contact_bit
            else:
                self.model.opt.disableflags |= self._contact_bit
        self._forces_t_s = t
        self._last_raw = (nu, damp, rest, ext, pert, am)

    def _kinematics_for_render(self) -> None:
        # positions only: keeps the solver warm start (and so the trajectory) untouched
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def _make_truth(
        self, p: list[float], rpy: tuple[float, ...], nu: list[float], t: float
    ) -> Truth:
        """A ``sim.sensors.Truth``; built without re-validation when its fields are the known
        four (the values come straight from the physics state), else through its constructor."""
        if self._truth_fast is None:
            import dataclasses

            names = {f.name for f in dataclasses.fields(Truth)}
            self._truth_fast = names == {"position_ned", "rpy", "body_twist", "stamp_s"}
        if not self._truth_fast:
            return Truth(
                position_ned=np.array(p), rpy=np.array(rpy), body_twist=np.array(nu), stamp_s=t
            )
        tr = object.__new__(Truth)
        object.__setattr__(tr, "position_ned", np.array(p))
        object.__setattr__(tr, "rpy", np.array(rpy))
        object.__setattr__(tr, "body_twist", np.array(nu))
        object.__setattr__(tr, "stamp_s", t)
        return tr

    def _push(self, deliver_s: float, meas: Measurement) -> None:
        self._pending.append((deliver_s, self._seq, meas))
        self._seq += 1

    def _on_tick(self) -> None:
        """Sensors, contacts and camera at a tick boundary (the physics state of now)."""
        t = self.clock_s()
        p, R, nu = self._state_floats()
        # ZYX angles of R (as iauv_toolbox.geometry.rotations.matrix_to_rpy)
        rpy = (
            math.atan2(R[7], R[8]),
            -math.asin(max(-1.0, min(1.0, R[6]))),
            math.atan2(R[3], R[0]),
        )
        for meas in self._sensors.poll(t, self._make_truth(p, rpy, nu, t)):
            self._push(t, meas)  # delivered now (a USBL fix keeps its earlier ping stamp)
        # the monitor only has work while collision detection runs (and once after, to clear)
        if self._collide or self._collide_prev:
            self._contacts.update(self.data, t)
        if self.camera_enabled and t + 1e-9 >= self._next_frame_s:
            self._kinematics_for_render()
            frame = self._make_renderer().render(self.data, t)
            self._push(t + self.cfg.vehicle.camera.latency_s, frame)
            period = 1.0 / self.cfg.vehicle.camera.rate_hz
            while self._next_frame_s <= t + 1e-9:
                self._next_frame_s += period

    def _deliver(self, now_s: float) -> list[Measurement]:
        due = [x for x in self._pending if x[0] <= now_s + 1e-9]
        if not due:
            return []
        self._pending = [x for x in self._pending if x[0] > now_s + 1e-9]
        due.sort(key=lambda x: (x[0], x[1]))
        return [x[2] for x in due]


__all__ = ["Simulator", "WrenchBreakdown"]
