"""Each failsafe through the loop: its trigger message in, neutral out within 3 periods, and latched or recovering.

The loop runs cycle by cycle on a simulated clock through the in-memory FakeLink, fed a vehicle
exactly on the paper helix (tests/test_autopilot_bad_input.py). "Neutral" is read off the wire:
the HIL_ACTUATOR_CONTROLS the loop sent in that cycle, decoded (not armed, every control zero).
"""
import numpy as np
import pytest

from auv.path import reference_of
from auv.wire import mavlink as codec
from auv.wire.mavlink import SensorFrame, mavlink2
from autopilot.io.mavlink_link import FakeLink
from autopilot.loop.clock import SimulatedClock
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.loop.state import Mode
from autopilot.pipeline import ControlPipeline
from autopilot.safety.config import SafetyConfig
from autopilot.safety.monitor import SafetyMonitor
from tests.test_autopilot_bad_input import PERIOD_NS, RATE, SC, VEH, feed

M = mavlink2
WITHIN = 3  # periods from the trigger message to neutral (the bound)


def ardusub_heartbeat(armed: bool, mode: int = 19):
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode,
                                       M.MAV_STATE_ACTIVE, 3)


class Vehicle:
    """The loop, its link, and a vehicle that sends a heartbeat every 10 cycles and the helix every cycle."""

    def __init__(self, **safety):
        self.clock = SimulatedClock()
        self.link = FakeLink(clock=self.clock)
        pipe = ControlPipeline(VEH, SC, "pid", 1.0 / RATE, actuators="thrusters")
        self.mon = SafetyMonitor(SafetyConfig(**safety), vehicle_component=1)
        self.runner = Runner(self.link, pipe, VEH, RunnerConfig(rate_hz=RATE), clock=self.clock,
                             watchdog=self.clock, safety=self.mon)
        self.armed, self.mode = False, 19
        self.neutral: list[bool] = []  # per cycle: the command sent was neutral
        self.modes: list[Mode] = []
        self.k = 0

    def now(self) -> float:
        return self.clock.now_ns() / 1e9

    def cycles(self, n: int, extra=None) -> None:
        for _ in range(n):
            if self.k % 10 == 0:
                self.link.inject_msg(ardusub_heartbeat(self.armed, self.mode))
            feed(self.link, self.now())
            if extra is not None:
                extra(self)
            before = len(self.link.sent)
            self.runner.cycle()
            cmds = [codec.decode_actuator_controls(m) for m in self.link.sent[before:]
                    if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
            self.neutral.append(not cmds[-1].armed and not np.any(cmds[-1].controls))
            self.modes.append(self.runner.mode)
            self.clock.advance_ns(PERIOD_NS)
            self.k += 1

    def texts(self) -> list[str]:
        """What the loop announced (in full: STATUSTEXT carries the first 50 bytes of each)."""
        return [t for _, t in self.runner.events]

    def arm_requests(self) -> int:
        return sum(1 for m in self.link.sent_of("COMMAND_LONG")
                   if m.command == M.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 1)


def fly_then_trigger(v: Vehicle, trigger) -> int:
    """Fly 50 cycles (ACTIVE, not neutral), inject ``trigger(v)`` once before the next cycle; its index."""
    v.cycles(50)
    assert v.runner.mode is Mode.ACTIVE and not any(v.neutral[20:]), "the loop must fly before the trigger"
    k0 = v.k
    v.cycles(1, extra=trigger)
    return k0


def assert_neutral_within(v: Vehicle, k0: int, latched: bool, hold_cycles: int = 100) -> int:
    v.cycles(hold_cycles)
    first = next(i for i in range(k0, len(v.neutral)) if v.neutral[i])
    assert first - k0 < WITHIN, f"neutral {first - k0} periods after the trigger"
    if latched:
        assert all(v.neutral[first:]) and v.modes[-1] is Mode.FAILSAFE
    return first - k0


LATCHED = {
    "battery": (dict(battery_debounce_s=0.0),
                lambda v: v.link.inject_msg(M.MAVLink_sys_status_message(0, 0, 0, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0)),
                "battery 12.00 V < 13.2 V"),
    "battery_status": (dict(battery_debounce_s=0.0),
                       lambda v: v.link.inject_msg(M.MAVLink_battery_status_message(
                           0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LION, 32767,
                           [3000, 3000, 3000, 3000] + [0xFFFF] * 6, -1, -1, -1, -1)),
                       "battery 0 12.00 V"),
    "leak": ({}, lambda v: v.link.inject_msg(M.MAVLink_statustext_message(M.MAV_SEVERITY_CRITICAL, b"Leak Detected",
                                                                          0, 0)),
             "vehicle leak: Leak Detected"),
    "mode": ({}, lambda v: setattr(v, "mode", 2) or v.link.inject_msg(ardusub_heartbeat(v.armed, 2)),
             "pilot took over: mode MANUAL -> ALT_HOLD"),
    "fence": (dict(max_tracking_error_m=None, fence_half_m=(1.0, 1.0, None)),
              lambda v: v.link.inject_msg(codec.sensor_messages(SensorFrame(
                  v.now(), reference_of(SC)(v.now())[0] + np.array([0.0, 1.5, 0.0]), np.eye(3), np.zeros(3),
                  np.zeros(3), 50.0), ["LOCAL_POSITION_NED"])[0]),
              "fence: east"),
    "depth": (dict(max_depth_m=55.0),
              lambda v: v.link.inject_msg(codec.sensor_messages(SensorFrame(
                  v.now(), np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), 60.0), ["SCALED_PRESSURE"])[0]),
              "depth 60.00 m > max 55 m"),
}


