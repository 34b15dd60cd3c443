"""Bad input at the autopilot's MAVLink boundary: ignored or rejected, counted, never a crash.

Most cases drive the loop cycle by cycle on a simulated clock through the
in-memory FakeLink; the flood and the reply-address cases use real UDP sockets
on 127.0.0.1.
"""
import math
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv.wire import mavlink as codec
from auv.wire.mavlink import SensorFrame, mavlink2
from auv.config import load_scenario, load_vehicle
from auv.frames import rot_zyx
from autopilot.io.mavlink_link import FakeLink, MavlinkLink
from autopilot.loop.clock import MonotonicClock, SimulatedClock
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.loop.scheduler import Scheduler
from autopilot.loop.state import Mode
from autopilot.pipeline import ControlPipeline
from auv.path import reference_of
from tests.procs import end_processes

ROOT = Path(__file__).resolve().parents[1]
SC = load_scenario("paper-helix")
VEH = load_vehicle("paper")
RATE = 100.0
PERIOD_NS = 10_000_000


def frame_msgs(t: float, kinds=("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU")):
    """Sensor messages of a vehicle exactly on the paper helix at time ``t`` (s)."""
    eta, deta, _ = reference_of(SC)(t)
    R = rot_zyx(0.0, 0.0, math.atan2(deta[1], deta[0]))
    f = SensorFrame(t, eta, R, R.T @ deta, np.array([0.0, 0.0, -SC.reference.omega_radps]), 50.0 + eta[2])
    return codec.sensor_messages(f, kinds)


def make_runner(controller="pid", **cfg):
    clock = SimulatedClock()
    link = FakeLink(clock=clock)
    pipe = ControlPipeline(VEH, SC, controller, 1.0 / RATE, actuators="thrusters")
    runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE, **cfg), clock=clock, watchdog=clock)
    return runner, link, clock


def feed(link, t, system=1, **kw):
    for m in frame_msgs(t, **kw):
        link.inject_msg(m, system=system)


def step(runner, link, clock, n, inject=True, extra=None):
    """``n`` cycles of 10 ms; before each, the vehicle's frame (and ``extra(link, t)``) is injected."""
    for _ in range(n):
        t = clock.now_ns() / 1e9
        if inject:
            feed(link, t)
        if extra is not None:
            extra(link, t)
        runner.cycle()
        clock.advance_ns(PERIOD_NS)


def sent_controls(link):
    return [codec.decode_actuator_controls(m) for m in link.sent_of("HIL_ACTUATOR_CONTROLS")]


def held_x(runner):
    return float(runner.hold.get("LOCAL_POSITION_NED").sample.pos_ned_m[0])


def test_valid_stream_goes_active_and_arms():
    runner, link, clock = make_runner()
    link.inject_msg(codec.vehicle_heartbeat(False))
    step(runner, link, clock, 5)
    assert runner.mode is Mode.ACTIVE
    assert link.sent_of("COMMAND_LONG")  # stream requests and the arm command
    arm = [m for m in link.sent_of("COMMAND_LONG") if m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM]
    assert arm and arm[0].param1 == 1
    assert any(b"ACTIVE" in m.text.encode() if isinstance(m.text, str) else b"ACTIVE" in m.text
               for m in link.sent_of("STATUSTEXT"))
    assert sent_controls(link)[-1].armed


def test_garbage_datagrams_are_counted_and_ignored():
    rng = np.random.default_rng(7)
    runner, link, clock = make_runner()

    def garbage(link, t):
        for _ in range(20):
            link.inject(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes())
        link.inject(b"\xfd" + bytes(5))  # a v2 start marker and then nothing useful

    step(runner, link, clock, 50, extra=garbage)
    assert runner.mode is Mode.ACTIVE
    st = link.stats.as_dict()
    assert st["bad_frames"] + st["truncated"] >= 50
    assert runner.log.n == 50


