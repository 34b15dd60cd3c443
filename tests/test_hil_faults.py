"""Faults: the plant dies, a stream stops, the peer goes silent, start-up order, signals, ESC timeout."""
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from autopilot.io.mavlink_link import FakeLink, MavlinkLink
from autopilot.loop.clock import MonotonicClock, SimulatedClock
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.loop.scheduler import Scheduler
from autopilot.loop.state import Mode
from autopilot.pipeline import ControlPipeline
from hil_plant.link.vehicle_link import EscInput
from tests.test_autopilot_bad_input import PERIOD_NS, RATE, SC, VEH, feed, frame_msgs, make_runner, sent_controls, step
from tests.procs import end_processes as _end

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _plant(port, *args):
    return subprocess.Popen([sys.executable, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{port}",
                             "--scenario", "paper-helix", "--exit-with-parent", *args], env=ENV,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _text(m):
    return m.text if isinstance(m.text, str) else m.text.decode()


# ---------------------------------------------------------------- stream stops (simulated clock)


@pytest.mark.parametrize("recover", [True, False])
def test_stream_stops_failsafe_after_its_limit_and_resumes(recover):
    runner, link, clock = make_runner(recover=recover, recover_cycles=3, stale_periods=1.5)  # the fixed limit
    step(runner, link, clock, 10)
    assert runner.mode is Mode.ACTIVE
    limit = runner.cfg.staleness()["position"]
    assert limit == pytest.approx(0.015)

    def no_position(link, t):
        feed(link, t, kinds=("ATTITUDE_QUATERNION", "HIGHRES_IMU"))

    step(runner, link, clock, 1, inject=False, extra=no_position)  # 10 ms old: still fresh
    assert runner.mode is Mode.ACTIVE
    step(runner, link, clock, 1, inject=False, extra=no_position)  # 20 ms > 15 ms
    assert runner.mode is Mode.FAILSAFE
    assert "position" in runner.events[-1][1]
    assert any("FAILSAFE" in _text(m) for m in link.sent_of("STATUSTEXT"))
    cmd = sent_controls(link)[-1]
    assert not cmd.armed and not cmd.controls.any()  # neutral at once
    step(runner, link, clock, 20, inject=False, extra=no_position)
    assert all(not c.controls.any() for c in sent_controls(link)[-20:])
    step(runner, link, clock, 5)  # the stream resumes
    assert runner.mode is (Mode.ACTIVE if recover else Mode.FAILSAFE)


# ---------------------------------------------------------------- lockstep peer goes silent (simulated clocks)


class FakePlant:
    """Answers each lockstep command with the next frame, until ``stop_after`` frames."""

    def __init__(self, link, stop_after):
        self.link, self.k, self.stop_after = link, 0, stop_after
        link.on_send = self.on_send
        self.frame()

    def frame(self):
        for m in frame_msgs(self.k / RATE, ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU")):
            self.link.inject_msg(m)

    def on_send(self, m):
        if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.flags & 1 and m.time_usec == round(self.k * 1e6 / RATE):
            self.k += 1
            if self.k < self.stop_after:
                self.frame()


def test_lockstep_peer_silent_failsafe_and_neutral():
    sim, wall = SimulatedClock(), SimulatedClock()
    link = FakeLink(clock=wall)  # waiting on the link advances the watchdog's (simulated) wall clock
    pipe = ControlPipeline(VEH, SC, "pid", 1.0 / RATE, actuators="thrusters")
    runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE, lockstep=True, frame_timeout_s=0.5,
                                                   exit_on_peer_loss=True), clock=sim, watchdog=wall)
    plant = FakePlant(link, stop_after=50)
    runner.run()
    assert plant.k == 50 and runner.log.n == 50
    assert sim.now_ns() == 49 * PERIOD_NS  # the loop's clock is the frame time
    assert runner.mode is Mode.FAILSAFE and "no sensor frame" in runner.events[-2][1]
    assert wall.now_ns() >= 0.5e9
    tail = sent_controls(link)[-4:]  # FAILSAFE neutral, then the shutdown's three
    assert all(not c.armed and not c.controls.any() and c.lockstep for c in tail)
    disarm = [m for m in link.sent_of("COMMAND_LONG") if m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM]
    assert disarm[-1].param1 == 0


# ---------------------------------------------------------------- plant side


