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


S2 = math.sqrt(0.5)
C15, S15 = math.cos(math.pi / 12), math.sin(math.pi / 12)
C30, S30 = math.cos(math.pi / 6), 0.5

# Physical attitudes written out by hand, independent of auv.frames. The MAVLink definitions (common.xml,
# ATTITUDE / ATTITUDE_QUATERNION): "the attitude in the aeronautical frame (right-handed, Z-down, X-front,
# Y-right)", Euler angles "ZYX, intrinsic", "quaternion order is w, x, y, z and a zero rotation would be
# expressed as (1 0 0 0)". Columns: name, q (w, x, y, z), (roll, pitch, yaw) rad, where the nose (body x) and
# the starboard side (body y) point in NED.
ATTITUDES = [
    ("level, nose north", (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1, 0, 0), (0, 1, 0)),
    ("yawed 90° right: nose east, starboard south", (S2, 0.0, 0.0, S2), (0.0, 0.0, math.pi / 2), (0, 1, 0), (-1, 0, 0)),
    ("nose 30° up", (C15, 0.0, S15, 0.0), (0.0, math.pi / 6, 0.0), (C30, 0, -S30), (0, 1, 0)),
    ("rolled 90° right: starboard down", (S2, S2, 0.0, 0.0), (math.pi / 2, 0.0, 0.0), (1, 0, 0), (0, 0, 1)),
    # yaw 90° then pitch 30° (intrinsic): q = (S2, 0, 0, S2) ⊗ (C15, 0, S15, 0), expanded by hand
    ("nose east and 30° up", (S2 * C15, -S2 * S15, S2 * S15, S2 * C15), (0.0, math.pi / 6, math.pi / 2),
     (0, C30, -S30), (-1, 0, 0)),
]


@pytest.mark.parametrize("name, q, euler, nose, starboard", ATTITUDES, ids=[a[0] for a in ATTITUDES])
def test_attitude_messages_decode_to_the_physical_attitude(name, q, euler, nose, starboard):
    """Hand-made ATTITUDE_QUATERNION and ATTITUDE messages: R's columns are where body x and y point in NED."""
    rates = (0.1, -0.2, 0.3)  # rad/s, body (the XML's unit for rollspeed, pitchspeed, yawspeed)
    assert mavlink2.MAVLink_attitude_message.fieldunits_by_name["roll"] == "rad"
    assert mavlink2.MAVLink_attitude_quaternion_message.fieldunits_by_name["rollspeed"] == "rad/s"
    msgs = _roundtrip([mavlink2.MAVLink_attitude_quaternion_message(4321, *q, *rates, [0, 0, 0, 0]),
                       mavlink2.MAVLink_attitude_message(4321, *euler, *rates)])
    for m in msgs:
        s = codec.decode_sensor(m)
        np.testing.assert_allclose(s.R[:, 0], nose, atol=1e-6, err_msg=m.get_type())
        np.testing.assert_allclose(s.R[:, 1], starboard, atol=1e-6, err_msg=m.get_type())
        np.testing.assert_allclose(s.rate_body_radps, rates, atol=1e-7)
        assert s.time_s == pytest.approx(4.321, abs=1e-12)  # time_boot_ms, "ms"


@pytest.mark.parametrize("name, q, euler, nose, starboard", ATTITUDES, ids=[a[0] for a in ATTITUDES])
def test_attitude_encodes_to_the_published_conventions(name, q, euler, nose, starboard):
    """The plant's side: an attitude given by where the nose and starboard point goes out as the Euler angles and
    the quaternion written above (a quaternion and its negative are the same attitude)."""
    R = np.column_stack([nose, starboard, np.cross(nose, starboard)]).astype(float)
    f = SensorFrame(1.0, np.zeros(3), R, np.zeros(3), np.zeros(3), 0.0)
    m = _by_type(_roundtrip(codec.sensor_messages(f, ["ATTITUDE", "ATTITUDE_QUATERNION"])))
    a = m["ATTITUDE"]
    np.testing.assert_allclose([a.roll, a.pitch, a.yaw], euler, atol=1e-6)
    qq = m["ATTITUDE_QUATERNION"]
    wire = np.array([qq.q1, qq.q2, qq.q3, qq.q4])
    assert min(np.abs(wire - q).max(), np.abs(wire + q).max()) < 1e-6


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


