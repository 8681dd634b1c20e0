"""The runtime loop against the vehicle contract, on the real simulator.

What a real vehicle brings to the loop: a ``neutral()`` that the loop calls first whenever a run
is stopped (an exception anywhere in the stack, Ctrl-C, SIGTERM), a ``health()`` whose failure
ends the mission LINK_LOST, ticks that overrun their period, and no ground truth. Faults are
injected with small wrappers around the simulator and the controller; the simulator itself is
never mocked. Runs are a few seconds of simulated time with the camera off (the mission stays
in its transit, which commands thrust from the EKF estimate), except for the command-line runs.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.interfaces.controller import Request
from iauv_toolbox.interfaces.measurements import Measurement, ThrusterCommand
from iauv_toolbox.interfaces.vehicle import VehicleHealth, VehicleInterface
from iauv_toolbox.mission.docking import DockingMission
from iauv_toolbox.mission.outcomes import Outcome
from iauv_toolbox.runtime.assembly import build_runner
from iauv_toolbox.runtime.faults import FaultyVehicle
from iauv_toolbox.runtime.loop import RunResult
from iauv_toolbox.runtime.report import jsonable, mission_report
from iauv_toolbox.types import BodyWrench, NedPose, VehicleState
from sim.simulator import Simulator
from sim.trial import TrialStopped, _raise_stop, evaluate, sample_start

#: Keys of the simulator's report that come from ground truth (or from the simulator's own
#: knobs): none may appear in the vehicle's own report.
TRUTH_KEYS = (
    "docked",
    "false_docked",
    "seated_at_declare",
    "seated_fraction_while_holding",
    "prewaypoint_error",
    "localization_rmse_m",
    "collisions",
    "true_panel",
    "start_pose",
    "hold_worst_retraction_m",
    "faults",
    "perturbation",
)


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config()


@pytest.fixture()
def sim(cfg: Config) -> Iterator[Simulator]:
    s = Simulator(cfg, seed=4, camera=False)
    s.reset(sample_start(cfg, np.random.default_rng(4)))
    yield s
    s.close()


class RecordingVehicle:
    """The simulator, passed through, with every contract call logged in order."""

    def __init__(
        self,
        inner: Simulator,
        calls: list[str],
        health: Callable[[float], VehicleHealth] | None = None,
    ) -> None:
        self.inner = inner
        self.calls = calls
        self._health = health
        self.commands: list[ThrusterCommand] = []

    @property
    def n_thrusters(self) -> int:
        return self.inner.n_thrusters

    def clock_s(self) -> float:
        return self.inner.clock_s()

    def command(self, cmd: ThrusterCommand) -> None:
        self.calls.append("command")
        self.commands.append(cmd)
        self.inner.command(cmd)

    def neutral(self) -> None:
        self.calls.append("neutral")
        self.inner.neutral()

    def advance(self, until_s: float) -> list[Measurement]:
        self.calls.append("advance")
        return self.inner.advance(until_s)

    def health(self) -> VehicleHealth:
        if self._health is not None:
            return self._health(self.inner.clock_s())
        return self.inner.health()

    def diagnostics(self) -> dict[str, Any]:
        return self.inner.diagnostics()

    def close(self) -> None:
        self.inner.close()


class FailingController:
    """The configured controller, which raises ``error`` at its ``k``-th step."""

    def __init__(
        self,
        inner: Any,
        k: int,
        error: BaseException,
        calls: list[str],
        phase: Callable[[], str] = lambda: "",
    ) -> None:
        self.inner, self.k, self.error, self.calls = inner, k, error, calls
        self.phase = phase
        self.name = inner.name
        self.steps = 0

    def reset(self) -> None:
        self.inner.reset()

    def step(self, state: VehicleState, request: Request) -> BodyWrench:
        self.steps += 1
        if self.steps == self.k:
            self.calls.append(f"phase {self.phase()}")
            self.calls.append("raise")
            raise self.error
        wrench: BodyWrench = self.inner.step(state, request)
        return wrench


class RecordingMission(DockingMission):
    """The docking mission, logging when it is finished."""

    def __init__(self, cfg: Config, calls: list[str]) -> None:
        super().__init__(cfg)
        self.calls = calls

    def finish(self, outcome: Outcome, t: float, reason: str) -> None:
        self.calls.append(f"finish {outcome.value}")
        super().finish(outcome, t, reason)


class ListHandler(logging.Handler):
    def __init__(self, calls: list[str]) -> None:
        super().__init__(logging.DEBUG)
        self.calls = calls

    def emit(self, record: logging.LogRecord) -> None:
        self.calls.append("log")


def run_failing(
    cfg: Config, sim: Simulator, k: int, error: BaseException
) -> tuple[RunResult, list[str], RecordingVehicle]:
    """A run whose controller raises ``error`` at its k-th step, all calls logged."""
    calls: list[str] = []
    vehicle = RecordingVehicle(sim, calls)
    runner = build_runner(cfg, vehicle)
    runner.mission = RecordingMission(cfg, calls)
    mission = runner.mission
    runner.controller = FailingController(
        runner.controller, k, error, calls, lambda: mission.status.phase.value
    )
    logger = logging.getLogger("iauv_toolbox.runtime.loop")
    handler, level = ListHandler(calls), logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    try:
        result = runner.run(sim.true_panel_pose(), max_s=6.0)
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    return result, calls, vehicle


def test_simulator_and_fault_wrapper_satisfy_the_vehicle_contract(
    cfg: Config, sim: Simulator
) -> None:
    faulty = FaultyVehicle(sim, cfg.runtime.faults, np.random.default_rng(0), phase=lambda: "")
    assert isinstance(sim, VehicleInterface)
    assert isinstance(faulty, VehicleInterface)
    faulty.command(ThrusterCommand(0.0, np.full(sim.n_thrusters, 0.5)))
    assert np.all(sim.data.ctrl != 0.0)
    faulty.neutral()
    assert np.array_equal(sim.thrusters.setpoints, np.zeros(sim.n_thrusters))
    assert np.array_equal(sim.data.ctrl, np.zeros(sim.n_thrusters))
    assert faulty.health().ok and faulty.health() == VehicleHealth()
    with pytest.raises(ValueError):
        faulty.command(ThrusterCommand(0.0, np.zeros(sim.n_thrusters + 1)))  # wrong length
    assert faulty.diagnostics() == {"rejected_commands": 1}


def test_an_exception_in_the_controller_stops_the_run_thrusters_neutral_first(
    cfg: Config, sim: Simulator
) -> None:
    result, calls, vehicle = run_failing(cfg, sim, 25, RuntimeError("solver blew up"))
    assert result.outcome is Outcome.STOPPED
    stop = result.stop
    assert stop is not None
    assert stop["kind"] == "exception"
    assert stop["message"] == "RuntimeError: solver blew up"
    # the phase of the tick that failed (1.25 s in: phase 1, transit or search by the start)
    assert stop["where"] in ("transit", "search") and stop["stage"] == "controller"
    assert calls[calls.index("raise") - 1] == f"phase {stop['where']}"
    assert stop["traceback"].startswith("Traceback") and ", in step" in stop["traceback"]
    assert "solver blew up" in stop["traceback"]
    # thrust was commanded before the fault, so a zero afterwards means something
    assert any(np.any(c.setpoints != 0.0) for c in vehicle.commands)
    i = calls.index("raise")
    assert calls[i + 1] == "neutral", calls[i - 2 :]
    assert "log" in calls[i + 2 :] and "finish STOPPED" in calls[i + 2 :]
    assert np.array_equal(sim.thrusters.setpoints, np.zeros(sim.n_thrusters))
    assert np.array_equal(sim.data.ctrl, np.zeros(sim.n_thrusters))
    assert result.recorder.phase_changes[-1][1] == "done"
    assert "STOPPED" in result.recorder.phase_changes[-1][2]
    # the tick stamps of the stop: the 25th controller step of a 20 Hz loop after the EKF's
    # initialisation at 0.5 s (one tick of slack)
    assert result.end_s == pytest.approx(0.5 + 24 / cfg.control.rate_hz, abs=1.01 / 20)


def test_ctrl_c_inside_the_run_is_a_stop_of_kind_interrupt(cfg: Config, sim: Simulator) -> None:
    result, calls, _ = run_failing(cfg, sim, 5, KeyboardInterrupt())
    assert result.outcome is Outcome.STOPPED
    assert result.stop is not None and result.stop["kind"] == "interrupt"
    assert result.stop["message"].startswith("KeyboardInterrupt: ")
    assert calls[calls.index("raise") + 1] == "neutral"
    assert np.array_equal(sim.data.ctrl, np.zeros(sim.n_thrusters))


def _wrapped(cause: BaseException) -> SystemError:
    """What numba's dispatcher raises when a signal's exception is set while its compiled code
    runs (seen: SIGTERM inside the detector's kernel)."""
    err = SystemError(
        "CPUDispatcher(<function _knn2_words>) returned a result with an exception set"
    )
    err.__cause__ = cause
    return err


def test_ctrl_c_wrapped_by_compiled_code_is_still_a_stop_of_kind_interrupt(
    cfg: Config, sim: Simulator
) -> None:
    result, _, _ = run_failing(cfg, sim, 5, _wrapped(KeyboardInterrupt()))
    assert result.stop is not None and result.stop["kind"] == "interrupt"
    assert "SystemError" in result.stop["traceback"]  # the whole story is kept


def test_sigterm_wrapped_by_compiled_code_is_still_a_stop_of_kind_sigterm(
    cfg: Config, sim: Simulator
) -> None:
    """``iauv dock`` exits 143 on SIGTERM, not 1 (an exception), even when the signal lands
    inside compiled code (the suite once saw exit 1 from exactly this)."""
    calls: list[str] = []
    vehicle = RecordingVehicle(sim, calls)
    runner = build_runner(cfg, vehicle)

    class Terminating(FailingController):
        def step(self, state: VehicleState, request: Request) -> BodyWrench:
            self.steps += 1
            if self.steps == 10:
                try:
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(0.5)
                except BaseException as sig:  # the runner's _Terminated
                    raise _wrapped(sig) from sig
            wrench: BodyWrench = self.inner.step(state, request)
            return wrench

    runner.controller = Terminating(runner.controller, 0, RuntimeError(), calls)
    result = runner.run(sim.true_panel_pose(), max_s=6.0)
    assert result.outcome is Outcome.STOPPED
    assert result.stop is not None and result.stop["kind"] == "sigterm"


def test_sigterm_inside_the_run_is_a_stop_and_the_handler_is_restored(
    cfg: Config, sim: Simulator
) -> None:
    def previous(signum: int, frame: object) -> None:  # pragma: no cover - must not run
        raise AssertionError("the runner's handler should have taken SIGTERM")

    old = signal.signal(signal.SIGTERM, previous)
    try:
        calls: list[str] = []
        vehicle = RecordingVehicle(sim, calls)
        runner = build_runner(cfg, vehicle)
        inner = runner.controller

        class Terminating(FailingController):
            def step(self, state: VehicleState, request: Request) -> BodyWrench:
                self.steps += 1
                if self.steps == 10:
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(0.5)  # the handler runs in the main thread before this returns
                wrench: BodyWrench = self.inner.step(state, request)
                return wrench

        runner.controller = Terminating(inner, 0, RuntimeError(), calls)
        result = runner.run(sim.true_panel_pose(), max_s=6.0)
        assert signal.getsignal(signal.SIGTERM) is previous
    finally:
        signal.signal(signal.SIGTERM, old)
    assert result.outcome is Outcome.STOPPED
    assert result.stop is not None and result.stop["kind"] == "sigterm"
    assert result.stop["message"].startswith("SIGTERM: ")
    assert calls[-1] == "neutral"  # nothing was commanded after it
    assert np.array_equal(sim.data.ctrl, np.zeros(sim.n_thrusters))


def test_a_vehicle_that_turns_unhealthy_ends_the_mission_link_lost_within_one_tick(
    cfg: Config, sim: Simulator
) -> None:
    def health(t_s: float) -> VehicleHealth:
        if t_s >= 3.0:
            return VehicleHealth(boards_alive=False, detail="thruster board heartbeat lost")
        return VehicleHealth()

    calls: list[str] = []
    vehicle = RecordingVehicle(sim, calls, health=health)
    runner = build_runner(cfg, vehicle)
    result = runner.run(sim.true_panel_pose(), max_s=8.0)
    dt = 1.0 / cfg.control.rate_hz
    assert result.outcome is Outcome.LINK_LOST
    assert result.stop is None
    assert 3.0 <= result.end_s <= 3.0 + dt + 1e-9
    assert result.recorder.phase_changes[-1][2] == "LINK_LOST: thruster board heartbeat lost"
    assert any(np.any(c.setpoints != 0.0) for c in vehicle.commands[:-1])
    assert calls[-3:] == ["advance", "neutral", "command"]
    assert np.array_equal(vehicle.commands[-1].setpoints, np.zeros(sim.n_thrusters))
    assert np.array_equal(sim.data.ctrl, np.zeros(sim.n_thrusters))


def test_ticks_that_outlast_the_period_are_counted_as_deadline_misses(
    cfg: Config, sim: Simulator
) -> None:
    dt = 1.0 / cfg.control.rate_hz
    runner = build_runner(cfg, sim)
    inner = runner.controller

    class Slow(FailingController):
        slow = 0

        def step(self, state: VehicleState, request: Request) -> BodyWrench:
            self.steps += 1
            if self.steps % 10 == 0:
                self.slow += 1
                time.sleep(1.2 * dt)
            wrench: BodyWrench = self.inner.step(state, request)
            return wrench

    slow = Slow(inner, 0, RuntimeError(), [])
    runner.controller = slow
    result = runner.run(sim.true_panel_pose(), max_s=3.0)
    assert slow.slow >= 4
    assert result.loop["deadline_misses"] >= slow.slow
    assert result.loop["ticks"] == len(result.recorder.t_s)
    # the simulator's clock waits for the loop: an overrun never skips a tick there
    assert result.loop["skipped_ticks"] == 0
    assert result.loop["period_ms"] == pytest.approx(1e3 * dt, rel=1e-12)


class LateVehicle(RecordingVehicle):
    """A real-time vehicle in miniature: on every 10th command its clock has run on by 2.4
    control periods (an overrun), the measurements of that time are delivered next."""

    def __init__(self, inner: Simulator, period_s: float) -> None:
        super().__init__(inner, [])
        self.period_s = period_s
        self.jumps = 0
        self._held: list[Measurement] = []

    def command(self, cmd: ThrusterCommand) -> None:
        super().command(cmd)
        if len(self.commands) % 10 == 0:
            self.jumps += 1
            self._held += self.inner.advance(self.inner.clock_s() + 2.4 * self.period_s)

    def advance(self, until_s: float) -> list[Measurement]:
        held, self._held = self._held, []
        return held + self.inner.advance(until_s)


def test_a_vehicle_clock_past_the_next_boundary_skips_to_the_next_future_tick(
    cfg: Config, sim: Simulator
) -> None:
    dt = 1.0 / cfg.control.rate_hz
    vehicle = LateVehicle(sim, dt)
    result = build_runner(cfg, vehicle).run(sim.true_panel_pose(), max_s=3.0)
    t = np.asarray(result.recorder.t_s)
    k = t / dt
    assert np.max(np.abs(k - np.round(k))) < 1e-6  # every tick on the t0 + k dt grid
    gaps = np.round(np.diff(k)).astype(int)
    assert vehicle.jumps >= 5
    assert result.loop["skipped_ticks"] == 2 * vehicle.jumps
    assert np.count_nonzero(gaps == 3) == vehicle.jumps and set(gaps) <= {1, 3}


def test_the_mission_report_of_a_run_without_truth_holds_no_truth(
    cfg: Config, sim: Simulator
) -> None:
    runner = build_runner(cfg, sim)  # no truth, no collision hook: the hardware path
    assert runner.truth is None and runner.collision is None
    rough = NedPose(13.0, 3.0, 2.5, 0.0, 0.0, 0.2)
    result = runner.run(rough, max_s=3.0)
    rep = mission_report(cfg, result, runner, sim)
    assert not set(TRUTH_KEYS) & set(rep)
    assert rep["outcome"] == "TIMEOUT" and rep["stop"] is None
    assert rep["rough_panel"] == {"north_m": 13.0, "east_m": 3.0, "down_m": 2.5, "yaw_rad": 0.2}
    assert rep["vehicle"] == {"rejected_commands": 0}
    assert rep["loop"]["ticks"] == len(result.recorder.t_s) == 60
    assert rep["estimator"]  # the EKF's counters
    assert np.all(np.isnan(result.recorder.arrays()["true_pose"]))
    json.dumps(jsonable(rep), allow_nan=False)
    # the simulator's scoring builds on it and adds exactly the truth on top
    full = evaluate(cfg, result, sim, runner.controller, runner=runner)
    assert set(rep) <= set(full)
    trial_only = {"true_panel", "start_pose", "hold_worst_retraction_m", "faults", "perturbation"}
    assert set(TRUTH_KEYS) - trial_only <= set(full)  # the rest run_trial adds
    assert full["localization_rmse_m"] is not None and math.isnan(full["localization_rmse_m"])


def _iauv(*args: str) -> list[str]:
    return [sys.executable, "-m", "iauv_toolbox.cli", *args]


def test_panel_fix_flag_overrides_the_config_and_reaches_the_mission(tmp_path: Path) -> None:
    """``--panel-fix`` beats a ``mission.panel_fix`` in the file; the trial flies to it."""
    conf = tmp_path / "short.yaml"
    conf.write_text(
        "mission:\n  timeout_s: 2.0\n"
        "  panel_fix: {north_m: 1.0, east_m: 1.0, down_m: 1.0, yaw_deg: 0.0}\n"
    )
    from iauv_toolbox.cli import main

    out = tmp_path / "dock"
    code = main(
        ["dock", "--config", str(conf), "--panel-fix", "12.5", "3.25", "2.75", "-30", "--out"]
        + [str(out)]
    )
    rep = json.loads((out / "report.json").read_text())
    assert code == 1 and rep["outcome"] == "TIMEOUT"
    assert rep["rough_panel_source"] == "operator"
    assert rep["rough_panel"] == pytest.approx(
        {"north_m": 12.5, "east_m": 3.25, "down_m": 2.75, "yaw_rad": math.radians(-30.0)},
        abs=1e-12,
    )


def test_sigterm_to_iauv_dock_stops_it_and_still_writes_the_report(tmp_path: Path) -> None:
    out = tmp_path / "dock"
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        _iauv("dock", "--seed", "0", "--out", str(out)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()  # printed just before the trial is built
        assert first.startswith("docking mission"), first
        time.sleep(6.0)  # set-up takes about 1 s; the mission runs for minutes
        assert proc.poll() is None
        t_sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
        waited = time.monotonic() - t_sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143, stdout + stderr
    assert waited < 30.0
    rep = json.loads((out / "report.json").read_text())
    assert rep["outcome"] == "STOPPED"
    assert rep["stop"]["kind"] == "sigterm"
    assert "Traceback" in rep["stop"]["traceback"]
    assert "Traceback" not in stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    # the stop is one line, the last; lines before it are the run's own warnings (e.g. an
    # EKF lock-out recovery), each one line
    stop = [ln for ln in lines if ln.startswith("iauv dock:")]
    assert len(stop) == 1 and "sigterm" in stop[0] and lines[-1] == stop[0], stderr
    assert "outcome              STOPPED" in stdout


@pytest.mark.parametrize(
    ("kind", "raised"),
    [("interrupt", KeyboardInterrupt), ("sigterm", SystemExit), ("exception", TrialStopped)],
)
def test_a_stopped_trial_raises_after_its_report_for_callers_of_many_trials(
    kind: str, raised: type[BaseException]
) -> None:
    """``iauv campaign`` stops on Ctrl-C / SIGTERM and records a crashed trial as ERROR."""
    report = {"stop": {"kind": kind, "where": "homing", "message": "RuntimeError: x"}}
    with pytest.raises(raised) as info:
        _raise_stop(report)
    err = info.value
    if isinstance(err, SystemExit):
        assert err.code == 143
    if isinstance(err, TrialStopped):
        assert isinstance(err, RuntimeError) and err.report is report
        assert str(err) == "trial stopped in homing: RuntimeError: x"