@pytest.mark.parametrize("name", sorted(LATCHED))
def test_latched_failsafe_neutral_within_three_periods(name):
    safety, trigger, words = LATCHED[name]
    v = Vehicle(**safety)
    k0 = fly_then_trigger(v, trigger)
    assert_neutral_within(v, k0, latched=True)
    assert words in v.mon.latched
    assert any(words in t for t in v.texts()), "the failsafe must be announced"


def test_pilot_disarm_stops_us_and_we_do_not_rearm():
    v = Vehicle()
    v.armed = True  # the vehicle is armed (by us or the pilot) when the loop engages
    k0 = fly_then_trigger(v, lambda v: setattr(v, "armed", False) or v.link.inject_msg(ardusub_heartbeat(False)))
    arms_before = v.arm_requests()
    assert_neutral_within(v, k0, latched=True, hold_cycles=300)  # 3 s: the old loop re-armed every 0.5 s
    assert v.arm_requests() == arms_before
    assert v.mon.latched == "pilot took over: vehicle disarmed"
    assert any("pilot took over: vehicle disarmed" in t for t in v.texts())


def test_without_the_takeover_failsafe_the_loop_rearms_over_the_pilot():
    """The hazard the takeover failsafe removes (so the test above can fail)."""
    v = Vehicle(takeover=False)
    v.armed = True
    fly_then_trigger(v, lambda v: setattr(v, "armed", False) or v.link.inject_msg(ardusub_heartbeat(False)))
    arms_before = v.arm_requests()
    v.cycles(300)
    assert v.arm_requests() - arms_before >= 5 and v.runner.mode is Mode.ACTIVE


def test_ekf_unusable_is_neutral_within_three_periods_and_recovers():
    v = Vehicle()
    bad = M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT | M.EKF_POS_VERT_ABS | M.EKF_CONST_POS_MODE
    k0 = fly_then_trigger(v, lambda v: v.link.inject_msg(M.MAVLink_ekf_status_report_message(bad, .1, .1, .1, .1, 0)))
    assert_neutral_within(v, k0, latched=False, hold_cycles=30)
    assert all(v.neutral[k0 + WITHIN:]) and v.runner.mode is Mode.FAILSAFE and v.mon.latched is None
    assert any("stale vehicle EKF (no VELOCITY_HORIZ, no POS_HORIZ_REL, CONST_POS_MODE)" in t for t in v.texts())
    good = M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT | M.EKF_POS_HORIZ_REL | M.EKF_POS_VERT_ABS
    v.cycles(1, extra=lambda v: v.link.inject_msg(M.MAVLink_ekf_status_report_message(good, .1, .1, .1, .1, 0)))
    v.cycles(110)  # recover_s = 1 s of healthy inputs
    assert v.runner.mode is Mode.ACTIVE and not v.neutral[-1]  # recoverable: flies again


def test_battery_debounce_through_the_loop():
    v = Vehicle(battery_debounce_s=0.1)
    low = lambda v: v.link.inject_msg(M.MAVLink_sys_status_message(0, 0, 0, 0, 12500, -1, -1, 0, 0, 0, 0, 0, 0))  # noqa
    v.cycles(50)
    k_first = v.k
    v.cycles(10, extra=low)  # 0.09 s of low readings: still flying
    assert v.runner.mode is Mode.ACTIVE and not any(v.neutral[k_first:])
    k0 = v.k
    v.cycles(1, extra=low)  # the reading 0.1 s after the first low one
    assert_neutral_within(v, k0, latched=True)
    assert any("battery low (battery 12.50 V < 13.2 V)" in t for t in v.texts())  # warned at the first
