"""Mission and runtime configuration: the docking state machine of paper §6 / Fig. 3."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from .base import StrictModel


class LayoutCheckConfig(StrictModel):
    """Thresholds of the load-time docking-layout check (``iauv_toolbox.geometry.layout``)."""

    min_mouth_gap_m: float = Field(0.01, ge=0)
    """At the pre-docking point the probe tips must be at least this far from the mouths [m]."""
    max_mouth_gap_m: float = Field(0.10, gt=0)
    """... and at most this far ("just short of the funnel mouths") [m]."""
    min_visible_fraction_predock: float = Field(0.6, gt=0, le=1)
    """Fraction of the target the camera must see at the pre-docking point [-]."""
    clearance_m: float = Field(0.01, ge=0)
    """Minimum clearance between vehicle (hulls, frame) and structure, pre-docking and docked [m]."""
    capture_factor: float = Field(1.25, ge=1.0)
    """Displaced by this times the funnel mouth radius in any direction of the mouth plane, the
    docked vehicle's hulls and frame must still clear the target pedestal and back plate by
    ``clearance_m``: then only the funnels guide the probes, and a vehicle outside their mouths
    is not steered in by a hull sliding along the structure [-]."""


class RoughFixConfig(StrictModel):
    """The rough panel position phase 1 starts from (the paper's future acoustic fix).

    In simulation it is the true panel pose plus a seeded error of these sizes.
    """

    position_error_m: float = Field(1.5, ge=0)
    """Horizontal distance between rough and true target position [m]."""
    depth_error_m: float = Field(0.3, ge=0)
    """Standard deviation of the rough fix's depth error [m]."""
    yaw_error_deg: float = Field(30.0, ge=0, le=90)
    """Rough panel heading error, drawn uniformly in +-this [deg]."""


class PanelFixConfig(StrictModel):
    """A rough panel fix given by the operator (chart, acoustic fix): where phase 1 flies to.

    World NED, from the tank's (or site's) origin, like ``panel.pose``.
    """

    north_m: float
    """Target centre, north [m]."""
    east_m: float
    """Target centre, east [m]."""
    down_m: float = Field(ge=0)
    """Target centre, depth [m]."""
    yaw_deg: float = Field(ge=-180.0, le=180.0)
    """Docking heading: the yaw a docked vehicle would have [deg]."""


class SearchConfig(StrictModel):
    """Phase 1 waypoints around the rough panel position, until the detector maps the panel."""

    standoffs_m: tuple[float, ...] = Field((3.5, 2.5), min_length=1)
    """Distances of the search viewpoints from the rough target position, far to near: each
    bearing is tried at every distance before the next bearing (turbid water hides the panel
    from afar) [m]."""
    bearing_offsets_deg: tuple[float, ...] = (0.0, 25.0, -25.0, 50.0, -50.0)
    """Viewpoints: angles around the rough position, relative to its docking direction [deg]."""
    yaw_sweep_deg: float = Field(20.0, ge=0, le=90)
    """At each viewpoint, also look this far left and right of the rough position [deg]."""
    dwell_s: float = Field(3.0, ge=0)
    """Time spent at each look direction once reached [s]."""
    max_waypoints: int = Field(10, ge=1)
    """Abort (ABORTED_NO_PANEL) after this many viewpoints without mapping the panel [-]."""
    wall_margin_m: float = Field(1.3, ge=0)
    """Viewpoints are moved inside the tank (``tank.size_m``, NED from its corner) so the vehicle
    centre stays this far from every wall, and this far beyond the radius of every
    ``tank.fixtures`` obstacle: turning in place (the yaw sweep, the turn towards the approach
    point) the hull ends sweep a circle of 0.86 m [m]."""


class TolerancesConfig(StrictModel):
    """When a holonomic waypoint counts as reached (estimated pose, per axis)."""

    approach_position_m: float = Field(0.15, gt=0)
    """Position tolerance at the 2 m approach / recovery waypoint [m]."""
    approach_yaw_deg: float = Field(3.0, gt=0)
    """Yaw tolerance at the approach waypoint [deg]."""
    predock_position_m: float = Field(0.02, gt=0)
    """Per-axis position tolerance at the 0.7 m pre-docking waypoint [m]."""
    predock_yaw_deg: float = Field(1.0, gt=0)
    """Yaw tolerance at the pre-docking waypoint [deg]."""
    predock_speed_m_s: float = Field(0.02, gt=0)
    """Speed below which the vehicle counts as settled [m/s]."""
    settle_s: float = Field(2.0, ge=0)
    """How long the pre-docking tolerances must hold before the push [s]."""
    predock_timeout_s: float = Field(60.0, gt=0)
    """Not settled at the pre-docking waypoint after this long: back to the recovery waypoint
    and home again, counted as a recovery [s]. Settling takes 6-30 s (median / 90th
    percentile of 100-trial campaigns); a vehicle that has not settled in 60 s is held off its
    tolerances by something a second homing can clear (a set-point it cannot reach, a
    thruster in its dead band against a steady load)."""


class DockDetectionConfig(StrictModel):
    """How the vehicle decides, from its own sensors, that its probes are seated."""

    seat_distance_tol_m: float = Field(0.02, gt=0)
    """|measured centre-to-target distance - seated distance| must be below this [m]."""
    tip_shortfall_tol_m: float = Field(0.02, gt=0)
    """Every probe tip, placed from the measured relative pose (camera yaw and position, AHRS
    roll and pitch) and the layout, must be within this of its seated position along the
    docking axis, at every sample of the settle window [m]. What it must tell apart is a probe
    inside its funnel's bore (``panel.funnel_geometry.throat_length_m``, 25 mm) from one held
    outside it (on a rim or the panel face: 75 mm short or more). It cannot certify the
    10 mm seat tolerance: the camera's calibration errors place a seated tip off by a constant
    amount (realistic profile, 12 trials: 6.4-10.2 mm in 5, each the same push after push;
    hard: up to about 2 cm), so a 6 mm limit called seated vehicles jammed in 5 of 12 trials.
    A probe in its bore comes to its stop under the compliant push (``compliant_within_m``):
    the cone cannot hold it (cot of its 39 deg wall angle is 1.23, above the 0.5 friction),
    and one sliding or levered out moves, which ``tip_motion_tol_m`` sees."""
    tip_motion_tol_m: float = Field(0.005, gt=0)
    """Every tip's spread (max - min) over the settle window must be below this [m]. Unlike the
    tips' absolute placement it does not depend on the calibration (its errors are constant):
    a probe sliding in, or levered out by a yaw (seed 4244: a side tip 1.2 cm short at the end
    of a window whose mean was 5 mm), moves."""
    tip_attitude_tol_m: float = Field(0.006, gt=0)
    """At every sample of the window, roll and pitch from the AHRS may place the tips at most
    this far apart along the docking axis [m] (:meth:`DockingMission.attitude_tip_spread_m`).
    The AHRS is gravity-referenced and the panel level, so unlike the camera's placement this
    has no calibration offset, and the 1 cm seat tolerance can be held: hard profile, seed 3001,
    a vehicle trimmed nose-down by its centre of buoyancy rested with its bottom probe 11-15 mm
    short (0.8-1.1 deg), inside the 2 cm the camera can judge, and was declared DOCKED."""
    lateral_tol_m: float = Field(0.03, gt=0)
    """Measured lateral / vertical offset from the docking axis must be below this [m]."""
    still_speed_m_s: float = Field(0.005, gt=0)
    """The mean body velocity over the settle window (DVL-driven estimate) must be slower than
    this for the vehicle to count as stopped [m/s]: 0.5 cm/s over the 2 s window is 1 cm of
    travel, the axial tolerance of a seated probe. The mean of the velocity, not of the speed:
    noise does not bias it (the speed of a still vehicle averages about 1.4 cm/s)."""
    settle_s: float = Field(2.0, gt=0)
    """Seated conditions must hold this long before DOCKED [s]."""
    compliant_within_m: float = Field(0.03, ge=0)
    """Once the measured range is within this of the seated distance, the push holds depth and
    yaw where the vehicle is rather than at the pre-docking set-points, so the funnels set the
    final pose instead of fighting the heading and depth loops (0 = never) [m]."""
    push_timeout_s: float = Field(15.0, gt=0)
    """A push that has not seated by then is a jam: back off and retry [s]."""
    backoff_s: float = Field(4.0, gt=0)
    """Time to back off to the pre-docking waypoint after a jam, before re-homing [s]."""
    max_measurement_age_s: float = Field(1.0, gt=0)
    """Use the latest detection's range if it is at most this old, else the EKF estimate [s]."""
    unseat_distance_m: float = Field(0.04, gt=0)
    """While holding, a measured distance this much above the seated one means the dock is lost [m]."""


class MissionConfig(StrictModel):
    """Docking mission (paper §6)."""

    rough_fix: RoughFixConfig = RoughFixConfig()
    panel_fix: PanelFixConfig | None = None
    """The operator's rough panel fix (north_m, east_m, down_m, yaw_deg), as ``iauv dock
    --panel-fix`` sets it; null = none given (a simulated trial then uses the true pose plus
    the ``rough_fix`` error)."""
    search: SearchConfig = SearchConfig()
    tolerances: TolerancesConfig = TolerancesConfig()
    dock_detection: DockDetectionConfig = DockDetectionConfig()
    homing_speed_m_s: float = Field(0.12, gt=0)
    """Speed of the moving set-point that carries the vehicle from 2.0 m to 0.7 m [m/s]."""
    detection_lost_s: float = Field(2.5, gt=0)
    """No detection for this long while homing: abort homing, return to the recovery waypoint [s]."""
    max_recoveries: int = Field(3, ge=0)
    """Recoveries (lost detection or jam) allowed before ABORTED_RETRIES [-]."""
    hold_s: float = Field(60.0, ge=0)
    """How long to hold docked (fixed-base manipulation) before the mission ends [s]."""
    hold_sway: bool = True
    """While docked, hold the seated lateral position (camera-measured) with the sway thruster
    (``control.contact_hold``), so a lateral load is not left to the funnels; off = sway free."""
    timeout_s: float = Field(400.0, gt=0)
    """Mission time limit (TIMEOUT) [s]."""
    estimator_init_timeout_s: float = Field(10.0, gt=0)
    """Abort if the EKF has not initialised (depth + USBL/GPS) by then [s]."""

    los_handover_m: float = Field(2.5, gt=0)
    """LOS pure pursuit (transit to the first search viewpoint, approach to the 2 m waypoint)
    hands over to the holonomic pose controller this far from its waypoint [m]. Eq. 20 ramps
    the surge down over the last ``control.guidance.los.approach_factor_m`` (4 m, the paper's)
    to zero at the waypoint, so the last metres of LOS are the slowest of the mission (down to
    0.06 m/s at 0.4 m); the pose controller covers them at its velocity limits and settles to
    the waypoint's tolerance, as the align and search phases need anyway."""
    approach_distance_m: float = Field(2.0, gt=0)
    """Recovery / approach waypoint: centre-to-target distance in front of the panel [m] (§7: 2.0 m)."""
    predock_distance_m: float = Field(0.7, gt=0)
    """Pre-docking waypoint: probes almost touching the funnels [m] (§7: 0.7 m)."""
    predock_reference: Literal["camera", "ekf"] = "camera"
    """Where the pre-docking set-point is placed. ``ekf``: in front of the mapped panel (the
    EKF landmark), as on the way there (the paper's). ``camera``: from each fresh detection,
    the vehicle's estimated pose less the camera-measured error from the pre-docking pose, so
    the vehicle settles where the camera (which also decides when to push) says it is right.
    Near the steel panel the compass heading is disturbed (``sim.plant
    .ahrs_heading_bias_near_panel_deg``): the AHRS heading the EKF takes as its attitude moves
    by up to the disturbance while the mapped panel's yaw follows it only slowly, so the EKF
    set-point is off the camera's by that difference (hard profile, 2 deg disturbance: 1-2 deg
    at 0.7 m, against the 1 deg settle tolerance; one trial in 100 never settled). The
    camera's own calibration error remains."""
    predock_camera_filter_s: float = Field(1.0, ge=0)
    """Time constant of the low-pass filter on the camera-placed pre-docking set-point [s]
    (0 = each detection's as is): it averages the detector's and the AHRS heading's white
    noise (0.5 deg per reading) out of the set-point."""
    push_force_n: float = Field(40.0, gt=0)
    """Forward force of the final push, held while docked [N] (§6: 40 N)."""
    layout: LayoutCheckConfig = LayoutCheckConfig()
    """Load-time layout check thresholds."""

    @model_validator(mode="after")
    def _order(self) -> MissionConfig:
        if self.predock_distance_m >= self.approach_distance_m:
            raise ValueError(
                "mission.predock_distance_m must be smaller than mission.approach_distance_m"
            )
        return self
