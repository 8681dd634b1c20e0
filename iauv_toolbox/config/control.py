"""Control configuration (paper §5): back end choice, PID cascade, feed-forward, guidance, allocation.

Units of the PID gains are physical, not normalised: the pose loop maps an error in metres
(radians for yaw) to a desired body velocity in m/s (rad/s), so its ``kp`` is in 1/s; the
velocity loop maps a velocity error in m/s (rad/s) to a force in N (moment in N m), so its
``kp`` is in N s/m (N m s/rad). ``integral_limit`` is in the loop's output unit.

The default gains were tuned on the linearised per-axis plant of the configured vehicle
(``iauv_toolbox.control.tuning``, notebook ``notebooks/tune_velocity_pid.ipynb``) and checked in
closed loop in MuJoCo (``tests/control/test_cascade_closed_loop.py``).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from .base import StrictModel
from .mpc import MpcConfig

#: the four controlled degrees of freedom, in the order of every 4-vector of the control layer
ControlledAxis = Literal["surge", "sway", "heave", "yaw"]
#: body wrench axes (Fossen's X, Y, Z, K, M, N)
WrenchAxis = Literal["x", "y", "z", "k", "m", "n"]


class PidGains(StrictModel):
    """Gains of one axis of a PID (eq. 16): ``kp * (e + 1/ti * int(e) + td * de/dt)``."""

    kp: float = Field(ge=0)
    """Proportional gain [loop output unit per error unit, see the module docstring]."""
    ti_s: float = Field(0.0, ge=0)
    """Integral time [s]; 0 disables the integral term."""
    td_s: float = Field(0.0, ge=0)
    """Derivative time [s] (the derivative acts on the measurement, not the error)."""
    integral_limit: float = Field(0.0, ge=0)
    """Bound on the magnitude of the integral term [loop output unit]."""
    tracking_time_s: float | None = Field(None, gt=0)
    """Back-calculation anti-windup tracking time [s]; null = ``ti_s``."""


class AxisGains(StrictModel):
    """PID gains of the four controlled axes."""

    surge: PidGains
    """Surge (body x; in the pose loop: x in the yaw frame)."""
    sway: PidGains
    """Sway (body y; in the pose loop: y in the yaw frame)."""
    heave: PidGains
    """Heave (body z; in the pose loop: depth)."""
    yaw: PidGains
    """Yaw (in the pose loop: wrapped heading error; in the velocity loop: yaw rate)."""


def _pose_gains() -> AxisGains:
    # Tuned on the linearised plant (iauv_toolbox.control.tuning): outer-loop crossover
    # ~1 rad/s with >= 70 deg phase margin, a decade below the inner loop's. Yaw kp 3.0 (was
    # 1.5, raised for an earlier docked heading hold; docked, ``contact_hold`` now holds sway
    # and heading instead, and the campaigns were measured with 3.0).
    return AxisGains(
        surge=PidGains(kp=1.0),
        sway=PidGains(kp=1.0),
        heave=PidGains(kp=1.0),
        yaw=PidGains(kp=3.0),
    )


def _velocity_gains() -> AxisGains:
    # Inner loop on G = 1 / ((m + m_a) s (0.2 s + 1)) at rest (the feed-forward carries the
    # damping), PI with ti 2 s. Surge and heave kp 300 N s/m -> crossover ~2 rad/s, 51 deg
    # phase margin and 25 dB gain margin with the 25 ms of the 20 Hz sample-and-hold, 45 deg /
    # 15 dB with 60 ms more of compute latency; sway 350 (2.2 rad/s, 50 / 42 deg) keeps a 20 N
    # lateral step under 5 cm (at 300 it peaks at 5.2 cm). All three were 500 (3 rad/s, 45 deg,
    # 35 deg with the latency): with the
    # EKF's velocity lag on top, that held still in the simulator only while simulated time
    # stood still for the computation. Across a real-time MAVLink link, or with 60 ms of
    # sim.plant.compute_latency_s, the pre-docking hold settled into a +-1-5 cm limit cycle of
    # ~2.5 s and never met its 2 cm / 2 cm/s settle test; now it docks with 0, 60 and 100 ms
    # of latency. Yaw: 200 N m s/rad, 84 deg, 16 dB; its integral may use nearly all of
    # the ~49 N m yaw authority.
    return AxisGains(
        surge=PidGains(kp=300.0, ti_s=2.0, integral_limit=100.0),
        sway=PidGains(kp=350.0, ti_s=2.0, integral_limit=80.0),
        heave=PidGains(kp=300.0, ti_s=2.0, integral_limit=100.0),
        yaw=PidGains(kp=200.0, ti_s=0.5, integral_limit=45.0),
    )


class PidLoopConfig(StrictModel):
    """One loop of the cascade: gains per axis and the derivative filter."""

    gains: AxisGains
    """Per-axis gains."""
    derivative_filter_s: float = Field(0.1, ge=0)
    """Time constant of the first-order filter on a finite-differenced measurement rate [s]
    (unused where the measured rate is available, as for the pose loop)."""


def _merge(defaults: dict[str, Any], data: Any) -> Any:
    """``data`` deep-merged onto ``defaults`` (so a partial YAML keeps the other defaults)."""
    if not isinstance(data, dict):
        return data
    out = dict(defaults)
    for k, v in data.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


class PoseLoopConfig(PidLoopConfig):
    """Pose PID: error in m (rad for yaw) -> desired velocity in m/s (rad/s); kp in 1/s.
    Keys left out keep these defaults (per axis and per gain)."""

    gains: AxisGains = Field(default_factory=_pose_gains)
    """Per-axis gains."""

    @model_validator(mode="before")
    @classmethod
    def _defaults(cls, data: Any) -> Any:
        return _merge(PidLoopConfig(gains=_pose_gains()).model_dump(), data)


class VelocityLoopConfig(PidLoopConfig):
    """Velocity PID: error in m/s (rad/s) -> force in N (moment in N m); kp in N s/m
    (N m s/rad). Keys left out keep these defaults (per axis and per gain)."""

    gains: AxisGains = Field(default_factory=_velocity_gains)
    """Per-axis gains."""

    @model_validator(mode="before")
    @classmethod
    def _defaults(cls, data: Any) -> Any:
        return _merge(PidLoopConfig(gains=_velocity_gains()).model_dump(), data)


class FeedForwardCoefficients(StrictModel):
    """``sign(v) * (a + b * abs(v) + c * v**2)`` of one axis."""

    a: float = 0.0
    """Constant term [N or N m]."""
    b: float = 0.0
    """Linear term [N s/m or N m s/rad]."""
    c: float = 0.0
    """Quadratic term [N s^2/m^2 or N m s^2/rad^2]."""


class FeedForwardTable(StrictModel):
    """Explicit feed-forward coefficients per axis. The defaults are those of a public port of
    the Girona 500 controller (a different vehicle model than the configured damping)."""

    surge: FeedForwardCoefficients = FeedForwardCoefficients(b=40.0, c=163.0)
    """Surge [N]."""
    sway: FeedForwardCoefficients = FeedForwardCoefficients(b=40.0, c=600.0)
    """Sway [N]."""
    heave: FeedForwardCoefficients = FeedForwardCoefficients(b=40.0, c=600.0)
    """Heave [N]."""
    yaw: FeedForwardCoefficients = FeedForwardCoefficients(b=10.0, c=80.0)
    """Yaw [N m]."""


class FeedForwardConfig(StrictModel):
    """Open-loop model feed-forward ``Model(nu')`` of eq. 18.

    Per axis ``sign(v) * (A + B * abs(v) + C * v**2)``. With ``source: damping`` the
    coefficients are the configured vehicle damping (A = 0, B = linear, C = quadratic of
    ``vehicle.damping_linear`` / ``damping_quadratic``), i.e. the same model the simulator
    integrates; with ``source: explicit`` they are ``coefficients``.
    """

    enabled: bool = True
    """Add the feed-forward to the velocity PID output."""
    source: Literal["damping", "explicit"] = "damping"
    """``damping``: A = 0, B = vehicle.damping_linear, C = vehicle.damping_quadratic (the model
    the simulator integrates); ``explicit``: the ``coefficients`` below."""
    coefficients: FeedForwardTable = FeedForwardTable()
    """Coefficients used only with ``source: explicit``."""
    scale: float = Field(1.0, ge=0, le=2.0)
    """Factor on the whole feed-forward [-] (1 = trust the model)."""
    compensate_net_buoyancy: bool = True
    """Add the force that cancels ``vehicle.net_buoyancy_n`` (rotated into the body frame)."""


class LimitsConfig(StrictModel):
    """How velocity and wrench limits are combined."""

    precedence: Literal["vehicle", "guidance"] = "vehicle"
    """Which limit wins when guidance asks for more than ``vehicle.velocity_limits`` (e.g. LOS
    max_surge 0.6 m/s against a 0.5 m/s surge limit): ``vehicle`` clips the request to the
    vehicle limit; ``guidance`` lets the LOS max_surge through (the velocity loop then accepts
    surge up to that value)."""
    achievable_velocity_fraction: float = Field(0.9, gt=0, le=1.0)
    """Desired velocities are also bounded by this fraction of the steady velocity the max
    wrench can hold against the configured damping (e.g. yaw rate: 46 N m holds about
    0.26 rad/s, below the 0.3 rad/s limit), so the velocity loop keeps authority to regulate [-]."""
    wrench_fraction: float = Field(1.0, gt=0, le=1.0)
    """The velocity loop's output is bounded by this fraction of the max wrench per axis that
    the allocation can produce from the thruster configuration [-]."""


class LosConfig(StrictModel):
    """Line-of-sight pure pursuit (eq. 19-20)."""

    angle_error_rad: float = Field(0.3, gt=0, lt=3.15)
    """Heading error above which surge is zero (eq. 20) [rad] (paper: 0.3)."""
    approach_factor_m: float = Field(4.0, gt=0)
    """Distance below which surge ramps down linearly (eq. 20) [m] (paper: 4)."""
    max_surge_m_s: float = Field(0.6, gt=0)
    """Surge far from the waypoint and on course (eq. 20) [m/s] (paper: 0.6)."""
    arrival_radius_m: float = Field(0.5, gt=0)
    """LOS has arrived when the horizontal distance is below this [m] (and depth within
    ``guidance.arrival.down_m``); LOS leaves a larger final error than holonomic mode (§5)."""
    turn_hold_gain_per_s: float = Field(0.5, ge=0)
    """While eq. (20) gives zero surge (facing away, turning on the spot), hold the point
    where the turn began: the request's surge and sway are this gain times its offset in the
    yaw frame, within ``max_surge_m_s``. Zero surge alone lets anything that pushes during
    the turn move the vehicle (hard seed 3005: a 70 % surge thruster made the yaw
    differential a net 33 N, 1.3 m towards the tank wall in 9 s); 0 = the paper's plain
    zero [1/s]."""


class ArrivalConfig(StrictModel):
    """Holonomic arrival tolerances, per axis (absolute errors in NED and yaw)."""

    north_m: float = Field(0.05, gt=0)
    """North error [m]."""
    east_m: float = Field(0.05, gt=0)
    """East error [m]."""
    down_m: float = Field(0.05, gt=0)
    """Depth error [m]."""
    yaw_deg: float = Field(2.0, gt=0)
    """Heading error [deg]."""
    max_speed_m_s: float = Field(0.05, gt=0)
    """Arrived only when the translational speed is below this as well [m/s]."""


class GuidanceConfig(StrictModel):
    """Motion modes (§5): holonomic waypoints and LOS pure pursuit."""

    los: LosConfig = LosConfig()
    """LOS pure pursuit."""
    arrival: ArrivalConfig = ArrivalConfig()
    """Arrival tolerances."""


class AllocationReserve(StrictModel):
    """Share of every thruster's range kept for an axis before the priority order applies.

    Strict priority lets a saturating first axis take the whole range of the thrusters it
    shares with later ones. Turning on the spot at full yaw moment, the surge pair then has
    no range left for X; with a weak surge thruster (the hard profile's 60-80 %) the yaw
    differential itself becomes a net surge force (65 %: 33 N) that X cannot cancel, and the
    vehicle drives on while it turns (hard seed 3005: 0.25 m/s into the tank wall in 9 s, X
    asked -175 N and got 0). Each axis's request is first placed within this fraction of the
    thrusters' limits, in priority order; then what is left of every request, in priority
    order, within the full limits. 0 everywhere is strict priority.
    """

    x: float = Field(0.25, ge=0.0, le=1.0)
    """Surge [-]: 25 % of the surge pair (~48 N of X each way) stays for X while yaw saturates."""
    y: float = Field(1.0, ge=0.0, le=1.0)
    """Sway [-]: all of it. The sway thruster's yaw arm is 0.063 m, so a sway force moves N by
    at most 6.6 N m (of the surge pair's ~50 N m); under strict priority that was enough to
    drop sway entirely whenever yaw saturated, since any Y moved N off its limit: turning at
    a search viewpoint the vehicle drifted sideways for seconds with Y asked at 95 N and 0 N
    produced, 0.6 m past the viewpoint into the tank wall or the perturbation thruster
    (realistic seeds 7014, 7018, 7044, 7058 and hard 5015 of the 100-trial campaigns at
    ``cc30d56``; all five dock with it)."""
    z: float = Field(0.0, ge=0.0, le=1.0)
    """Heave [-]."""
    m: float = Field(0.0, ge=0.0, le=1.0)
    """Pitch [-]."""
    n: float = Field(0.0, ge=0.0, le=1.0)
    """Yaw [-]."""


class AllocationConfig(StrictModel):
    """Thruster allocation (pseudo-inverse of the thruster allocation matrix)."""

    allocated_axes: tuple[WrenchAxis, ...] = ("x", "y", "z", "m", "n")
    """Wrench rows the pseudo-inverse solves for. M (pitch) is included with a zero request
    so the heave pair cancels the surge thrusters' pitch moment; K (roll) is unactuated."""
    priority: tuple[WrenchAxis, ...] = ("n", "x", "y", "z")
    """When a thruster would saturate, axes are added in this order, each scaled down as far
    as needed (direction kept) so the thrusters stay within their limits; axes allocated but
    not listed follow in x, y, z, k, m, n order."""
    reserve: AllocationReserve = AllocationReserve()
    """Range kept per axis before the priority order applies (see :class:`AllocationReserve`)."""

    @model_validator(mode="after")
    def _check(self) -> AllocationConfig:
        for name, axes in (("allocated_axes", self.allocated_axes), ("priority", self.priority)):
            if len(set(axes)) != len(axes):
                raise ValueError(f"control.allocation.{name}: duplicate axes in {list(axes)}")
        missing = [a for a in self.priority if a not in self.allocated_axes]
        if missing:
            raise ValueError(
                f"control.allocation.priority: {missing} not in allocated_axes "
                f"{list(self.allocated_axes)}"
            )
        return self


class ContactHoldConfig(StrictModel):
    """Docked hold of sway and heading (``ForceRequest.hold_position_ne_m``), both back ends.

    Seated, the probes leave the vehicle only the throat clearance (a few millimetres) of
    lateral play and none in yaw (both side probes rest on their back stops), so the
    free-flight cascade, tuned for metres, does not fit. Two loops in force units replace its
    sway and yaw axes::

        Y = kp * (e_y + 1/ti * int(e_y)) - kp * td * v_y     [N]
        N = kp * e_psi - kp * td * r                         [N m]

    Sway cancels a lateral load (an arm's reaction) with the sway thruster before the funnels
    must carry it: a lateral force at the centre, 0.9 m behind the probe tips, is also a yaw
    moment about them that only the push (40 N x 0.5 m = 20 N m) and the heading hold resist.
    Sway may integrate, slowly: the back stops' friction (0.5 x 40 N) holds the tips still
    until the load exceeds it, so a fast integrator winds up while they stick and then
    overshoots (measured with ti 0.5 s: 10-15 N too much sway force, which levered a probe
    out 7-10 mm). Heading must not integrate: with no play, any bias in the camera-measured
    heading winds an integrator up against the back stops until one probe is levered out
    (the free-flight yaw integral did exactly that, 1 cm every few seconds); a stiff P + D
    adds to the back stops instead.

    Measured (``benchmarks/stay_docked.py``, PID, 30 N / 10 N m both signs, perturbation on):
    worst probe retraction over 60 s 4.1-4.6 mm with these defaults, against 3.9-4.5 mm with
    no wrench at all (the settling right after DOCKED is declared); seated tolerance 10 mm.
    """

    sway: PidGains = PidGains(kp=1500.0, ti_s=2.0, td_s=0.4, integral_limit=60.0)
    """Across-track loop (at the probe tips): kp [N/m], ti_s [s], td_s [s], integral_limit [N].
    2 mm of error gives 3 N at once and 1.5 N more per second; kp * td = 600 N s/m damps the
    ~150 kg sway mode."""
    yaw: PidGains = PidGains(kp=4000.0, td_s=0.2)
    """Heading loop: kp [N m/rad], td_s [s] (keep ti_s 0, see above). A probe backed out 5 mm
    (0.29 deg) gives 20 N m on top of the back stops' 20 N m; kp * td = 800 N m s/rad."""
    max_force_n: float = Field(80.0, gt=0)
    """Bound on the contact-hold sway force (before the allocator's own limits) [N]."""
    max_moment_nm: float = Field(40.0, gt=0)
    """Bound on the contact-hold yaw moment [N m]."""


class PitchHoldConfig(StrictModel):
    """Pitch levelling with the heave pair (both back ends; :mod:`iauv_toolbox.control.pitch_hold`).

    Roll and pitch are otherwise left to the metacentric stability (W h = 961 N x 0.05 m =
    48 N m/rad), which a trim error of a few millimetres tilts by degrees; each degree puts the
    bottom probe, 0.65 m below the side ones, 1.1 cm behind them. Pitch dynamics with the
    configured vehicle: 8 kg m^2, 130 N m s/rad, 48 N m/rad (over-damped, ~2.7 s). With these
    gains, the 0.2 s thruster lag and 0.1 s of latency: crossover ~1.5 rad/s, phase margin
    ~55 deg; the integral removes the trim's tilt in a few seconds.
    """

    enabled: bool = True
    """Level the vehicle with the heave pair's differential thrust (false: pitch passive, as
    in the paper; the M row is then requested as zero). On by default: hard profile, PID,
    seeds 3000-3011, with it on (and the surge reserve and LOS turn hold) 12/12 docked with no
    jam, against 9/12 with 13 jams with neither (``results/campaign_hard_pid_dev12*``); the
    100-trial campaigns of the README are with it on [-]."""
    gains: PidGains = PidGains(kp=200.0, ti_s=2.0, integral_limit=15.0)
    """kp [N m/rad], ti_s [s], td_s [s] (on the measured pitch rate), integral_limit [N m]:
    a 4 mm trim error (3.8 N m) is inside the integral's bound."""
    max_moment_nm: float = Field(20.0, gt=0)
    """Bound on the levelling moment (before the allocator's own limits; it saturates last,
    after yaw, surge, sway and heave) [N m]."""
    setpoint_deg: float = Field(0.0, ge=-10.0, le=10.0)
    """Pitch held [deg]; 0 for a panel that stands level (horizontal funnel axes)."""


class ControlConfig(StrictModel):
    """Controllers."""

    backend: Literal["pid", "mpc"] = "pid"
    """Controller back end: the paper's PID cascade or the CasADi MPC."""
    rate_hz: float = Field(20.0, gt=0, le=1000)
    """Rate at which the control loop calls the controller and commands the thrusters [Hz]."""
    max_dt_s: float = Field(0.2, gt=0)
    """A time step longer than this (or negative) resets integrators and derivative memory [s]."""
    latency_compensation_s: float = Field(0.06, ge=0, le=0.5)
    """The actuation delay both back ends compensate [s]: from a tick's measurements to its
    command acting on the thrusters (the companion's compute time, which
    ``benchmarks/companion_loop.py`` measures, plus the link). The controller is given the
    state predicted that far ahead through the on-board model under the commands in flight
    (``iauv_toolbox.control.latency``); 0 = none. Set it to what your companion measures.
    The default, 60 ms, is a companion computer's: the stack's ~8 ms per tick here several
    times over on a Raspberry Pi / Jetson class board, plus frame delivery and the link (the
    ``realistic`` profile's ``sim.plant.compute_latency_s``). The simulator's nominal plant
    computes in no time; predicting 60 ms there costs nothing measurable (the nominal
    closed-loop tests hold), while with a 100 ms delay not compensated the cascade and the
    MPC both limit-cycle at a waypoint on a hard-profile plant (tests/control
    /test_latency.py), and 60 ms compensated is enough to stop it."""
    latency_load_time_constant_s: float = Field(1.0, gt=0)
    """Time constant of the latency predictor's estimate of the load its model does not know
    (a current, a jet, model error) [s]: long enough to average the EKF's velocity steps at
    each 5 Hz DVL reading, short against the loads' changes (the perturbation thruster's
    20 s)."""
    pose: PoseLoopConfig = PoseLoopConfig()
    """Pose PID (eq. 16-17): pose error in the yaw frame -> desired body velocity."""
    velocity: VelocityLoopConfig = VelocityLoopConfig()
    """Velocity PID (eq. 18): velocity error -> body wrench (plus the feed-forward)."""
    feedforward: FeedForwardConfig = FeedForwardConfig()
    """Open-loop model feed-forward of the velocity loop."""
    limits: LimitsConfig = LimitsConfig()
    """Velocity and wrench limits."""
    guidance: GuidanceConfig = GuidanceConfig()
    """Motion modes and arrival tolerances."""
    allocation: AllocationConfig = AllocationConfig()
    """Thruster allocation."""
    mpc: MpcConfig = MpcConfig()
    """The MPC back end."""
    contact_hold: ContactHoldConfig = ContactHoldConfig()
    """Sway hold while docked (both back ends)."""
    pitch_hold: PitchHoldConfig = PitchHoldConfig()
    """Pitch levelling with the heave pair (both back ends)."""

    @model_validator(mode="after")
    def _pitch_hold_needs_m(self) -> ControlConfig:
        if self.pitch_hold.enabled and "m" not in self.allocation.allocated_axes:
            raise ValueError(
                "control.pitch_hold.enabled: the levelling moment needs 'm' in "
                f"control.allocation.allocated_axes {list(self.allocation.allocated_axes)}"
            )
        return self