def test_raw_imu_accelerometer_reads_minus_one_g_down_when_level():
    """At rest and level an accelerometer measures the specific force, 1 g up: zacc = −1000 mG in FRD."""
    assert mavlink2.MAVLink_raw_imu_message.fieldunits_by_name["zacc"] == "mG"
    f = SensorFrame(0.5, np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), 0.0)
    m = _by_type(_roundtrip(codec.sensor_messages(f, ["RAW_IMU"])))["RAW_IMU"]
    assert (m.xacc, m.yacc, m.zacc) == (0, 0, -1000) and m.time_usec == 500_000
    # nose 30° up: the specific force (1 g up, NED (0, 0, −1)) seen in the body is (sin 30°, 0, −cos 30°) g
    f = SensorFrame(0.5, np.zeros(3), np.column_stack([(C30, 0, -S30), (0, 1, 0), (S30, 0, C30)]), np.zeros(3),
                    np.zeros(3), 0.0)
    m = _by_type(_roundtrip(codec.sensor_messages(f, ["RAW_IMU"])))["RAW_IMU"]
    assert (m.xacc, m.yacc, m.zacc) == (500, 0, -866)


@pytest.mark.parametrize("cls", [mavlink2.MAVLink_scaled_imu_message, mavlink2.MAVLink_scaled_imu2_message,
                                 mavlink2.MAVLink_scaled_imu3_message])
def test_scaled_imu_gyro_decodes_from_mrad_per_s(cls):
    """SCALED_IMU, SCALED_IMU2, SCALED_IMU3 (common.xml): time_boot_ms in ms, x/y/zgyro int16 in mrad/s."""
    units = cls.fieldunits_by_name
    assert (units["time_boot_ms"], units["xgyro"], units["ygyro"], units["zgyro"]) == ("ms", "mrad/s", "mrad/s",
                                                                                         "mrad/s")
    (m,) = _roundtrip([cls(98_765, 0, 0, -1000, 1500, -250, 7, 0, 0, 0)])
    s = codec.decode_sensor(m)
    assert s.source == m.get_type()
    np.testing.assert_allclose(s.rate_body_radps, [1.5, -0.25, 0.007], rtol=0, atol=1e-15)
    assert s.time_s == pytest.approx(98.765, abs=1e-12)
    (m,) = _roundtrip([cls(0, 0, 0, 0, 32767, -32768, 0, 0, 0, 0)])  # the int16 extremes: ±32.8 rad/s
    np.testing.assert_allclose(codec.decode_sensor(m).rate_body_radps, [32.767, -32.768, 0.0], atol=1e-12)


def test_raw_and_highres_imu_decode_from_their_units():
    """RAW_IMU: time_usec µs, gyro mrad/s; HIGHRES_IMU: time_usec µs, gyro rad/s (float32)."""
    assert mavlink2.MAVLink_raw_imu_message.fieldunits_by_name["xgyro"] == "mrad/s"
    assert mavlink2.MAVLink_highres_imu_message.fieldunits_by_name["xgyro"] == "rad/s"
    (m,) = _roundtrip([mavlink2.MAVLink_raw_imu_message(2_500_000, 0, 0, -1000, -40, 80, 1200, 0, 0, 0)])
    s = codec.decode_sensor(m)
    np.testing.assert_allclose(s.rate_body_radps, [-0.04, 0.08, 1.2], atol=1e-15)
    assert s.time_s == 2.5
    gyro = (mavlink2.HIGHRES_IMU_UPDATED_XGYRO | mavlink2.HIGHRES_IMU_UPDATED_YGYRO
            | mavlink2.HIGHRES_IMU_UPDATED_ZGYRO)
    (m,) = _roundtrip([mavlink2.MAVLink_highres_imu_message(7_000_001, 0, 0, -9.8, 0.25, -0.5, 2.0, 0, 0, 0, 0, 0,
                                                            0, 0, gyro, 0)])
    s = codec.decode_sensor(m)
    np.testing.assert_allclose(s.rate_body_radps, [0.25, -0.5, 2.0], atol=0)  # exact in float32
    assert s.time_s == pytest.approx(7.000001, abs=1e-12)


