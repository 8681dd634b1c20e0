"""The runtime loop: sensors -> EKF-SLAM -> mission -> guidance -> controller -> allocator -> thrusters.

One :class:`MissionRunner` drives any :class:`~iauv_toolbox.interfaces.VehicleInterface` — the
MuJoCo simulator or the vehicle's boards — and never knows which it holds. Time comes only from
the vehicle's clock and the measurement stamps: each control tick asks the vehicle to
``advance`` to the next tick time, feeds every delivered measurement to the estimator (camera
frames first through the detector, late frames included: the EKF replays them at their
exposure stamp), then runs mission, guidance, controller and allocator once. In simulation the
vehicle steps physics instead of waiting, so the loop runs faster than real time.

Ticks lie on the grid ``t0 + k / rate_hz`` of the vehicle's clock. On a real-time vehicle a tick
whose work outlasts the period lands past the next boundary: the loop then carries on at the
next boundary still in the future and counts the boundaries it skipped. Each tick's compute
time (from the return of ``advance`` to the command being sent) is measured with
:func:`time.perf_counter` for the run report only; nothing decides anything from it.

The loop ends the mission with ``LINK_LOST`` when the vehicle reports itself unhealthy, and
with ``STOPPED`` on any exception in the stack, Ctrl-C or SIGTERM: the thrusters are set
neutral first, then the stop is recorded in :attr:`RunResult.stop` and :meth:`MissionRunner.run`
returns normally, so the caller still writes its report.
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType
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
#: Optional safety judge outside the vehicle (the simulator's ground-truth contacts, a tank's
#: safety officer): True stops the run as ``COLLISION``. The mission never sees it — no vehicle
#: senses a hull collision — and the report says the judge, not the vehicle, stopped the run.
CollisionSource = Callable[[], bool]

#: A clock reading within this fraction of a period of a tick boundary counts as on it (it
#: absorbs the rounding of a simulator's clock to its physics step) [-].
_BOUNDARY_TOLERANCE = 1e-6


class _Terminated(BaseException):
    """Raised inside :meth:`MissionRunner.run` by its SIGTERM handler (never escapes it)."""


def _stop_cause(err: BaseException) -> BaseException:
    """The stop ``err`` stands for: a signal's exception (SIGTERM, Ctrl-C) raised while
    compiled code ran reaches the loop wrapped, as the ``__cause__`` / ``__context__`` of the
    ``SystemError`` that code's dispatcher raises for "a result with an exception set" (numba:
    seen with SIGTERM inside the detector's kernel); otherwise ``err`` itself."""
    seen: set[int] = set()
    e: BaseException | None = err
    while e is not None and id(e) not in seen:
        if isinstance(e, _Terminated | KeyboardInterrupt):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return err


