"""Measurements and thruster commands <-> MAVLink messages, both directions.

The companion (:mod:`hw_interfaces.vehicle`) decodes what the board emulator
(:mod:`hw_interfaces.emulator`) encodes, through this one table of conventions, so the two
cannot drift apart. Stamps on the wire are the sending board's clock (``time_boot_ms`` or
``time_usec`` since its boot); :class:`Codec` converts between seconds and those fields and
leaves the mapping onto the companion's clock to :mod:`hw_interfaces.clock`.

============================  ===========================  ==============================
reading                       message                      fields used
============================  ===========================  ==============================
AHRS attitude + gyro rates    ATTITUDE (30)                roll, pitch, yaw [rad], rates
                              ATTITUDE_QUATERNION (31)     q1..q4 (w, x, y, z), rates
depth                         SCALED_PRESSURE2 (137)       press_abs [hPa] -> depth =
                                                           (p - p_atm) / (rho g)
GPS (surface)                 GPS_RAW_INT (24)             lat, lon [degE7]
USBL fix                      GPS_INPUT (232)              lat, lon [degE7], alt [m, up]
                              GLOBAL_VISION_POSITION_      x, y, z (tank NED) [m]
                              ESTIMATE (101)
DVL                           VISION_POSITION_DELTA        position_delta (body FRD) over
                              (11011)                      time_delta_usec; confidence
                                                           0 = no bottom lock
                              VISION_SPEED_ESTIMATE (103)  x, y, z velocity in NED [m/s]
camera frame announced        CAMERA_IMAGE_CAPTURED (263)  time_boot_ms (exposure),
                                                           image_index
thrust                        RC_CHANNELS_OVERRIDE (70)    PWM per channel [µs]; 65535 =
                                                           no change, 0 = release
                              SET_ACTUATOR_CONTROL_TARGET  controls[8] in -1..1
                              (139)
============================  ===========================  ==============================

Latitude and longitude map to the tank frame by a local flat-earth approximation about
``mavlink.origin_lat_deg`` / ``origin_lon_deg`` (metres per degree on the WGS-84 sphere of
radius 6 378 137 m; exact to well under a millimetre over a tank or a harbour).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from iauv_toolbox.config import Config
from iauv_toolbox.geometry.rotations import matrix_to_rpy, rpy_to_matrix
from iauv_toolbox.interfaces.measurements import (
    AhrsMeasurement,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    Measurement,
    UsblMeasurement,
)
from iauv_toolbox.mission.outcomes import Phase
from iauv_toolbox.types import FloatArray

from .mavlink import dialect

EARTH_RADIUS_M = 6378137.0
UINT16_MAX = 65535
#: RC_CHANNELS_OVERRIDE: channels 1-8 are released with 0, 9-18 with UINT16_MAX - 1.
RELEASE_LOW, RELEASE_HIGH = 0, UINT16_MAX - 1


class RejectedReading(ValueError):
    """A message that decodes to a physically absurd or malformed reading (counted, dropped)."""

    def __init__(self, kind: str, reason: str) -> None:
        super().__init__(f"{kind}: {reason}")
        self.kind = kind
        self.reason = reason


def ms(t_s: float) -> int:
    """Seconds -> a ``time_boot_ms`` field (uint32, wraps after 49.7 days)."""
    return int(round(t_s * 1000.0)) & 0xFFFFFFFF


def usec(t_s: float) -> int:
    """Seconds -> a ``time_usec`` field (uint64)."""
    return max(0, int(round(t_s * 1e6)))


def rpy_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the body-to-NED rotation of ZYX angles [rad]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_rpy(w: float, x: float, y: float, z: float) -> FloatArray:
    """ZYX angles [rad] of a (w, x, y, z) quaternion (normalised here)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-6:
        raise ValueError(f"quaternion of norm {n}")
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return matrix_to_rpy(R)


_PHASES = [p.value for p in Phase]


def phase_to_custom_mode(phase: str) -> int:
    """The companion's HEARTBEAT ``custom_mode``: the mission phase's index in :class:`Phase`."""
    return _PHASES.index(phase) if phase in _PHASES else len(_PHASES)


def custom_mode_to_phase(custom_mode: int) -> str | None:
    """The mission phase a companion HEARTBEAT's ``custom_mode`` announces (None if unknown)."""
    return _PHASES[custom_mode] if 0 <= custom_mode < len(_PHASES) else None