def test_local_position_decodes_ned_metres_and_metres_per_second():
    """LOCAL_POSITION_NED (common.xml): x, y, z in m and vx, vy, vz in m/s, NED, as sent."""
    units = mavlink2.MAVLink_local_position_ned_message.fieldunits_by_name
    assert [units[k] for k in ("x", "y", "z", "vx", "vy", "vz")] == ["m"] * 3 + ["m/s"] * 3
    (m,) = _roundtrip([mavlink2.MAVLink_local_position_ned_message(60_000, 12.5, -3.25, 4.0, 0.5, -0.25, 0.125)])
    s = codec.decode_sensor(m)
    np.testing.assert_array_equal(s.pos_ned_m, [12.5, -3.25, 4.0])
    np.testing.assert_array_equal(s.vel_ned_mps, [0.5, -0.25, 0.125])
    assert s.time_s == 60.0


def test_pressure_increases_with_depth():
    """SCALED_PRESSURE press_abs is in hPa (common.xml). At the surface: the standard atmosphere, 1013.25 hPa.
    10 m of sea water (1025 kg/m³, standard gravity 9.80665 m/s²) add 1025 · 9.80665 · 10 Pa = 1005.18 hPa,
    i.e. about one bar (fresh water would give 980.7 hPa)."""
    assert mavlink2.MAVLink_scaled_pressure_message.fieldunits_by_name["press_abs"] == "hPa"
    assert codec.depth_to_pressure_hPa(0.0) == pytest.approx(1013.25, abs=1e-9)
    assert codec.depth_to_pressure_hPa(10.0) == pytest.approx(2018.43, abs=0.01)
    (m,) = _roundtrip([mavlink2.MAVLink_scaled_pressure_message(1_000, 2018.43, 0.0, 1500, 0)])  # hand-made
    assert codec.decode_sensor(m).depth_m == pytest.approx(10.0, abs=1e-4)
    (m,) = _roundtrip([mavlink2.MAVLink_scaled_pressure_message(1_000, 1013.25, 0.0, 1500, 0)])
    assert codec.decode_sensor(m).depth_m == pytest.approx(0.0, abs=1e-4)
    m = _by_type(_roundtrip(codec.sensor_messages(_frame(depth=7.0), ALL)))["SCALED_PRESSURE"]
    assert m.press_abs == pytest.approx(1013.25 + 0.7 * 1005.18, abs=0.01)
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
    """fields_updated (HIGHRES_IMU_UPDATED_FLAGS, common.xml): accelerometer bits only, so no gyro sample."""
    acc = mavlink2.HIGHRES_IMU_UPDATED_XACC | mavlink2.HIGHRES_IMU_UPDATED_YACC | mavlink2.HIGHRES_IMU_UPDATED_ZACC
    assert acc == 0b000111
    msg = mavlink2.MAVLink_highres_imu_message(1, 0, 0, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, acc, 0)
    assert codec.decode_sensor(_roundtrip([msg])[0]) is None
    msg = mavlink2.MAVLink_highres_imu_message(1, 0, 0, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0,
                                               acc | mavlink2.HIGHRES_IMU_UPDATED_XGYRO, 0)  # one gyro bit of three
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


def test_actuator_sanitising_is_the_numpy_formulation():
    """The sanitising of HIL_ACTUATOR_CONTROLS (both directions) is done on Python floats for speed; the oracle is the
    numpy formulation it replaced: non-finite → 0, clipped to [-1, 1], the count of either, to the bit (−0.0 kept)."""
    import math

    from auv.wire.mavlink import _sanitise, _sanitised_list

    def numpy_form(values):
        a = np.array(values, dtype=float)
        bad = ~np.isfinite(a)
        a[bad] = 0.0
        return np.clip(a, -1.0, 1.0), int(bad.sum() + np.count_nonzero(np.abs(a) > 1.0))

    rng = np.random.default_rng(3)
    edge = [0.0, -0.0, 1.0, -1.0, 1.0000000000000002, -1.0000000000000002, math.inf, -math.inf, math.nan, 5e-324]
    for _ in range(500):
        v = list(rng.choice(edge, 16)) if rng.random() < 0.5 else list(rng.normal(0.0, 1.5, 16))
        (a, n), (b, m) = _sanitise(v), numpy_form(v)
        assert n == m
        assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
        assert np.array_equal(np.array(_sanitised_list(v)).view(np.uint64), b.view(np.uint64))
