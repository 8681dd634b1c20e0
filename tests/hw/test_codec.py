"""The one table of MAVLink conventions: every reading and command survives the wire.

Each message is packed into real MAVLink 2 bytes by pymavlink and parsed back, as it would be
between the boards and the companion. Tolerances are those of the wire formats: float32
fields (relative 1e-7), degE7 latitude / longitude (1.1 cm), PWM in whole microseconds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hw_interfaces.codec import (
    CameraAnnouncement,
    Codec,
    RejectedReading,
    custom_mode_to_phase,
    phase_to_custom_mode,
    quat_to_rpy,
    rpy_to_quat,
)
from hw_interfaces.mavlink import dialect
from iauv_toolbox.config import load_config
from iauv_toolbox.interfaces.measurements import (
    AhrsMeasurement,
    DepthMeasurement,
    DvlMeasurement,
    GpsMeasurement,
    UsblMeasurement,
)
from iauv_toolbox.mission.outcomes import Phase

TX = dialect.MAVLink(None, srcSystem=1, srcComponent=1)


def wire(msg: object) -> object:
    """Pack ``msg`` into MAVLink 2 bytes and parse it back, as a peer would."""
    rx = dialect.MAVLink(None)
    rx.robust_parsing = True
    out = rx.parse_char(bytearray(msg.pack(TX)))  # type: ignore[attr-defined]
    assert out is not None and out.get_type() == msg.get_type()  # type: ignore[attr-defined]
    return out


def codec(**mavlink: object) -> Codec:
    return Codec(load_config(overrides={"mavlink": mavlink} if mavlink else None))


def roundtrip(c: Codec, m: object, offset_s: float = 100.0) -> object:
    msgs = c.encode_measurement(m, m.stamp_s + offset_s)  # type: ignore[attr-defined]
    assert len(msgs) == 1
    return c.decode_sensor(wire(msgs[0]))


def test_attitude_and_rates_survive_as_attitude_and_as_quaternion() -> None:
    rng = np.random.default_rng(1)
    for msg_type in ("ATTITUDE", "ATTITUDE_QUATERNION"):
        boards = [
            {
                "name": "thr",
                "component_id": 1,
                "thrusters": True,
                "sends": [msg_type, "SCALED_PRESSURE2"],
            }
        ]
        c = codec(boards=boards)
        for _ in range(200):
            rpy = rng.uniform([-0.5, -1.2, -math.pi], [0.5, 1.2, math.pi])
            rates = rng.uniform(-1, 1, 3)
            back = roundtrip(c, AhrsMeasurement(12.345, rpy, rates))
            assert isinstance(back, AhrsMeasurement)
            assert back.stamp_s == pytest.approx(112.345, abs=5e-4)  # time_boot_ms
            d = (back.rpy_rad - rpy + math.pi) % (2 * math.pi) - math.pi
            assert np.max(np.abs(d)) < 2e-6, msg_type  # float32 angles / quaternion
            assert np.allclose(back.rates_rad_s, rates, atol=1e-6)


def test_depth_from_pressure_uses_the_configured_water() -> None:
    for rho in (997.0, 1025.0):
        c = codec(water_density_kg_m3=rho)
        for d in (0.0, 0.37, 2.5, 4.99, 300.0):
            back = roundtrip(c, DepthMeasurement(1.0, d))
            assert isinstance(back, DepthMeasurement)
            # float32 hPa: 1e-7 relative of ~1000-30000 hPa is under 3 mm of water at 300 m
            assert back.depth_m == pytest.approx(d, abs=3e-3 if d > 10 else 2e-4)


def test_positions_survive_lat_lon_and_local_frames() -> None:
    for usbl in ("GPS_INPUT", "GLOBAL_VISION_POSITION_ESTIMATE"):
        boards = [
            {
                "name": "thr",
                "component_id": 1,
                "thrusters": True,
                "sends": ["ATTITUDE", "SCALED_PRESSURE2"],
            },
            {"name": "nav", "component_id": 2, "sends": [usbl, "GPS_RAW_INT"]},
        ]
        c = codec(boards=boards)
        for n, e, d in ((0.0, 0.0, 0.0), (8.1, 3.2, 2.5), (15.9, 7.9, 4.9), (-120.0, 350.0, 40.0)):
            u = roundtrip(c, UsblMeasurement(7.5, np.array([n, e, d])))
            assert isinstance(u, UsblMeasurement)
            assert u.stamp_s == pytest.approx(107.5, abs=1e-6)
            assert np.allclose(u.position_m, [n, e, d], atol=0.012)  # degE7 is 1.1 cm
            g = roundtrip(c, GpsMeasurement(3.0, n, e))
            assert isinstance(g, GpsMeasurement)
            assert g.north_m == pytest.approx(n, abs=0.012)
            assert g.east_m == pytest.approx(e, abs=0.012)


def test_dvl_velocity_and_lost_bottom_lock_survive_both_messages() -> None:
    mount = load_config().vehicle.dvl_position_m
    for dvl in ("VISION_POSITION_DELTA", "VISION_SPEED_ESTIMATE"):
        boards = [
            {
                "name": "thr",
                "component_id": 1,
                "thrusters": True,
                "sends": ["ATTITUDE", "SCALED_PRESSURE2"],
            },
            {"name": "nav", "component_id": 2, "sends": [dvl]},
        ]
        c = codec(boards=boards)
        att = AhrsMeasurement(4.9, [0.02, -0.03, 1.1], [0.0, 0.0, 0.0])
        assert isinstance(roundtrip(c, att), AhrsMeasurement)  # the NED message needs attitude
        v = np.array([0.31, -0.12, 0.05])
        back = roundtrip(c, DvlMeasurement(5.0, v, True, np.asarray(mount)))
        assert isinstance(back, DvlMeasurement) and back.valid
        assert np.allclose(back.velocity_m_s, v, atol=1e-5)
        assert np.allclose(back.mount_m, mount)
        lost = c.encode_measurement(DvlMeasurement(5.2, np.zeros(3), False), 105.2)
        if dvl == "VISION_POSITION_DELTA":
            b = c.decode_sensor(wire(lost[0]))
            assert isinstance(b, DvlMeasurement) and not b.valid  # confidence 0
        else:
            assert lost == []  # a NED speed message has no way to say "no lock"


@pytest.mark.parametrize(
    ("field", "value", "kind"),
    [
        ("press_abs", -5.0, "depth"),  # below vacuum
        ("press_abs", float("nan"), "depth"),
        ("press_abs", 1e6, "depth"),  # 10 km of water
        ("press_abs", 500.0, "depth"),  # 5 m above the surface
    ],
)
def test_absurd_pressure_is_rejected(field: str, value: float, kind: str) -> None:
    c = codec()
    msg = c.encode_measurement(DepthMeasurement(1.0, 2.0), 1.0)[0]
    setattr(msg, field, value)
    with pytest.raises(RejectedReading) as err:
        c.decode_sensor(wire(msg))
    assert err.value.kind == kind


def test_absurd_attitude_and_speed_are_rejected() -> None:
    c = codec()
    att = c.encode_measurement(AhrsMeasurement(1.0, [0, 0, 0], [0, 0, 0]), 1.0)[0]
    for f, v in (("roll", 7.0), ("pitch", 2.0), ("yaw", float("nan")), ("yawspeed", 50.0)):
        bad = c.encode_measurement(AhrsMeasurement(1.0, [0, 0, 0], [0, 0, 0]), 1.0)[0]
        setattr(bad, f, v)
        with pytest.raises(RejectedReading):
            c.decode_sensor(wire(bad))
    assert isinstance(c.decode_sensor(wire(att)), AhrsMeasurement)
    fast = c.encode_measurement(DvlMeasurement(1.0, [50.0, 0.0, 0.0], True), 1.0)[0]
    with pytest.raises(RejectedReading, match="speed"):
        c.decode_sensor(wire(fast))


def test_pwm_never_leaves_the_configured_range_and_round_trips() -> None:
    c = codec()
    for s in np.linspace(-1.5, 1.5, 301):
        pwm = c.setpoint_to_pwm(float(s))
        assert 1100 <= pwm <= 1900
        assert c.pwm_to_setpoint(pwm) == pytest.approx(float(np.clip(s, -1, 1)), abs=1.3e-3)
    with pytest.raises(ValueError, match="PWM 1950"):
        c.pwm_to_setpoint(1950)


def test_thrust_commands_round_trip_with_channel_map_reversal_and_no_change() -> None:
    chans = [
        {"channel": 3},
        {"channel": 1, "reversed": True},
        {"channel": 9},
        {"channel": 2},
        {"channel": 5},
    ]
    sp = np.array([0.5, -0.25, 0.8, 0.0, -1.0])
    for msg_type in ("RC_CHANNELS_OVERRIDE", "SET_ACTUATOR_CONTROL_TARGET"):
        over = {"channels": chans, "actuator_message": msg_type}
        if msg_type == "SET_ACTUATOR_CONTROL_TARGET":
            over["channels"] = [
                {"channel": 3},
                {"channel": 1, "reversed": True},
                {"channel": 8},
                {"channel": 2},
                {"channel": 5},
            ]
        c = codec(**over)
        msg = wire(c.encode_thrust(sp, 1, 1, 2.0))
        back = c.decode_thrust(msg, np.zeros(5))
        assert np.allclose(back, sp, atol=2.5e-3), msg_type  # 1 µs of 400
        if msg_type == "RC_CHANNELS_OVERRIDE":
            assert msg.chan1_raw == 1600  # -0.25 reversed on the wire  # type: ignore[attr-defined]
            assert msg.chan4_raw == 65535  # not ours: no change  # type: ignore[attr-defined]
            rel = c.decode_thrust(wire(c.encode_release(1, 1)), back)
            assert np.all(rel == 0.0)  # released channels go neutral
            bad = c.encode_thrust(sp, 1, 1, 2.0)
            bad.chan3_raw = 2500  # type: ignore[attr-defined]
            with pytest.raises(ValueError, match="outside"):
                c.decode_thrust(wire(bad), back)


def test_camera_announcement_and_phase_codes() -> None:
    c = codec()
    a = c.decode_sensor(wire(c.encode_camera_captured(3.25, 17)))
    assert a == CameraAnnouncement(3.25, 17)
    for p in Phase:
        assert custom_mode_to_phase(phase_to_custom_mode(p.value)) == p.value
    assert custom_mode_to_phase(999) is None


def test_quaternion_helpers_are_inverse() -> None:
    rng = np.random.default_rng(2)
    for _ in range(500):
        rpy = rng.uniform([-math.pi, -1.5, -math.pi], [math.pi, 1.5, math.pi])
        back = quat_to_rpy(*rpy_to_quat(*rpy))
        d = (back - rpy + math.pi) % (2 * math.pi) - math.pi
        assert np.max(np.abs(d)) < 1e-9
