"""Build the whole on-board stack for a vehicle from one configuration.

The same function serves the simulator and the real vehicle: it takes any
:class:`~iauv_toolbox.interfaces.VehicleInterface` and wires EKF-SLAM, the ORB detector, the
configured controller back end, the allocator and LOS guidance into a :class:`MissionRunner`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from ..config import Config
from ..control.factory import make_allocator, make_controller
from ..control.guidance import LosGuidance
from ..estimation.ekf_slam import EkfSlam
from ..interfaces.controller import Request, WaypointRequest
from ..interfaces.vehicle import VehicleInterface
from ..mission.outcomes import LosGoal
from ..perception.orb_detector import PanelDetector
from ..types import NedPose, VehicleState
from .loop import CollisionSource, MissionRunner, TruthSource


def make_los_law(cfg: Config) -> Callable[[VehicleState, LosGoal], Request]:
    """LOS pure pursuit (paper eq. 19-20) from the configured guidance constants."""
    guidance = LosGuidance(cfg.control, cfg.vehicle)
    period_s = 1.0 / cfg.control.rate_hz
    last: list[Any] = [None, -math.inf]  # the previous goal and its state stamp

    def law(state: VehicleState, goal: LosGoal) -> Request:
        # a turn on the spot holds where it began only within one leg flown without a break
        # (a new goal, or other requests in between, start afresh)
        if goal != last[0] or not 0.0 <= state.stamp_s - last[1] <= 2.5 * period_s:
            guidance.reset()
        last[0], last[1] = goal, state.stamp_s
        # LOS ignores the waypoint's yaw: the bearing becomes the desired yaw (eq. 19)
        wp = WaypointRequest(goal.north_m, goal.east_m, goal.down_m, state.pose.yaw_rad)
        return guidance.request(state, wp)

    return law


def operator_panel_fix(cfg: Config) -> NedPose | None:
    """The operator's rough panel fix (``mission.panel_fix``) as a pose, yaw in radians; None
    when the configuration gives none."""
    f = cfg.mission.panel_fix
    if f is None:
        return None
    return NedPose(f.north_m, f.east_m, f.down_m, 0.0, 0.0, math.radians(f.yaw_deg))


def build_runner(
    cfg: Config,
    vehicle: VehicleInterface,
    truth: TruthSource | None = None,
    collision: CollisionSource | None = None,
    on_tick: Callable[[float], None] | None = None,
) -> MissionRunner:
    """A :class:`MissionRunner` with the stack the configuration asks for."""
    allocator = make_allocator(cfg)
    controller = make_controller(cfg, allocator)
    fault_after = cfg.runtime.faults.software.controller_raises_after_s
    if fault_after is not None:
        from .faults import FaultyController

        controller = FaultyController(controller, fault_after)  # type: ignore[assignment]
    return MissionRunner(
        cfg,
        vehicle,
        estimator=EkfSlam.from_config(cfg),
        detector=PanelDetector.from_config(cfg),
        controller=controller,
        allocator=allocator,
        los=make_los_law(cfg),
        truth=truth,
        collision=collision,
        on_tick=on_tick,
    )