class LoopMonitor:
    """Tick bookkeeping of the runtime loop: compute times, deadline misses, skipped ticks.

    Pure instrumentation: the compute times it is given come from the wall clock, and no
    algorithm reads them back. The tick grid it keeps (:meth:`next_tick`) is in the vehicle's
    clock only.

    Parameters
    ----------
    t0_s : float
        Vehicle time of tick 0 [s].
    period_s : float
        Control period, ``1 / cfg.control.rate_hz`` [s].
    """

    def __init__(self, t0_s: float, period_s: float) -> None:
        if not period_s > 0.0 or not math.isfinite(period_s):
            raise ValueError(f"LoopMonitor: period_s must be finite and > 0, is {period_s}")
        self.t0_s = float(t0_s)
        self.period_s = float(period_s)
        self.compute_s: list[float] = []
        """Compute time of every completed tick [s]."""
        self.deadline_misses = 0
        """Ticks whose compute time exceeded the period."""
        self.skipped_ticks = 0
        """Tick boundaries the vehicle's clock had passed before the loop got to them."""

    def boundary_s(self, k: int) -> float:
        """Vehicle time of tick ``k``: ``t0 + k * period`` [s]."""
        return self.t0_s + k * self.period_s

    def record(self, compute_s: float) -> None:
        """Count one tick that took ``compute_s`` of wall time [s] to compute."""
        self.compute_s.append(float(compute_s))
        if compute_s > self.period_s:
            self.deadline_misses += 1

    def next_tick(self, k: int, now_s: float) -> int:
        """Index of the tick to run after tick ``k``, given the vehicle's clock ``now_s`` [s].

        ``k + 1`` unless the clock has already passed that boundary; then the first boundary
        still ahead (or at ``now_s``), and the boundaries jumped over are counted as skipped.
        """
        j = math.ceil((now_s - self.t0_s) / self.period_s - _BOUNDARY_TOLERANCE)
        nxt = max(k + 1, j)
        self.skipped_ticks += nxt - (k + 1)
        return nxt

    def as_dict(self) -> dict[str, Any]:
        """``ticks``, ``deadline_misses``, ``skipped_ticks``, ``tick_compute_ms`` (``mean``,
        ``p99``, ``worst``; None before the first tick) and ``period_ms``."""
        c = np.asarray(self.compute_s, dtype=np.float64) * 1e3
        stats: dict[str, float | None] = {"mean": None, "p99": None, "worst": None}
        if c.size:
            stats = {
                "mean": float(np.mean(c)),
                "p99": float(np.percentile(c, 99.0)),
                "worst": float(np.max(c)),
            }
        return {
            "ticks": int(c.size),
            "deadline_misses": self.deadline_misses,
            "skipped_ticks": self.skipped_ticks,
            "tick_compute_ms": stats,
            "period_ms": self.period_s * 1e3,
        }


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
    loop: dict[str, Any] = field(default_factory=dict)
    """Tick statistics (:meth:`LoopMonitor.as_dict`)."""
    stop: dict[str, Any] | None = None
    """Why the run was STOPPED: ``kind`` ("exception", "interrupt" or "sigterm"), ``message``
    ("<Type>: <text>"), ``where`` (the mission phase at the time), ``stage`` (the step of the
    tick), ``t_s`` (vehicle time) and ``traceback`` (formatted); None when it was not."""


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
        self.rough_panel: NedPose | None = None
        """The rough panel fix of the last :meth:`run`."""
        self._last_detection: PanelDetection | None = None
        self._last_detection_frame: CameraFrame | None = None
        self._last_frame: CameraFrame | None = None
        self._frames = 0
        self._detections = 0
        self._t = math.nan
        self._stage = "start"
        self._armed = False
        self._stopping = False

    def _handle(self, m: Measurement) -> None:
        if isinstance(m, CameraFrame):
            self._frames += 1
            self._last_frame = m
            if (self._frames - 1) % self.cfg.runtime.detector_every_nth_frame:
                return
            self._stage = "detector"
            det = self.detector.detect(m)
            self._stage = "estimator"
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
            self._stage = "estimator"
            self.estimator.process(m)

    def _request(self, state: VehicleState | None, goal: Goal | None) -> Request | None:
        if goal is None or state is None:
            return None
        if isinstance(goal, LosGoal):
            return self.los(state, goal)
        return goal

    # ------------------------------------------------------------------ safe stop
    def _neutral(self) -> None:
        """``vehicle.neutral()``, guarded: a failing neutral must not mask why we stopped."""
        try:
            self.vehicle.neutral()
        except BaseException as err:  # best effort, by contract
            log.error("vehicle.neutral() failed: %s: %s", type(err).__name__, err)

    def _on_sigterm(self, signum: int, frame: FrameType | None) -> None:
        if self._armed and not self._stopping:
            self._stopping = True
            raise _Terminated(f"the process was asked to terminate (signal {signum})")

    def _install_sigterm(self) -> tuple[bool, Any]:
        """Route SIGTERM into the loop (main thread only); returns what to restore."""
        if threading.current_thread() is not threading.main_thread():
            return False, None
        try:
            prev = signal.signal(signal.SIGTERM, self._on_sigterm)
        except (ValueError, OSError):  # pragma: no cover - not the main interpreter
            return False, None
        return True, prev

    @staticmethod
    def _restore_sigterm(installed: tuple[bool, Any]) -> None:
        ok, prev = installed
        if ok:
            signal.signal(signal.SIGTERM, prev if prev is not None else signal.SIG_DFL)

    def _stop_record(self, raised: BaseException) -> dict[str, Any]:
        err = _stop_cause(raised)
        if isinstance(err, _Terminated):
            kind, message = "sigterm", f"SIGTERM: {err}"
        elif isinstance(err, KeyboardInterrupt):
            kind, message = "interrupt", f"KeyboardInterrupt: {err or 'Ctrl-C'}"
        else:
            kind, message = "exception", f"{type(err).__name__}: {err}"
        try:
            where = self.mission.status.phase.value
        except Exception:  # the mission itself may be what broke
            where = "?"
        return {
            "kind": kind,
            "message": message,
            "where": where,
            "stage": self._stage,
            "t_s": self._t,
            "traceback": "".join(traceback.format_exception(raised)),
        }

    def _trim_recorder(self) -> None:
        """Cut the per-tick series to one length (a stop can land inside :meth:`Recorder.log`)."""
        r = self.recorder
        series = ("t_s", "est_pose", "est_twist", "true_pose", "phase", "wrench", "setpoints")
        n = min(len(getattr(r, k)) for k in (*series, "est_panel"))
        for k in (*series, "est_panel", "seated"):
            del getattr(r, k)[n:]

    # ------------------------------------------------------------------ the loop
    def run(self, rough_panel: NedPose, max_s: float | None = None) -> RunResult:
        """Run until the mission ends (or ``max_s`` of vehicle time); returns the outcome.

        Does not raise for what happens inside the run: an exception anywhere in the stack,
        Ctrl-C or SIGTERM (routed here while ``run`` executes in the main thread) sets the
        thrusters neutral first and ends the run with ``Outcome.STOPPED`` and
        :attr:`RunResult.stop` filled in. Only a ``SystemExit`` (or another non-``Exception``
        base exception) goes through, after ``neutral()``. A vehicle whose ``health()``
        is not ``ok`` ends the mission ``LINK_LOST`` (neutral, then a zero command).
        """
        self.rough_panel = rough_panel
        self._t = math.nan
        self._stage = "start"
        self._stopping = False
        stop: dict[str, Any] | None = None
        monitor = LoopMonitor(0.0, 1.0 / self.cfg.control.rate_hz)
        installed = self._install_sigterm()
        try:
            self._armed = True
            try:
                outcome = self._loop(rough_panel, max_s, monitor)
            except (Exception, KeyboardInterrupt, _Terminated) as err:
                self._neutral()  # first, before anything else
                self._stopping = True
                self._armed = False
                stop = self._stop_record(err)
                outcome = Outcome.STOPPED
                log.info("run stopped (%s) in %s: %s", stop["kind"], stop["where"], stop["message"])
                try:
                    self.mission.finish(Outcome.STOPPED, self._t, stop["message"])
                except Exception as fin_err:  # keep the original stop
                    log.error("mission.finish failed after the stop: %s", fin_err)
                self._trim_recorder()
            except BaseException:  # SystemExit and the like: neutral, then let it through
                self._neutral()
                raise
            finally:
                self._armed = False
        finally:
            self._restore_sigterm(installed)
        self.recorder.phase_changes = [
            (c.stamp_s, c.phase.value, c.reason) for c in self.mission.status.changes
        ]
        return RunResult(
            outcome=outcome,
            end_s=self._t,
            recorder=self.recorder,
            last_frame=self._last_frame,
            last_detection=self._last_detection,
            last_detection_frame=self._last_detection_frame,
            detections=self._detections,
            frames=self._frames,
            loop=monitor.as_dict(),
            stop=stop,
        )

    def _loop(self, rough_panel: NedPose, max_s: float | None, monitor: LoopMonitor) -> Outcome:
        """The ticks of :meth:`run`; returns the outcome of a mission that ended by itself."""
        self._stage = "start"
        t = self._t = self.vehicle.clock_s()
        monitor.t0_s = t
        self.mission.reset(rough_panel, t)
        limit = t + (
            max_s
            if max_s is not None
            else self.cfg.mission.timeout_s + self.cfg.mission.hold_s + 60.0
        )
        n_thr = self.vehicle.n_thrusters
        idle = np.zeros(n_thr)
        outcome: Outcome | None = None
        k = 1
        while t < limit:
            self._stage = "advance"
            delivered = self.vehicle.advance(monitor.boundary_s(k))
            work0 = time.perf_counter()  # instrumentation only (tick compute time)
            t = self._t = self.vehicle.clock_s()
            self._stage = "health"
            h = self.vehicle.health()
            if not h.ok:
                self._neutral()
                self.mission.finish(
                    Outcome.LINK_LOST, t, h.detail or "the vehicle reported itself unhealthy"
                )
                outcome = Outcome.LINK_LOST
                break
            for m in delivered:
                self._handle(m)
            self._stage = "estimator"
            ok = not self.estimator.ahrs_stale(t)
            state = self.estimator.vehicle_state(t) if self.estimator.initialised and ok else None
            panel = self.estimator.landmark(self.panel_id)
            self._stage = "mission"
            goal = self.mission.step(MissionInputs(t, state, panel, self._last_detection, ok))
            self._stage = "collision check"
            if self.collision is not None and self.collision():
                self.mission.finish(
                    Outcome.COLLISION,
                    t,
                    "stopped by the safety judge (the simulator's ground truth: hull collision), "
                    "not by the vehicle",
                )
                goal = None
            self._stage = "guidance"
            request = self._request(state, goal)
            if request is None or state is None:
                self._stage = "controller"
                self.controller.reset()
                wrench = BodyWrench()
                cmd = ThrusterCommand(t, idle)
            else:
                self._stage = "controller"
                wrench = self.controller.step(state, request)
                self._stage = "allocator"
                cmd = self.allocator.allocate(wrench, t)
            self._stage = "command"
            self.vehicle.command(cmd)
            monitor.record(time.perf_counter() - work0)
            self._stage = "record"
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
                self._stage = "on_tick"
                self.on_tick(t)
            if self.mission.status.outcome is not None:
                outcome = self.mission.status.outcome
                break
            k = monitor.next_tick(k, self.vehicle.clock_s())
        if outcome is None:
            self.mission.finish(Outcome.TIMEOUT, t, "runner time limit")
            outcome = Outcome.TIMEOUT
        self._stage = "final command"
        if outcome is Outcome.LINK_LOST:
            try:  # neutral() has been sent; a dead link may refuse the command too
                self.vehicle.command(ThrusterCommand(t, idle))
            except Exception as err:
                log.info("zero command after LINK_LOST refused: %s: %s", type(err).__name__, err)
        else:
            self.vehicle.command(ThrusterCommand(t, idle))
        return outcome
