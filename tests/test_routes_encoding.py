"""Output routes: wire encoding, neutral, clamps, thrust scale, the Lua message, and the loop's neutral on FAILSAFE/exit."""
import math
import struct

import numpy as np
import pytest

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from auv.config import load_vehicle
from autopilot.io.mavlink_link import FakeLink
from autopilot.loop.clock import SimulatedClock
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.loop.state import Mode
from autopilot.pipeline import ControlPipeline
from autopilot.routes.base import CheckContext
from autopilot.routes.registry import ROUTE_NAMES, DryRun, make_route
from autopilot.routes.ardusub_lua import LUA_COMMAND, SCRIPT_PARAMS, decode_slots, script_text
from hil_plant.firmware.params import SCRIPT_PARAM_DEFAULTS
from tests.test_autopilot_bad_input import PERIOD_NS, RATE, SC, VEH, feed

ACTUATOR_KINDS = {"HIL_ACTUATOR_CONTROLS", "RC_CHANNELS_OVERRIDE"}
ACTUATOR_COMMANDS = {mavlink2.MAV_CMD_DO_SET_SERVO, LUA_COMMAND, mavlink2.MAV_CMD_DO_SET_ACTUATOR,
                     mavlink2.MAV_CMD_COMPONENT_ARM_DISARM}


def actuator_messages(msgs):
    return [m for m in msgs if m.get_type() in ACTUATOR_KINDS
            or (m.get_type() == "COMMAND_LONG" and m.command in ACTUATOR_COMMANDS)]


def pwms_of(route, msgs):
    """Per-thruster PWM (µs) or normalised command decoded from a route's messages."""
    if route.name == "ardusub-rc":
        (m,) = msgs
        return [getattr(m, f"chan{i + 1}_raw") for i in range(route.n)]
    if route.name == "ardusub-servo":
        return {int(m.param1): m.param2 for m in msgs}
    if route.name == "ardusub-lua":
        (m,) = msgs
        by_output = decode_slots([m.param1, m.param2, m.param3, m.param4, m.param5, m.param6], m.param7)
        return [by_output[c] for c in route.channels]
    if route.name == "px4-actuator":
        (m,) = msgs
        return [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6][:route.n]
    (m,) = msgs
    return list(m.controls)


U = np.array([0.5, -0.5, 1.7, -3.0, math.nan, 0.0025])


def test_rc_override_channels_pwm_clamp_and_ignore_fields():
    r = make_route("ardusub-rc", VEH)
    (m,) = r.command(U, True, 0.0)
    # thruster i -> RC i+1, 1500 + 400 u, clamped to 1100..1900, NaN -> neutral, 1 us resolution
    assert [getattr(m, f"chan{i}_raw") for i in range(1, 7)] == [1700, 1300, 1900, 1100, 1500, 1501]
    assert m.chan7_raw == m.chan8_raw == 65535  # 1-8: UINT16_MAX = ignore
    assert all(getattr(m, f"chan{i}_raw") == 0 for i in range(9, 19))  # 9-18: 0 = ignore
    (n,) = r.neutral(0.0)
    assert [getattr(n, f"chan{i}_raw") for i in range(1, 7)] == [1500] * 6


def test_servo_one_command_per_output():
    r = make_route("ardusub-servo", VEH)
    msgs = r.command(U, True, 0.0)
    assert [m.command for m in msgs] == [mavlink2.MAV_CMD_DO_SET_SERVO] * 6
    assert {int(m.param1): m.param2 for m in msgs} == {1: 1700, 2: 1300, 3: 1900, 4: 1100, 5: 1500, 6: 1501}
    assert all(m.param2 == 1500 for m in r.neutral(0.0))


def test_lua_message_packs_two_slots_a_param_exactly_in_float32():
    r = make_route("ardusub-lua", VEH)
    (m,) = r.command(U, True, 0.0)
    assert m.command == 31011 and m.target_system == 1
    # PWM 1700 1300 1900 1100 1500 1501 on outputs 1..6 (param7 = 0b111111), two per param, by hand
    assert [m.param1, m.param2, m.param3] == [700300, 900100, 500501] and math.isnan(m.param4)
    assert m.param7 == 63
    for v in (m.param1, m.param2, m.param3, 999999.0, 65535.0):
        assert struct.unpack("<f", struct.pack("<f", v))[0] == v  # below 2^24: exact on the wire
    (n,) = r.neutral(0.0)
    assert [n.param1, n.param2, n.param3] == [500500] * 3


def _lua_levels(**over):
    r = make_route("ardusub-lua", VEH)
    params = {**r.vehicle_setup(), **over}
    params = {k: v for k, v in params.items() if v is not None}
    found = {}
    for f in r.check_params(params, CheckContext(system_id=255)):
        found.setdefault(f.what, set()).add(f.level)
    return found, r.vehicle_timeout_s(params)


def test_lua_check_wants_the_neutral_fallback_and_the_current_script():
    found, timeout = _lua_levels()
    assert found["NNT_FALLBACK"] == {"ok"} and timeout == 0.3  # the route's setup: neutral after 300 ms
    found, timeout = _lua_levels(NNT_FALLBACK=1.0)  # the mixer gets the outputs back: thrusts in DEPTH_HOLD
    assert found["NNT_FALLBACK"] == {"unsafe"} and timeout is None
    found, timeout = _lua_levels(NNT_FALLBACK=None)  # the older script: the old layout, the mixer after it
    assert found["NNT_FALLBACK"] == {"error"} and timeout is None


def test_px4_actuator_set_normalised_and_index():
    r = make_route("px4-actuator", VEH)
    (m,) = r.command(U, True, 0.0)
    assert m.command == mavlink2.MAV_CMD_DO_SET_ACTUATOR and m.param7 == 0
    assert [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6] == pytest.approx([0.5, -0.5, 1, -1, 0, 0.0025])
    (n,) = r.neutral(0.0)
    assert [n.param1, n.param2, n.param3, n.param4, n.param5, n.param6] == [0.0] * 6