@dataclass(frozen=True)
class CameraAnnouncement:
    """A board's CAMERA_IMAGE_CAPTURED: frame ``index`` was exposed at ``stamp_s`` (board clock)."""

    stamp_s: float
    index: int


class Codec:
    """The conventions of one configuration, both directions.

    Parameters
    ----------
    cfg : Config
        Uses ``mavlink`` (messages, channel map, PWM, water, geodetic origin, plausibility),
        ``vehicle`` (DVL mount, gravity) and the thruster count.
    """

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        m = cfg.mavlink
        self.m = m
        self.n_thrusters = len(cfg.vehicle.thrusters)
        self.g = cfg.vehicle.gravity_m_s2
        self.rho = m.water_density_kg_m3
        self.p_atm_pa = m.atmospheric_pressure_hpa * 100.0
        self.lat0 = math.radians(m.origin_lat_deg)
        self.lon0 = math.radians(m.origin_lon_deg)
        self.dvl_mount = np.asarray(cfg.vehicle.dvl_position_m, dtype=np.float64)
        self._mav = dialect.MAVLink(None)  # a message factory: encode only, never sends
        self._last_rpy: FloatArray | None = None
        self._last_dvl_s: float | None = None
        self.attitude_msg = next(
            x for b in m.boards for x in b.sends if x in ("ATTITUDE", "ATTITUDE_QUATERNION")
        )
        self.usbl_msg = next(
            (
                x
                for b in m.boards
                for x in b.sends
                if x in ("GPS_INPUT", "GLOBAL_VISION_POSITION_ESTIMATE")
            ),
            None,
        )
        self.dvl_msg = next(
            (
                x
                for b in m.boards
                for x in b.sends
                if x in ("VISION_POSITION_DELTA", "VISION_SPEED_ESTIMATE")
            ),
            None,
        )

    # ------------------------------------------------------------------ geodesy
    def ned_to_latlon(self, north_m: float, east_m: float) -> tuple[int, int]:
        """Tank-frame north/east [m] -> (lat, lon) [degE7]."""
        lat = self.lat0 + north_m / EARTH_RADIUS_M
        lon = self.lon0 + east_m / (EARTH_RADIUS_M * math.cos(self.lat0))
        return int(round(math.degrees(lat) * 1e7)), int(round(math.degrees(lon) * 1e7))

    def latlon_to_ne(self, lat_e7: int, lon_e7: int) -> tuple[float, float]:
        """(lat, lon) [degE7] -> tank-frame north/east [m]."""
        lat = math.radians(lat_e7 * 1e-7)
        lon = math.radians(lon_e7 * 1e-7)
        return (
            (lat - self.lat0) * EARTH_RADIUS_M,
            (lon - self.lon0) * EARTH_RADIUS_M * math.cos(self.lat0),
        )

    # ------------------------------------------------------------------ boards: encode sensors
    def encode_measurement(self, meas: Measurement, board_s: float) -> list[Any]:
        """The message(s) carrying ``meas`` with its stamp at ``board_s`` on the board's clock.

        Camera frames are not encoded here (they travel on the video stream; see
        :meth:`encode_camera_captured`). A reading of a kind no board is configured to send
        gives an empty list.
        """
        mav = self._mav
        if isinstance(meas, AhrsMeasurement):
            r, p, y = (float(v) for v in meas.rpy_rad)
            wx, wy, wz = (float(v) for v in meas.rates_rad_s)
            self._last_rpy = np.array([r, p, y])
            if self.attitude_msg == "ATTITUDE_QUATERNION":
                q = rpy_to_quat(r, p, y)
                return [mav.attitude_quaternion_encode(ms(board_s), *q, wx, wy, wz)]
            return [mav.attitude_encode(ms(board_s), r, p, y, wx, wy, wz)]
        if isinstance(meas, DepthMeasurement):
            p_pa = self.p_atm_pa + self.rho * self.g * meas.depth_m
            return [mav.scaled_pressure2_encode(ms(board_s), p_pa / 100.0, 0.0, 1500)]
        if isinstance(meas, GpsMeasurement):
            lat, lon = self.ned_to_latlon(meas.north_m, meas.east_m)
            return [mav.gps_raw_int_encode(usec(board_s), 3, lat, lon, 0, 100, 100, 0, 0, 10)]
        if isinstance(meas, UsblMeasurement):
            n, e, d = (float(v) for v in meas.position_m)
            if self.usbl_msg == "GLOBAL_VISION_POSITION_ESTIMATE":
                cov = [math.nan] + [0.0] * 20  # NaN first: covariance unknown
                return [
                    mav.global_vision_position_estimate_encode(
                        usec(board_s), n, e, d, 0.0, 0.0, 0.0, cov
                    )
                ]
            if self.usbl_msg == "GPS_INPUT":
                lat, lon = self.ned_to_latlon(n, e)
                # ignore velocity and speed accuracy (a USBL gives position only)
                ignore = (
                    dialect.GPS_INPUT_IGNORE_FLAG_VEL_HORIZ
                    | dialect.GPS_INPUT_IGNORE_FLAG_VEL_VERT
                    | dialect.GPS_INPUT_IGNORE_FLAG_SPEED_ACCURACY
                )
                return [
                    mav.gps_input_encode(
                        usec(board_s),
                        0,
                        ignore,
                        0,
                        0,
                        3,
                        lat,
                        lon,
                        -d,
                        1.0,
                        1.0,
                        0.0,
                        0.0,
                        0.0,
                        0.0,
                        0.05,
                        0.05,
                        10,
                    )
                ]
            return []
        if isinstance(meas, DvlMeasurement):
            dt = 1.0 / self.cfg.sensors.dvl.rate_hz
            v = meas.velocity_m_s
            if self.dvl_msg == "VISION_SPEED_ESTIMATE":
                if not meas.valid or self._last_rpy is None:
                    return []  # no bottom lock: nothing to say in this message
                v_ned = rpy_to_matrix(*self._last_rpy) @ v
                return [mav.vision_speed_estimate_encode(usec(board_s), *(float(x) for x in v_ned))]
            if self.dvl_msg == "VISION_POSITION_DELTA":
                delta = [float(x) * dt for x in v] if meas.valid else [0.0, 0.0, 0.0]
                return [
                    mav.vision_position_delta_encode(
                        usec(board_s),
                        usec(dt),
                        [0.0, 0.0, 0.0],
                        delta,
                        100.0 if meas.valid else 0.0,
                    )
                ]
            return []
        return []

    def note_attitude(self, rpy_rad: FloatArray) -> None:
        """Tell the encoder the latest attitude (VISION_SPEED_ESTIMATE rotates body -> NED)."""
        self._last_rpy = np.asarray(rpy_rad, dtype=np.float64)

    def encode_camera_captured(self, board_s: float, index: int) -> Any:
        """CAMERA_IMAGE_CAPTURED announcing frame ``index`` exposed at ``board_s``."""
        return self._mav.camera_image_captured_encode(
            ms(board_s), 0, 0, 0, 0, 0, 0, [1.0, 0.0, 0.0, 0.0], int(index), 1, b""
        )

    # ------------------------------------------------------------------ companion: decode sensors
    def decode_sensor(self, msg: Any) -> Measurement | CameraAnnouncement | None:
        """The reading in ``msg`` stamped on the sending board's clock [s]; None for other
        message types.

        Raises
        ------
        RejectedReading
            Malformed or physically absurd content (NaN, pressure below vacuum, attitude out
            of range, an impossible speed, a fix far outside the configured area).
        """
        t = msg.get_type()
        pl = self.m.plausible
        try:
            if t == "ATTITUDE" or t == "ATTITUDE_QUATERNION":
                if t == "ATTITUDE":
                    rpy = np.array([msg.roll, msg.pitch, msg.yaw], dtype=np.float64)
                    if not np.all(np.isfinite(rpy)):
                        raise RejectedReading("attitude", f"non-finite angles {rpy.tolist()}")
                    lim = math.pi + 1e-3
                    if abs(rpy[0]) > lim or abs(rpy[2]) > lim or abs(rpy[1]) > math.pi / 2 + 1e-3:
                        raise RejectedReading("attitude", f"angles out of range {rpy.tolist()}")
                else:
                    rpy = quat_to_rpy(msg.q1, msg.q2, msg.q3, msg.q4)
                rates = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=np.float64)
                if not np.all(np.isfinite(rates)) or np.any(np.abs(rates) > pl.max_rate_rad_s):
                    raise RejectedReading("attitude", f"implausible rates {rates.tolist()}")
                self._last_rpy = rpy
                return AhrsMeasurement(msg.time_boot_ms * 1e-3, rpy, rates)
            if t == "SCALED_PRESSURE2":
                p_pa = float(msg.press_abs) * 100.0
                if not math.isfinite(p_pa) or p_pa <= 0.0:
                    raise RejectedReading("depth", f"absolute pressure {p_pa} Pa (vacuum is 0)")
                depth = (p_pa - self.p_atm_pa) / (self.rho * self.g)
                if not pl.min_depth_m <= depth <= pl.max_depth_m:
                    raise RejectedReading("depth", f"depth {depth:.3f} m out of range")
                return DepthMeasurement(msg.time_boot_ms * 1e-3, depth)
            if t == "GPS_RAW_INT":
                if msg.fix_type < 2:
                    return None  # no fix: nothing to measure
                n, e = self.latlon_to_ne(msg.lat, msg.lon)
                self._check_position("GPS", n, e, 0.0)
                return GpsMeasurement(msg.time_usec * 1e-6, n, e)
            if t == "GPS_INPUT":
                if msg.fix_type < 2:
                    return None
                n, e = self.latlon_to_ne(msg.lat, msg.lon)
                d = -float(msg.alt)
                self._check_position("USBL", n, e, d)
                return UsblMeasurement(msg.time_usec * 1e-6, np.array([n, e, d]))
            if t == "GLOBAL_VISION_POSITION_ESTIMATE":
                p = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
                self._check_position("USBL", *p)
                return UsblMeasurement(msg.usec * 1e-6, p)
            if t == "VISION_POSITION_DELTA":
                dt = msg.time_delta_usec * 1e-6
                if msg.confidence <= 0.0:
                    return DvlMeasurement(
                        msg.time_usec * 1e-6, np.zeros(3), valid=False, mount_m=self.dvl_mount
                    )
                if dt <= 0.0:
                    raise RejectedReading("DVL", f"time_delta_usec {msg.time_delta_usec}")
                v = np.asarray(msg.position_delta, dtype=np.float64) / dt
                self._check_speed(v)
                return DvlMeasurement(msg.time_usec * 1e-6, v, valid=True, mount_m=self.dvl_mount)
            if t == "VISION_SPEED_ESTIMATE":
                v_ned = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
                self._check_speed(v_ned)
                if self._last_rpy is None:
                    raise RejectedReading("DVL", "NED speed before any attitude")
                v = rpy_to_matrix(*self._last_rpy).T @ v_ned
                return DvlMeasurement(msg.usec * 1e-6, v, valid=True, mount_m=self.dvl_mount)
            if t == "CAMERA_IMAGE_CAPTURED":
                return CameraAnnouncement(msg.time_boot_ms * 1e-3, int(msg.image_index))
        except RejectedReading:
            raise
        except (ValueError, TypeError, OverflowError) as err:
            raise RejectedReading(t, str(err)) from None
        return None

    def _check_position(self, kind: str, n: float, e: float, d: float) -> None:
        lim = self.m.plausible.max_position_m
        if not all(math.isfinite(v) and abs(v) <= lim for v in (n, e, d)):
            raise RejectedReading(kind, f"fix ({n:.1f}, {e:.1f}, {d:.1f}) m out of range")

    def _check_speed(self, v: FloatArray) -> None:
        s = float(np.linalg.norm(v))
        if not math.isfinite(s) or s > self.m.plausible.max_speed_m_s:
            raise RejectedReading("DVL", f"speed {s:.2f} m/s is implausible")

    # ------------------------------------------------------------------ thrust: both directions
    def setpoint_to_pwm(self, s: float) -> int:
        """Normalised setpoint -> PWM [µs], always within [min_us, max_us]."""
        pw = self.m.pwm
        s = min(1.0, max(-1.0, float(s)))
        span = (pw.max_us - pw.neutral_us) if s >= 0.0 else (pw.neutral_us - pw.min_us)
        return int(min(pw.max_us, max(pw.min_us, round(pw.neutral_us + s * span))))

    def pwm_to_setpoint(self, pwm: int) -> float:
        """PWM [µs] -> normalised setpoint; raises ValueError outside [min_us, max_us]."""
        pw = self.m.pwm
        if not pw.min_us <= pwm <= pw.max_us:
            raise ValueError(f"PWM {pwm} µs outside [{pw.min_us}, {pw.max_us}]")
        if pwm >= pw.neutral_us:
            return (pwm - pw.neutral_us) / (pw.max_us - pw.neutral_us)
        return (pwm - pw.neutral_us) / (pw.neutral_us - pw.min_us)

    def encode_thrust(
        self, setpoints: FloatArray, target_system: int, target_component: int, board_s: float
    ) -> Any:
        """The configured actuator message for ``setpoints`` (thruster order, -1..1)."""
        s = np.asarray(setpoints, dtype=np.float64)
        if s.shape != (self.n_thrusters,) or not np.all(np.isfinite(s)):
            raise ValueError(f"need {self.n_thrusters} finite setpoints, got {s.tolist()}")
        signed = [(-v if ch.reversed else v) for v, ch in zip(s, self.m.channels, strict=True)]
        if self.m.actuator_message == "SET_ACTUATOR_CONTROL_TARGET":
            controls = [0.0] * 8
            for v, ch in zip(signed, self.m.channels, strict=True):
                controls[ch.channel - 1] = float(min(1.0, max(-1.0, v)))
            return self._mav.set_actuator_control_target_encode(
                usec(board_s), 0, target_system, target_component, controls
            )
        chans = [UINT16_MAX] * 18  # 65535: leave the channel as it is
        for v, ch in zip(signed, self.m.channels, strict=True):
            chans[ch.channel - 1] = self.setpoint_to_pwm(v)
        return self._mav.rc_channels_override_encode(target_system, target_component, *chans)

    def encode_release(self, target_system: int, target_component: int) -> Any:
        """RC_CHANNELS_OVERRIDE handing the thruster channels back (0 / 65534), or zero controls."""
        if self.m.actuator_message == "SET_ACTUATOR_CONTROL_TARGET":
            return self._mav.set_actuator_control_target_encode(
                0, 0, target_system, target_component, [0.0] * 8
            )
        chans = [UINT16_MAX] * 18
        for ch in self.m.channels:
            chans[ch.channel - 1] = RELEASE_LOW if ch.channel <= 8 else RELEASE_HIGH
        return self._mav.rc_channels_override_encode(target_system, target_component, *chans)

    def decode_thrust(self, msg: Any, previous: FloatArray) -> FloatArray:
        """Setpoints (thruster order) commanded by an actuator message.

        A channel left at 65535 keeps its ``previous`` setpoint; a released channel (0, or 65534
        on channels 9-18) goes to neutral.

        Raises
        ------
        ValueError
            A PWM outside the configured range or a control outside -1..1 / non-finite (the
            board rejects the whole message and counts it).
        """
        out = np.array(previous, dtype=np.float64, copy=True)
        t = msg.get_type()
        if t == "SET_ACTUATOR_CONTROL_TARGET":
            c = np.asarray(msg.controls, dtype=np.float64)
            for i, ch in enumerate(self.m.channels):
                v = float(c[ch.channel - 1])
                if not math.isfinite(v) or abs(v) > 1.0 + 1e-6:
                    raise ValueError(f"control {ch.channel} = {v} outside -1..1")
                out[i] = -v if ch.reversed else v
            return np.clip(out, -1.0, 1.0)
        if t == "RC_CHANNELS_OVERRIDE":
            for i, ch in enumerate(self.m.channels):
                raw = int(getattr(msg, f"chan{ch.channel}_raw"))
                if raw == UINT16_MAX or (ch.channel > 8 and raw == 0):
                    continue  # no change
                if raw == RELEASE_LOW or raw == RELEASE_HIGH:
                    out[i] = 0.0
                    continue
                v = self.pwm_to_setpoint(raw)
                out[i] = -v if ch.reversed else v
            return out
        raise ValueError(f"{t} is not an actuator message")


__all__ = [
    "CameraAnnouncement",
    "Codec",
    "RejectedReading",
    "custom_mode_to_phase",
    "phase_to_custom_mode",
    "ms",
    "quat_to_rpy",
    "rpy_to_quat",
    "usec",
]
