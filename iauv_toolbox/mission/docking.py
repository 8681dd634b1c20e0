"""The docking state machine of paper §6 / Fig. 3.

Phase 1 — find the panel: LOS to a viewpoint in front of the rough panel position (the
paper's future acoustic fix), then viewpoints around it (each with a yaw sweep) until the EKF
has mapped the panel; ``ABORTED_NO_PANEL`` after ``search.max_waypoints`` viewpoints.

Phase 2 — dock: LOS to the waypoint ``approach_distance_m`` (2.0 m) in front of the mapped panel
(LOS, here and in phase 1, hands over to the holonomic waypoint ``los_handover_m`` from its
goal, where eq. 20's ramp would make it crawl), holonomic alignment there (this pose is kept as
the recovery waypoint), holonomic homing along the docking axis to ``predock_distance_m``
(0.7 m) with a moving set-point; detection lost for ``detection_lost_s`` -> back to the
recovery waypoint and retry; settled at 0.7 m -> the final
push (a force request: ``push_force_n`` along X, depth and yaw held). DOCKED is declared from
what the vehicle senses — the panel's measured range and offset (camera, else EKF) at the
seated distance of the layout, and the vehicle at rest — never from ground truth. A probe jammed
on a funnel rim stops the vehicle short of the seated distance: after ``push_timeout_s`` the
mission backs off and retries. Once seated it holds the push for ``hold_s``.

The class is pure logic: :meth:`DockingMission.step` takes the estimate and the latest detection
and returns the goal for guidance; the runtime loop does the rest.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..config import Config
from ..geometry.layout import docked_distance_m
from ..geometry.rotations import relative_pose, rot_z, rpy_to_matrix, wrap_angle
from ..interfaces.controller import ForceRequest, WaypointRequest
from ..interfaces.detection import PanelDetection
from ..types import NedPose, VehicleState
from .outcomes import LosGoal, Outcome, Phase

Goal = LosGoal | WaypointRequest | ForceRequest


class LandmarkView(Protocol):
    """What the mission reads of a mapped landmark (the EKF's landmark estimate)."""

    @property
    def pose(self) -> NedPose: ...


@dataclass(frozen=True)
class MissionInputs:
    """Everything the mission looks at in one tick."""

    stamp_s: float
    state: VehicleState | None
    """Estimated vehicle state, or None while the EKF is not initialised."""
    panel: LandmarkView | None
    """The mapped panel (EKF landmark), or None while unmapped."""
    detection: PanelDetection | None
    """The most recent panel detection (any age), or None."""
    estimator_ok: bool = True
    """False when the estimator reports a fault (e.g. stale attitude)."""


@dataclass
class PhaseChange:
    """A logged transition."""

    stamp_s: float
    phase: Phase
    reason: str


@dataclass
class MissionStatus:
    """Counters and times the report needs."""

    phase: Phase = Phase.INIT
    outcome: Outcome | None = None
    recoveries: int = 0
    jams: int = 0
    search_waypoints: int = 0
    mapped_s: float | None = None
    phase2_start_s: float | None = None
    push_start_s: float | None = None
    docked_s: float | None = None
    docked_source: str | None = None
    """What DOCKED was decided from: ``"camera"`` (a fresh detection at every sample of the
    settle window), ``"ekf"`` (the EKF's vehicle and panel estimates only, no fresh detection)
    or ``"camera+ekf"`` (some of each); None until DOCKED."""
    changes: list[PhaseChange] = field(default_factory=list)


def pose_in_front_of(panel: NedPose, distance_m: float) -> tuple[np.ndarray, float]:
    """Vehicle position and yaw ``distance_m`` in front of a panel pose (docking axis = its x)."""
    R = rot_z(panel.yaw_rad)
    return panel.position - distance_m * R[:, 0], panel.yaw_rad


def vehicle_in_panel_frame(state: VehicleState, panel: NedPose) -> np.ndarray:
    """Vehicle centre in the (yaw-only) panel frame [m]: x = -distance, y, z offsets."""
    R = rot_z(panel.yaw_rad)
    return R.T @ (state.pose.position - panel.position)


def vehicle_from_detection(det: PanelDetection) -> np.ndarray:
    """Vehicle centre in the panel frame, measured by the camera [m]."""
    p, _ = relative_pose(det.position_body_m, det.rpy_body_rad, np.zeros(3), np.zeros(3))
    return p


class DockingMission:
    """The docking state machine. Call :meth:`reset` with the rough panel fix, then :meth:`step`."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.m = cfg.mission
        self.seated_distance_m = docked_distance_m(cfg.vehicle, cfg.panel)
        self._tips_body = np.array([pr.tip_m for pr in cfg.vehicle.probes], dtype=np.float64)
        self._tip_x_m = float(np.mean(self._tips_body[:, 0]))
        # the back stops along the docking axis, in the panel frame: where the foremost tip is
        # at the seated distance (one plane)
        self._stop_x_m = -self.seated_distance_m + float(np.max(self._tips_body[:, 0]))
        self.status = MissionStatus()
        self._rough = NedPose(0.0, 0.0, 0.0)
        self._t_phase = 0.0
        self._since: dict[str, float | None] = {}
        self._recovery: WaypointRequest | None = None
        self._homing_progress_m = 0.0
        self._last_t: float | None = None
        self._viewpoints: list[tuple[np.ndarray, float]] = []
        self._look = 0
        self._push_depth = 0.0
        self._push_yaw = 0.0
        self._compliant = False  # this push has engaged: depth and yaw follow the funnels
        # the camera-placed pre-docking set-point [north, east, down, yaw] and the stamp of
        # the detection that last moved it
        self._cam_target: np.ndarray | None = None
        self._cam_stamp_s: float | None = None
        self._window: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._seat_ref: np.ndarray | None = None
        self._seat_check = ""
        self._hold_ne: tuple[float, float] | None = None

    # ------------------------------------------------------------------ set-up
    def reset(self, rough_panel: NedPose, start_s: float = 0.0) -> None:
        """Start a mission towards a rough panel pose (position and docking heading)."""
        self._rough = rough_panel
        self.status = MissionStatus()
        self._since = {}
        self._recovery = None
        self._homing_progress_m = 0.0
        self._last_t = None
        self._look = 0
        self._seat_ref = None
        self._hold_ne = None
        self._viewpoints = self._make_viewpoints(rough_panel)
        self._enter(Phase.INIT, start_s, "mission start")

    def _make_viewpoints(self, rough: NedPose) -> list[tuple[np.ndarray, float]]:
        """Search viewpoints: per bearing offset, each standoff far to near, facing the rough fix;
        the list repeats if ``max_waypoints`` asks for more. A viewpoint closer than
        ``search.wall_margin_m`` to a tank wall is moved inside (and faces the rough fix from
        there): a rough fix with a large yaw error can put it against a wall. One within that
        margin of a ``tank.fixtures`` obstacle is moved radially out of it (then inside the
        walls again), and left out if it cannot be: a wall-moved viewpoint once sat beside
        the perturbation thruster."""
        s = self.m.search
        size = np.array(self.cfg.tank.size_m[:2], dtype=np.float64)
        lo = np.minimum(s.wall_margin_m, size / 2)
        hi = np.maximum(size - s.wall_margin_m, size / 2)
        fixtures = [
            (np.array([f.north_m, f.east_m]), f.radius_m + s.wall_margin_m)
            for f in self.cfg.tank.fixtures
        ]
        ring = []
        for off in s.bearing_offsets_deg:
            heading = rough.yaw_rad + math.radians(off)
            for d in s.standoffs_m:
                p = rough.position - d * np.array([math.cos(heading), math.sin(heading), 0.0])
                q = p.copy()
                q[:2] = np.clip(p[:2], lo, hi)
                for centre, keep_out in fixtures:
                    r = q[:2] - centre
                    dist = float(np.linalg.norm(r))
                    if dist < keep_out:
                        away = r / dist if dist > 1e-9 else np.array([-1.0, 0.0])
                        q[:2] = np.clip(centre + keep_out * away, lo, hi)
                if any(np.linalg.norm(q[:2] - c) < k - 1e-9 for c, k in fixtures):
                    continue
                look = heading
                v = rough.position[:2] - q[:2]
                if not np.allclose(q, p) and np.linalg.norm(v) > 1e-6:
                    look = math.atan2(v[1], v[0])
                ring.append((q, look))
        if not ring:
            raise ValueError(
                "mission.search: every search viewpoint is within mission.search.wall_margin_m "
                "of a tank wall or a tank.fixtures obstacle"
            )
        return [ring[i % len(ring)] for i in range(s.max_waypoints)]

    # ------------------------------------------------------------------ helpers
    def _enter(self, phase: Phase, t: float, reason: str) -> None:
        self._window.clear()
        self._cam_target = self._cam_stamp_s = None
        self._seat_check = ""
        self.status.phase = phase
        self.status.changes.append(PhaseChange(t, phase, reason))
        self._t_phase = t
        self._since = {}

    def finish(self, outcome: Outcome, t: float, reason: str) -> None:
        self.status.outcome = outcome
        self._enter(Phase.DONE, t, f"{outcome.value}: {reason}")

    def _held(self, key: str, condition: bool, t: float, duration_s: float) -> bool:
        """True once ``condition`` has held continuously for ``duration_s``."""
        if not condition:
            self._since[key] = None
            return False
        start = self._since.get(key)
        if start is None:
            self._since[key] = t
            start = t
        return t - start >= duration_s

    def _recent(self, det: PanelDetection | None, t: float, age_s: float) -> bool:
        return det is not None and t - det.stamp_s <= age_s

    def _reached(
        self, state: VehicleState, wp: WaypointRequest, pos_tol: float, yaw_tol: float
    ) -> bool:
        e = np.array([wp.north_m, wp.east_m, wp.down_m]) - state.pose.position
        return (
            bool(np.all(np.abs(e) <= pos_tol))
            and abs(float(wrap_angle(wp.yaw_rad - state.pose.yaw_rad))) <= yaw_tol
        )

    def _wp(self, p: np.ndarray, yaw: float) -> WaypointRequest:
        return WaypointRequest(float(p[0]), float(p[1]), float(p[2]), float(wrap_angle(yaw)))

    def _speed(self, state: VehicleState) -> float:
        tw = state.twist
        return math.sqrt(tw.u_m_s**2 + tw.v_m_s**2 + tw.w_m_s**2)

    def _start_phase2(self, t: float, reason: str) -> None:
        self.status.mapped_s = self.status.mapped_s if self.status.mapped_s is not None else t
        if self.status.phase2_start_s is None:
            self.status.phase2_start_s = t
        self._enter(Phase.APPROACH, t, reason)

    def measured_offset(self, inp: MissionInputs) -> np.ndarray | None:
        """Vehicle centre in the panel frame from the freshest source: camera, else EKF [m]."""
        dd = self.m.dock_detection
        if self._recent(inp.detection, inp.stamp_s, dd.max_measurement_age_s):
            assert inp.detection is not None
            return vehicle_from_detection(inp.detection)
        if inp.state is not None and inp.panel is not None:
            return vehicle_in_panel_frame(inp.state, inp.panel.pose)
        return None

    def measured_relative_yaw(self, inp: MissionInputs) -> float | None:
        """Vehicle yaw relative to the panel [rad]: camera when fresh, else EKF/AHRS."""
        dd = self.m.dock_detection
        if self._recent(inp.detection, inp.stamp_s, dd.max_measurement_age_s):
            assert inp.detection is not None
            return -float(inp.detection.rpy_body_rad[2])
        if inp.state is not None and inp.panel is not None:
            return float(wrap_angle(inp.state.pose.yaw_rad - inp.panel.pose.yaw_rad))
        return None

    # ------------------------------------------------------------------ the step
    def step(self, inp: MissionInputs) -> Goal | None:
        """Advance the state machine; the goal for guidance (None = idle thrusters)."""
        t = inp.stamp_s
        st = self.status
        if st.phase is Phase.DONE:
            return None
        if st.phase is not Phase.DOCKED and t - self.status.changes[0].stamp_s > self.m.timeout_s:
            self.finish(Outcome.TIMEOUT, t, f"no dock within {self.m.timeout_s:.0f} s")
            return None
        if st.phase is Phase.INIT:
            if inp.state is not None and inp.estimator_ok:
                self._enter(Phase.TRANSIT, t, "estimator initialised")
            elif t - self._t_phase > self.m.estimator_init_timeout_s:
                self.finish(Outcome.ESTIMATOR_FAILURE, t, "EKF did not initialise")
            return None
        state = inp.state
        if state is None or not inp.estimator_ok:
            if st.phase is Phase.DOCKED:
                return ForceRequest(self.m.push_force_n, self._push_depth, self._push_yaw)
            self.finish(Outcome.ESTIMATOR_FAILURE, t, "estimator fault")
            return None

        if st.phase in (Phase.TRANSIT, Phase.SEARCH) and inp.panel is not None:
            self._start_phase2(t, "panel mapped")

        handler = getattr(self, f"_step_{st.phase.value}")
        goal: Goal | None = handler(inp, state, t)
        return goal

    def _los_handover_m(self) -> float:
        """Distance from an LOS goal at which the holonomic waypoint takes over [m]."""
        return self.m.los_handover_m

    # --- phase 1
    def _step_transit(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        p, _ = self._viewpoints[0]
        tol = self._los_handover_m()
        if np.linalg.norm((p - state.pose.position)[:2]) < tol:
            self.status.search_waypoints = 1
            self._look = 0
            self._enter(Phase.SEARCH, t, "rough position reached: search viewpoint 1")
        return LosGoal(float(p[0]), float(p[1]), float(p[2]), tol)

    def _step_search(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        s = self.m.search
        i = self.status.search_waypoints - 1
        p, heading = self._viewpoints[i]
        looks = (0.0, s.yaw_sweep_deg, -s.yaw_sweep_deg)
        wp = self._wp(p, heading + math.radians(looks[self._look]))
        tol = self.m.tolerances
        reached = self._reached(
            state, wp, tol.approach_position_m * 2, math.radians(tol.approach_yaw_deg * 2)
        )
        if self._held("look", reached, t, s.dwell_s):
            self._since["look"] = None
            self._look += 1
            if self._look >= len(looks):
                if self.status.search_waypoints >= s.max_waypoints:
                    self.finish(
                        Outcome.ABORTED_NO_PANEL,
                        t,
                        f"panel not detected from {s.max_waypoints} viewpoints",
                    )
                    return None
                self.status.search_waypoints += 1
                self._look = 0
                self._enter(Phase.SEARCH, t, f"search viewpoint {self.status.search_waypoints}")
        return wp

    # --- phase 2
    def _approach_wp(self, panel: NedPose) -> WaypointRequest:
        p, yaw = pose_in_front_of(panel, self.m.approach_distance_m)
        return self._wp(p, yaw)

    def _step_approach(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        assert inp.panel is not None
        wp = self._approach_wp(inp.panel.pose)
        tol = self._los_handover_m()
        if math.hypot(wp.north_m - state.pose.north_m, wp.east_m - state.pose.east_m) < tol:
            self._enter(Phase.ALIGN, t, "approach waypoint reached (LOS)")
            return wp
        return LosGoal(wp.north_m, wp.east_m, wp.down_m, tol)

    def _step_align(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        assert inp.panel is not None
        wp = self._approach_wp(inp.panel.pose)
        tol = self.m.tolerances
        ok = self._reached(state, wp, tol.approach_position_m, math.radians(tol.approach_yaw_deg))
        ok = ok and self._speed(state) < 5 * tol.predock_speed_m_s
        if self._held("align", ok, t, tol.settle_s):
            if self._recent(inp.detection, t, self.m.detection_lost_s):
                self._recovery = wp
                self._homing_progress_m = 0.0
                self._enter(Phase.HOMING, t, "aligned at the recovery waypoint")
            elif t - self._t_phase > self.m.timeout_s / 4:
                self.finish(
                    Outcome.ABORTED_RETRIES, t, "panel not in view at the recovery waypoint"
                )
                return None
        return wp

    def _step_homing(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        assert inp.panel is not None
        if not self._recent(inp.detection, t, self.m.detection_lost_s) and t - self._t_phase > 1.0:
            return self._recover(t, "detection lost while homing")
        dt = 0.0 if self._last_t is None else max(0.0, t - self._last_t)
        self._last_t = t
        travel = self.m.approach_distance_m - self.m.predock_distance_m
        self._homing_progress_m = min(
            travel, self._homing_progress_m + self.m.homing_speed_m_s * dt
        )
        d = self.m.approach_distance_m - self._homing_progress_m
        p, yaw = pose_in_front_of(inp.panel.pose, d)
        if self._homing_progress_m >= travel:
            self._enter(Phase.PREDOCK, t, "homing set-point at the pre-docking waypoint")
        return self._wp(p, yaw)

    def _recover(self, t: float, reason: str) -> Goal | None:
        self.status.recoveries += 1
        if self.status.recoveries > self.m.max_recoveries:
            self.finish(
                Outcome.ABORTED_RETRIES, t, f"{reason}; {self.m.max_recoveries} recoveries used"
            )
            return None
        self._enter(Phase.RECOVERY, t, reason)
        self._last_t = None
        return self._recovery

    def _step_recovery(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        assert inp.panel is not None
        wp = self._approach_wp(inp.panel.pose)
        self._recovery = wp
        tol = self.m.tolerances
        ok = self._reached(state, wp, tol.approach_position_m, math.radians(tol.approach_yaw_deg))
        seen = self._recent(inp.detection, t, self.m.detection_lost_s)
        if self._held("recovery", ok and seen, t, tol.settle_s):
            self._homing_progress_m = 0.0
            self._last_t = None
            self._enter(Phase.HOMING, t, "back at the recovery waypoint, panel in view: retry")
        elif t - self._t_phase > self.m.timeout_s / 4:
            self.finish(Outcome.ABORTED_RETRIES, t, "panel not seen again at the recovery waypoint")
            return None
        return wp

    def _window_mean(
        self, sample: np.ndarray | None, state: VehicleState, t: float, span_s: float
    ) -> tuple[np.ndarray, float] | None:
        """Add a sample; once samples cover ``span_s``, their mean and the mean speed."""
        if sample is not None:
            tw = state.twist
            self._window.append((t, sample, np.array([tw.u_m_s, tw.v_m_s, tw.w_m_s])))
        w = self._window
        while len(w) > 1 and w[1][0] <= t - span_s:
            w.popleft()
        if not w or t - w[0][0] < span_s - 1e-6:
            return None
        speeds = [float(np.linalg.norm(x[2])) for x in w]
        return np.mean([x[1] for x in w], axis=0), float(np.mean(speeds))

    def _window_drift_speed(self) -> float:
        """Norm of the mean body velocity over the window [m/s]: how fast the vehicle moves on
        average. The mean of the speeds (:meth:`_window_mean`) is biased upward by sensor
        noise (a still vehicle whose DVL-driven estimate has 1 cm/s of noise per axis averages
        1.4 cm/s of speed); the mean of the velocities is not, and a probe sliding in or out
        moves the vehicle with it."""
        return float(np.linalg.norm(np.mean([x[2] for x in self._window], axis=0)))

    def predock_error(self, inp: MissionInputs, state: VehicleState) -> np.ndarray | None:
        """[x, y, z, yaw] error from the pre-docking pose in the panel frame [m, rad].

        From the freshest camera detection when there is one (the vehicle's own, most precise
        measure of where it is relative to the panel), else from the EKF estimates.
        """
        m = self.m
        if self._recent(inp.detection, inp.stamp_s, m.dock_detection.max_measurement_age_s):
            assert inp.detection is not None
            off = vehicle_from_detection(inp.detection)
            dyaw = -float(inp.detection.rpy_body_rad[2])
        elif inp.panel is not None:
            off = vehicle_in_panel_frame(state, inp.panel.pose)
            dyaw = float(wrap_angle(state.pose.yaw_rad - inp.panel.pose.yaw_rad))
        else:
            return None
        return np.array([off[0] + m.predock_distance_m, off[1], off[2], dyaw])

    def camera_predock_setpoint(
        self, inp: MissionInputs, state: VehicleState
    ) -> WaypointRequest | None:
        """The pre-docking set-point placed from the camera (``mission.predock_reference``).

        Each fresh detection gives the error ``e = [x, y, z, yaw]`` of the vehicle from the
        pre-docking pose in the panel frame (:meth:`predock_error`). The panel's yaw it
        implies in the vehicle's own heading frame is ``psi_p = psi - e_yaw`` and the set-point
        is where that error is zero::

            p_sp = p - R_z(psi_p) e_xyz,    psi_sp = psi_p

        with ``p``, ``psi`` the estimated pose. The controller's error is then the camera's,
        not the EKF's; set-points from successive detections are low-pass filtered with
        ``mission.predock_camera_filter_s``. Between detections the last one is kept; None
        before the first fresh one.
        """
        det = inp.detection
        age = self.m.dock_detection.max_measurement_age_s
        if (
            det is not None
            and self._recent(det, inp.stamp_s, age)
            and det.stamp_s != self._cam_stamp_s
        ):
            e = self.predock_error(inp, state)
            assert e is not None
            psi_p = float(wrap_angle(state.pose.yaw_rad - e[3]))
            new = np.empty(4)
            new[:3] = state.pose.position - rot_z(psi_p) @ e[:3]
            new[3] = psi_p
            old, last = self._cam_target, self._cam_stamp_s
            if old is None or last is None:
                self._cam_target = new
            else:
                dt = max(0.0, det.stamp_s - last)
                tc = self.m.predock_camera_filter_s
                a = 1.0 if tc <= 0.0 else dt / (tc + dt)
                step = new - old
                step[3] = float(wrap_angle(step[3]))
                self._cam_target = old + a * step
            self._cam_stamp_s = det.stamp_s
        c = self._cam_target
        return None if c is None else self._wp(c[:3], float(c[3]))

    def _step_predock(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        assert inp.panel is not None
        p, yaw = pose_in_front_of(inp.panel.pose, self.m.predock_distance_m)
        wp = self._wp(p, yaw)
        if self.m.predock_reference == "camera":
            wp = self.camera_predock_setpoint(inp, state) or wp
        if not self._recent(inp.detection, t, self.m.detection_lost_s) and t - self._t_phase > 1.0:
            return self._recover(t, "detection lost at the pre-docking waypoint")
        tol = self.m.tolerances
        if t - self._t_phase > tol.predock_timeout_s:
            return self._recover(
                t, f"not settled at the pre-docking waypoint within {tol.predock_timeout_s:.0f} s"
            )
        # settled: over the last settle_s the mean error is inside the tolerances and the
        # vehicle is at rest (means, so sensor noise does not reset the clock every tick)
        stats = self._window_mean(self.predock_error(inp, state), state, t, tol.settle_s)
        if stats is not None:
            e, v = stats
            pos_ok = bool(np.all(np.abs(e[:3]) <= tol.predock_position_m))
            if (
                pos_ok
                and abs(e[3]) <= math.radians(tol.predock_yaw_deg)
                and v < tol.predock_speed_m_s
            ):
                self._push_depth = wp.down_m
                self._push_yaw = wp.yaw_rad
                self._compliant = False
                self.status.push_start_s = t
                self._enter(Phase.PUSH, t, "settled at the pre-docking waypoint: push")
                return self._push_request()
        return wp

    def attitude_tip_spread_m(self, roll_rad: float, pitch_rad: float) -> float:
        """How far apart along the docking axis roll and pitch place the probe tips, beyond the
        seated layout [m]: max - min over the tips of the x shift that the attitude alone gives
        (a nose-down pitch of 1 deg puts the bottom tip, 0.65 m below the side ones, 1.1 cm
        behind them). Seated on a level panel, roll and pitch are zero."""
        R = rpy_to_matrix(roll_rad, pitch_rad, 0.0)
        dx = (self._tips_body @ R.T)[:, 0] - self._tips_body[:, 0]
        return float(np.max(dx) - np.min(dx))

    def tip_shortfalls_m(self, inp: MissionInputs, state: VehicleState) -> np.ndarray | None:
        """How far each probe tip is short of its seated position along the docking axis [m]
        (> 0 = short), from the measured relative pose (the camera's full 6-DoF when fresh,
        else the EKF) and the layout. One side probe short while the centre is at the seated
        range shows as yaw, the bottom one as pitch: the range alone cannot tell."""
        dd = self.m.dock_detection
        if self._recent(inp.detection, inp.stamp_s, dd.max_measurement_age_s):
            assert inp.detection is not None
            p, rpy = relative_pose(
                inp.detection.position_body_m, inp.detection.rpy_body_rad, np.zeros(3), np.zeros(3)
            )
            # roll and pitch from the AHRS (gravity-referenced, the panel stands level), yaw
            # and position from the camera: a camera mounted 1 deg off in pitch would otherwise
            # place the bottom tip 0.65 m below the side ones 1.1 cm off its stop
            ps = state.pose
            R = rpy_to_matrix(ps.roll_rad, ps.pitch_rad, float(rpy[2]))
        elif inp.panel is not None:
            p = vehicle_in_panel_frame(state, inp.panel.pose)
            ps = state.pose
            R = rot_z(inp.panel.pose.yaw_rad).T @ rpy_to_matrix(
                ps.roll_rad, ps.pitch_rad, ps.yaw_rad
            )
        else:
            return None
        tips_x = p[0] + (self._tips_body @ R.T)[:, 0]
        return np.asarray(self._stop_x_m - tips_x)

    def _seated(self, inp: MissionInputs, state: VehicleState, t: float) -> bool:
        """Probes seated, judged over the last ``settle_s``: the mean measured range is at the
        seated distance of the layout, every probe tip (from the measured relative pose) is
        within ``tip_shortfall_tol_m`` of its seated position (inside its bore), has not
        moved by more than ``tip_motion_tol_m`` and is no more than ``tip_attitude_tol_m`` off
        the others by the AHRS's roll and pitch, the mean offsets from the docking axis are
        small and the vehicle is at rest although it pushes. A probe held on a rim stops far
        short of that range; one still sliding in, or levered out, moves."""
        dd = self.m.dock_detection
        off, rel = self.measured_offset(inp), self.measured_relative_yaw(inp)
        short = self.tip_shortfalls_m(inp, state)
        camera = float(self._recent(inp.detection, inp.stamp_s, dd.max_measurement_age_s))
        ps = state.pose
        tilt = self.attitude_tip_spread_m(ps.roll_rad, ps.pitch_rad)
        sample = (
            None
            if off is None or rel is None or short is None
            else np.hstack([off, rel, short, tilt, camera])
        )
        stats = self._window_mean(sample, state, t, dd.settle_s)
        if stats is None:
            return False
        o, _ = stats
        v = self._window_drift_speed()
        self._seat_ref = o[:4]
        dist_ok = abs(-o[0] - self.seated_distance_m) <= dd.seat_distance_tol_m
        # every tip within tolerance at every sample of the window, not on average: a window
        # mean hides a probe backing out at its end (seed 4244 declared DOCKED while a side
        # probe, pulled out by a slow yaw, measured 1.2 cm short; its 2 s mean was 5 mm)
        tips = np.array([s[4:-2] for _, s, _ in self._window])
        tips_ok = float(np.max(np.abs(tips))) <= dd.tip_shortfall_tol_m
        # and no tip moves: the calibration's offsets are constant, a probe going in or out is not
        spread = float(np.max(np.ptp(tips, axis=0)))
        tips_ok = tips_ok and spread <= dd.tip_motion_tol_m
        # the tips' offsets from one another that roll and pitch make, from the AHRS (gravity-
        # referenced, the panel stands level: no camera calibration in it), held to the seat
        tilt_max = max(float(s[-2]) for _, s, _ in self._window)
        tips_ok = tips_ok and tilt_max <= dd.tip_attitude_tol_m
        lat_ok = abs(o[1]) <= dd.lateral_tol_m and abs(o[2]) <= dd.lateral_tol_m
        seated = bool(dist_ok and tips_ok and lat_ok and v < dd.still_speed_m_s)
        # what the last judgement saw, for the jam message: which condition failed
        worst_tip = float(np.max(np.abs(tips)))
        self._seat_check = (
            f"range {-o[0]:.3f} m, worst tip {1000 * worst_tip:+.1f} mm "
            f"(moved {1000 * spread:.1f} mm, {1000 * tilt_max:.1f} mm by attitude), "
            f"lateral {100 * o[1]:+.1f}/{100 * o[2]:+.1f} cm, drift {100 * v:.1f} cm/s"
        )
        if seated:
            frac = float(o[-1])
            self.status.docked_source = (
                "camera" if frac >= 1.0 else "ekf" if frac <= 0.0 else "camera+ekf"
            )
        return seated

    def _step_push(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        dd = self.m.dock_detection
        if self._seated(inp, state, t):
            self.status.docked_s = t
            self._enter(
                Phase.DOCKED,
                t,
                "probes seated (measured range at the seated distance, every tip at its stop, "
                f"at rest; from {self.status.docked_source})",
            )
        elif t - self._t_phase > dd.push_timeout_s:
            self.status.jams += 1
            off = self.measured_offset(inp)
            rng = f"{-off[0]:.3f} m" if off is not None else "unknown"
            if self._seat_check:
                rng = self._seat_check.removeprefix("range ")
            self.status.recoveries += 1
            if self.status.recoveries > self.m.max_recoveries:
                self.finish(Outcome.ABORTED_RETRIES, t, f"jammed (range {rng}); recoveries used")
                return None
            self._enter(
                Phase.BACKOFF, t, f"not seated after {dd.push_timeout_s:.0f} s (range {rng}): jam"
            )
            return self._step_backoff(inp, state, t)
        self._follow_funnels(inp, state)
        return self._push_request()

    def _push_request(self) -> ForceRequest:
        """The push, compliant once the probes are engaged (:meth:`_follow_funnels`)."""
        return ForceRequest(
            self.m.push_force_n, self._push_depth, self._push_yaw, compliant_yaw=self._compliant
        )

    def _follow_funnels(self, inp: MissionInputs, state: VehicleState) -> None:
        """Once the probes are engaged, hold depth and yaw where the funnels put the vehicle.

        Before engagement the push holds the pre-docking depth and yaw, which keeps the probes
        on the funnel mouths. Those set-points come from the vehicle's estimate of the panel,
        which is off the funnels' own axis by its calibration errors (a camera mounted 0.5 deg
        off in yaw puts the set-point 0.5 deg off the seated heading). Once the measured range
        is within ``dock_detection.compliant_within_m`` of the seated distance, the funnels
        guide: holding the estimated set-point there makes the heading and depth loops fight
        them, their integrals wind up against the back stops and lever a probe out, and the
        vehicle never comes to rest (measured, realistic profile: a port probe levered 1-2 cm
        out every ~3 s for 15 s, four jams, ABORTED_RETRIES while the vehicle could seat). From
        engagement to the end of the push the set-points follow the estimated depth and yaw,
        so the loops only damp motion and the funnels set the pose; the request says so
        (``ForceRequest.compliant_yaw``), for the controllers' own integral action on yaw
        would still hold the heading of engagement (hard profile, seed 5036: the port probe
        held 15 mm short against its bore wall, 0.9 deg the camera's calibration cannot see,
        and DOCKED declared falsely).
        """
        if not self._compliant:
            off = self.measured_offset(inp)
            if off is None:
                return
            within = self.m.dock_detection.compliant_within_m
            self._compliant = bool(-off[0] <= self.seated_distance_m + within)
        if self._compliant:
            self._push_depth = state.pose.down_m
            self._push_yaw = state.pose.yaw_rad

    def _step_backoff(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        assert inp.panel is not None
        p, yaw = pose_in_front_of(inp.panel.pose, self.m.predock_distance_m)
        if t - self._t_phase >= self.m.dock_detection.backoff_s:
            self._enter(Phase.PREDOCK, t, "backed off: settle and push again")
        return self._wp(p, yaw)

    def _step_docked(self, inp: MissionInputs, state: VehicleState, t: float) -> Goal | None:
        dd = self.m.dock_detection
        off = self.measured_offset(inp)
        out = off is not None and -off[0] > self.seated_distance_m + dd.unseat_distance_m
        if self._held("unseated", out, t, dd.settle_s):
            self.finish(
                Outcome.LOST_DOCK, t, "measured range left the seated distance while holding"
            )
            return None
        if t - self._t_phase >= self.m.hold_s:
            self.finish(Outcome.DOCKED, t, f"held docked for {self.m.hold_s:.0f} s")
            return None
        rel = self.measured_relative_yaw(inp)
        if off is not None and rel is not None and self._seat_ref is not None:
            # hold = now minus the measured deviation from the seated reference, so the
            # controller's depth, yaw and across-track errors are exactly the (camera)
            # measured deviations
            self._push_depth = state.pose.down_m - float(off[2] - self._seat_ref[2])
            self._push_yaw = float(wrap_angle(state.pose.yaw_rad - (rel - self._seat_ref[3])))
            if self.m.hold_sway:
                # lateral deviation of the probe tips, not of the centre: yawing about the
                # seated tips moves the centre sideways by x_tip * dpsi, which is not a
                # lateral load to cancel (panel y ~ yaw-frame y when seated)
                dpsi = float(wrap_angle(rel - self._seat_ref[3]))
                dy = float(off[1] - self._seat_ref[1]) + self._tip_x_m * dpsi
                psi = state.pose.yaw_rad
                self._hold_ne = (
                    state.pose.north_m + math.sin(psi) * dy,
                    state.pose.east_m - math.cos(psi) * dy,
                )
        return self._docked_request()

    def _docked_request(self) -> ForceRequest:
        """The hold: the push, depth and yaw held, and (``hold_sway``) the seated lateral position."""
        return ForceRequest(
            self.m.push_force_n,
            self._push_depth,
            self._push_yaw,
            hold_position_ne_m=self._hold_ne if self.m.hold_sway else None,
        )
