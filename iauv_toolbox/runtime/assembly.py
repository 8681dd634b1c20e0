"""Build the whole on-board stack for a vehicle from one configuration.

The same function serves the simulator and the real vehicle: it takes any
:class:`~iauv_toolbox.interfaces.VehicleInterface` and wires EKF-SLAM, the ORB detector, the
configured controller back end, the allocator and LOS guidance into a :class:`MissionRunner`.
"""

from __future__ import annotations

from collections.abc import Callable

from ..config import Config
from ..control.factory import make_allocator, make_controller
from ..control.guidance import LosGuidance
from ..estimation.ekf_slam import EkfSlam
from ..interfaces.controller import Request, WaypointRequest
from ..interfaces.vehicle import VehicleInterface
from ..mission.outcomes import LosGoal
from ..perception.orb_detector import PanelDetector
from ..types import VehicleState
from .loop import CollisionSource, MissionRunner, TruthSource


def make_los_law(cfg: Config) -> Callable[[VehicleState, LosGoal], Request]:
    """LOS pure pursuit (paper eq. 19-20) from the configured guidance constants."""
    guidance = LosGuidance(cfg.control, cfg.vehicle)

    def law(state: VehicleState, goal: LosGoal) -> Request:
        # LOS ignores the waypoint's yaw: the bearing becomes the desired yaw (eq. 19)
        wp = WaypointRequest(goal.north_m, goal.east_m, goal.down_m, state.pose.yaw_rad)
        return guidance.request(state, wp)

    return law


def build_runner(
    cfg: Config,
    vehicle: VehicleInterface,
    truth: TruthSource | None = None,
    collision: CollisionSource | None = None,
    on_tick: Callable[[float], None] | None = None,
) -> MissionRunner:
    """A :class:`MissionRunner` with the stack the configuration asks for."""
    allocator = make_allocator(cfg)
    return MissionRunner(
        cfg,
        vehicle,
        estimator=EkfSlam.from_config(cfg),
        detector=PanelDetector.from_config(cfg),
        controller=make_controller(cfg, allocator),
        allocator=allocator,
        los=make_los_law(cfg),
        truth=truth,
        collision=collision,
        on_tick=on_tick,
    )
