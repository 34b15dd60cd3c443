"""Who may talk, sensor liveness, floods: the vehicle's address is fixed, gyros stuck at zero are dead, a read is bounded.

The link cases use real UDP sockets on 127.0.0.1 (the address screening is the live link's); the loop cases drive
the runner cycle by cycle on a simulated clock through the in-memory FakeLink.
"""
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from auv.frames import rot_zyx
from auv.path import reference_of
from auv.wire import mavlink as codec
from auv.wire import signing
from auv.wire.mavlink import SampleRejected, SensorFrame, mavlink2
from autopilot.io.mavlink_link import PEER_RELEARN_S, MavlinkLink
from autopilot.loop.liveness import MIN_SAMPLES, STUCK_S, LivenessCheck
from autopilot.loop.state import Mode
from tests.test_autopilot_bad_input import PERIOD_NS, SC, make_runner

ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(32))


# ---------------------------------------------------------------- the vehicle's address


class Udp:
    """A sender on 127.0.0.1 with its own port and MAVLink ids."""

    def __init__(self, system: int, component: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = codec.new_codec(system, component)

    def send(self, port: int, *msgs) -> None:
        for m in msgs:
            self.sock.sendto(codec.pack(self.mav, m), ("127.0.0.1", port))

    def received(self) -> int:
        n = 0
        while True:
            try:
                self.sock.recvfrom(65535)
                n += 1
            except BlockingIOError:
                return n

    def close(self) -> None:
        self.sock.close()


def _position(x: float):
    return mavlink2.MAVLink_local_position_ned_message(1000, x, 0, 0, 0, 0, 0)


def _read_all(link, expect: int, timeout_s: float = 2.0) -> list:
    """Read until ``expect`` more datagrams have arrived (loopback: they are in the socket within milliseconds)."""
    out, n0, t0 = [], link.stats.datagrams_in, time.monotonic()
    while link.stats.datagrams_in - n0 < expect and time.monotonic() - t0 < timeout_s:
        if link.poll(0.05):
            out += link.read()
    return out


@pytest.fixture
def udpin():
    clock = [100.0]
    link = MavlinkLink("udpin:127.0.0.1:0", peer_system=1, clock=lambda: clock[0], read_budget_s=None)
    senders = []

    def sender(system):
        s = Udp(system)
        senders.append(s)
        return s

    yield link, link.local_address[1], sender, clock
    link.close()
    for s in senders:
        s.close()


def test_spoofed_vehicle_id_from_another_address_is_dropped_and_counted(udpin):
    link, port, sender, _ = udpin
    vehicle, spoofer, gcs = sender(1), sender(1), sender(255)
    vehicle.send(port, codec.vehicle_heartbeat(False))
    assert [m.get_type() for m in _read_all(link, 1)] == ["HEARTBEAT"]
    assert link.peer == vehicle.sock.getsockname()
    spoofer.send(port, _position(9e3), _position(9e3), codec.vehicle_heartbeat(True))
    gcs.send(port, codec.heartbeat(mavlink2.MAV_TYPE_GCS, 4))  # another system: passes, wherever it comes from
    vehicle.send(port, _position(1.0))
    got = _read_all(link, 5)
    assert [(m.get_srcSystem(), m.get_type()) for m in got] == [(255, "HEARTBEAT"), (1, "LOCAL_POSITION_NED")]
    assert got[1].x == 1.0
    assert link.stats.spoofed_dropped == 3 and link.stats.peer_changes == 0
    assert link.send(codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 4))
    time.sleep(0.05)
    assert (vehicle.received(), spoofer.received(), gcs.received()) == (1, 0, 0)  # commands go to the vehicle only


