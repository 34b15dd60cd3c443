"""MAVLink codec: units, frames and signs at the wire boundary; rejection of bad values."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv.wire import mavlink as codec
from auv.wire.mavlink import SampleRejected, SensorFrame, mavlink2
from auv.frames import rot_zyx

ALL = codec.SENSOR_MESSAGES


def _frame(roll=0.1, pitch=-0.2, yaw=2.5, t=12.34, depth=7.0):
    R = rot_zyx(roll, pitch, yaw)
    return SensorFrame(t, np.array([30.0, -4.0, 2.5]), R, np.array([0.3, -0.05, 0.02]),
                       np.array([0.01, -0.02, 0.03]), depth)


def _roundtrip(msgs):
    """Pack with a vehicle's ids and parse back, as the wire would."""
    mav = codec.new_codec(1, 1)
    p = codec.Parser()
    return [p.feed(codec.pack(mav, m))[0] for m in msgs]


def _by_type(msgs):
    return {m.get_type(): m for m in msgs}


def test_frame_order_marker_last_and_same_time():
    msgs = _roundtrip(codec.sensor_messages(_frame(), ALL))
    assert [m.get_type() for m in msgs][-1] == codec.FRAME_MARKER
    m = _by_type(msgs)
    assert m["HIGHRES_IMU"].time_usec == 12_340_000
    assert m["ATTITUDE"].time_boot_ms == m["LOCAL_POSITION_NED"].time_boot_ms == 12_340


def test_attitude_roundtrip_quaternion_and_euler():
    f = _frame()
    m = _by_type(_roundtrip(codec.sensor_messages(f, ALL)))
    for kind in ("ATTITUDE_QUATERNION", "ATTITUDE"):
        s = codec.decode_sensor(m[kind])
        assert np.allclose(s.R, f.R, atol=1e-6), kind  # float32 on the wire
        assert np.allclose(s.rate_body_radps, f.rate_body_radps, atol=1e-7)
        assert abs(s.time_s - 12.34) < 1e-9


def test_velocity_goes_out_in_ned_and_comes_back_in_body():
    # Yawed 90° (nose east), moving forward at 1 m/s: NED velocity is east (+y).
    f = SensorFrame(0.0, np.zeros(3), rot_zyx(0.0, 0.0, math.pi / 2), np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.0)
    m = _by_type(_roundtrip(codec.sensor_messages(f, ALL)))
    lp = m["LOCAL_POSITION_NED"]
    assert abs(lp.vx) < 1e-6 and abs(lp.vy - 1.0) < 1e-6
    pos = codec.decode_sensor(lp)
    att = codec.decode_sensor(m["ATTITUDE_QUATERNION"])
    assert np.allclose(codec.body_velocity(att.R, pos.vel_ned_mps), [1.0, 0.0, 0.0], atol=1e-6)


def test_raw_imu_gyro_is_mrad_per_s():
    f = _frame()
    m = _by_type(_roundtrip(codec.sensor_messages(f, ["RAW_IMU"])))["RAW_IMU"]
    assert (m.xgyro, m.ygyro, m.zgyro) == (10, -20, 30)  # 0.01 rad/s = 10 mrad/s
    assert np.allclose(codec.decode_sensor(m).rate_body_radps, f.rate_body_radps)


def test_pressure_increases_with_depth():
    # Deeper (positive depth, NED z down) means more pressure: ρ g = 100.5 hPa per metre of sea water.
    assert codec.depth_to_pressure_hPa(0.0) == pytest.approx(1013.25)
    assert codec.depth_to_pressure_hPa(10.0) == pytest.approx(1013.25 + 1025 * 9.80665 * 10 / 100)
    m = _by_type(_roundtrip(codec.sensor_messages(_frame(depth=7.0), ALL)))["SCALED_PRESSURE"]
    assert codec.decode_sensor(m).depth_m == pytest.approx(7.0, abs=1e-3)


@settings(max_examples=50, deadline=None)
@given(st.floats(-math.pi + 1e-3, math.pi - 1e-3), st.floats(-1.5, 1.5), st.floats(-math.pi + 1e-3, math.pi - 1e-3))
def test_any_attitude_survives_the_wire(roll, pitch, yaw):
    f = _frame(roll, pitch, yaw)
    m = _by_type(_roundtrip(codec.sensor_messages(f, ["ATTITUDE_QUATERNION"])))
    assert np.allclose(codec.decode_sensor(m["ATTITUDE_QUATERNION"]).R, f.R, atol=2e-6)


def test_encoding_refuses_nonfinite_sensor_values():
    f = _frame()
    bad = SensorFrame(f.time_s, np.array([np.nan, 0, 0]), f.R, f.vel_body_mps, f.rate_body_radps, 0.0)
    with pytest.raises(codec.CodecError):
        codec.sensor_messages(bad, ["LOCAL_POSITION_NED"])
    with pytest.raises(codec.CodecError):
        codec.sensor_messages(SensorFrame(-1.0, f.pos_ned_m, f.R, f.vel_body_mps, f.rate_body_radps, 0.0), ALL)