def test_esc_input_zero_when_disarmed_unarmed_or_timed_out():
    esc = EscInput(2, (1, 2), timeout_s=0.2)
    assert esc.target(0.0, True) is None  # nothing received
    armed = codec.decode_actuator_controls(codec.encode_actuator_controls(0.0, [0.5, -0.5], True, False))
    esc.put(armed, vehicle_armed=True, plant_t_s=1.0)
    assert np.allclose(esc.target(1.1, True), [0.5, -0.5])
    assert esc.target(1.1, False) is None  # disarmed since
    assert esc.target(1.2001, True) is None  # 200 ms of plant time without a command: ESCs time out
    esc.put(armed, vehicle_armed=False, plant_t_s=2.0)
    assert esc.target(2.0, True) is None  # it arrived while disarmed
    unarmed = codec.decode_actuator_controls(codec.encode_actuator_controls(0.0, [0.5, -0.5], False, False))
    esc.put(unarmed, vehicle_armed=True, plant_t_s=3.0)
    assert esc.target(3.0, True) is None  # the command itself is not armed


def test_plant_lockstep_resends_then_gives_up_on_a_silent_autopilot(tmp_path):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    p = _plant(rx.getsockname()[1], "--mode", "lockstep", "--resend", "0.05", "--peer-timeout", "0.4",
               "--on-peer-loss", "exit", "--run-dir", str(tmp_path))
    try:
        assert p.wait(timeout=30) == 4
        parser, markers = codec.Parser(), []
        while select.select([rx], [], [], 0)[0]:
            markers += [m.time_usec for m in parser.feed(rx.recv(65535)) if m.get_type() == "HIGHRES_IMU"]
        assert len(markers) >= 4 and set(markers) == {0}  # frame 0, resent; never advanced
        assert "thrusters stopped" in p.stderr.read()
    finally:
        _end(p)
        rx.close()


# ---------------------------------------------------------------- real processes


@pytest.mark.realtime
def test_plant_killed_failsafe_within_three_periods():
    link = MavlinkLink("udpin:127.0.0.1:0", peer_system=1)
    p = _plant(link.local_address[1], "--mode", "realtime", "--duration", "60")
    try:
        clock = MonotonicClock()
        pipe = ControlPipeline(VEH, SC, "mlnn", 1.0 / RATE, actuators="thrusters")
        runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE), clock=clock)
        sched = Scheduler(clock, PERIOD_NS, runner.loop_stats)
        wake = sched.start()
        t_end = clock.now_ns() + 20_000_000_000
        active = 0
        while active < 50 and clock.now_ns() < t_end:
            runner.cycle(wake)
            active = active + 1 if runner.mode is Mode.ACTIVE else 0
            wake = sched.wait_next(idle=runner._idle)
        assert active == 50
        p.kill()
        p.wait()
        t_kill = clock.now_ns()
        n_events = len(runner.events)
        periods = 0
        while runner.mode is Mode.ACTIVE and periods < 20:
            wake = sched.wait_next(idle=runner._idle)
            runner.cycle(wake)
            periods += 1
        assert runner.mode is Mode.FAILSAFE
        assert periods <= 3 and clock.now_ns() - t_kill <= 3 * PERIOD_NS + 2_000_000
        # said so (console and STATUSTEXT), after perhaps asking for the streams again (a coast: hold.py)
        assert any(text.startswith("FAILSAFE") for _, text in runner.events[n_events:])
        assert not runner.log.arrays()["controls"][-1].any()  # neutral
    finally:
        _end(p)
        link.close()


def test_autopilot_started_before_the_plant(tmp_path):
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                           "--lockstep", "--duration", "2", "--controller", "pid", "--exit-on-peer-loss",
                           "--log-dir", str(tmp_path / "ap")], env=ENV, stdin=subprocess.DEVNULL,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    plant = None
    try:
        assert "lockstep 100 Hz on udpin" in ap.stderr.readline()  # listening, no plant yet
        plant = _plant(port, "--mode", "lockstep", "--duration", "2", "--run-dir", str(tmp_path / "plant"))
        assert ap.wait(timeout=60) == 0 and plant.wait(timeout=30) == 0
        import json

        s = json.loads((tmp_path / "ap" / "summary.json").read_text())
        assert s["cycles"] == 200 and s["messages_in"] > 600
        assert [e[1].split(":")[0] for e in s["events"]][:1] == ["ACTIVE"]
    finally:
        _end(ap, *([plant] if plant else []))