def test_the_vehicle_is_relearned_only_after_its_address_has_been_silent(udpin):
    link, port, sender, clock = udpin
    old, new = sender(1), sender(1)
    old.send(port, codec.vehicle_heartbeat(False))
    _read_all(link, 1)
    clock[0] += PEER_RELEARN_S - 0.01  # not silent long enough
    new.send(port, _position(2.0))
    assert _read_all(link, 1) == [] and link.stats.spoofed_dropped == 1
    clock[0] += 0.02  # now PEER_RELEARN_S + 0.01 since the old address was last heard
    new.send(port, _position(3.0))
    got = _read_all(link, 1)
    assert [m.x for m in got] == [3.0] and link.peer == new.sock.getsockname() and link.stats.peer_changes == 1
    old.send(port, _position(4.0))  # the old address is now the stranger
    assert _read_all(link, 1) == [] and link.stats.spoofed_dropped == 2


def test_no_relearn_when_disabled(udpin):
    link, port, sender, clock = udpin
    link.peer_relearn_s = None
    old, new = sender(1), sender(1)
    old.send(port, codec.vehicle_heartbeat(False))
    _read_all(link, 1)
    clock[0] += 3600.0
    new.send(port, _position(2.0))
    assert _read_all(link, 1) == [] and link.peer == old.sock.getsockname()


def test_a_signed_vehicle_is_accepted_from_a_new_address_and_replies_follow_it(udpin):
    link, port, sender, _ = udpin
    signing.enable_on_link(link, KEY, allow_unsigned=True)  # unsigned accepted by the parser: the lock decides
    old, new, stranger = sender(1), sender(1), sender(1)
    for s in (old, new):
        signing.configure(s.mav, KEY, link_id=1 if s is old else 2)
    old.send(port, codec.vehicle_heartbeat(False))
    _read_all(link, 1)
    stranger.send(port, _position(9e3))  # unsigned, another address: dropped
    assert _read_all(link, 1) == [] and link.stats.spoofed_dropped == 1
    new.send(port, _position(5.0))  # signed with the key: it is the vehicle
    got = _read_all(link, 1)
    assert [m.x for m in got] == [5.0] and got[0].get_signed()
    assert link.peer == new.sock.getsockname() and link.stats.peer_changes == 1
    assert link.send(codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 4))
    time.sleep(0.05)
    assert (new.received(), old.received(), stranger.received()) == (1, 0, 0)


def test_udpout_accepts_the_vehicle_only_from_its_destination():
    vehicle, spoofer = Udp(1), Udp(1)
    link = MavlinkLink(f"udpout:127.0.0.1:{vehicle.sock.getsockname()[1]}", peer_system=1, read_budget_s=None)
    try:
        assert link.send(codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 4))
        time.sleep(0.05)
        assert vehicle.received() == 1
        me = link.local_address[1]
        spoofer.send(me, _position(9e3))
        vehicle.send(me, _position(1.0))
        assert [m.x for m in _read_all(link, 2)] == [1.0] and link.stats.spoofed_dropped == 1
    finally:
        link.close()
        vehicle.close()
        spoofer.close()


# ---------------------------------------------------------------- a read is bounded


