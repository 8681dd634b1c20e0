"""EKF-SLAM of paper §4: the stateful shell around :mod:`iauv_toolbox.estimation.ekf_math`.

Usage
-----
::

    from iauv_toolbox.estimation import EkfSlam
    ekf = EkfSlam.from_config(cfg)            # or EkfSlam(cfg.estimation, cfg.vehicle, cfg.tank)
    for m in vehicle.advance(t):              # AHRS, DVL, depth, GPS, USBL (camera frames skipped)
        ekf.process(m)                        # -> UpdateResult(kind, outcome, reason, nis, late)
    ekf.process_detection(det)                # PanelDetection (body frame), applied at det.stamp_s
    if ekf.initialised:
        st = ekf.vehicle_state(at_s=t)        # VehicleState: NED pose (AHRS attitude), body twist
        Pp = ekf.position_covariance()        # (3, 3) [m^2]
        panel = ekf.landmark("panel")         # LandmarkEstimate | None: NedPose, (6, 6) cov, n_updates
    ekf.stats["landmark"].gated               # per type: applied, gated, invalid, skipped, replayed ...
    ekf.ahrs_stale(now_s)                     # True if no attitude for > ahrs_timeout_s

Behaviour
---------
- State ``[x y z u v w l_1 .. l_n]`` (eq. 1): NED position, *body* velocity, landmark poses in
  the world. The AHRS attitude and rates are inputs, not states.
- Prediction (eq. 2-5, constant velocity) runs to the stamp of each position/velocity/landmark
  measurement, with the attitude interpolated from the AHRS readings around that stamp.
- Updates (eq. 6-15): GPS (x, y), depth (z), USBL (x, y, z), DVL (u, v, w) moved from its mount
  to the vehicle centre with the AHRS rates, landmark ``[relative position in the vehicle
  frame, orientation in the world]``. Joseph form; orientation innovation wrapped to +-pi.
- Every update is chi-square gated (``cfg.gates``); NaN, inf, wrong shapes and absurd readings
  (``cfg.sanity``) are rejected before they reach the state. Nothing raises on bad input: each
  call returns an :class:`UpdateResult` and the reason is counted in :attr:`stats`.
- Lock-out recovery (``cfg.recovery``): when every reading of one sensor has been gated for
  ``min_gated`` readings AND ``min_duration_s`` seconds, the states it observes are
  re-initialised from the reading (velocity from the DVL, z from depth, x y from GPS, x y z from
  USBL) with its covariance, their cross-covariances zeroed; a landmark likewise re-mapped from
  the detection while no vehicle sensor is in such a streak. Outcome ``RESET``, counted in
  ``stats[kind].reset``, the event in ``stats.reset_log`` and logged (``logging`` WARNING).
  An isolated outlier is still only gated.
- Initialisation from GPS + a recent depth reading, or from USBL; velocity zero; no landmarks.
  Never from ground truth. A landmark enters on its first sighting (or after
  ``landmarks.confirm_sightings`` consistent ones) by compounding the vehicle pose with the
  detection, with the cross-covariance to the vehicle and the other landmarks.
- Time comes only from measurement stamps. A measurement older than the filter's time (late
  camera detection, reordered packet) is applied at its own stamp by restoring a stored
  state and replaying (``cfg.replay``); older than the window it is rejected as too late.
  AHRS readings are stored by stamp and are not replayed (they are inputs).
- Arithmetic: with numba installed the prediction and every update that passes its gate run
  as compiled kernels (:mod:`~iauv_toolbox.estimation.ekf_kernels`, one call each, compiled
  on first use and cached on disk); gated, reset and degenerate updates, and everything without
  numba, take the numpy reference path of :mod:`~iauv_toolbox.estimation.ekf_math`. The two
  agree to about 1e-15 relative per step (tests: 1e-9); ``compiled=False`` forces numpy.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..config.estimation import EstimationConfig
from ..config.vehicle import VehicleConfig
from ..config.world import TankConfig
from ..interfaces.detection import PanelDetection
from ..interfaces.measurements import (
    AhrsMeasurement,
    CameraFrame,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    UsblMeasurement,
)
from ..types import BodyTwist, FloatArray, NedPose, VehicleState
from . import ekf_math as em
from .gating import (
    FilterStats,
    GateStreak,
    Outcome,
    Rejection,
    ResetEvent,
    SanityChecker,
    UpdateKind,
    UpdateResult,
    extend_streak,
    is_locked_out,
    passes_gate,
)
from .replay import AttitudeHistory, AttitudeSample, ReplayBuffer

if TYPE_CHECKING:
    from . import ekf_kernels as ek

__all__ = ["EkfSlam", "LandmarkEstimate"]

# Enum members as module constants: ``UpdateKind.DVL`` is a descriptor call in Python 3.11
# (about 0.2 us), and the hot path compares kinds and outcomes dozens of times per step.
_AHRS, _DVL, _DEPTH, _GPS, _USBL, _LANDMARK, _OTHER = (
    UpdateKind.AHRS,
    UpdateKind.DVL,
    UpdateKind.DEPTH,
    UpdateKind.GPS,
    UpdateKind.USBL,
    UpdateKind.LANDMARK,
    UpdateKind.OTHER,
)
_APPLIED, _GATED, _RESET, _SKIPPED, _INVALID = (
    Outcome.APPLIED,
    Outcome.GATED,
    Outcome.RESET,
    Outcome.SKIPPED,
    Outcome.INVALID,
)
_KIND_VALUE = {k: k.value for k in UpdateKind}

_log = logging.getLogger(__name__)

_RESET_STATES = {
    _DVL: "velocity",
    _DEPTH: "depth",
    _GPS: "x, y",
    _USBL: "x, y, z",
}
_VEHICLE_KINDS = tuple(_RESET_STATES)


@dataclass(frozen=True)
class LandmarkEstimate:
    """A mapped landmark: world pose, its (6, 6) covariance of [position m, rpy rad], and how
    many detections updated it after it was created."""

    landmark_id: str
    pose: NedPose
    covariance: FloatArray
    n_updates: int
    first_seen_s: float
    last_seen_s: float


@dataclass
class _Candidate:
    stamps: list[float]
    pose: FloatArray
    cov: FloatArray


@dataclass
class _State:
    """Everything the filter's estimate depends on (what a snapshot stores).

    The live state's ``x`` and ``P`` are updated in place (no n x n array is allocated per
    measurement), so :meth:`copy` copies them: a snapshot never shares them with the live state.
    """

    t: float = -math.inf
    x: FloatArray | None = None
    P: FloatArray | None = None
    ids: list[str] = field(default_factory=list)
    n_updates: list[int] = field(default_factory=list)
    first_seen: list[float] = field(default_factory=list)
    last_seen: list[float] = field(default_factory=list)
    candidates: dict[str, _Candidate] = field(default_factory=dict)
    last_depth: tuple[float, float] | None = None
    streaks: dict[str, GateStreak] = field(default_factory=dict)
    """Gate streaks by update kind value, or ``"landmark:<id>"`` (lock-out recovery)."""

    def copy(self) -> _State:
        return _State(
            self.t,
            None if self.x is None else self.x.copy(),
            None if self.P is None else self.P.copy(),
            list(self.ids),
            list(self.n_updates),
            list(self.first_seen),
            list(self.last_seen),
            dict(self.candidates),
            self.last_depth,
            dict(self.streaks),
        )


def _kernels() -> ek.Kernels | None:
    """The numba kernels, or None without numba (imported here, on the first filter built:
    importing numba costs about half a second)."""
    from . import ekf_kernels

    return ekf_kernels.load()


_KINDS: dict[type, UpdateKind] = {
    AhrsMeasurement: _AHRS,
    DvlMeasurement: _DVL,
    DepthMeasurement: _DEPTH,
    GpsMeasurement: _GPS,
    UsblMeasurement: _USBL,
    PanelDetection: _LANDMARK,
}


class EkfSlam:
    """The paper's EKF-SLAM with gating, sanity checks and late-measurement replay.

    Parameters
    ----------
    cfg : EstimationConfig
        ``cfg.estimation``: noise, gates, limits, replay window.
    vehicle : VehicleConfig
        ``cfg.vehicle``: the DVL mount (used when a reading carries no mount of its own).
    tank : TankConfig, optional
        ``cfg.tank``: positions outside it (plus ``sanity.bounds_margin_m``) are absurd.
    compiled : bool, optional
        Use the numba kernels of :mod:`~iauv_toolbox.estimation.ekf_kernels` for the prediction
        and the updates that pass their gate (the same estimates to ~1e-15 relative per step;
        several times faster). ``None`` (default): if numba is installed; ``False``: the numpy
        reference path only; ``True``: required (``RuntimeError`` without numba).
    """

    def __init__(
        self,
        cfg: EstimationConfig,
        vehicle: VehicleConfig,
        tank: TankConfig | None = None,
        *,
        compiled: bool | None = None,
    ) -> None:
        self._k = _kernels() if compiled is not False else None
        if compiled and self._k is None:
            raise RuntimeError("compiled=True needs numba (pip install 'numba>=0.59')")
        self.cfg = cfg
        self.vehicle = vehicle
        self._check = SanityChecker(cfg, tank)
        self._q = np.array(cfg.acceleration_noise_psd, dtype=np.float64)
        self._qp = np.array(cfg.position_noise_psd, dtype=np.float64)
        self._Sigma_att = np.diag(np.square(np.array(cfg.ahrs_attitude_sigma_rad)))
        self._dvl_mount = np.array(vehicle.dvl_position_m, dtype=np.float64)
        self._usbl_head = np.array(cfg.usbl_transceiver_ned_m, dtype=np.float64)
        self._work = em.JosephWork()  # n x n scratch of the in-place update
        self._gates = {  # floats: the compiled kernels are specialised on argument types
            _GPS: float(cfg.gates.gps),
            _DEPTH: float(cfg.gates.depth),
            _USBL: float(cfg.gates.usbl),
            _DVL: float(cfg.gates.dvl),
            _LANDMARK: float(cfg.gates.landmark),
        }
        self._dvl_sigmas = (float(cfg.dvl_sigma_m_s), float(cfg.ahrs_rate_sigma_rad_s))
        rc = cfg.recovery
        self._rules = {
            _DVL: rc.dvl,
            _DEPTH: rc.depth,
            _GPS: rc.gps,
            _USBL: rc.usbl,
            _LANDMARK: rc.landmark,
        }
        self.reset()

    @classmethod
    def from_config(cls, cfg: object) -> EkfSlam:
        """Build from the root :class:`~iauv_toolbox.config.Config` (estimation, vehicle, tank)."""
        return cls(cfg.estimation, cfg.vehicle, cfg.tank)  # type: ignore[attr-defined]

    def reset(self) -> None:
        """Forget everything: uninitialised, no landmarks, empty buffers, zero counters."""
        r = self.cfg.replay
        self._s = _State()
        self._buf: ReplayBuffer[_State] = ReplayBuffer(
            r.window_s, r.snapshot_interval_s, r.max_entries
        )
        self._buf.reset(self._s.copy())
        self._att = AttitudeHistory(
            keep_s=r.window_s + 2.0 * self.cfg.ahrs_timeout_s, max_gap_s=self.cfg.ahrs_timeout_s
        )
        self._newest_s = -math.inf
        self._last_reset: ResetEvent | None = None
        self.stats = FilterStats()
        self.stats.recent = type(self.stats.recent)(maxlen=self.cfg.rejection_log_length)
        self.stats.reset_log = type(self.stats.reset_log)(maxlen=self.cfg.recovery.log_length)

    # ------------------------------------------------------------------ public queries

    @property
    def compiled(self) -> bool:
        """True if the numba kernels do the arithmetic (see the ``compiled`` parameter)."""
        return self._k is not None

    @property
    def initialised(self) -> bool:
        """True once a position fix initialised the state."""
        return self._s.x is not None

    @property
    def time_s(self) -> float:
        """Stamp of the estimate (the newest applied measurement) [s]; -inf before any."""
        return self._s.t

    @property
    def state(self) -> tuple[FloatArray, FloatArray]:
        """Copies of the state vector (n,) and covariance (n, n) at :attr:`time_s`."""
        x, P = self._require()
        return x.copy(), P.copy()

    @property
    def landmark_ids(self) -> list[str]:
        """Ids of the mapped landmarks, in state order."""
        return list(self._s.ids)

    def ahrs_stale(self, now_s: float) -> bool:
        """True if the newest AHRS reading is older than ``ahrs_timeout_s`` at ``now_s`` (or none)."""
        last = self._att.latest_stamp
        return last is None or now_s - last > self.cfg.ahrs_timeout_s

    def vehicle_state(self, at_s: float | None = None) -> VehicleState:
        """Vehicle estimate: NED position from the filter, attitude and rates from the AHRS.

        ``at_s`` later than :attr:`time_s` predicts forward (without changing the filter);
        ``None`` or an earlier time gives the estimate at :attr:`time_s`.
        """
        x, P = self._require()
        t = self._s.t if at_s is None or at_s <= self._s.t else float(at_s)
        att = self._att.at(t)
        if att is None:
            raise RuntimeError("no AHRS attitude available for the vehicle state")
        p = x[em.POS] + att.R @ x[em.VEL] * (t - self._s.t)  # eq. (3) for the position
        pose = NedPose.from_arrays(p, att.rpy)
        twist = BodyTwist.from_array(np.concatenate((x[em.VEL], att.rates)))
        return VehicleState(stamp_s=t, pose=pose, twist=twist)

    def position_covariance(self, at_s: float | None = None) -> FloatArray:
        """(3, 3) NED position covariance [m^2], predicted to ``at_s`` if that is later."""
        x, P = self._require()
        if at_s is not None and at_s > self._s.t:
            att = self._att.at(at_s)
            if att is not None:
                _, P = em.predict(x[:6], P[:6, :6], att.R, at_s - self._s.t, self._q, self._qp)
        return P[0:3, 0:3].copy()

    def velocity_covariance(self) -> FloatArray:
        """(3, 3) body-velocity covariance [m^2/s^2] at :attr:`time_s`."""
        _, P = self._require()
        return P[3:6, 3:6].copy()

    def landmark(self, landmark_id: str) -> LandmarkEstimate | None:
        """The estimate of one landmark, or None if it is not (yet) mapped."""
        s = self._s
        if s.x is None or s.P is None or landmark_id not in s.ids:
            return None
        k = s.ids.index(landmark_id)
        o = em.landmark_offset(k)
        return LandmarkEstimate(
            landmark_id=landmark_id,
            pose=NedPose.from_arrays(s.x[o : o + 3], s.x[o + 3 : o + 6]),
            covariance=s.P[o : o + 6, o : o + 6].copy(),
            n_updates=s.n_updates[k],
            first_seen_s=s.first_seen[k],
            last_seen_s=s.last_seen[k],
        )

    # ------------------------------------------------------------------ input

    def process(self, m: object) -> UpdateResult:
        """Feed one navigation measurement (AHRS, DVL, depth, GPS, USBL) or a detection.

        A :class:`CameraFrame` (or anything else) is skipped and counted under ``other``:
        images go to the detector, whose :class:`PanelDetection` goes to
        :meth:`process_detection`.
        """
        kind = _KINDS.get(type(m), _OTHER)
        if kind is _OTHER:
            what = "camera frames go to the detector" if isinstance(m, CameraFrame) else ""
            return self._reject(
                kind,
                getattr(m, "stamp_s", math.nan),
                _SKIPPED,
                Rejection(
                    "unsupported", what or f"not a navigation measurement: {type(m).__name__}"
                ),
            )
        stamp = getattr(m, "stamp_s", None)
        bad = self._check.stamp(stamp)
        if bad:
            return self._reject(kind, math.nan, _INVALID, bad)
        t = float(stamp)  # type: ignore[arg-type]
        bad = self._sanity(kind, m)
        if bad:
            return self._reject(kind, t, _INVALID, bad)
        if kind is _AHRS:
            assert isinstance(m, AhrsMeasurement)
            self._att.add(t, np.asarray(m.rpy_rad, dtype=np.float64), m.rates_rad_s)
            self.stats[kind].add(_APPLIED)
            return UpdateResult(kind, _APPLIED, t)
        return self._submit(kind, t, m)

    def process_detection(self, det: PanelDetection) -> UpdateResult:
        """Feed a panel detection (body frame); applied at ``det.stamp_s`` even if late."""
        if not isinstance(det, PanelDetection):
            return self._reject(
                _LANDMARK,
                math.nan,
                _INVALID,
                Rejection("wrong_type", f"expected PanelDetection, got {type(det).__name__}"),
            )
        return self.process(det)

    def process_all(self, items: Iterable[object]) -> list[UpdateResult]:
        """:meth:`process` each item in order."""
        return [self.process(m) for m in items]

    # ------------------------------------------------------------------ internals

    def _require(self) -> tuple[FloatArray, FloatArray]:
        if self._s.x is None or self._s.P is None:
            raise RuntimeError("the EKF is not initialised yet (needs GPS + depth or USBL)")
        return self._s.x, self._s.P

    def _sanity(self, kind: UpdateKind, m: object) -> Rejection | None:
        c = self._check
        if kind is _AHRS:
            return c.ahrs(m)  # type: ignore[arg-type]
        if kind is _DVL:
            return c.dvl(m)  # type: ignore[arg-type]
        if kind is _DEPTH:
            return c.depth(m)  # type: ignore[arg-type]
        if kind is _GPS:
            last = self._s.last_depth[1] if self._s.last_depth else None
            return c.gps(m, last)  # type: ignore[arg-type]
        if kind is _USBL:
            return c.usbl(m)  # type: ignore[arg-type]
        return c.detection(m)  # type: ignore[arg-type]

    def _reject(
        self, kind: UpdateKind, t: float, outcome: Outcome, why: Rejection, count: bool = True
    ) -> UpdateResult:
        if count:
            self.stats[kind].add(outcome)
        self.stats.reasons[(kind.value, why.code)] += 1
        self.stats.recent.append(f"t={t:.3f} {kind.value} {outcome.value}: {why.message}")
        return UpdateResult(kind, outcome, t, why.message, why.code)

    def _submit(self, kind: UpdateKind, t: float, m: object) -> UpdateResult:
        s = self._s
        if math.isfinite(s.t) and t > s.t + self.cfg.sanity.max_time_jump_s:
            return self._reject(
                kind,
                t,
                _INVALID,
                Rejection(
                    "time_jump",
                    f"stamp {t:.3f} s is {t - s.t:.1f} s ahead of the filter "
                    f"(> {self.cfg.sanity.max_time_jump_s} s)",
                ),
            )
        buf = self._buf
        if t >= s.t:
            e = buf.append(t, (kind, m))
            res = self._apply(self._s, kind, t, m)
            e.outcome = res.outcome
            self._count(res)
            self._newest_s = max(self._newest_s, t)
            buf.maybe_snapshot(self._s.t, buf.end, self._s.copy)
            buf.prune(self._newest_s)
            return res
        # late: restore the newest state at or before t, insert, replay
        snap = buf.restart_point(t)
        if snap is None or t < self._newest_s - self.cfg.replay.window_s:
            return self._reject(
                kind,
                t,
                Outcome.TOO_LATE,
                Rejection(
                    "too_late",
                    f"stamp {t:.3f} s is {self._newest_s - t:.2f} s old, beyond the replay "
                    f"window {self.cfg.replay.window_s} s",
                ),
            )
        entry, _ = buf.insert(t, (kind, m))
        buf.drop_snapshots_after(snap.index)
        self._s = snap.state.copy()
        result = UpdateResult(kind, _SKIPPED, t)
        index = snap.index
        for e in buf.entries_from(snap.index):
            k, item = e.item
            res = self._apply(self._s, k, e.stamp_s, item, quiet=e is not entry)
            index += 1
            if e is entry:
                self._count(res)
                self.stats[k].replayed += 1
                result = UpdateResult(
                    res.kind, res.outcome, res.stamp_s, res.reason, res.code, res.nis, late=True
                )
            else:
                self.stats[k].reapplied += 1
                if res.outcome != e.outcome:
                    self.stats[k].add(e.outcome, -1)
                    self.stats[k].add(res.outcome)
                    if res.outcome is _RESET:
                        self._log_reset(res)
            e.outcome = res.outcome
            buf.maybe_snapshot(self._s.t, index, self._s.copy)
        return result

    def _count(self, res: UpdateResult) -> None:
        self.stats[res.kind].add(res.outcome)
        if res.outcome is _RESET:
            self._log_reset(res)
        if res.code:
            self.stats.reasons[(res.kind.value, res.code)] += 1
            self.stats.recent.append(
                f"t={res.stamp_s:.3f} {res.kind.value} {res.outcome.value}: {res.reason}"
            )

    def _log_reset(self, res: UpdateResult) -> None:
        """Record a lock-out recovery (the event was stashed by :meth:`_gated`)."""
        ev = self._last_reset
        if ev is None or ev.stamp_s != res.stamp_s or ev.kind is not res.kind:
            return
        self.stats.reset_log.append(ev)
        _log.warning("EKF lock-out recovery at t=%.3f s: %s", ev.stamp_s, ev.reason)

    def _gated(
        self, s: _State, kind: UpdateKind, key: str, t: float, d2: float, msg: str
    ) -> tuple[UpdateResult, GateStreak]:
        """A gated reading: extend its streak and say whether it locks the states out
        (``outcome`` RESET: the caller re-initialises them) or is simply GATED."""
        streak = extend_streak(s.streaks.get(key), t)
        s.streaks[key] = streak
        rule = self._rules[kind]
        if self.cfg.recovery.enabled and is_locked_out(streak, rule.min_gated, rule.min_duration_s):
            if kind is _LANDMARK and not self._vehicle_healthy(s, t):
                return UpdateResult(kind, _GATED, t, msg, "gate", d2), streak
            del s.streaks[key]
            lid = key.partition(":")[2]
            ev = ResetEvent(
                stamp_s=t,
                kind=kind,
                states=f"landmark {lid}" if lid else _RESET_STATES[kind],
                n_gated=streak.count,
                gated_for_s=streak.last_s - streak.first_s,
                last_nis=d2,
                landmark_id=lid,
            )
            self._last_reset = ev
            return UpdateResult(kind, _RESET, t, ev.reason, "lockout_reset", d2), streak
        return UpdateResult(kind, _GATED, t, msg, "gate", d2), streak

    def _vehicle_healthy(self, s: _State, t: float) -> bool:
        """No DVL / depth / GPS / USBL gate streak whose latest gated reading is more recent
        than the landmark rule's ``min_duration_s`` (the vehicle estimate itself is trusted)."""
        window = self.cfg.recovery.landmark.min_duration_s
        for k in _VEHICLE_KINDS:
            st = s.streaks.get(k.value)
            if st is not None and t - st.last_s <= window:
                return False
        return True

    def _apply(
        self, s: _State, kind: UpdateKind, t: float, m: object, quiet: bool = False
    ) -> UpdateResult:
        """Apply one measurement to ``s`` (predicting to ``t`` first). Counts nothing."""
        if kind is _DEPTH:
            assert isinstance(m, DepthMeasurement)
            s.last_depth = (t, float(m.depth_m))
        if s.x is None:
            s.t = max(s.t, t)
            return self._try_initialise(s, kind, t, m)
        att = self._att.at(t)
        if att is None:
            return self._skip(kind, t, "no_attitude", "no AHRS reading at or before this stamp")
        if self._k is not None:
            self._k.predict(s.x, s.P, att.R, t - s.t, self._q, self._qp)  # eq. (2)-(5)
        else:
            em.predict_inplace(s.x, s.P, att.R, t - s.t, self._q, self._qp)  # type: ignore[arg-type]
        s.t = t
        if kind is _DEPTH:
            assert isinstance(m, DepthMeasurement)
            R = np.array([[self.cfg.depth_sigma_m**2]])
            z = np.array([float(m.depth_m)])
            return self._linear(s, kind, t, z, em.DEPTH_COLS, None, R)  # eq. (10)-(11), z only
        if kind is _GPS:
            assert isinstance(m, GpsMeasurement)
            R = np.eye(2) * self.cfg.gps_sigma_m**2
            z = np.array([m.north_m, m.east_m])
            return self._linear(s, kind, t, z, em.GPS_COLS, None, R)  # eq. (10)-(11), x y only
        if kind is _USBL:
            assert isinstance(m, UsblMeasurement)
            R = self._usbl_R(m.position_m)
            return self._linear(s, kind, t, m.position_m, em.USBL_COLS, None, R)  # eq. (10)-(11)
        if att.age_s > self.cfg.ahrs_timeout_s:
            if not quiet:
                self.stats.ahrs_stale_events += 1
            return self._skip(
                kind,
                t,
                "stale_ahrs",
                f"AHRS attitude is {att.age_s:.2f} s old (> {self.cfg.ahrs_timeout_s} s)",
            )
        if kind is _DVL:
            assert isinstance(m, DvlMeasurement)
            return self._dvl(s, t, m, att)
        assert isinstance(m, PanelDetection)
        return self._landmark(s, t, m, att)

    def _skip(self, kind: UpdateKind, t: float, code: str, msg: str) -> UpdateResult:
        return UpdateResult(kind, _SKIPPED, t, msg, code)

    def _usbl_R(self, p: FloatArray) -> FloatArray:
        rng = float(np.linalg.norm(p - self._usbl_head))
        var = self.cfg.usbl_sigma_m**2 + (self.cfg.usbl_range_fraction * rng) ** 2
        return np.eye(3) * var

    def _linear(
        self,
        s: _State,
        kind: UpdateKind,
        t: float,
        z: FloatArray,
        cols: em.Cols,
        Hc: FloatArray | None,
        R: FloatArray,
    ) -> UpdateResult:
        assert s.x is not None and s.P is not None
        gate = self._gates[kind]
        if self._k is not None and Hc is None and isinstance(cols, slice):
            status, d2 = self._k.selection_update(s.x, s.P, cols.start, z, R, gate)
            if status == 1:  # applied; else nothing changed: the reference path below decides
                s.streaks.pop(_KIND_VALUE[kind], None)
                return UpdateResult(kind, _APPLIED, t, nis=d2)
        y = z - (s.x[cols] if Hc is None else Hc @ s.x[cols])  # y = z - H x
        inn = em.innovation(s.P, y, cols, Hc, R)
        if not passes_gate(inn.d2, gate):
            msg = f"innovation {np.round(y, 4).tolist()}: d2 = {inn.d2:.1f} > gate {gate}"
            res, _ = self._gated(s, kind, kind.value, t, inn.d2, msg)
            if res.outcome is _RESET:
                assert Hc is None  # direct measurements only: the states are set from the reading
                s.x, s.P = em.reinitialise(s.x, s.P, cols, z, R)
            return res
        s.streaks.pop(_KIND_VALUE[kind], None)
        em.joseph_update_inplace(s.x, s.P, inn, self._work)  # eq. (7)-(9)
        return UpdateResult(kind, _APPLIED, t, nis=inn.d2)

    def _try_initialise(self, s: _State, kind: UpdateKind, t: float, m: object) -> UpdateResult:
        if kind not in (_GPS, _USBL):
            return self._skip(kind, t, "not_initialised", "waiting for a position fix")
        v0 = self.cfg.initial_velocity_sigma_m_s**2
        if kind is _GPS:
            assert isinstance(m, GpsMeasurement)
            if s.last_depth is None or t - s.last_depth[0] > self.cfg.init_depth_max_age_s:
                return self._skip(kind, t, "no_depth", "GPS initialisation needs a recent depth")
            p = np.array([m.north_m, m.east_m, s.last_depth[1]])
            pv = [self.cfg.gps_sigma_m**2] * 2 + [self.cfg.depth_sigma_m**2]
        else:
            assert isinstance(m, UsblMeasurement)
            if not self.cfg.init_from_usbl:
                return self._skip(kind, t, "not_initialised", "USBL initialisation disabled")
            p = m.position_m.copy()
            pv = list(np.diag(self._usbl_R(p)))
        s.x = np.concatenate((p, np.zeros(3)))
        s.P = np.diag(pv + [v0] * 3)
        s.t = t
        return UpdateResult(kind, Outcome.INITIALISED, t)

    def _dvl(self, s: _State, t: float, m: DvlMeasurement, att: AttitudeSample) -> UpdateResult:
        if not m.valid:
            return self._skip(_DVL, t, "no_bottom_lock", "DVL reports no bottom lock")
        lever = m.mount_m if any(m.mount_m.tolist()) else self._dvl_mount
        if self._k is not None:
            status, d2 = self._k.dvl_update(
                s.x,
                s.P,
                m.velocity_m_s,
                att.rates,
                lever,
                *self._dvl_sigmas,
                self._gates[_DVL],
            )
            if status == 1:  # applied; else nothing changed: the reference path decides
                s.streaks.pop(_KIND_VALUE[_DVL], None)
                return UpdateResult(_DVL, _APPLIED, t, nis=d2)
        # eq. (12): the centre's velocity v = v_dvl - omega x r
        z, R = em.dvl_measurement(
            m.velocity_m_s, att.rates, lever, self.cfg.dvl_sigma_m_s, self.cfg.ahrs_rate_sigma_rad_s
        )
        return self._linear(s, _DVL, t, z, em.DVL_COLS, None, R)

    def _landmark(
        self, s: _State, t: float, d: PanelDetection, att: AttitudeSample
    ) -> UpdateResult:
        assert s.x is not None and s.P is not None
        kind = _LANDMARK
        C = np.asarray(d.covariance, dtype=np.float64)  # only read below
        scale = self.cfg.landmarks.detection_covariance_scale
        if scale != 1.0:
            C = C * scale
        lid = d.landmark_id
        if lid in s.ids:
            k = s.ids.index(lid)
            if self._k is not None:
                status, d2 = self._k.landmark_update(
                    s.x,
                    s.P,
                    em.landmark_offset(k),
                    att.R,
                    att.rpy,
                    d.position_body_m,
                    d.rpy_body_rad,
                    C,
                    self._Sigma_att,
                    self._gates[kind],
                )
                if status == 1:  # applied, angles wrapped; else the reference path decides
                    s.streaks.pop(f"landmark:{lid}", None)
                    s.n_updates[k] += 1
                    s.last_seen[k] = t
                    return UpdateResult(kind, _APPLIED, t, nis=d2)
            ob = em.landmark_observation(
                s.x, k, att.R, att.rpy, d.position_body_m, d.rpy_body_rad, C, self._Sigma_att
            )
            inn = em.innovation(s.P, ob.y, ob.cols, ob.Hc, ob.R)
            gate = self._gates[kind]
            key = f"landmark:{lid}"
            if not passes_gate(inn.d2, gate):
                msg = f"landmark {lid!r}: d2 = {inn.d2:.1f} > gate {gate}"
                res, _ = self._gated(s, kind, key, t, inn.d2, msg)
                if res.outcome is _RESET:
                    l, G_p, N, _ = em.landmark_from_detection(
                        s.x, att.R, att.rpy, d.position_body_m, d.rpy_body_rad, C, self._Sigma_att
                    )
                    s.x, s.P = em.reinitialise_landmark(s.x, s.P, k, l, G_p, N)
                    s.last_seen[k] = t
                return res
            s.streaks.pop(key, None)
            em.joseph_update_inplace(s.x, s.P, inn, self._work)  # eq. (7)-(9)
            em.wrap_landmark_angles(s.x)
            s.n_updates[k] += 1
            s.last_seen[k] = t
            return UpdateResult(kind, _APPLIED, t, nis=inn.d2)
        if len(s.ids) >= self.cfg.landmarks.max_landmarks:
            return self._skip(
                kind, t, "landmark_limit", f"{len(s.ids)} landmarks mapped, {lid!r} not added"
            )
        l, G_p, N, _ = em.landmark_from_detection(
            s.x, att.R, att.rpy, d.position_body_m, d.rpy_body_rad, C, self._Sigma_att
        )
        need = self.cfg.landmarks.confirm_sightings
        if need > 1:
            cov = G_p @ s.P[0:3, 0:3] @ G_p.T + N
            c = s.candidates.get(lid)
            if c is not None and t - c.stamps[-1] <= self.cfg.landmarks.candidate_timeout_s:
                dl = l - c.pose
                dl[3:] = (dl[3:] + np.pi) % (2.0 * np.pi) - np.pi
                d2 = float(dl @ np.linalg.solve(cov + c.cov, dl))
                if passes_gate(d2, self.cfg.gates.candidate):
                    c = _Candidate(c.stamps + [t], l, cov)
                else:
                    s.candidates[lid] = _Candidate([t], l, cov)
                    return UpdateResult(
                        kind,
                        Outcome.CANDIDATE,
                        t,
                        f"candidate {lid!r} inconsistent with its last sighting (d2 = {d2:.1f}); "
                        "restarted",
                        "candidate_inconsistent",
                        d2,
                    )
            else:
                c = _Candidate([t], l, cov)
            if len(c.stamps) < need:
                s.candidates[lid] = c
                return UpdateResult(kind, Outcome.CANDIDATE, t)
            s.candidates.pop(lid, None)
        s.x, s.P = em.augment(s.x, s.P, l, G_p, N)
        s.ids.append(lid)
        s.n_updates.append(0)
        s.first_seen.append(t)
        s.last_seen.append(t)
        return UpdateResult(kind, Outcome.LANDMARK_CREATED, t)