def test_truncated_and_bad_crc_frames_never_reach_the_hold():
    runner, link, clock = make_runner()
    step(runner, link, clock, 3)
    x0 = held_x(runner)
    mav = codec.new_codec(1, 1)

    def corrupt(link, t):
        wild = mavlink2.MAVLink_local_position_ned_message(round((t + 0.001) * 1e3), 1e4, 0, 0, 0, 0, 0)
        buf = codec.pack(mav, wild)
        link.inject(buf[: len(buf) // 2])  # truncated
        bad = bytearray(buf)
        bad[-2] ^= 0x55  # wrong CRC
        link.inject(bytes(bad))
        bad2 = bytearray(buf)
        bad2[12] ^= 0x01  # payload bit flip, CRC now wrong
        link.inject(bytes(bad2))

    step(runner, link, clock, 20, extra=corrupt)
    st = link.stats.as_dict()
    assert st["truncated"] >= 20 and st["bad_frames"] >= 40
    assert abs(held_x(runner) - x0) < 1.0  # never 1e4
    assert runner.mode is Mode.ACTIVE


def test_other_system_ids_are_counted_and_ignored():
    runner, link, clock = make_runner()

    def intruder(link, t):
        link.inject_msg(mavlink2.MAVLink_local_position_ned_message(round(t * 1e3), 9e3, 9e3, 9e3, 0, 0, 0), system=2)
        link.inject_msg(codec.vehicle_heartbeat(True), system=42)

    step(runner, link, clock, 30, extra=intruder)
    assert runner.counters["foreign_system"] == 60
    assert held_x(runner) < 100
    assert not runner.vehicle_armed  # an armed HEARTBEAT from system 42 is not the vehicle's


def test_out_of_range_and_nan_values_are_rejected_and_never_reach_the_wire():
    runner, link, clock = make_runner()

    def bad_values(link, t):
        ms = round(t * 1e3) + 1
        link.inject_msg(mavlink2.MAVLink_local_position_ned_message(ms, float("nan"), 0, 0, 0, 0, 0))
        link.inject_msg(mavlink2.MAVLink_local_position_ned_message(ms, 0, 0, 0, float("inf"), 0, 0))
        link.inject_msg(mavlink2.MAVLink_local_position_ned_message(ms, 3e5, 0, 0, 0, 0, 0))
        link.inject_msg(mavlink2.MAVLink_attitude_quaternion_message(ms, 0, 0, 0, 0, 0, 0, 0, [0, 0, 0, 0]))
        link.inject_msg(mavlink2.MAVLink_attitude_message(ms, float("nan"), 0, 0, 0, 0, 0))
        link.inject_msg(mavlink2.MAVLink_highres_imu_message(round(t * 1e6) + 1, 0, 0, 0, 1e9, 0, 0, 0, 0, 0, 0, 0,
                                                             0, 0, 0b111000, 0))

    step(runner, link, clock, 30, extra=bad_values)
    c = runner.counters
    assert c["rejected_nonfinite"] == 90 and c["rejected_out_of_range"] == 90  # 3 of each per cycle
    assert runner.mode is Mode.ACTIVE
    for cmd in sent_controls(link):
        assert np.isfinite(cmd.controls).all()
    assert np.isfinite(runner.log.arrays()["thrust_N"]).all()


def test_timestamps_going_backwards_are_rejected():
    runner, link, clock = make_runner()

    def stale_replay(link, t):
        old = mavlink2.MAVLink_local_position_ned_message(max(0, round(t * 1e3) - 500), 7e3, 0, 0, 0, 0, 0)
        link.inject_msg(old)

    step(runner, link, clock, 2)
    step(runner, link, clock, 30, extra=stale_replay)
    assert runner.counters["rejected_time_backwards"] >= 29
    assert held_x(runner) < 100


def test_far_future_timestamp_cannot_block_the_stream():
    runner, link, clock = make_runner()
    step(runner, link, clock, 10)
    link.inject_msg(mavlink2.MAVLink_local_position_ned_message(4_000_000_000, 7e3, 0, 0, 0, 0, 0))
    step(runner, link, clock, 10)
    assert runner.counters["rejected_time_future"] == 1
    assert runner.mode is Mode.ACTIVE and held_x(runner) < 100


def test_nonfinite_thrust_never_reaches_the_wire(monkeypatch):
    runner, link, clock = make_runner()
    real = runner.pipeline.step

    def nan_step(*a, **k):
        out = real(*a, **k)
        out.thrust_N = np.full_like(out.thrust_N, np.nan)
        return out

    monkeypatch.setattr(runner.pipeline, "step", nan_step)
    step(runner, link, clock, 10)
    for cmd in sent_controls(link):
        assert np.isfinite(cmd.controls).all() and not cmd.controls.any()


def test_pipeline_fault_means_failsafe_and_neutral(monkeypatch):
    runner, link, clock = make_runner()
    step(runner, link, clock, 5)
    real = runner.pipeline.step

    def faulty(*a, **k):
        out = real(*a, **k)
        out.fault = "nonfinite_output"
        return out

    monkeypatch.setattr(runner.pipeline, "step", faulty)
    step(runner, link, clock, 1)
    assert runner.mode is Mode.FAILSAFE
    last = sent_controls(link)[-1]
    assert not last.armed and not last.controls.any()


# ---------------------------------------------------------------- real sockets


def _udp(port_to):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def test_udpin_replies_only_to_the_vehicle():
    link = MavlinkLink("udpin:127.0.0.1:0", peer_system=1)
    port = link.local_address[1]
    vehicle, stray = _udp(port), _udp(port)
    try:
        stray.sendto(b"garbage", ("127.0.0.1", port))
        stray.sendto(codec.pack(codec.new_codec(7, 1), codec.vehicle_heartbeat(False)), ("127.0.0.1", port))
        assert link.poll(1.0)
        link.read()
        assert not link.send(codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 3))  # no vehicle yet
        vehicle.sendto(codec.pack(codec.new_codec(1, 1), codec.vehicle_heartbeat(False)), ("127.0.0.1", port))
        for _ in range(100):
            if link.poll(0.1) and link.read():
                break
        assert link.send(codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 3))
        assert vehicle.recvfrom(1000)  # the vehicle got it …
        with pytest.raises(BlockingIOError):
            stray.recvfrom(1000)  # … the stray sender did not
    finally:
        link.close()
        vehicle.close()
        stray.close()


