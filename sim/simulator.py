"""The MuJoCo simulator of the Girona 500 in its tank: implements ``VehicleInterface``.

Layout
------
:class:`Simulator` is a thin shell composing

* :mod:`sim.physics` (:class:`~sim.physics.VehiclePhysics`): the MuJoCo model and data, the
  held hydrodynamic wrench, thruster commands and their latency, stepping, with the collision
  broad phase of :mod:`sim.broadphase`;
* :mod:`sim.sensor_delivery` (:class:`~sim.sensor_delivery.SensorDelivery`): sensor readings
  and camera frames scheduled, held for their latency and delivered;
* :mod:`sim.rendering` (:class:`~sim.rendering.CameraView`): the camera renderer
  (:mod:`sim.camera`), made once and reused;
* :mod:`sim.contacts`: the contact monitor (seated probes, hull collisions).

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
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from iauv_toolbox.config import Config
from iauv_toolbox.geometry.layout import pose_in_front
from iauv_toolbox.geometry.rotations import matrix_to_rpy
from iauv_toolbox.interfaces.measurements import CameraFrame, Measurement, ThrusterCommand
from iauv_toolbox.interfaces.vehicle import VehicleHealth
from iauv_toolbox.types import BodyTwist, BodyWrench, NedPose, VehicleState

from .contacts import ContactMonitor, ContactReport
from .perturbation import PerturbationThruster
from .physics import StateFloats, VehiclePhysics
from .plant import plant_vehicle
from .rendering import CameraView
from .sensor_delivery import SensorDelivery
from .sensors import SensorSuite
from .thrusters import ThrusterBank
from .water_current import WaterCurrent

FloatArray = NDArray[np.float64]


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

    A thin shell over :class:`sim.physics.VehiclePhysics` (model, forces, stepping),
    :class:`sim.sensor_delivery.SensorDelivery` (readings and frames until due),
    :class:`sim.rendering.CameraView` (the camera) and :class:`sim.contacts.ContactMonitor`.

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
        self._physics = VehiclePhysics(self._plant_cfg, self.plant)
        self.model = self._physics.model
        self.data = self._physics.data
        self._body = self._physics.body
        self.thrusters: ThrusterBank = self._physics.thrusters
        self._camera = CameraView(self.model, self.data, self.cfg, self.plant.camera)
        self._current_override: FloatArray | None = None
        self._contacts = ContactMonitor(self.model, self.cfg)
        self._report_cache: tuple[tuple[int, bytes], ContactReport] | None = None
        self.rejected_commands = 0
        """Commands refused by :meth:`command` (wrong type or length)."""
        self._closed = False
        p, yaw = pose_in_front(cfg.panel, cfg.mission.approach_distance_m)
        self.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))

    # ----------------------------------------------------------------------- VehicleInterface
    @property
    def n_thrusters(self) -> int:
        """Number of thrusters (5 on the Girona 500)."""
        return self.thrusters.n

    def clock_s(self) -> float:
        """Simulated time since the last :meth:`reset` [s]."""
        return self._physics.step * self._physics.dt

    def reset(self, pose: NedPose, twist: BodyTwist | None = None, seed: int | None = None) -> None:
        """Put the vehicle at ``pose`` with body ``twist`` (over ground), clock to 0.

        Thrusters idle, external wrench cleared, current, perturbation and sensors re-seeded
        from ``seed`` (default: the constructor's seed), so a reset run is reproducible.
        """
        if seed is not None:
            self.seed = int(seed)
        ss = np.random.SeedSequence(self.seed)
        s_current, s_pert, s_sensors, s_camera = ss.spawn(4)
        self._camera.reseed(np.random.default_rng(s_camera))
        self.current = WaterCurrent(self.cfg.sim.current, np.random.default_rng(s_current))
        if self._current_override is not None:
            self.current.set_constant(self._current_override)
        self.perturbation: PerturbationThruster | None = None
        if self.perturbation_enabled:
            self.perturbation = PerturbationThruster(
                self.cfg.sim.perturbation,
                self.cfg.panel,
                self.plant_vehicle,
                self._physics.rho,
                np.random.default_rng(s_pert),
            )
        self._physics.reset(pose, twist, self.current, self.perturbation)
        self._delivery = SensorDelivery(
            self.cfg, SensorSuite(self.cfg, np.random.default_rng(s_sensors), plant=self.plant)
        )
        self._contacts.reset()
        self._report_cache = None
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
            self._physics.command(cmd.setpoints)
        except ValueError:
            self.rejected_commands += 1
            raise

    def neutral(self) -> None:
        """All thruster setpoints to zero at once (the produced forces then decay with the
        thrusters' lag); never raises."""
        self._physics.neutral()  # a safe stop is not delayed by the compute latency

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
        target = int(round(until_s / self._physics.dt))
        if target < self._physics.step:
            raise ValueError(
                f"advance(until_s={until_s}): the clock is already at {self.clock_s():.6f} s"
            )
        self._physics.step_to(target, self._on_tick)
        return self._delivery.deliver(self.clock_s())

    def close(self) -> None:
        """Release the renderer; safe to call twice."""
        self._camera.close()
        self._closed = True

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- ground truth and hooks
    def true_state(self) -> VehicleState:
        """Ground-truth pose (NED) and body twist over ground (not relative to the water)."""
        p, R, nu = self._physics.pose_twist()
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
        self._physics.set_external_wrench(wrench.as_array())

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
        return np.array(self._physics.water_ned, dtype=np.float64)

    def thruster_forces_n(self) -> FloatArray:
        """Produced (lagged) force of each thruster [N]."""
        return np.array(self.data.act[: self.thrusters.n], dtype=np.float64)

    def thruster_commanded_forces_n(self) -> FloatArray:
        """Steady-state force each thruster is commanded to [N] (curve and saturation)."""
        return np.array(self.data.ctrl[: self.thrusters.n], dtype=np.float64)

    def perturbation_force_on_vehicle_n(self) -> FloatArray:
        """Body-frame force the perturbation jet causes now (through the damping) [N]."""
        return np.array(self._physics.pert_force_body[:3], dtype=np.float64)

    def wrench_breakdown(self) -> WrenchBreakdown:
        """The body wrenches that acted in the last tick, by cause (thrusters: now)."""
        nu, damp, restoring, external, pert, am = (
            np.asarray(x, float) for x in self._physics.last_raw
        )
        rot_damp = np.zeros(6)
        rot_damp[3:] = -self._physics.d_lin_all[3:] * nu[3:]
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
        return self._camera.render(self.clock_s())

    def contact_report(self) -> ContactReport:
        """The contact monitor's report (seated probes, hull collisions, event log).

        Asked again for the same state (no tick, reset or change of ``data.qpos`` since; a
        trial asks twice per control cycle) it returns the same report without recomputing it.
        """
        key = (self._physics.step, self.data.qpos.tobytes())
        if self._report_cache is not None and self._report_cache[0] == key:
            return self._report_cache[1]
        mujoco.mj_kinematics(self.model, self.data)  # probe tips of the current state
        rep = self._contacts.report(self.data)
        self._report_cache = (key, rep)
        return rep

    # ---------------------------------------------------------------------------- internals
    @property
    def _contacts_needed(self) -> Any:
        """The broad phase's answer ``(p_mj, speed) -> bool`` (replaceable, for tests)."""
        return self._physics.contacts_needed

    @_contacts_needed.setter
    def _contacts_needed(self, f: Any) -> None:
        self._physics.contacts_needed = f

    @property
    def _collide(self) -> bool:
        """Does collision detection run in the current tick?"""
        return self._physics.collide

    def _state_floats(self) -> StateFloats:
        return self._physics.state_floats()

    def _update_forces(self) -> None:
        self._physics.update_forces()

    def _on_tick(self) -> None:
        """Sensors, contacts and camera at a tick boundary (the physics state of now)."""
        t = self.clock_s()
        ph = self._physics
        self._report_cache = None  # the monitor may learn of new contacts
        p, R, nu = ph.state_floats()
        self._delivery.on_tick(t, p, R, nu)
        # the monitor only has work while collision detection runs (and once after, to clear)
        if ph.collide or ph.collide_prev:
            self._contacts.update(self.data, t)
        if self.camera_enabled and self._delivery.frame_due(t):
            self._delivery.push_frame(t, self._camera.render(t))


__all__ = ["Simulator", "WrenchBreakdown"]
