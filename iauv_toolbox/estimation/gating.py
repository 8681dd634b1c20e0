"""What may enter the filter: sanity checks, chi-square gates and the counters of rejections.

Every check returns ``None`` (fine) or a :class:`Rejection` with a short machine-readable
``code`` (counted per update type) and a message naming what was wrong. Nothing here raises
on bad input: the filter must survive it.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from scipy.linalg import lapack
from scipy.stats import chi2

from ..config.estimation import EstimationConfig
from ..config.world import TankConfig
from ..interfaces.detection import PanelDetection
from ..interfaces.measurements import (
    AhrsMeasurement,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    UsblMeasurement,
)


class UpdateKind(Enum):
    """The update types the filter counts separately."""

    AHRS = "ahrs"
    DVL = "dvl"
    DEPTH = "depth"
    GPS = "gps"
    USBL = "usbl"
    LANDMARK = "landmark"
    OTHER = "other"

    # Members are singletons compared by identity: hash them by identity too (Enum's own
    # __hash__ is Python code hashing the name, several hundred ns per dict lookup).
    __hash__ = object.__hash__


class Outcome(Enum):
    """What happened to one measurement."""

    APPLIED = "applied"
    """Entered the state (for AHRS: stored as the attitude input)."""
    INITIALISED = "initialised"
    """Used to initialise the filter."""
    LANDMARK_CREATED = "landmark_created"
    """A new landmark was added to the state."""
    CANDIDATE = "candidate"
    """A sighting of a landmark not yet confirmed (candidate validation)."""
    GATED = "gated"
    """Rejected by the chi-square gate (innovation too large for its covariance)."""
    RESET = "reset"
    """Persistently gated (``recovery``): the states it observes were re-initialised from it."""
    INVALID = "invalid"
    """Rejected before reaching the filter: NaN/inf, wrong shape, absurd value."""
    SKIPPED = "skipped"
    """Valid but unusable now: not initialised, stale AHRS, no bottom lock, landmark limit."""
    TOO_LATE = "too_late"
    """Older than the replay window."""

    __hash__ = object.__hash__  # identity hash (see UpdateKind)


@dataclass(frozen=True)
class Rejection:
    """Why a measurement did not enter the state: ``code`` (counted) and a message."""

    code: str
    message: str


@dataclass(frozen=True)
class UpdateResult:
    """Returned by ``EkfSlam.process*``: the outcome, why, and the gate statistic if any."""

    kind: UpdateKind
    outcome: Outcome
    stamp_s: float
    reason: str = ""
    code: str = ""
    nis: float | None = None
    """Squared Mahalanobis distance of the innovation [-], where an innovation was formed."""
    late: bool = False
    """Applied at its own stamp by replay (it arrived after newer measurements)."""

    @property
    def accepted(self) -> bool:
        """True if the measurement changed the estimate (or the attitude input)."""
        return self.outcome in (
            Outcome.APPLIED,
            Outcome.INITIALISED,
            Outcome.LANDMARK_CREATED,
            Outcome.RESET,
        )


_FIELD = {o: o.value for o in Outcome}
"""KindStats field of each outcome."""


@dataclass
class KindStats:
    """Counters of one update type. ``replayed``: late arrivals applied at their stamp;
    ``reapplied``: buffered measurements re-run during replays."""

    applied: int = 0
    initialised: int = 0
    landmark_created: int = 0
    candidate: int = 0
    gated: int = 0
    reset: int = 0
    invalid: int = 0
    skipped: int = 0
    too_late: int = 0
    replayed: int = 0
    reapplied: int = 0

    def add(self, outcome: Outcome, n: int = 1) -> None:
        name = _FIELD[outcome]  # (Enum.value is a Python-level property: slow in a hot path)
        setattr(self, name, getattr(self, name) + n)


@dataclass(frozen=True)
class ResetEvent:
    """One lock-out recovery: which update type (and landmark) re-initialised which states."""

    stamp_s: float
    kind: UpdateKind
    states: str
    """What was re-initialised: "velocity", "depth", "x, y", "x, y, z" or "landmark <id>"."""
    n_gated: int
    """Consecutive gated readings of the streak, the resetting one included [-]."""
    gated_for_s: float
    """Time from the first gated reading of the streak to the resetting one [s]."""
    last_nis: float
    """Squared Mahalanobis distance of the resetting reading [-]."""
    landmark_id: str = ""

    @property
    def reason(self) -> str:
        """Human-readable reason."""
        what = f"landmark {self.landmark_id!r}" if self.landmark_id else self.kind.value
        return (
            f"{what}: {self.n_gated} consecutive readings gated over {self.gated_for_s:.2f} s "
            f"(last d2 = {self.last_nis:.1f}): {self.states} re-initialised from the reading"
        )


@dataclass(frozen=True)
class GateStreak:
    """Consecutive gated readings of one update type (or one landmark) since its last accepted
    reading: how many, and the stamps of the first and latest [s]."""

    count: int
    first_s: float
    last_s: float


def extend_streak(streak: GateStreak | None, t: float) -> GateStreak:
    """The streak after one more gated reading at ``t`` [s]."""
    if streak is None:
        return GateStreak(1, t, t)
    return GateStreak(streak.count + 1, streak.first_s, max(streak.last_s, t))


def is_locked_out(streak: GateStreak, min_gated: int, min_duration_s: float) -> bool:
    """True if a streak is persistent enough for a reset: at least ``min_gated`` readings AND
    at least ``min_duration_s`` [s] from the first to the latest."""
    # 1 us slack: stamps on a sensor grid (0.1 k) must not miss the duration by rounding
    return streak.count >= min_gated and streak.last_s - streak.first_s >= min_duration_s - 1e-6


@dataclass
class FilterStats:
    """Per-type counters, rejection reasons (``(kind, code)`` -> count) and recent messages."""

    per_kind: dict[UpdateKind, KindStats] = field(
        default_factory=lambda: {k: KindStats() for k in UpdateKind}
    )
    reasons: Counter[tuple[str, str]] = field(default_factory=Counter)
    recent: deque[str] = field(default_factory=lambda: deque(maxlen=100))
    ahrs_stale_events: int = 0
    """Times a DVL or landmark update found the attitude older than ``ahrs_timeout_s``."""
    reset_log: deque[ResetEvent] = field(default_factory=lambda: deque(maxlen=100))
    """Recent lock-out recoveries (``recovery``), oldest first."""

    def __getitem__(self, kind: UpdateKind | str) -> KindStats:
        return self.per_kind[UpdateKind(kind) if isinstance(kind, str) else kind]

    def summary(self) -> dict[str, dict[str, int]]:
        """Non-zero counters per type, as plain dicts (for logs and reports)."""
        return {
            k.value: {n: v for n, v in vars(s).items() if v}
            for k, s in self.per_kind.items()
            if any(vars(s).values())
        }


def gate_probability(threshold: float, dof: int) -> float:
    """False-rejection probability of a chi-square gate ``threshold`` with ``dof`` degrees."""
    return float(chi2.sf(threshold, dof))


def passes_gate(d2: float, threshold: float) -> bool:
    """True if ``d2`` is within the gate (a gate of 0 disables gating)."""
    return threshold <= 0.0 or (math.isfinite(d2) and d2 <= threshold)


# --------------------------------------------------------------------------- sanity checks


def _finite_vector(a: object, n: int, name: str) -> Rejection | None:
    v = np.asarray(a, dtype=np.float64) if not isinstance(a, np.ndarray) else a
    if v.shape != (n,):
        return Rejection("wrong_shape", f"{name} must have shape ({n},), has {v.shape}")
    if not math.isfinite(v @ v):  # NaN or inf in any element (finite readings are << 1e150)
        if not np.isfinite(v).all():
            return Rejection("non_finite", f"{name} is not finite: {v.tolist()}")
    return None


def _finite3(a: object) -> bool:
    """True for a float64 array of shape (3,) with finite elements (the common case, checked
    without array operations); False means "look closer" (:func:`_finite_vector`)."""
    if type(a) is not np.ndarray or a.shape != (3,) or a.dtype != np.float64:
        return False
    x, y, z = a.tolist()
    return math.isfinite(x + y + z)  # NaN and inf propagate (a sum overflow is only "look closer")


def _norm3(v: object) -> float:
    """Euclidean norm of a finite 3-vector (``np.linalg.norm`` costs several microseconds)."""
    x, y, z = np.asarray(v, dtype=np.float64).tolist()
    return math.sqrt(x * x + y * y + z * z)


def _finite_scalar(v: object, name: str) -> Rejection | None:
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return Rejection("wrong_shape", f"{name} must be a number, is {type(v).__name__}")
    if not math.isfinite(f):
        return Rejection("non_finite", f"{name} is not finite: {f}")
    return None


class SanityChecker:
    """Absurd-reading checks with the limits of ``cfg.sanity`` and, if given, the tank."""

    def __init__(self, cfg: EstimationConfig, tank: TankConfig | None = None) -> None:
        self.cfg = cfg
        s = cfg.sanity
        m = s.bounds_margin_m
        if tank is not None:
            self.lo = np.array([-m, -m, -m])
            self.hi = np.array(tank.size_m) + m
        else:
            self.lo = np.array([-np.inf, -np.inf, -m])
            self.hi = np.array([np.inf, np.inf, s.max_depth_m + m])

    def stamp(self, stamp: object) -> Rejection | None:
        return _finite_scalar(stamp, "stamp_s")

    def ahrs(self, m: AhrsMeasurement) -> Rejection | None:
        if not (_finite3(m.rpy_rad) and _finite3(m.rates_rad_s)):  # else: which one, and why
            r = _finite_vector(m.rpy_rad, 3, "AHRS rpy_rad") or _finite_vector(
                m.rates_rad_s, 3, "AHRS rates_rad_s"
            )
            if r:
                return r
        s = self.cfg.sanity
        roll, pitch, yaw = np.asarray(m.rpy_rad, dtype=np.float64).tolist()
        if max(abs(roll), abs(pitch)) > s.ahrs_max_tilt_rad:
            return Rejection(
                "absurd_tilt",
                f"AHRS roll/pitch {[roll, pitch]} rad beyond {s.ahrs_max_tilt_rad}",
            )
        if abs(yaw) > 2.0 * math.pi:
            return Rejection("absurd_yaw", f"AHRS yaw {yaw} rad outside +-2 pi")
        if max(map(abs, np.asarray(m.rates_rad_s).tolist())) > s.ahrs_max_rate_rad_s:
            return Rejection(
                "absurd_rate",
                f"AHRS rates {m.rates_rad_s.tolist()} rad/s beyond {s.ahrs_max_rate_rad_s}",
            )
        return None

    def dvl(self, m: DvlMeasurement) -> Rejection | None:
        if not (_finite3(m.velocity_m_s) and _finite3(m.mount_m)):
            r = _finite_vector(m.velocity_m_s, 3, "DVL velocity_m_s") or _finite_vector(
                m.mount_m, 3, "DVL mount_m"
            )
            if r:
                return r
        speed = _norm3(m.velocity_m_s)
        if speed > self.cfg.sanity.dvl_max_speed_m_s:
            return Rejection(
                "absurd_speed",
                f"DVL speed {speed:.3f} m/s beyond {self.cfg.sanity.dvl_max_speed_m_s} m/s",
            )
        return None

    def _inside(self, p: np.ndarray, axes: slice, name: str) -> Rejection | None:
        lo, hi = self.lo[axes], self.hi[axes]
        if np.any(p < lo) or np.any(p > hi):
            return Rejection(
                "out_of_bounds",
                f"{name} {np.round(p, 3).tolist()} m outside [{lo.tolist()}, {hi.tolist()}] m",
            )
        return None

    def depth(self, m: DepthMeasurement) -> Rejection | None:
        r = _finite_scalar(m.depth_m, "depth_m")
        return r or self._inside(np.array([float(m.depth_m)]), slice(2, 3), "depth")

    def gps(self, m: GpsMeasurement, last_depth_m: float | None) -> Rejection | None:
        r = _finite_scalar(m.north_m, "GPS north_m") or _finite_scalar(m.east_m, "GPS east_m")
        if r:
            return r
        if last_depth_m is not None and last_depth_m > self.cfg.sanity.gps_max_depth_m:
            return Rejection(
                "gps_submerged",
                f"GPS fix while the vehicle is {last_depth_m:.2f} m deep "
                f"(> {self.cfg.sanity.gps_max_depth_m} m): GPS only works at the surface",
            )
        return self._inside(np.array([float(m.north_m), float(m.east_m)]), slice(0, 2), "GPS")

    def usbl(self, m: UsblMeasurement) -> Rejection | None:
        r = _finite_vector(m.position_m, 3, "USBL position_m")
        return r or self._inside(m.position_m, slice(0, 3), "USBL")

    def detection(self, d: PanelDetection) -> Rejection | None:
        if not (_finite3(d.position_body_m) and _finite3(d.rpy_body_rad)):
            r = _finite_vector(d.position_body_m, 3, "detection position_body_m") or (
                _finite_vector(d.rpy_body_rad, 3, "detection rpy_body_rad")
            )
            if r:
                return r
        r = _finite_scalar(d.stamp_s, "detection stamp_s")
        if r:
            return r
        C = np.asarray(d.covariance, dtype=np.float64)
        if C.shape != (6, 6):
            return Rejection("wrong_shape", f"detection covariance must be (6, 6), is {C.shape}")
        c_max = float(np.abs(C).max())  # NaN propagates through max; inf stays inf
        if not math.isfinite(c_max):
            return Rejection("non_finite", "detection covariance is not finite")
        if not (C == C.T).all() and float(np.abs(C - C.T).max()) > 1e-9 * max(1.0, c_max):
            return Rejection("bad_covariance", "detection covariance is not symmetric")
        if lapack.dpotrf(C)[1] != 0:  # Cholesky succeeds iff (symmetric) C is positive definite
            return Rejection("bad_covariance", "detection covariance is not positive definite")
        rng = _norm3(d.position_body_m)
        if rng > self.cfg.sanity.detection_max_range_m:
            return Rejection(
                "absurd_range",
                f"detection at {rng:.2f} m beyond {self.cfg.sanity.detection_max_range_m} m",
            )
        if not isinstance(d.landmark_id, str) or not d.landmark_id:
            return Rejection(
                "bad_id", f"landmark_id must be a non-empty string, is {d.landmark_id!r}"
            )
        return None