@pytest.mark.parametrize("msg, reason", [
    (mavlink2.MAVLink_local_position_ned_message(1, float("nan"), 0, 0, 0, 0, 0), "nonfinite"),
    (mavlink2.MAVLink_local_position_ned_message(1, 2e5, 0, 0, 0, 0, 0), "out_of_range"),
    (mavlink2.MAVLink_local_position_ned_message(1, 0, 0, 0, 0, float("inf"), 0), "nonfinite"),
    (mavlink2.MAVLink_attitude_quaternion_message(1, 0.5, 0, 0, 0, 0, 0, 0, [0, 0, 0, 0]), "out_of_range"),
    (mavlink2.MAVLink_attitude_message(1, 4.0, 0, 0, 0, 0, 0), "out_of_range"),
    (mavlink2.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 99.0), "out_of_range"),
    (mavlink2.MAVLink_highres_imu_message(1, 0, 0, 0, float("nan"), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0b111000, 0),
     "nonfinite"),
    (mavlink2.MAVLink_scaled_pressure_message(1, float("nan"), 0, 0, 0), "nonfinite"),
])
def test_decoding_rejects_bad_values(msg, reason):
    (m,) = _roundtrip([msg])
    with pytest.raises(SampleRejected) as e:
        codec.decode_sensor(m)
    assert e.value.reason == reason


def test_highres_without_gyro_bits_is_not_a_rate_sample():
    msg = mavlink2.MAVLink_highres_imu_message(1, 0, 0, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0b000111, 0)
    assert codec.decode_sensor(_roundtrip([msg])[0]) is None


def test_actuator_controls_channels_flags_and_sanitising():
    u = [0.5, -0.25, 2.0, float("nan"), -float("inf"), 0.1]
    controls = codec.controls_by_channel(u, [1, 2, 3, 4, 5, 9])
    msg = codec.encode_actuator_controls(1.5, controls, armed=True, lockstep=True)
    (echo,) = _roundtrip([msg])
    assert echo.mode & 128 and echo.flags & 1  # MAV_MODE_FLAG_SAFETY_ARMED, HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    assert all(math.isfinite(c) and -1 <= c <= 1 for c in echo.controls)  # NaN never reaches the wire
    cmd = codec.decode_actuator_controls(echo)
    assert cmd.time_us == 1_500_000 and cmd.armed and cmd.lockstep
    back = codec.normalised_by_channel(cmd.controls, [1, 2, 3, 4, 5, 9])
    assert np.allclose(back, [0.5, -0.25, 1.0, 0.0, 0.0, 0.1], atol=1e-7)
    neutral = codec.decode_actuator_controls(_roundtrip([codec.encode_actuator_controls(0, [0] * 16, False, False)])[0])
    assert not neutral.armed and not neutral.lockstep and not neutral.controls.any()
    with pytest.raises(codec.CodecError):
        codec.controls_by_channel([0.1], [17])


def test_parser_counts_garbage_truncated_and_bad_crc():
    good = codec.pack(codec.new_codec(1, 1), mavlink2.MAVLink_heartbeat_message(12, 0, 0, 0, 3, 3))
    p = codec.Parser()
    assert p.feed(b"\x00\x01garbage\xff" * 3) == []
    assert p.stats.bad_frames >= 1
    assert p.feed(good[:-4]) == [] and p.stats.truncated == 1
    crc = bytearray(good)
    crc[-1] ^= 0xFF
    assert p.feed(bytes(crc)) == []
    bad = p.stats.bad_frames
    assert bad >= 2
    # A truncated datagram does not swallow the next one (UDP: one datagram = whole frames).
    assert len(p.feed(good[:10])) == 0 and [m.get_type() for m in p.feed(good)] == ["HEARTBEAT"]
    assert [m.get_type() for m in p.feed(good + good)] == ["HEARTBEAT", "HEARTBEAT"]


def test_commands_encode_their_parameters():
    m = _roundtrip([codec.set_message_interval(1, 1, 31, 10000.0)])[0]
    assert m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL and m.param1 == 31 and m.param2 == 10000
    a = _roundtrip([codec.arm_disarm(1, 1, True)])[0]
    assert a.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM and a.param1 == 1
    s = _roundtrip([codec.statustext(mavlink2.MAV_SEVERITY_CRITICAL, "FAILSAFE: stale position ü" * 5)])[0]
    assert len(s.text) <= 50
    hb = _roundtrip([codec.vehicle_heartbeat(True)])[0]
    assert hb.type == mavlink2.MAV_TYPE_SUBMARINE and hb.autopilot == mavlink2.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
