"""Stream health (``autopilot.logs.streams``), the judgement ``autopilot check`` and the log audit share.

Every sequence here is made by hand (real pymavlink packets, decoded), and every expected rate, interval, gap
and count is worked out by hand in the comments; times are multiples of 1/8 s so that they are exact in binary.
"""
import math

from auv.wire.mavlink import mavlink2, new_codec, pack
from autopilot.logs.audit import audit_inputs
from autopilot.logs.streams import StreamMonitor, sensor_all_zero, sequence_lost, silences
from autopilot.logs.tlog import decode_record
from autopilot.loop.settings import GROUPS, REQUIRED
from autopilot.preflight.listen import Listener


class Sender:
    """One MAVLink sender: packs with its own sequence numbers (``skip`` loses some on purpose)."""

    def __init__(self, system: int = 1, component: int = 1, seq: int = 0):
        self.mav = new_codec(system, component)
        self.mav.seq = seq

    def skip(self, n: int) -> None:
        self.mav.seq = (self.mav.seq + n) % 256

    def packet(self, msg) -> bytes:
        return pack(self.mav, msg)

    def msg(self, msg):
        return decode_record(self.packet(msg))


def attitude(t_s: float, roll: float = 0.1):
    return mavlink2.MAVLink_attitude_message(round(t_s * 1000), roll, 0.2, 0.3, 0.01, 0.02, 0.03)


def imu2(t_s: float, gyro=(0, 0, 0), acc=(0, 0, 0)):
    return mavlink2.MAVLink_scaled_imu2_message(round(t_s * 1000), *acc, *gyro, 0, 0, 0)


def position(t_s: float):
    return mavlink2.MAVLink_local_position_ned_message(round(t_s * 1000), 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)


def param_value():
    return mavlink2.MAVLink_param_value_message(b"SYSID_MYGCS", 255.0, mavlink2.MAV_PARAM_TYPE_INT32, 1, 0)


# ----------------------------------------------------------------- rates in a window (check)


def test_window_rates_count_what_arrived_in_the_window():
    v = Sender()
    mon = StreamMonitor()
    for k in range(17):  # ATTITUDE at 0, 1/8, ..., 2 s: 17 messages
        mon.take(k / 8, v.msg(attitude(k / 8)))
    for t in (0.0, 1.0, 2.0):
        mon.take(t, v.msg(mavlink2.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3)))
    mon.take(0.5, v.msg(param_value()))
    # [0, 2] s, both ends in: 17 / 2 = 8.5 Hz, 3 / 2 = 1.5 Hz, the reply 1 / 2 = 0.5 Hz
    assert mon.rates(0.0, 2.0) == {"ATTITUDE": 8.5, "HEARTBEAT": 1.5, "PARAM_VALUE": 0.5}
    assert mon.rates(0.0, 2.0, exclude=("PARAM_VALUE",)) == {"ATTITUDE": 8.5, "HEARTBEAT": 1.5}
    # [0.25, 0.75] s: ATTITUDE at 2/8 .. 6/8 = 5 messages in 0.5 s = 10 Hz; no HEARTBEAT: left out, not 0
    assert mon.rates(0.25, 0.75) == {"ATTITUDE": 10.0, "PARAM_VALUE": 2.0}
    assert mon.rates(3.0, 4.0) == {}


def test_checks_listener_judges_the_vehicles_system_through_the_monitor():
    """check counts every component of the vehicle's system, not other systems (heard as "others") nor replies."""
    L = Listener(1, 1)
    v, v2, gcs = Sender(1, 1), Sender(1, 2), Sender(255, 190)
    for k in range(17):  # 0 .. 2 s
        t = k / 8
        L.take(v.msg(attitude(t)), t)
        if k % 2 == 0:  # every 1/4 s: 9 messages
            L.take(v2.msg(position(t)), t)
    L.take(gcs.msg(mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS, 8, 0, 0, 4, 3)), 1.0)
    L.take(v.msg(param_value()), 1.0)
    assert L.rates(0.0, 2.0) == {"ATTITUDE": 17 / 2, "LOCAL_POSITION_NED": 9 / 2}
    assert L.others == {255: "ground station"} and L.params["SYSID_MYGCS"] == (255.0, mavlink2.MAV_PARAM_TYPE_INT32)


# ----------------------------------------------------------------- intervals (audit)


def test_interval_stats_median_longest_gap_and_span():
    v = Sender()
    mon = StreamMonitor()
    times = [10.0, 10.5, 11.0, 11.5, 14.5, 15.0]  # intervals 0.5, 0.5, 0.5, 3.0, 0.5
    for t in times:
        mon.take(t, v.msg(position(t)))
    s = mon.stats("LOCAL_POSITION_NED", t0_s=10.0)
    assert (s.count, s.first_s, s.last_s) == (6, 0.0, 5.0)
    assert (s.median_dt_s, s.max_gap_s, s.rate_hz) == (0.5, 3.0, 2.0)  # median 0.5 s: 2 Hz, gap not counted
    assert s.all_zero is False  # x, y, z = 1, 2, 3
    one = StreamMonitor()
    one.take(3.0, v.msg(position(3.0)))
    s = one.stats("LOCAL_POSITION_NED")
    assert s.count == 1 and s.first_s == s.last_s == 3.0
    assert math.isnan(s.median_dt_s) and math.isnan(s.max_gap_s) and math.isnan(s.rate_hz)
    assert s.as_dict()["rate_hz"] is None and s.as_dict()["max_gap_s"] is None
    assert one.stats("ATTITUDE").count == 0  # never seen


# ----------------------------------------------------------------- stuck at zero