FLOODER = r"""
import socket, sys, time
sys.path.insert(0, sys.argv[2])
from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
port = int(sys.argv[1]); rate = 10000
mav = codec.new_codec(2, 1)
bufs = [codec.pack(mav, mavlink2.MAVLink_local_position_ned_message(i, 9e3, 0, 0, 0, 0, 0)) for i in range(50)]
bufs += [b"\xfe\x09garbage" * 3] * 50
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0 = time.monotonic(); n = 0
while True:
    due = int((time.monotonic() - t0) * rate)
    while n < due:
        try:
            s.sendto(bufs[n % 100], ("127.0.0.1", port))
        except OSError:
            pass
        n += 1
    time.sleep(0.002)
"""


@pytest.mark.realtime
def test_flood_of_10000_messages_per_second_keeps_the_loop_period(tmp_path):
    """A real plant (realtime) and a flooder process at 10 kHz: the loop keeps 100 Hz and stays ACTIVE."""
    link = MavlinkLink("udpin:127.0.0.1:0", peer_system=1)
    port = link.local_address[1]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = []
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "hil_plant", "--mode", "realtime", "--scenario",
                                       "paper-helix", "--url", f"udpout:127.0.0.1:{port}", "--duration", "60",
                                       "--exit-with-parent"], env=env, stderr=subprocess.DEVNULL))
        procs.append(subprocess.Popen([sys.executable, "-c", FLOODER, str(port), str(ROOT)], env=env))
        clock = MonotonicClock()
        pipe = ControlPipeline(VEH, SC, "pid", 1.0 / RATE, actuators="thrusters")
        runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE, stale_periods=3.0), clock=clock)
        sched = Scheduler(clock, PERIOD_NS, runner.loop_stats)
        wake = sched.start()
        deadline = clock.now_ns() + 15_000_000_000
        while runner.mode is not Mode.ACTIVE and clock.now_ns() < deadline:  # plant start-up
            runner.cycle(wake)
            wake = sched.wait_next()
        assert runner.mode is Mode.ACTIVE
        def flood_count():  # parsed (system 2: foreign_system) or, past a read's budget, dropped unparsed
            return runner.counters["foreign_system"] + link.stats.overload_dropped

        foreign0, cycles0, over0, t0 = flood_count(), runner.log.n, sched.stats.overruns, clock.now_ns()
        while clock.now_ns() - t0 < 2_000_000_000:
            runner.cycle(wake)
            wake = sched.wait_next()
        cycles = runner.log.n - cycles0
        flooded = flood_count() - foreign0
        assert flooded > 5000  # ~10 000/s × 2 s, half of them valid MAVLink from system 2
        assert 180 <= cycles <= 202  # the period is kept (deadlines are absolute)
        assert sched.stats.overruns - over0 < 20
        assert runner.mode is Mode.ACTIVE
        assert link.stats.as_dict()["bad_frames"] + link.stats.overload_dropped > 1000
    finally:
        end_processes(*procs)
        link.close()
