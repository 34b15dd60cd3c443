"""Safety: vehicle heartbeat lost, tracking-error bound, operator commands by system id, the stall watchdog."""
import time

import numpy as np

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from autopilot.io.mavlink_link import FakeLink
from autopilot.loop.clock import SimulatedClock
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.loop.state import Mode
from autopilot.pipeline import ControlPipeline
from autopilot.routes.registry import make_route
from autopilot.safety.config import SafetyConfig
from autopilot.safety.monitor import SafetyMonitor
from autopilot.safety.operator import OperatorGate
from autopilot.safety.watchdog import LockedLink, StallWatchdog
from tests.test_autopilot_bad_input import PERIOD_NS, RATE, SC, VEH, feed


def make(route="ardusub-rc", **safety):
    clock = SimulatedClock()
    link = FakeLink(clock=clock)
    pipe = ControlPipeline(VEH, SC, "pid", 1.0 / RATE, actuators="thrusters")
    mon = SafetyMonitor(SafetyConfig(**safety))
    r = make_route(route, VEH)
    runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE, arm=r.arms), clock=clock, watchdog=clock, route=r,
                    safety=mon, operator=OperatorGate(255, 191, mon.cfg.command_sysids))
    return runner, link, clock, mon


def cycles(runner, link, clock, n, hb=True, extra=None):
    for k in range(n):
        t = clock.now_ns() / 1e9
        if hb and k % 10 == 0:
            link.inject_msg(codec.vehicle_heartbeat(False))
        feed(link, t)
        if extra is not None:
            extra(link)
        runner.cycle()
        clock.advance_ns(PERIOD_NS)


def texts(link):
    return [m.text for m in link.sent_of("STATUSTEXT")]


def last_override(link):
    return [getattr(m, f"chan{i}_raw") for i in range(1, 7) for m in link.sent_of("RC_CHANNELS_OVERRIDE")[-1:]]


def test_no_heartbeat_no_flight_and_heartbeat_lost_is_failsafe():
    runner, link, clock, _ = make(heartbeat_timeout_s=0.5)
    cycles(runner, link, clock, 10, hb=False)
    assert runner.mode is Mode.WAIT_SENSORS
    cycles(runner, link, clock, 10)
    assert runner.mode is Mode.ACTIVE
    cycles(runner, link, clock, 60, hb=False)  # sensors keep coming, the heartbeat stops
    assert runner.mode is Mode.FAILSAFE and any("vehicle heartbeat" in t for t in texts(link))
    assert last_override(link) == [1500] * 6
    cycles(runner, link, clock, 99)
    assert runner.mode is Mode.FAILSAFE  # healthy for less than recover_s = 1 s: not yet
    cycles(runner, link, clock, 2)
    assert runner.mode is Mode.ACTIVE  # it recovers as a stale input does


def test_tracking_error_bound_latches_failsafe():
    runner, link, clock, mon = make(max_tracking_error_m=0.5)
    cycles(runner, link, clock, 10)
    assert runner.mode is Mode.ACTIVE

    def off_path(link):  # a position 2 m from the reference
        m = codec.sensor_messages(codec.SensorFrame(clock.now_ns() / 1e9, np.array([32.0, 0.0, 0.0]), np.eye(3),
                                                    np.zeros(3), np.zeros(3), 50.0), ["LOCAL_POSITION_NED"])[0]
        link.inject_msg(m)

    cycles(runner, link, clock, 2, extra=off_path)
    assert runner.mode is Mode.FAILSAFE and "tracking error" in runner.events[-1][1]
    cycles(runner, link, clock, 20)
    assert runner.mode is Mode.FAILSAFE and last_override(link) == [1500] * 6  # latched


def _cmd(command, p1, target=255):
    return mavlink2.MAVLink_command_long_message(target, 191, command, 0, p1, 0, 0, 0, 0, 0, 0)


def test_operator_commands_only_from_configured_systems():
    runner, link, clock, mon = make(command_sysids=(200,))
    cycles(runner, link, clock, 10)
    link.inject_msg(_cmd(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0), system=42, component=190)
    cycles(runner, link, clock, 1)
    ack = link.sent_of("COMMAND_ACK")[-1]
    assert ack.result == mavlink2.MAV_RESULT_DENIED and runner.mode is Mode.ACTIVE
    assert any("refused" in t for t in texts(link))
    link.inject_msg(_cmd(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0), system=200, component=190)
    cycles(runner, link, clock, 10)
    assert link.sent_of("COMMAND_ACK")[-1].result == mavlink2.MAV_RESULT_ACCEPTED
    assert runner.mode is Mode.FAILSAFE and last_override(link) == [1500] * 6  # held
    link.inject_msg(_cmd(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1), system=200, component=190)
    cycles(runner, link, clock, 102)  # recover_s = 1 s of healthy inputs after the release
    assert runner.mode is Mode.ACTIVE
    link.inject_msg(_cmd(mavlink2.MAV_CMD_DO_FLIGHTTERMINATION, 1), system=200, component=190)
    cycles(runner, link, clock, 1)
    assert runner._stop and runner.mode is Mode.FAILSAFE


def test_stall_watchdog_sends_only_neutral_while_the_loop_is_stuck():
    route = make_route("ardusub-lua", VEH)
    link = LockedLink(FakeLink())
    count = {"n": 0}
    wd = StallWatchdog(progress=lambda: count["n"], neutral=lambda: route.neutral(0.0), send=link.send,
                       timeout_s=0.05).start()
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.2:  # the loop runs: no neutral
            count["n"] += 1
            time.sleep(0.005)
        assert wd.fired == 0
        time.sleep(0.25)  # the loop stalls
        assert wd.fired >= 2 and wd.stalls == 1
        sent = link.sent
        assert sent and all(m.get_type() == "COMMAND_LONG" and m.command == 31011 and m.param1 == 500500 for m in sent)
        n = wd.fired
        count["n"] += 1
        time.sleep(0.03)
        assert wd.fired == n  # resumed: silent again
    finally:
        wd.stop()
