"""Fault injection between the vehicle and the algorithms, seeded and configurable.

:class:`FaultyVehicle` wraps any :class:`~iauv_toolbox.interfaces.VehicleInterface` (it is one
itself): camera blackouts (frames delivered black), DVL dropouts (readings withheld in bursts), a
miscalibrated camera mount (frames carry wrong extrinsics).
:class:`FaultyDetector` mixes wrong panel detections into a detector's output. The algorithms
cannot tell an injected fault from a real one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..config.runtime import FaultsConfig
from ..geometry.rotations import rpy_to_matrix
from ..interfaces.detection import PanelDetection
from ..interfaces.measurements import CameraFrame, DvlMeasurement, Measurement, ThrusterCommand
from ..interfaces.vehicle import VehicleHealth, VehicleInterface


class FaultyVehicle:
    """A vehicle whose camera and DVL fail as configured."""

    def __init__(
        self,
        inner: VehicleInterface,
        faults: FaultsConfig,
        rng: np.random.Generator,
        phase: Callable[[], str],
    ) -> None:
        self.inner = inner
        self.faults = faults
        self.rng = rng
        self.phase = phase
        self._blackout_start: float | None = None
        self._dvl_until = -np.inf
        self._last_t = inner.clock_s()
        self.blacked_out_frames = 0
        self.dropped_dvl = 0

    @property
    def n_thrusters(self) -> int:
        return self.inner.n_thrusters

    def clock_s(self) -> float:
        return self.inner.clock_s()

    def command(self, cmd: ThrusterCommand) -> None:
        self.inner.command(cmd)

    def neutral(self) -> None:
        self.inner.neutral()

    def health(self) -> VehicleHealth:
        return self.inner.health()

    def diagnostics(self) -> dict[str, Any]:
        return self.inner.diagnostics()

    def close(self) -> None:
        self.inner.close()

    def _blackout(self, stamp_s: float) -> bool:
        b = self.faults.camera_blackout
        if not b.enabled:
            return False
        if self._blackout_start is None and self.phase() == b.phase:
            self._blackout_start = self.inner.clock_s() + b.after_s
        s = self._blackout_start
        return s is not None and s <= stamp_s < s + b.duration_s

    def advance(self, until_s: float) -> list[Measurement]:
        out: list[Measurement] = []
        d = self.faults.dvl_dropout
        if d.enabled:
            dt = max(0.0, until_s - self._last_t)
            if self.rng.random() < d.burst_rate_hz * dt:
                self._dvl_until = until_s + d.burst_duration_s
        self._last_t = until_s
        cal = np.asarray(self.faults.camera_extrinsics_error_m, dtype=np.float64)
        for m in self.inner.advance(until_s):
            if isinstance(m, CameraFrame) and np.any(cal != 0.0):
                m = CameraFrame(m.stamp_s, m.image, m.K, m.R_body_camera, m.t_body_camera_m + cal)
            if isinstance(m, CameraFrame) and self._blackout(m.stamp_s):
                self.blacked_out_frames += 1
                m = CameraFrame(
                    m.stamp_s, np.zeros_like(m.image), m.K, m.R_body_camera, m.t_body_camera_m
                )
            elif isinstance(m, DvlMeasurement) and m.stamp_s < self._dvl_until:
                self.dropped_dvl += 1
                continue
            out.append(m)
        return out


class FaultyDetector:
    """A detector that sometimes reports the panel somewhere it is not."""

    def __init__(self, inner: object, faults: FaultsConfig, rng: np.random.Generator) -> None:
        self.inner = inner
        self.cfg = faults.false_detections
        self.rng = rng
        self._last_stamp: float | None = None
        self.injected = 0

    def detect(self, frame: CameraFrame) -> PanelDetection | None:
        det: PanelDetection | None = self.inner.detect(frame)  # type: ignore[attr-defined]
        f = self.cfg
        dt = 0.0 if self._last_stamp is None else frame.stamp_s - self._last_stamp
        self._last_stamp = frame.stamp_s
        if not f.enabled or self.rng.random() >= f.rate_hz * max(dt, 0.0):
            return det
        self.injected += 1
        direction = self.rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        if det is not None:
            pos, rpy, cov = det.position_body_m, det.rpy_body_rad, det.covariance
        else:  # a ghost panel 2 m ahead
            pos, rpy = np.array([2.0, 0.0, 0.0]), np.zeros(3)
            cov = np.diag([1e-4] * 3 + [1e-4] * 3)
        wrong = pos + f.position_error_m * direction
        dyaw = np.radians(f.yaw_error_deg) * self.rng.choice([-1.0, 1.0])
        R = rpy_to_matrix(0.0, 0.0, dyaw)
        return PanelDetection(
            stamp_s=frame.stamp_s,
            landmark_id=det.landmark_id if det is not None else "panel",
            position_body_m=R @ wrong,
            rpy_body_rad=rpy + np.array([0.0, 0.0, dyaw]),
            covariance=cov,
            inliers=det.inliers if det is not None else 50,
            reprojection_error_px=1.0,
        )


class FaultyController:
    """A controller that raises once the configured mission time has passed (a software bug).

    Wraps any :class:`~iauv_toolbox.interfaces.controller.Controller`; everything else is the
    inner controller's.
    """

    def __init__(self, inner: Any, raises_after_s: float) -> None:
        self.inner = inner
        self.raises_after_s = float(raises_after_s)
        self._t0: float | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def reset(self) -> None:
        self.inner.reset()

    def step(self, state: Any, request: Any) -> Any:
        t = float(state.stamp_s)
        if self._t0 is None:
            self._t0 = t
        if t - self._t0 >= self.raises_after_s:
            raise RuntimeError(
                f"injected software fault: the controller raises {self.raises_after_s:g} s "
                "into the mission (runtime.faults.software)"
            )
        return self.inner.step(state, request)
