"""Time series for identification: commanded axis force and measured axis velocity.

The same :class:`StepTestData` is built from step tests run on a vehicle
(:func:`iauv_toolbox.tuning.step_tests.run_step_tests`) or from a recorded run
(:func:`step_data_from_recording`), so one identification function serves both.

The input is what the thrusters were told, not what the controller asked for: the recorded
thruster setpoints are mapped through the configured thruster model to forces ``f`` and
through the thruster allocation matrix to the body wrench ``tau = T f``; its surge, sway,
heave or yaw component is the axis input ``u`` (a saturating allocator that scaled a
request down is then accounted for). The output is what the vehicle senses: the DVL's body
velocity moved from its mount point to the body origin with the AHRS rates,
``v_0 = v_dvl - omega x r_mount``, for surge, sway and heave; the AHRS yaw rate ``r`` for yaw.
Or, with ``velocity_source="estimate"``, the EKF's body velocity.

A recorded mission is only used where the vehicle flew free: the ticks of its contact
phases (:data:`CONTACT_PHASES`: the push into the funnels, the docked hold, the end, the
back-off from a jam) are left out, because the panel's reaction force, which no model of the
free vehicle holds, balances the thrust there (a docked hold of 60 s at 40 N and 0 m/s
explains none of a surge fit). The stretches in between become separate segments.
"""

from __future__ import annotations

import hashlib
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..config import Config
from ..control.allocation import Allocator
from ..control.tuning import AXES
from ..types import FloatArray

if TYPE_CHECKING:
    from ..runtime.recording import Recording

#: index of each controlled axis in a 6-DoF body vector [X Y Z K M N] / [u v w p q r]
AXIS_6DOF = {"surge": 0, "sway": 1, "heave": 2, "yaw": 5}

VelocitySource = Literal["sensors", "estimate"]

#: Mission phases (``iauv_toolbox.mission.outcomes.Phase`` values) in which the vehicle may
#: touch the panel: left out of identification from a recording.
CONTACT_PHASES = ("push", "docked", "done", "backoff")


