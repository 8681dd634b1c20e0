"""The runtime loop: sensors -> EKF-SLAM -> mission -> guidance -> controller -> allocator -> thrusters.

One :class:`MissionRunner` drives any :class:`~iauv_toolbox.interfaces.VehicleInterface` — the
MuJoCo simulator or the vehicle's boards — and never knows which it holds. Time comes only from
the vehicle's clock and the measurement stamps: each control tick asks the vehicle to
``advance`` to the next tick time, feeds every delivered measurement to the estimator (camera
frames first through the detector, late frames included: the EKF replays them at their
exposure stamp), then runs mission, guidance, controller and allocator once. In simulation the
vehicle steps physics instead of waiting, so the loop runs faster than real time.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..config import Config
from ..interfaces.controller import Controller, Request
from ..interfaces.detection import PanelDetection
from ..interfaces.measurements import CameraFrame, Measurement, ThrusterCommand
from ..interfaces.vehicle import VehicleInterface
from ..mission.docking import DockingMission, Goal, MissionInputs
from ..mission.outcomes import LosGoal, Outcome
from ..types import BodyWrench, NedPose, VehicleState
from .recorder import Recorder

log = logging.getLogger(__name__)


class Estimator(Protocol):
    """What the loop needs of the EKF-SLAM (:class:`~iauv_toolbox.estimation.ekf_slam.EkfSlam`)."""

    @property
    def initialised(self) -> bool: ...

    def process(self, m: object) -> Any: ...

    def process_detection(self, det: PanelDetection) -> Any: ...

    def vehicle_state(self, at_s: float | None = None) -> VehicleState: ...

    def landmark(self, landmark_id: str) -> Any: ...

    def ahrs_stale(self, now_s: float) -> bool: ...


class Detector(Protocol):
    """What the loop needs of the panel detector."""

    def detect(self, frame: CameraFrame) -> PanelDetection | None: ...


class Allocator(Protocol):
    """What the loop needs of the thruster allocator."""

    def allocate(self, wrench: BodyWrench, stamp_s: float) -> ThrusterCommand: ...


#: LOS guidance: (estimated state, goal) -> controller request (paper eq. 19-20).
LosLaw = Callable[[VehicleState, LosGoal], Request]
#: Optional evaluation hook (simulator only): ground-truth pose, never used to decide anything.
TruthSource = Callable[[], NedPose]
#: Optional safety hook: True when the back end reports a hull collision.
CollisionSource = Callable[[], bool]


@dataclass
class RunResult:
    """What a run produced."""

    outcome: Outcome
    end_s: float
    recorder: Recorder
    last_frame: CameraFrame | None
    last_detection: PanelDetection | None
    last_detection_frame: CameraFrame | None
    detections: int
    frames: int


class MissionRunner:
    """Runs the docking mission on a vehicle at ``cfg.control.rate_hz``."""

    def __init__(
        self,
        cfg: Config,
        vehicle: VehicleInterface,
        estimator: Estimator,
        detector: Detector,
        controller: Controller,
        allocator: Allocator,
        los: LosLaw,
        mission: DockingMission | None = None,
        truth: TruthSource | None = None,
        collision: CollisionSource | None = None,
        on_tick: Callable[[float], None] | None = None,
    ) -> None:
        self.cfg = cfg
        self.vehicle = vehicle
        self.estimator = estimator
        self.detector = detector
        self.controller = controller
        self.allocator = allocator
        self.los = los
        self.mission = mission if mission is not None else DockingMission(cfg)
        self.truth = truth
        self.collision = collision
        self.on_tick = on_tick
        self.panel_id = cfg.perception.landmark_id
        self.recorder = Recorder()
        self._last_detection: PanelDetection | None = None
        self._last_detection_frame: CameraFrame | None = None
        self._last_frame: CameraFrame | None = None
        self._frames = 0
        self._detections = 0

    def _handle(self, m: Measurement) -> None:
        if isinstance(m, CameraFrame):
            self._frames += 1
            self._last_frame = m
            if (self._frames - 1) % self.cfg.runtime.detector_every_nth_frame:
                return
            det = self.detector.detect(m)
            if det is None:
                return
            self._detections += 1
            self.recorder.detections_t_s.append(det.stamp_s)
            res = self.estimator.process_detection(det)
            if getattr(getattr(res, "outcome", None), "value", None) in ("gated", "invalid"):
                self.recorder.detections_gated_t_s.append(det.stamp_s)
                return
            self._last_detection = det
            self._last_detection_frame = m
        else:
            self.estimator.process(m)

    def _request(self, state: VehicleState | None, goal: Goal | None) -> Request | None:
        if goal is None or state is None:
            return None
        if isinstance(goal, LosGoal):
            return self.los(state, goal)
        return goal

    def run(self, rough_panel: NedPose, max_s: float | None = None) -> RunResult:
        """Run until the mission ends (or ``max_s`` of vehicle time); returns the outcome."""
        dt = 1.0 / self.cfg.control.rate_hz
        t = self.vehicle.clock_s()
        self.mission.reset(rough_panel, t)
        limit = t + (
            max_s
            if max_s is not None
            else self.cfg.mission.timeout_s + self.cfg.mission.hold_s + 60.0
        )
        n_thr = self.vehicle.n_thrusters
        idle = np.zeros(n_thr)
        outcome: Outcome | None = None
        while t < limit:
            t_next = t + dt
            for m in self.vehicle.advance(t_next):
                self._handle(m)
            t = self.vehicle.clock_s()
            ok = not self.estimator.ahrs_stale(t)
            state = self.estimator.vehicle_state(t) if self.estimator.initialised and ok else None
            panel = self.estimator.landmark(self.panel_id)
            goal = self.mission.step(MissionInputs(t, state, panel, self._last_detection, ok))
            if self.collision is not None and self.collision():
                self.mission.finish(Outcome.COLLISION, t, "hull collision reported by the vehicle")
                goal = None
            request = self._request(state, goal)
            if request is None or state is None:
                self.controller.reset()
                wrench = BodyWrench()
                cmd = ThrusterCommand(t, idle)
            else:
                wrench = self.controller.step(state, request)
                cmd = self.allocator.allocate(wrench, t)
            self.vehicle.command(cmd)
            true = None
            if self.truth is not None:
                tp = self.truth()
                true = np.concatenate([tp.position, tp.rpy])
            est_pose = (
                None if state is None else np.concatenate([state.pose.position, state.pose.rpy])
            )
            est_tw = None if state is None else state.twist.as_array()
            est_panel = None
            if panel is not None:
                est_panel = np.concatenate([panel.pose.position, panel.pose.rpy])
            self.recorder.log(
                t,
                est_pose,
                est_tw,
                true,
                self.mission.status.phase.value,
                wrench.as_array(),
                cmd.setpoints,
                est_panel,
            )
            if self.on_tick is not None:
                self.on_tick(t)
            if self.mission.status.outcome is not None:
                outcome = self.mission.status.outcome
                break
        if outcome is None:
            self.mission.finish(Outcome.TIMEOUT, t, "runner time limit")
            outcome = Outcome.TIMEOUT
        self.vehicle.command(ThrusterCommand(t, idle))
        self.recorder.phase_changes = [
            (c.stamp_s, c.phase.value, c.reason) for c in self.mission.status.changes
        ]
        return RunResult(
            outcome=outcome,
            end_s=t,
            recorder=self.recorder,
            last_frame=self._last_frame,
            last_detection=self._last_detection,
            last_detection_frame=self._last_detection_frame,
            detections=self._detections,
            frames=self._frames,
        )
