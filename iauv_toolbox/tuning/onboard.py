"""The on-board stack the tuning experiments drive: EKF-SLAM, controller, allocator.

The same parts as the mission's runtime loop (:func:`iauv_toolbox.runtime.assembly.build_runner`):
:class:`~iauv_toolbox.estimation.ekf_slam.EkfSlam` from the configuration fed with every
measurement the vehicle delivers, the configured controller back end and the shared
allocator, at ``control.rate_hz`` on the vehicle's clock. No ground truth: the controller
sees the EKF estimate, as on the vehicle. What was sensed and commanded is kept for
identification (DVL, AHRS, thruster setpoints, the estimated twist).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..config import Config
from ..control.factory import make_allocator, make_controller
from ..estimation.ekf_slam import EkfSlam
from ..interfaces.controller import Request
from ..interfaces.measurements import AhrsMeasurement, DvlMeasurement, ThrusterCommand
from ..interfaces.vehicle import VehicleInterface
from ..types import BodyWrench, FloatArray, VehicleState

#: Builds a fresh vehicle (at its start, clock at 0) for one experiment.
VehicleFactory = Callable[[], VehicleInterface]

#: Replaces the controller's (6,) wrench [X Y Z K M N] at time t [s] (open-loop tests).
WrenchOverride = Callable[[float, FloatArray], FloatArray]


@dataclass
class Log:
    """What the vehicle sensed and was commanded, as lists (see :meth:`tables`)."""

    dvl: list[DvlMeasurement] = field(default_factory=list)
    ahrs: list[AhrsMeasurement] = field(default_factory=list)
    cmd_t_s: list[float] = field(default_factory=list)
    cmd: list[FloatArray] = field(default_factory=list)
    tick_t_s: list[float] = field(default_factory=list)
    est_twist: list[FloatArray] = field(default_factory=list)
    """(6,) EKF body twist per tick (NaN before the EKF initialised)."""
    est_pose: list[FloatArray] = field(default_factory=list)
    """(6,) EKF pose [n e d roll pitch yaw] per tick (NaN before the EKF initialised)."""

    def tables(
        self, t0_s: float = -np.inf, t1_s: float = np.inf
    ) -> dict[str, dict[str, FloatArray]]:
        """Recording-style tables (``dvl``, ``ahrs``, ``commands``, ``estimates``) in [t0, t1]."""

        def win(t: FloatArray) -> NDArray[np.bool_]:
            return (t >= t0_s) & (t <= t1_s)

        dt = np.array([m.stamp_s for m in self.dvl])
        at = np.array([m.stamp_s for m in self.ahrs])
        ct = np.array(self.cmd_t_s)
        tt = np.array(self.tick_t_s)
        kd, ka, kc, kt = win(dt), win(at), win(ct), win(tt)
        return {
            "dvl": {
                "stamp_s": dt[kd],
                "velocity_m_s": np.array([m.velocity_m_s for m in self.dvl]).reshape(-1, 3)[kd],
                "mount_m": np.array([m.mount_m for m in self.dvl]).reshape(-1, 3)[kd],
                "valid": np.array([m.valid for m in self.dvl], dtype=bool)[kd],
            },
            "ahrs": {
                "stamp_s": at[ka],
                "rates_rad_s": np.array([m.rates_rad_s for m in self.ahrs]).reshape(-1, 3)[ka],
                "rpy_rad": np.array([m.rpy_rad for m in self.ahrs]).reshape(-1, 3)[ka],
            },
            "commands": {
                "stamp_s": ct[kc],
                "setpoints": np.array(self.cmd).reshape(len(self.cmd), -1)[kc],
            },
            "estimates": {
                "stamp_s": tt[kt],
                "twist": np.array(self.est_twist).reshape(-1, 6)[kt],
                "pose": np.array(self.est_pose).reshape(-1, 6)[kt],
            },
        }


class OnboardStack:
    """EKF + controller + allocator on one vehicle, one control tick at a time.

    Parameters
    ----------
    cfg : Config
        Estimator, controller back end, allocation and ``control.rate_hz``.
    vehicle : VehicleInterface
        Any back end (simulator or the vehicle's boards).
    """

    def __init__(self, cfg: Config, vehicle: VehicleInterface) -> None:
        self.cfg = cfg
        self.vehicle = vehicle
        self.period_s = 1.0 / cfg.control.rate_hz
        self.estimator = EkfSlam.from_config(cfg)
        self.allocator = make_allocator(cfg)
        self.controller = make_controller(cfg, self.allocator)
        self.log = Log()
        self._k = 0
        self._t0 = vehicle.clock_s()
        self._idle = np.zeros(vehicle.n_thrusters)

    @property
    def t_s(self) -> float:
        """The vehicle's clock [s]."""
        return self.vehicle.clock_s()

    def state(self) -> VehicleState | None:
        """The EKF's vehicle state now, or None before it initialised."""
        if not self.estimator.initialised or self.estimator.ahrs_stale(self.t_s):
            return None
        return self.estimator.vehicle_state(self.t_s)

    def tick(
        self,
        request: Request | Callable[[VehicleState], Request] | None,
        override: WrenchOverride | None = None,
    ) -> VehicleState | None:
        """Advance one control period, update the EKF, command the thrusters.

        ``request`` (or ``request(state)``) goes to the controller; None (or no estimate yet)
        commands idle thrusters. ``override`` may replace the wrench before allocation.
        Returns the state the controller saw.
        """
        self._k += 1
        for m in self.vehicle.advance(self._t0 + self._k * self.period_s):
            self.estimator.process(m)
            if isinstance(m, DvlMeasurement):
                self.log.dvl.append(m)
            elif isinstance(m, AhrsMeasurement):
                self.log.ahrs.append(m)
        t = self.t_s
        state = self.state()
        if request is None or state is None:
            self.controller.reset()
            cmd = ThrusterCommand(t, self._idle)
        else:
            req = request(state) if callable(request) else request
            tau = self.controller.step(state, req).as_array()
            if override is not None:
                tau = override(t, tau)
            cmd = self.allocator.allocate(BodyWrench.from_array(tau), t)
        self.vehicle.command(cmd)
        self.log.cmd_t_s.append(cmd.stamp_s)
        self.log.cmd.append(cmd.setpoints)
        self.log.tick_t_s.append(t)
        nan6 = np.full(6, np.nan)
        self.log.est_twist.append(nan6 if state is None else state.twist.as_array())
        self.log.est_pose.append(
            nan6 if state is None else np.concatenate([state.pose.position, state.pose.rpy])
        )
        return state