@dataclass(frozen=True)
class Segment:
    """One continuous stretch of data of one axis.

    ``u`` is held from each ``u_t_s`` stamp to the next (the thrusters hold a command until
    the next one); ``v`` is sampled at ``v_t_s``.
    """

    u_t_s: FloatArray
    """Command stamps [s], increasing."""
    u: FloatArray
    """Commanded axis force [N] (moment [N m] for yaw), one per command."""
    v_t_s: FloatArray
    """Velocity sample stamps [s], increasing."""
    v: FloatArray
    """Measured axis velocity [m/s] ([rad/s] for yaw)."""

    def __post_init__(self) -> None:
        for name in ("u_t_s", "u", "v_t_s", "v"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.ndim != 1 or not np.all(np.isfinite(a)):
                raise ValueError(f"Segment.{name} must be a finite 1-D array, has shape {a.shape}")
            object.__setattr__(self, name, a)
        if self.u_t_s.size != self.u.size or self.v_t_s.size != self.v.size:
            raise ValueError(
                f"Segment: {self.u_t_s.size} command stamps for {self.u.size} commands, "
                f"{self.v_t_s.size} velocity stamps for {self.v.size} velocities"
            )
        if self.u.size < 2 or self.v.size < 3:
            raise ValueError(
                f"Segment: too short ({self.u.size} commands, {self.v.size} velocity samples)"
            )
        if np.any(np.diff(self.u_t_s) <= 0) or np.any(np.diff(self.v_t_s) <= 0):
            raise ValueError("Segment: stamps must be strictly increasing")


@dataclass(frozen=True)
class StepTestData:
    """Identification data of one axis: one or more segments and where they came from."""

    axis: str
    """``surge``, ``sway``, ``heave`` or ``yaw``."""
    segments: tuple[Segment, ...]
    source: str
    """Human-readable origin (``sim step tests, seed 0`` / ``recording PATH sha256 ...``)."""
    actuator_lag_s: float
    """Thruster time constant the input went through (known from the vehicle model) [s]."""
    control_period_s: float
    """Period of the commands [s] (for the zero-order hold in the design)."""
    info: dict[str, Any] = field(default_factory=dict)
    """Anything else worth keeping with the design inputs (amplitudes, seed, file hash)."""

    def __post_init__(self) -> None:
        if self.axis not in AXES:
            raise ValueError(f"StepTestData.axis must be one of {AXES}, is {self.axis!r}")
        if not self.segments:
            raise ValueError("StepTestData: no segments")


def axis_wrench_from_setpoints(allocator: Allocator, setpoints: FloatArray) -> FloatArray:
    """(n, 6) body wrench ``tau = T f(s)`` of (n, n_thrusters) thruster setpoints.

    ``f(s)`` is the allocator's thruster model (steady-state force of each setpoint) and ``T``
    its thruster allocation matrix.
    """
    s = np.asarray(setpoints, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != allocator.n_thrusters:
        raise ValueError(f"setpoints must be (n, {allocator.n_thrusters}), are {s.shape}")
    forces = np.array([allocator.thruster_model.force(row) for row in s])
    return forces @ allocator.tam.T  # tau = T f, row by row


def body_velocity_from_dvl(
    dvl_t_s: FloatArray,
    dvl_v: FloatArray,
    mount_m: FloatArray,
    ahrs_t_s: FloatArray,
    ahrs_rates: FloatArray,
) -> FloatArray:
    """(n, 3) body-origin velocity ``v_0 = v_dvl - omega x r_mount`` at the DVL stamps.

    ``omega`` is the AHRS body rate linearly interpolated to each DVL stamp.
    """
    w = np.column_stack([np.interp(dvl_t_s, ahrs_t_s, ahrs_rates[:, i]) for i in range(3)])
    return np.asarray(dvl_v - np.cross(w, mount_m), dtype=np.float64)


def axis_velocity_from_measurements(
    axis: str,
    dvl: dict[str, FloatArray],
    ahrs: dict[str, FloatArray],
) -> tuple[FloatArray, FloatArray]:
    """(stamps, velocity) of ``axis`` from DVL and AHRS tables (recording layout).

    ``dvl``: ``stamp_s``, ``velocity_m_s`` (n, 3), ``mount_m`` (n, 3), ``valid``; ``ahrs``:
    ``stamp_s``, ``rates_rad_s`` (n, 3). Invalid DVL readings (no bottom lock) are dropped.
    """
    if axis == "yaw":
        return np.asarray(ahrs["stamp_s"], float), np.asarray(ahrs["rates_rad_s"], float)[:, 2]
    ok = np.asarray(dvl["valid"], dtype=bool)
    t = np.asarray(dvl["stamp_s"], dtype=np.float64)[ok]
    v0 = body_velocity_from_dvl(
        t,
        np.asarray(dvl["velocity_m_s"], dtype=np.float64)[ok],
        np.asarray(dvl["mount_m"], dtype=np.float64)[ok],
        np.asarray(ahrs["stamp_s"], dtype=np.float64),
        np.asarray(ahrs["rates_rad_s"], dtype=np.float64),
    )
    return t, v0[:, AXIS_6DOF[axis]]


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (names the recording a design came from)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _unique_increasing(t: FloatArray, *cols: FloatArray) -> tuple[FloatArray, ...]:
    """Rows sorted by ``t`` with repeated stamps dropped (the last one of a stamp kept)."""
    order = np.argsort(t, kind="stable")
    t = t[order]
    keep = np.append(np.diff(t) > 0, True)
    return (t[keep], *(c[order][keep] for c in cols))


def free_flight_spans(
    recording: Recording, exclude_phases: Collection[str] = CONTACT_PHASES
) -> list[tuple[float, float]]:
    """(first, last) tick stamps [s] of each run of ticks whose phase is not in
    ``exclude_phases``; the whole recording when it holds no phases."""
    t = np.asarray(recording.phases.get("stamp_s", ()), dtype=np.float64)
    if t.size == 0:
        return [(-np.inf, np.inf)]
    free = np.array([str(p) not in exclude_phases for p in recording.phases["phase"]])
    cuts = np.flatnonzero(np.diff(free.astype(np.int8))) + 1
    return [
        (float(t[run[0]]), float(t[run[-1]]))
        for run in np.split(np.arange(t.size), cuts)
        if free[run[0]]
    ]


def step_data_from_recording(
    recording: Recording,
    axis: str,
    velocity_source: VelocitySource = "sensors",
    t_range_s: tuple[float, float] | None = None,
    exclude_phases: Collection[str] = CONTACT_PHASES,
) -> StepTestData:
    """:class:`StepTestData` of ``axis`` from a recording of ``iauv dock --record``.

    Parameters
    ----------
    recording : Recording
        From :func:`iauv_toolbox.runtime.recording.read_recording`.
    axis : str
        ``surge``, ``sway``, ``heave`` or ``yaw``.
    velocity_source : {"sensors", "estimate"}
        DVL/AHRS measurements (default) or the EKF's recorded body velocity.
    t_range_s : (float, float), optional
        Only data stamped in ``[t0, t1]`` [s].
    exclude_phases : collection of str
        Mission phases left out (default :data:`CONTACT_PHASES`, where the panel pushes
        back); each stretch between them is one segment.

    Raises
    ------
    ValueError
        Unknown axis, or too little data (no commands, no velocities, no free flight) in the
        recording.
    """
    if axis not in AXES:
        raise ValueError(f"axis must be one of {AXES}, is {axis!r}")
    cfg: Config = recording.config()
    allocator = Allocator(cfg.vehicle, cfg.control.allocation)
    cmd = recording.commands
    if len(cmd.get("stamp_s", ())) < 2:
        raise ValueError(f"{recording.path}: fewer than 2 thruster commands recorded")
    tau = axis_wrench_from_setpoints(allocator, cmd["setpoints"])
    u_t, u = _unique_increasing(np.asarray(cmd["stamp_s"], float), tau[:, AXIS_6DOF[axis]])
    if velocity_source == "sensors":
        v_t, v = axis_velocity_from_measurements(
            axis, recording.measurements["dvl"], recording.measurements["ahrs"]
        )
    else:
        est = recording.estimates
        ok = np.asarray(est["valid"], dtype=bool)
        v_t = np.asarray(est["stamp_s"], float)[ok]
        v = np.asarray(est["twist"], float)[ok][:, AXIS_6DOF[axis]]
    v_t, v = _unique_increasing(v_t, v)
    fin = np.isfinite(v)
    v_t, v = v_t[fin], v[fin]
    lo = max(u_t[0], v_t[0]) if t_range_s is None else max(t_range_s[0], u_t[0], v_t[0])
    hi = min(u_t[-1], v_t[-1]) if t_range_s is None else min(t_range_s[1], u_t[-1], v_t[-1])
    segments, spans = [], []
    for a, b in free_flight_spans(recording, exclude_phases):
        a, b = max(a, lo), min(b, hi)
        ku = (u_t >= a) & (u_t <= b)
        kv = (v_t >= a) & (v_t <= b)
        if np.count_nonzero(ku) >= 2 and np.count_nonzero(kv) >= 3:
            segments.append(Segment(u_t[ku], u[ku], v_t[kv], v[kv]))
            spans.append((float(u_t[ku][0]), float(u_t[ku][-1])))
    if not segments:
        raise ValueError(
            f"{recording.path}: no stretch of free flight to identify from (phases "
            f"{', '.join(exclude_phases)} left out)"
        )
    digest = file_sha256(recording.path)
    return StepTestData(
        axis=axis,
        segments=tuple(segments),
        source=f"recording {recording.path} (sha256 {digest[:16]})",
        actuator_lag_s=max(t.time_constant_s for t in cfg.vehicle.thrusters),
        control_period_s=1.0 / cfg.control.rate_hz,
        info={
            "recording": str(recording.path),
            "sha256": digest,
            "velocity_source": velocity_source,
            "excluded_phases": list(exclude_phases),
            "spans_s": spans,
        },
    )