def test_hil_route_is_the_old_message():
    r = make_route("hil", VEH)
    (m,) = r.command(np.full(6, 0.25), True, 1.5, lockstep=True)
    c = codec.decode_actuator_controls(m)
    assert c.armed and c.lockstep and c.time_us == 1_500_000 and list(c.controls[:6]) == [0.25] * 6


@pytest.mark.parametrize("name", ROUTE_NAMES)
def test_thrust_scale_limits_the_wire(name):
    veh = load_vehicle("bluerov")  # T200 table curves: the limit goes through the curve
    r = make_route(name, veh, thrust_scale=0.3)
    u = r.limit(np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0]))
    from mixers.curves import get_curve
    t = veh.thrusters[0]
    c = get_curve(t.curve, max_forward_N=t.max_forward_N, max_reverse_N=t.max_reverse_N)
    # the commands produce at most 30 % of each thruster's limits
    assert c.normalised_to_thrust(u[0]) == pytest.approx(0.3 * t.max_forward_N, abs=0.05)
    assert c.normalised_to_thrust(u[1]) == pytest.approx(-0.3 * t.max_reverse_N, abs=0.05)
    with pytest.raises(ValueError):
        make_route(name, veh, thrust_scale=1.5)


def test_lua_script_is_package_data_and_defaults_agree():
    text = script_text()
    assert "31011" in text and "set_output_pwm_chan_timeout" in text and "block_command" in text
    assert SCRIPT_PARAMS == SCRIPT_PARAM_DEFAULTS
    for name, default in SCRIPT_PARAMS.items():
        assert f'"{name[4:]}", {default:g})' in text  # param:add_param(KEY, i, "ENABLE", 1)


def test_route_limits():
    with pytest.raises(ValueError, match="unknown output route"):
        make_route("mavros", VEH)
    with pytest.raises(ValueError, match="distinct"):
        from dataclasses import replace
        thr = [replace(t, channel=1) for t in VEH.thrusters]
        make_route("hil", replace(VEH, thrusters=thr))


# ---------------------------------------------------------------- the loop with each route (simulated clock)


def _runner(name, **cfg):
    clock = SimulatedClock()
    link = FakeLink(clock=clock)
    pipe = ControlPipeline(VEH, SC, "pid", 1.0 / RATE, actuators="thrusters")
    route = make_route(name, VEH)
    runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE, arm=route.arms, **cfg), clock=clock, watchdog=clock,
                    route=route)
    return runner, link, clock, route


def _cycles(runner, link, clock, n, inject=True):
    for _ in range(n):
        if inject:
            feed(link, clock.now_ns() / 1e9)
        runner.cycle()
        clock.advance_ns(PERIOD_NS)


def _is_neutral(route, msgs):
    v = pwms_of(route, msgs)
    vals = list(v.values()) if isinstance(v, dict) else list(v)[:route.n]
    return all(x in (0.0, 1500) for x in vals)


MAVLINK_ROUTES = tuple(n for n in ROUTE_NAMES if n != "can")  # can: its commands go on the bus (test_can_loop)


@pytest.mark.parametrize("name", MAVLINK_ROUTES)
def test_sensor_link_drop_sends_route_neutral_within_three_periods_and_on_exit(name):
    runner, link, clock, route = _runner(name, recover=False)
    _cycles(runner, link, clock, 20)
    assert runner.mode is Mode.ACTIVE
    per_cycle = len(route.neutral(0.0))
    sent = actuator_messages(link.sent)
    assert not _is_neutral(route, [m for m in sent if m.get_type() != "COMMAND_LONG"
                                   or m.command != mavlink2.MAV_CMD_COMPONENT_ARM_DISARM][-per_cycle:])
    if name != "hil":
        assert not link.sent_of("HIL_ACTUATOR_CONTROLS")  # only the route's own messages
    link.sent.clear()
    _cycles(runner, link, clock, 3, inject=False)  # the vehicle goes silent
    assert runner.mode is Mode.FAILSAFE
    out = [m for m in actuator_messages(link.sent) if m.get_type() != "COMMAND_LONG"
           or m.command != mavlink2.MAV_CMD_COMPONENT_ARM_DISARM]
    assert len(out) == 3 * per_cycle and _is_neutral(route, out[-per_cycle:])
    link.sent.clear()
    runner.shutdown()
    out = [m for m in actuator_messages(link.sent) if m.get_type() != "COMMAND_LONG"
           or m.command != mavlink2.MAV_CMD_COMPONENT_ARM_DISARM]
    assert len(out) == 3 * per_cycle
    assert all(_is_neutral(route, out[i:i + per_cycle]) for i in range(0, len(out), per_cycle))


@pytest.mark.parametrize("name", ROUTE_NAMES)
def test_dry_run_sends_no_actuator_message_in_process(name):
    clock = SimulatedClock()
    link = FakeLink(clock=clock)
    pipe = ControlPipeline(VEH, SC, "pid", 1.0 / RATE, actuators="thrusters")
    route = DryRun(make_route(name, VEH))
    runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE, arm=False), clock=clock, watchdog=clock, route=route)
    _cycles(runner, link, clock, 30)
    assert runner.mode is Mode.ACTIVE and runner.log.n == 30
    _cycles(runner, link, clock, 3, inject=False)
    runner.shutdown()
    assert not actuator_messages(link.sent)
    assert route.suppressed >= 33 * len(route.route.neutral(0.0))
    assert link.sent_of("STATUSTEXT") and link.sent_of("HEARTBEAT")  # the operator still sees everything