def test_a_sensor_is_dead_when_every_reading_of_its_fields_is_zero():
    v = Sender()
    assert sensor_all_zero(v.msg(imu2(0.0)))
    assert sensor_all_zero(v.msg(imu2(0.0, acc=(10, -3, 981))))  # the gyro is what counts for SCALED_IMU2
    assert not sensor_all_zero(v.msg(imu2(0.0, gyro=(0, 1, 0))))
    assert sensor_all_zero(v.msg(mavlink2.MAVLink_attitude_message(5, 0, 0, 0, 0, 0, 0)))
    assert not sensor_all_zero(v.msg(mavlink2.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3)))  # not a sensor

    mon = StreamMonitor()
    for k in range(6):
        mon.take(k / 8, v.msg(imu2(k / 8)))
    assert mon.zero["SCALED_IMU2"] and mon.stats("SCALED_IMU2").all_zero
    mon.take(1.0, v.msg(imu2(1.0, gyro=(0, 0, -2))))  # one live reading: not stuck
    mon.take(1.125, v.msg(imu2(1.125)))
    assert not mon.zero["SCALED_IMU2"] and not mon.stats("SCALED_IMU2").all_zero


# ----------------------------------------------------------------- lost sequence numbers


def test_sequence_gaps_are_counted_per_sender_across_the_wrap():
    assert sequence_lost(5, 6) == 0 and sequence_lost(255, 0) == 0
    assert sequence_lost(12, 15) == 2  # 13, 14
    assert sequence_lost(250, 3) == 8  # 251..255 and 0..2
    a, b, c = Sender(1, 1, seq=10), Sender(1, 2, seq=254), Sender(2, 1, seq=250)
    mon = StreamMonitor()
    for k in range(5):  # a: 10, 11, 12, then two lost, 15, 16; b: 254, 255, 0, 1, 2 (wraps, none lost)
        if k == 3:
            a.skip(2)
        mon.take(k / 8, a.msg(attitude(k / 8)))
        mon.take(k / 8, b.msg(position(k / 8)))
    mon.take(1.0, c.msg(attitude(1.0)))  # c: 250, then 3: 251..255 and 0..2 lost
    c.mav.seq = 3
    mon.take(1.125, c.msg(attitude(1.125)))
    assert mon.lost == {(1, 1): 2, (1, 2): 0, (2, 1): 8}


# ----------------------------------------------------------------- silences of a link


def test_silences_are_measured_from_the_latest_time_seen():
    # 1 → 4: 3 s; 4.5 → 7: 2.5 s; the 3 that goes backwards opens nothing (7 − 3 = 4 would be a false one)
    assert silences([0.0, 1.0, 4.0, 4.5, 3.0, 7.0], 2.0) == [(1.0, 4.0), (4.5, 7.0)]
    assert silences([0.0, 2.0, 4.0], 2.0) == []  # exactly the limit: not longer than it
    assert silences([], 2.0) == [] and silences([5.0], 0.0) == []


# ----------------------------------------------------------------- the audit judges through the same functions


def test_the_audit_reports_the_monitors_rates_gaps_dead_sensors_and_lost_packets():
    """A vehicle that streams ATTITUDE at 8 Hz and an all-zero SCALED_IMU2 at 4 Hz from 0 to 4 s and from 7 to 10 s,
    nothing in between, and loses 3 sequence numbers once; a ground station heartbeats at 0.5 s."""
    v, gcs = Sender(1, 1), Sender(255, 190)
    p = gcs.packet(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    entries = [(0.5, decode_record(p), p)]
    ks = list(range(0, 33)) + list(range(56, 81))  # 0..4 s and 7..10 s in steps of 1/8 s: 33 + 25 = 58
    for k in ks:
        t = k / 8
        if k == 20:
            v.skip(3)
        p = v.packet(attitude(t))
        entries.append((t, decode_record(p), p))
        if k % 2 == 0:
            p = v.packet(imu2(t))
            entries.append((t, decode_record(p), p))
    entries.sort(key=lambda e: e[0])  # the ground station's packet in its place (stable: ATTITUDE first)
    a = audit_inputs(entries, groups=GROUPS, required=REQUIRED, vehicle=(1, 1), rate_hz=100.0)
    att = a.kinds["ATTITUDE"]
    assert (att.count, att.first_s, att.last_s) == (58, 0.0, 10.0)
    assert (att.median_dt_s, att.max_gap_s, att.rate_hz) == (0.125, 3.0, 8.0)
    imu = a.kinds["SCALED_IMU2"]
    assert (imu.count, imu.median_dt_s, imu.max_gap_s, imu.all_zero) == (17 + 13, 0.25, 3.0, True)
    assert a.dead == ["SCALED_IMU2"] and a.packets == 1 + 58 + 30 and a.span_s == 10.0
    codes = {}
    for f in a.findings:
        codes.setdefault(f["code"], []).append(f)
    assert [(f["from_s"], f["to_s"]) for f in codes["log_gap"]] == [(4.0, 7.0)]
    assert [f["count"] for f in codes["sequence_gaps"]] == [3]  # the ground station's own numbers do not count
    assert [f["message"] for f in codes["dead_sensor"]] == ["SCALED_IMU2"]
    assert a.by_source == {"1/1": 88, "255/190": 1}
    # 3 s without ATTITUDE is more than 10 intervals of 0.125 s: the attitude input is partial
    assert [f["max_gap_s"] for f in codes["partial_input"] if f["input"] == "attitude"] == [3.0]
    assert a.staleness_s["attitude"] == 2.5 * 0.125  # 2.5 median intervals (a slow input)