def test_a_read_past_its_budget_drops_other_addresses_unparsed_and_returns_in_twice_the_budget():
    """CPU clock: 40 µs per datagram read (a flood datagram's measured parse cost). Budget 1 ms: past ~25 datagrams
    those from other addresses are dropped unparsed, past ~50 the call returns and the rest waits in the socket;
    nothing is lost from the vehicle, every flood datagram is counted once."""
    holder = {}
    link = MavlinkLink("udpin:127.0.0.1:0", peer_system=1, read_budget_s=1e-3,
                       cpu_clock=lambda: 40e-6 * holder["link"].stats.datagrams_in)
    holder["link"] = link
    port = link.local_address[1]
    vehicle, flooder = Udp(1), Udp(2)
    try:
        vehicle.send(port, codec.vehicle_heartbeat(False))
        _read_all(link, 1)
        frame = codec.pack(flooder.mav, _position(7.0))
        n_flood, n_vehicle = 400, 20
        for i in range(n_flood):
            flooder.sock.sendto(frame[: len(frame) // 2] if i % 2 else frame, ("127.0.0.1", port))  # half truncated
            if i % (n_flood // n_vehicle) == 0:
                vehicle.send(port, _position(float(i)))
        time.sleep(0.1)
        per_call, got = [], []
        while True:
            n0 = link.stats.datagrams_in
            msgs = link.read(2000)
            if link.stats.datagrams_in == n0:
                break
            per_call.append(link.stats.datagrams_in - n0)
            got += msgs
        st, truncated = link.stats, link.stats.parser.truncated
        assert len(per_call) >= 2 and max(per_call) <= 2e-3 / 40e-6 + 8  # twice the budget, checked every 8
        assert st.datagrams_in == 1 + n_flood + n_vehicle
        assert [m.x for m in got if m.get_srcSystem() == 1] == [float(i) for i in range(0, n_flood, n_flood // n_vehicle)]
        flood_parsed = sum(1 for m in got if m.get_srcSystem() == 2)
        assert st.overload_dropped > n_flood // 4  # about half of each call's flood datagrams were never parsed
        assert st.overload_dropped + flood_parsed + truncated == n_flood  # each flood datagram counted once
    finally:
        link.close()
        vehicle.close()
        flooder.close()


def test_a_preempted_read_drops_nothing():
    """A call whose wall time went by asleep (under load) has used no CPU: it parses everything, however much."""
    link = MavlinkLink("udpin:127.0.0.1:0", peer_system=1, read_budget_s=1e-3, cpu_clock=lambda: 0.0)
    port = link.local_address[1]
    vehicle, gcs = Udp(1), Udp(255)
    try:
        vehicle.send(port, codec.vehicle_heartbeat(False))
        _read_all(link, 1)
        gcs.send(port, *[codec.heartbeat(mavlink2.MAV_TYPE_GCS, 4) for _ in range(200)])
        time.sleep(0.05)
        got = _read_all(link, 200)
        assert len(got) == 200 and link.stats.overload_dropped == 0
    finally:
        link.close()
        vehicle.close()
        gcs.close()


# ---------------------------------------------------------------- the IMU messages' checks


@pytest.mark.parametrize("make", [
    lambda g: mavlink2.MAVLink_raw_imu_message(1000, 0, 0, 0, *g, 0, 0, 0),
    lambda g: mavlink2.MAVLink_scaled_imu_message(1, 0, 0, 0, *g, 0, 0, 0),
    lambda g: mavlink2.MAVLink_scaled_imu2_message(1, 0, 0, 0, *g, 0, 0, 0),
    lambda g: mavlink2.MAVLink_scaled_imu3_message(1, 0, 0, 0, *g, 0, 0, 0),
])
def test_raw_and_scaled_imu_get_the_finite_and_range_checks(make):
    """A message built in code (not parsed from int16) can hold anything: the same reasons as the float messages."""
    for g, reason in (((float("nan"), 0, 0), "nonfinite"), ((0, float("inf"), 0), "nonfinite"),
                      ((0, 0, 50_001), "out_of_range"), ((-60_000, 0, 0), "out_of_range")):
        with pytest.raises(SampleRejected) as e:
            codec.decode_sensor(make(g))
        assert e.value.reason == reason
    s = codec.decode_sensor(make((50_000, -1, 0)))  # the limit itself: 50 rad/s, as HIGHRES_IMU's
    np.testing.assert_allclose(s.rate_body_radps, [50.0, -0.001, 0.0])


# ---------------------------------------------------------------- dead gyros: the detector


class S:
    def __init__(self, t, w):
        self.time_s, self.rate_body_radps = t, np.asarray(w, float)


def _feed(check, kind, times, w):
    """Which samples were rejected (index list)."""
    out = []
    for i, t in enumerate(times):
        try:
            check.check(kind, S(t, w))
        except SampleRejected as e:
            assert e.reason == "dead_sensor"
            out.append(i)
    return out


def test_a_gyro_at_exactly_zero_for_the_stated_time_is_dead_and_recovers_on_a_reading():
    c = LivenessCheck()
    assert _feed(c, "HIGHRES_IMU", [0.0, 0.01], (0.01, 0, 0)) == []
    times = [0.02 + 0.01 * k for k in range(80)]  # zeros from 0.02 s at 100 Hz
    rejected = _feed(c, "HIGHRES_IMU", times, (0, 0, 0))
    first = next(i for i, t in enumerate(times) if t - times[0] >= STUCK_S - 1e-12)  # independent: the rule in words
    assert rejected == list(range(first, 80)) and first == 50
    assert c.dead() == ["HIGHRES_IMU"] and c.missing() and "HIGHRES_IMU" in c.missing()[0]
    assert _feed(c, "HIGHRES_IMU", [0.9], (0, 0, -1e-6)) == []  # one live reading: alive again at once
    assert c.dead() == [] and c.missing() == []
    assert _feed(c, "HIGHRES_IMU", [0.91, 0.92], (0, 0, 0)) == []  # a new run starts from zero


def test_one_axis_at_zero_is_not_dead_and_attitude_messages_are_not_checked():
    c = LivenessCheck()
    assert _feed(c, "RAW_IMU", [0.1 * k for k in range(50)], (0, 0, 0.029)) == []  # the bench log's z: 29 mrad/s
    assert _feed(c, "ATTITUDE_QUATERNION", [0.1 * k for k in range(50)], (0, 0, 0)) == []
    assert c.dead() == []


def test_a_slow_stream_needs_min_samples_and_a_never_live_gyro_is_absent_not_a_fault():
    c = LivenessCheck()
    times = [0.5 * k for k in range(6)]  # SCALED_IMU2 at 2 Hz, zeros from the start (ArduSub without a 2nd IMU)
    assert _feed(c, "SCALED_IMU2", times, (0, 0, 0)) == list(range(MIN_SAMPLES - 1, 6))
    assert c.dead() == ["SCALED_IMU2"] and c.missing() == []  # never read anything: not an input, no FAILSAFE


def test_a_vehicle_clock_restart_starts_a_new_run():
    c = LivenessCheck()
    _feed(c, "RAW_IMU", [10.0], (0.001, 0, 0))
    assert _feed(c, "RAW_IMU", [10.1, 10.2, 10.3, 10.4], (0, 0, 0)) == []
    assert _feed(c, "RAW_IMU", [0.0, 0.1, 0.2, 0.3, 0.4, 0.5], (0, 0, 0)) == [5]  # the run restarts at 0.0 s


# ---------------------------------------------------------------- dead gyros: the loop


def _frame(t: float, gyro_zero: bool, extra=()):
    """The paper-helix vehicle at ``t``: ATTITUDE_QUATERNION (true rates), LOCAL_POSITION_NED, HIGHRES_IMU (zero gyro
    when ``gyro_zero``), and ``extra`` kinds."""
    eta, deta, _ = reference_of(SC)(t)
    R = rot_zyx(0.0, 0.0, math.atan2(deta[1], deta[0]))
    w = np.array([0.0, 0.0, -SC.reference.omega_radps])
    f = SensorFrame(t, eta, R, R.T @ deta, w, 50.0 + eta[2])
    msgs = codec.sensor_messages(f, ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", *extra))
    imu = codec.sensor_messages(SensorFrame(t, eta, R, R.T @ deta, 0 * w if gyro_zero else w, 0.0), ("HIGHRES_IMU",))
    return msgs + imu


def _fly(runner, link, clock, n, gyro_zero, extra=(), extra_msgs=None):
    modes = []
    for _ in range(n):
        t = clock.now_ns() / 1e9
        for m in _frame(t, gyro_zero, extra) + (extra_msgs(t) if extra_msgs else []):
            link.inject_msg(m)
        runner.cycle()
        modes.append(runner.mode)
        clock.advance_ns(PERIOD_NS)
    return modes


def test_zero_gyros_are_detected_live_failsafe_then_recovery():
    runner, link, clock = make_runner()
    assert _fly(runner, link, clock, 100, False)[-1] is Mode.ACTIVE
    modes = _fly(runner, link, clock, 100, True)  # HIGHRES_IMU dies; ATTITUDE_QUATERNION's rates still come
    first_fs = modes.index(Mode.FAILSAFE)
    assert 50 <= first_fs <= 52  # the 51st zero sample (0.5 s of its own time) is rejected, FAILSAFE that cycle
    assert all(m is Mode.FAILSAFE for m in modes[first_fs:])
    assert runner.counters["rejected_dead_sensor"] == 100 - first_fs
    last = codec.decode_actuator_controls(link.sent_of("HIL_ACTUATOR_CONTROLS")[-1])
    assert not last.armed and not last.controls.any()  # neutral
    assert any("HIGHRES_IMU (gyro dead" in e[1] for e in runner.events)
    modes = _fly(runner, link, clock, 110, False)  # the gyro reads again (healthy for recover_s = 1 s)
    assert modes[-1] is Mode.ACTIVE and runner.counters["rejected_dead_sensor"] == 100 - first_fs


def test_a_gyro_that_is_zero_from_the_start_is_rejected_but_the_loop_flies_on_the_others():
    """ArduSub's SCALED_IMU2 on a vehicle with one IMU: all zeros at 2 Hz (both real ArduSub logs)."""
    runner, link, clock = make_runner()

    def imu2(t):
        if round(t * 100) % 50:
            return []
        return [mavlink2.MAVLink_scaled_imu2_message(round(t * 1e3), 0, 0, 0, 0, 0, 0, 0, 0, 0)]

    modes = _fly(runner, link, clock, 300, False, extra_msgs=imu2)
    assert Mode.FAILSAFE not in modes and modes[-1] is Mode.ACTIVE
    assert runner.counters["rejected_dead_sensor"] == 6 - (MIN_SAMPLES - 1)  # 6 samples in 3 s, dead at the 3rd
    assert runner.hold.get("SCALED_IMU2").sample.time_s == 0.5  # the held one: never a dead one


# ---------------------------------------------------------------- the flood, end to end


@pytest.mark.realtime
@pytest.mark.slow
def test_flood_of_10000_bad_datagrams_per_second_for_10_s(tmp_path):
    """tools/bench_flood.py (HIL plant realtime, the autopilot, a relay that floods; bluerov-helix): nothing crashes,
    every bad datagram is counted (by the autopilot, or by the kernel when its socket buffer was full), the loop keeps
    most of its cycles and the path. Measured on the 2-core machine at load average 1.6-2.5 (4 runs): 999-1000 of
    1000 cycles in the window, longest interval 15-18 ms, no FAILSAFE, no kernel drop, all 100,000 counted. At load
    5-8 (other processes) the loop is starved, the vehicle's frames queue behind the flood, the measured loop delay
    reaches 0.3-0.9 s, and the gain schedule's answer for it (35 s of CPU at 0.3 s), which the loop waits for
    (autopilot/loop/timing.py, ``job.future.result()``), stops the loop: this test then fails."""
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "bench_flood.py"), "--json", "--no-reference"],
                       cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    (run,) = json.loads(r.stdout)["runs"]
    assert "error" not in run and run["autopilot_returncode"] == 0
    acc = run["accounted"]
    sent = acc["from_another_port_sent"] + acc["from_the_vehicle_port_sent"]
    assert sent == 100_000
    counted = acc["from_another_port_counted"] + acc["nonfinite_counted"]
    assert counted <= sent <= counted + run["kernel_drops"]  # the kernel's drops also hold some of the plant's
    assert run["cycles_in_flood"] >= 0.5 * run["expected_cycles_in_flood"]
    assert run["final_mode"] == "ACTIVE" and not run["diverged"]
    assert run["true_err_max_in_flood_m"] < 0.5  # 6× the measured 0.080 m

