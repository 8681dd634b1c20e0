"""Closed-loop flights for the EKF tests: the simulator (sim.Simulator, no camera), the PID
controller of ``iauv_toolbox.control.factory`` fed with the EKF estimate, and the per-reading
normalised innovation squared (NIS) and the true estimation / tracking errors."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from iauv_toolbox.config import Config
from iauv_toolbox.control.factory import make_allocator, make_controller
from iauv_toolbox.estimation import EkfSlam, Outcome, UpdateKind
from iauv_toolbox.interfaces.controller import WaypointRequest
from iauv_toolbox.types import NedPose


@dataclass
class Flight:
    """What a closed-loop flight recorded (one row per control tick after initialisation)."""

    t: np.ndarray
    """Control tick times [s]."""
    est_err: np.ndarray
    """(k, 6): EKF estimate minus truth, [NED position m, body velocity m/s]."""
    nees: np.ndarray
    """(k,): vehicle-state NEES e' P^-1 e (6 dof) at each tick [-]."""
    track_err: np.ndarray
    """(k, 3): TRUE position minus the active waypoint, NED [m]."""
    fresh: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    """(k,): the filter's stamp equals the tick (a reading arrived this tick), so the estimate
    and the truth refer to the same instant."""
    nis: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    """Per update kind: (stamp, NIS) of every reading that formed an innovation."""
    ekf: EkfSlam | None = None
    collisions: int = 0


def fly(
    cfg: Config,
    start: NedPose,
    legs: Sequence[tuple[float, WaypointRequest]],
    duration_s: float,
    seed: int = 0,
) -> Flight:
    """Fly ``legs`` = [(from time s, waypoint)] on the EKF estimate for ``duration_s`` [s]."""
    from sim import Simulator

    sim = Simulator(cfg, seed=seed, camera=False, perturbation=False)
    try:
        sim.reset(start)
        ekf = EkfSlam.from_config(cfg)
        alloc = make_allocator(cfg)
        ctl = make_controller(cfg, alloc)
        dt = 1.0 / cfg.control.rate_hz
        nis: dict[str, list[tuple[float, float]]] = {k.value: [] for k in UpdateKind}
        rows_t, rows_e, rows_n, rows_w, rows_f = [], [], [], [], []
        k = 0
        while k * dt < duration_s:
            k += 1
            t = k * dt
            for m in sim.advance(t):
                r = ekf.process(m)
                if r.nis is not None and r.outcome in (Outcome.APPLIED, Outcome.GATED):
                    nis[r.kind.value].append((r.stamp_s, r.nis))
            if not ekf.initialised:
                continue
            wp = [w for t0, w in legs if t0 <= t][-1]
            st = ekf.vehicle_state(t)
            sim.command(alloc.allocate(ctl.step(st, wp), t))
            tr = sim.true_state()
            x, P = ekf.state
            e = np.concatenate((x[:3] - tr.pose.position, x[3:6] - tr.twist.as_array()[:3]))
            rows_t.append(t)
            rows_e.append(e)
            rows_f.append(abs(ekf.time_s - t) < 1e-6)
            rows_n.append(float(e @ np.linalg.solve(P[:6, :6], e)))
            rows_w.append(tr.pose.position - np.array([wp.north_m, wp.east_m, wp.down_m]))
        return Flight(
            t=np.array(rows_t),
            est_err=np.array(rows_e),
            nees=np.array(rows_n),
            track_err=np.array(rows_w),
            fresh=np.array(rows_f),
            nis=nis,
            ekf=ekf,
            collisions=sim.contact_report().collision_events,
        )
    finally:
        sim.close()


START = NedPose(8.0, 4.0, 2.5, 0.0, 0.0, 0.0)
"""Mid-tank, 6.6 m short of the default panel, well clear of walls and structure."""


def step_legs(depth_step_at_s: float = 2.0, horizontal_step_at_s: float = 14.0):
    """Hold (8, 4, 2.5), a 0.5 m depth step to 3.0 m, then a 1 m step north to (9, 4, 3)."""
    return [
        (0.0, WaypointRequest(8.0, 4.0, 2.5, 0.0)),
        (depth_step_at_s, WaypointRequest(8.0, 4.0, 3.0, 0.0)),
        (horizontal_step_at_s, WaypointRequest(9.0, 4.0, 3.0, 0.0)),
    ]
