"""Contact classification: probes in funnels, seated probes, hull/frame collisions.

* A contact between a probe geom and a geom of a funnel (:func:`sim.mjcf_world.geom_roles`)
  is *probe-in-funnel*; a probe touching anything else of the world is a *probe strike*.
* A probe is *seated* when its tip is within ``seat_axial_tolerance_m`` of its funnel's
  throat along the funnel axis and within ``seat_radial_tolerance_m`` of that axis
  (``panel.funnel_geometry``); this is geometry, so it holds with or without contact force.
* Any contact of a hull or frame geom (every vehicle geom that is not a probe) with the
  structure or the tank is a COLLISION: counted on each new touching pair and logged with
  time, geom names, penetration and normal force (also to the ``sim.contacts`` logger).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from iauv_toolbox.config.root import Config
from iauv_toolbox.geometry.layout import panel_frame

from .frames import frd_to_mj, mj_to_ned, ned_to_mj
from .mjcf_world import ROLE_FUNNEL, world_xml

FloatArray = NDArray[np.float64]

log = logging.getLogger(__name__)

VEHICLE_BODY = "vehicle"
#: Most recent events kept in the log (all are counted).
MAX_LOGGED_EVENTS = 10_000


@dataclass(frozen=True)
class ContactEvent:
    """A new touching pair: time [s], kind, the two geoms, penetration [m] (> 0 = overlap),
    normal force [N] and contact point in NED [m]."""

    stamp_s: float
    kind: str
    vehicle_geom: str
    world_geom: str
    penetration_m: float
    normal_force_n: float
    position_ned_m: tuple[float, float, float]


@dataclass(frozen=True)
class ProbeState:
    """One probe: its funnel contact, tip offsets from its throat and whether it is seated."""

    probe: str
    funnel: str
    seated: bool
    in_funnel_contact: bool
    axial_offset_m: float
    """Tip position along the funnel axis relative to the throat (negative = short) [m]."""
    radial_offset_m: float
    """Distance of the tip from the funnel axis [m]."""


@dataclass(frozen=True)
class ContactReport:
    """Snapshot of the contact state at ``stamp_s`` and the event history."""

    stamp_s: float
    probes: tuple[ProbeState, ...]
    hull_collision: bool
    """A hull or frame geom touches the structure or tank now."""
    collision_events: int
    """Number of hull/frame collisions (new touching pairs) since reset."""
    probe_strikes: int
    """Number of probe contacts with world geoms outside their funnel since reset."""
    events: tuple[ContactEvent, ...] = field(default_factory=tuple)

    @property
    def seated(self) -> dict[str, bool]:
        """Seated flag per probe name."""
        return {p.probe: p.seated for p in self.probes}

    @property
    def all_seated(self) -> bool:
        """Every probe seated."""
        return all(p.seated for p in self.probes)

    @property
    def probes_in_funnel_contact(self) -> int:
        """How many probes touch their funnel now."""
        return sum(p.in_funnel_contact for p in self.probes)


def _name(model: mujoco.MjModel, g: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"


class ContactMonitor:
    """Classifies MuJoCo contacts each tick (``update``) and reports (``report``).

    Parameters
    ----------
    model : mujoco.MjModel
        A model built by :func:`sim.mjcf.build_model_xml`.
    cfg : Config
        Probe and funnel geometry, seat tolerances.
    """

    def __init__(self, model: mujoco.MjModel, cfg: Config) -> None:
        self.model = model
        self.cfg = cfg
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, VEHICLE_BODY)
        if body < 0:
            raise ValueError(f"the model has no body named {VEHICLE_BODY!r}")
        self._body = int(body)
        w = world_xml(cfg)
        self._probe_geom: dict[int, int] = {}  # geom id -> probe index
        for i, pr in enumerate(cfg.vehicle.probes):
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, pr.name)
            if g < 0:
                raise ValueError(f"the model has no probe geom named {pr.name!r}")
            self._probe_geom[int(g)] = i
        self._funnel_of_geom: dict[int, int] = {}  # world geom id -> funnel index
        for j, fu in enumerate(cfg.panel.funnels):
            for nm in w.funnel_geoms[fu.name]:
                g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, nm)
                if g < 0:
                    raise ValueError(f"the model has no funnel geom named {nm!r}")
                self._funnel_of_geom[int(g)] = j
        self._world_role: dict[int, str] = {}
        for nm, role in w.roles.items():
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, nm)
            if g >= 0:
                self._world_role[int(g)] = role
        # seat geometry in MuJoCo world coordinates: throat points and funnel axes
        p0, R = panel_frame(cfg.panel)
        g = cfg.panel.funnel_geometry
        x_throat = g.mouth_setback_m + g.length_m
        self._throat_mj = np.array(
            [
                ned_to_mj(p0 + R @ np.array([x_throat, f.center_yz_m[0], f.center_yz_m[1]]))
                for f in cfg.panel.funnels
            ]
        )
        self._axis_mj = ned_to_mj(R[:, 0])
        self._tips_body_mj = np.array([frd_to_mj(np.asarray(p.tip_m)) for p in cfg.vehicle.probes])
        self._force = np.zeros(6)
        self.reset()

    def reset(self) -> None:
        """Forget events and counts (a new run)."""
        self._events: list[ContactEvent] = []
        self.collision_events = 0
        self.probe_strikes = 0
        self._touching: set[tuple[int, int]] = set()
        self._strike_pairs: set[tuple[int, int]] = set()
        self._hull_now = False
        self._in_funnel = [False] * len(self.cfg.vehicle.probes)
        self._stamp_s = 0.0
        self._probe_states: tuple[ProbeState, ...] | None = ()
        self._pose_at_update: tuple[FloatArray, FloatArray] = (np.zeros(3), np.eye(3).ravel())
        self._have_update = False

    # ---------------------------------------------------------------------------------------

    def tip_positions_mj(self, data: mujoco.MjData) -> FloatArray:
        """Probe tip positions in MuJoCo world coordinates, (n_probes, 3) [m]."""
        return self._tips_mj(data.xpos[self._body], data.xmat[self._body])

    def _tips_mj(self, xpos: FloatArray, xmat: FloatArray) -> FloatArray:
        R = xmat.reshape(3, 3)
        return np.asarray(xpos + self._tips_body_mj @ R.T, dtype=np.float64)

    def _probe_states_now(self, data: mujoco.MjData) -> tuple[ProbeState, ...]:
        return self._probe_states_at(data.xpos[self._body], data.xmat[self._body])

    def _probe_states_at(self, xpos: FloatArray, xmat: FloatArray) -> tuple[ProbeState, ...]:
        """The probe states with the vehicle body at ``xpos``, ``xmat`` (MuJoCo world)."""
        g = self.cfg.panel.funnel_geometry
        tips = self._tips_mj(xpos, xmat)
        out = []
        for i, (pr, fu) in enumerate(
            zip(self.cfg.vehicle.probes, self.cfg.panel.funnels, strict=True)
        ):
            d = tips[i] - self._throat_mj[i]
            axial = float(d @ self._axis_mj)
            radial = float(np.linalg.norm(d - axial * self._axis_mj))
            seated = abs(axial) <= g.seat_axial_tolerance_m and radial <= g.seat_radial_tolerance_m
            out.append(ProbeState(pr.name, fu.name, seated, self._in_funnel[i], axial, radial))
        return tuple(out)

    def update(self, data: mujoco.MjData, t_s: float) -> None:
        """Classify the contacts in ``data`` at time ``t_s`` [s]."""
        m = self.model
        touching: set[tuple[int, int]] = set()
        in_funnel = [False] * len(self.cfg.vehicle.probes)
        hull_now = False
        for k in range(data.ncon):
            c = data.contact[k]
            g1, g2 = int(c.geom1), int(c.geom2)
            b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
            if (b1 == self._body) == (b2 == self._body):
                continue  # not a vehicle-world pair
            gv, gw = (g1, g2) if b1 == self._body else (g2, g1)
            if c.dist > 0.0:
                continue  # within margin, not touching
            if gv in self._probe_geom:
                i = self._probe_geom[gv]
                if self._funnel_of_geom.get(gw) == i:
                    in_funnel[i] = True
                    continue
                kind = (
                    "probe_wrong_funnel"
                    if self._world_role.get(gw) == ROLE_FUNNEL
                    else "probe_strike"
                )
                pair = (gv, gw)
                if pair not in self._strike_pairs:
                    self.probe_strikes += 1
                    self._log_event(data, k, t_s, kind, gv, gw)
                touching.add(pair)
                continue
            hull_now = True
            pair = (gv, gw)
            touching.add(pair)
            if pair not in self._touching:
                self.collision_events += 1
                ev = self._log_event(data, k, t_s, "collision", gv, gw)
                log.warning(
                    "COLLISION t=%.3f s: %s hit %s (penetration %.1f mm, %.1f N)",
                    t_s,
                    ev.vehicle_geom,
                    ev.world_geom,
                    ev.penetration_m * 1000.0,
                    ev.normal_force_n,
                )
        self._strike_pairs = {p for p in touching if p[0] in self._probe_geom}
        self._touching = {p for p in touching if p[0] not in self._probe_geom}
        self._hull_now = hull_now
        self._in_funnel = in_funnel
        self._stamp_s = float(t_s)
        # the probe states of this update, computed when a report without data asks for them
        self._probe_states = None
        self._pose_at_update = (data.xpos[self._body].copy(), data.xmat[self._body].copy())
        self._have_update = True

    def _log_event(
        self, data: mujoco.MjData, k: int, t_s: float, kind: str, gv: int, gw: int
    ) -> ContactEvent:
        c = data.contact[k]
        mujoco.mj_contactForce(self.model, data, k, self._force)
        p = mj_to_ned(np.asarray(c.pos, dtype=np.float64))
        ev = ContactEvent(
            stamp_s=float(t_s),
            kind=kind,
            vehicle_geom=_name(self.model, gv),
            world_geom=_name(self.model, gw),
            penetration_m=float(-c.dist),
            normal_force_n=float(abs(self._force[0])),
            position_ned_m=(float(p[0]), float(p[1]), float(p[2])),
        )
        self._events.append(ev)
        if len(self._events) > MAX_LOGGED_EVENTS:
            del self._events[0]
        return ev

    def report(self, data: mujoco.MjData | None = None) -> ContactReport:
        """The current contact state (probe seats recomputed from ``data`` if given)."""
        if data is not None or not self._have_update:
            if data is None:
                raise RuntimeError("ContactMonitor.report() before any update() needs data")
            states = self._probe_states_now(data)
        else:
            if self._probe_states is None:
                self._probe_states = self._probe_states_at(*self._pose_at_update)
            states = self._probe_states
        return ContactReport(
            stamp_s=self._stamp_s,
            probes=states,
            hull_collision=self._hull_now,
            collision_events=self.collision_events,
            probe_strikes=self.probe_strikes,
            events=tuple(self._events),
        )


def seat_offsets(report: ContactReport) -> dict[str, tuple[float, float]]:
    """(axial, radial) tip offsets from the throat per probe [m] (diagnostics)."""
    return {p.probe: (p.axial_offset_m, p.radial_offset_m) for p in report.probes}


__all__ = ["ContactEvent", "ContactMonitor", "ContactReport", "ProbeState", "seat_offsets"]