def test_sigterm_sends_neutral_and_disarm_before_exit(tmp_path):
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect",
                           f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", "--controller", "pid", "--quiet",
                           "--log-dir", str(tmp_path)],
                          env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    mav, parser = codec.new_codec(1, 1), codec.Parser()
    peer, got, t0 = None, [], time.monotonic()
    try:
        k, armed_seen = 0, False
        while time.monotonic() - t0 < 30 and not armed_seen:  # act as the vehicle until it flies us
            if select.select([vehicle], [], [], 0.01)[0]:
                data, peer = vehicle.recvfrom(65535)
                for m in parser.feed(data):
                    armed_seen |= m.get_type() == "HIL_ACTUATOR_CONTROLS" and bool(m.mode & 128)
            if peer is not None:
                for m in [codec.vehicle_heartbeat(False)] + frame_msgs(k * 0.01):
                    vehicle.sendto(codec.pack(mav, m), peer)
                k += 1
        assert armed_seen
        ap.send_signal(signal.SIGTERM)
        assert ap.wait(timeout=10) == 0
        while select.select([vehicle], [], [], 0.2)[0]:
            got += parser.feed(vehicle.recv(65535))
        controls = [m for m in got if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        assert controls and not any(controls[-1].controls) and not controls[-1].mode & 128
        assert any(m.get_type() == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
                   and m.param1 == 0 for m in got)
        for m in controls:
            assert all(np.isfinite(m.controls))
    finally:
        _end(ap)
        vehicle.close()


# ---------------------------------------------------------------- stream requests and commands


def test_plant_answers_interval_stream_and_arm_commands():
    from hil_plant.link.vehicle_link import VehicleLink

    vl = VehicleLink("udpin:127.0.0.1:0", frame_dt=0.01)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    mav, parser = codec.new_codec(255, 191), codec.Parser()
    addr = vl.sock.getsockname()

    def exchange(msg):
        gcs.sendto(codec.pack(mav, msg), addr)
        assert vl.poll(2.0)
        vl.service()
        out = []
        while select.select([gcs], [], [], 0.2)[0]:
            out += parser.feed(gcs.recv(65535))
            if any(m.get_type() == "COMMAND_ACK" for m in out):
                break
        return out

    try:
        assert "ATTITUDE" not in vl.due(1, lockstep=False) and "ATTITUDE" in vl.due(10, lockstep=False)
        acks = exchange(codec.set_message_interval(1, 1, codec.MSG_ID["ATTITUDE"], 10_000))
        assert [a.result for a in acks if a.get_type() == "COMMAND_ACK"] == [mavlink2.MAV_RESULT_ACCEPTED]
        assert "ATTITUDE" in vl.due(1, lockstep=False)  # now every frame
        acks = exchange(codec.set_message_interval(1, 1, 9999, 10_000))
        assert [a.result for a in acks if a.get_type() == "COMMAND_ACK"] == [mavlink2.MAV_RESULT_UNSUPPORTED]
        acks = exchange(codec.arm_disarm(1, 1, True))
        assert vl.armed and any(a.get_type() == "COMMAND_ACK" and a.result == 0 for a in acks)
        more = []
        while select.select([gcs], [], [], 0.2)[0]:
            more += parser.feed(gcs.recv(65535))
        assert any(m.get_type() == "HEARTBEAT" and m.base_mode & 128 for m in acks + more)  # armed, at once
        gcs.sendto(codec.pack(mav, codec.request_data_stream(1, 1, mavlink2.MAV_DATA_STREAM_EXTRA1, 0, False)), addr)
        assert vl.poll(2.0)
        vl.service()
        assert "ATTITUDE" not in vl.due(0, False) and "ATTITUDE_QUATERNION" not in vl.due(0, False)
        assert codec.FRAME_MARKER in vl.due(0, lockstep=True)  # the marker is always in a lockstep frame
    finally:
        vl.close()
        gcs.close()


def test_autopilot_falls_back_to_request_data_stream():
    runner, link, clock = make_runner(request_retry_s=0.05)

    def refuse(m):
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            link.inject_msg(codec.command_ack(m.command, mavlink2.MAV_RESULT_UNSUPPORTED))

    link.on_send = refuse
    link.inject_msg(codec.vehicle_heartbeat(False))
    step(runner, link, clock, 10, inject=False)
    assert runner.counters["interval_requests"] >= 2 and runner.counters["interval_refused"] >= 3
    req = link.sent_of("REQUEST_DATA_STREAM")
    assert {m.req_stream_id for m in req} == {mavlink2.MAV_DATA_STREAM_EXTRA1, mavlink2.MAV_DATA_STREAM_POSITION,
                                               mavlink2.MAV_DATA_STREAM_RAW_SENSORS}
    assert all(m.req_message_rate == 100 and m.start_stop == 1 for m in req)
    assert runner.mode is Mode.WAIT_SENSORS
    step(runner, link, clock, 3)  # the streams arrive
    assert runner.mode is Mode.ACTIVE
