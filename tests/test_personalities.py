"""Plant personalities emulate the firmware side of each route (in process, on a simulated clock)."""
import math
import struct

import numpy as np
import pytest

from auv.wire.mavlink import Parser, mavlink2, new_codec, pack
from autopilot.routes.registry import make_route
from hil_plant.firmware.ardusub import ArduSubFirmware
from hil_plant.firmware.params import ParamTable, parse_param
from hil_plant.firmware.base import PwmOutputs
from hil_plant.firmware.px4 import Px4Firmware
from hil_plant.firmware.personalities import attach
from tests.test_autopilot_bad_input import VEH

CH = (1, 2, 3, 4, 5, 6)


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class Link:  # the parts of VehicleLink a firmware uses
    def __init__(self):
        self.armed, self.system_id = False, 1


def wire(msgs, sysid=255, compid=191):
    """Messages as the plant receives them (packed with our ids and parsed)."""
    mav, P = new_codec(sysid, compid), Parser()
    return [m2 for m in msgs for m2 in P.feed(pack(mav, m))]


def vehicle(cls=ArduSubFirmware, personality="ardusub", **params):
    clock, link = Clock(), Link()
    fw = cls(ParamTable(personality, params), link, clock, lambda s: None)
    return fw, PwmOutputs(fw, CH, clock), clock, link


def send(fw, clock, msgs, sysid=255):
    out = []
    for m in wire(msgs, sysid):
        r = fw.handle(m, clock())
        out += r or []
    out += fw.tick(clock())
    return out


RC_PASSTHROUGH = {f"SERVO{c}_FUNCTION": 50.0 + c for c in CH}
U = np.array([0.5, -0.5, 0.25, -0.25, 0.1, -0.1])


def test_ardusub_rc_override_reaches_passthrough_outputs_not_gated_by_arming():
    fw, out, clock, link = vehicle(**RC_PASSTHROUGH, FS_PILOT_TIMEOUT=1.0)
    assert out.target(0, False) is None  # nothing commanded yet: the plant holds its start
    send(fw, clock, make_route("ardusub-rc", VEH).command(U, True, 0))
    assert not link.armed
    assert out.target(0, False) == pytest.approx(U)
    assert fw.counters["override_accepted"] == 1


def test_ardusub_ignores_overrides_from_a_wrong_system_id():
    fw, out, clock, _ = vehicle(**RC_PASSTHROUGH)
    send(fw, clock, make_route("ardusub-rc", VEH, system_id=42).command(U, True, 0), sysid=42)
    assert fw.counters["override_wrong_sysid"] == 1 and out.target(0, False) is None
    fw2, out2, clock2, _ = vehicle(**RC_PASSTHROUGH, MAV_GCS_SYSID=40, MAV_GCS_SYSID_HI=45)  # 4.7 range
    send(fw2, clock2, make_route("ardusub-rc", VEH, system_id=42).command(U, True, 0), sysid=42)
    assert out2.target(0, False) == pytest.approx(U)


def test_ardusub_override_sticks_until_the_pilot_input_failsafe_then_neutral_and_disarm():
    fw, out, clock, link = vehicle(**RC_PASSTHROUGH, FS_PILOT_TIMEOUT=1.0, RC_OVERRIDE_TIME=0.5)
    link.armed = True
    send(fw, clock, make_route("ardusub-rc", VEH).command(U, True, 0))
    clock.t += 0.9  # past RC_OVERRIDE_TIME: the last value sticks (no receiver)
    assert send(fw, clock, []) == [] and out.target(0, True) == pytest.approx(U)
    clock.t += 0.2  # past FS_PILOT_TIMEOUT: RC 1-6 = 1500, disarm (FS_PILOT_INPUT 2)
    texts = [m.text for m in send(fw, clock, []) if m.get_type() == "STATUSTEXT"]
    assert "Lost manual control" in texts[0]
    assert out.target(0, False) == pytest.approx(np.zeros(6)) and not link.armed


def test_ardusub_without_pilot_failsafe_the_last_override_holds_for_ever():
    fw, out, clock, _ = vehicle(**RC_PASSTHROUGH, FS_PILOT_INPUT=0)
    send(fw, clock, make_route("ardusub-rc", VEH).command(U, True, 0))
    clock.t += 3600.0
    send(fw, clock, [])
    assert out.target(0, False) == pytest.approx(U)


def test_ardusub_override_fields_ignore_and_disable():
    fw, out, clock, _ = vehicle(**RC_PASSTHROUGH, RC_OVERRIDE_TIME=0)
    send(fw, clock, make_route("ardusub-rc", VEH).command(U, True, 0))
    assert fw.counters["override_disabled"] == 1 and out.target(0, False) is None
    fw, out, clock, _ = vehicle(**RC_PASSTHROUGH, SERVO7_FUNCTION=59.0)  # output 7 = RCIN9
    m = mavlink2.MAVLink_rc_channels_override_message(1, 1, 1600, 65535, *[65535] * 6, 0, *[0] * 9)
    send(fw, clock, [m])
    assert fw.pwm_of(1, clock()) == 1600 and fw.pwm_of(2, clock()) == 1500 and fw.pwm_of(7, clock()) == 1500


def test_joystick_manual_control_rewrites_the_override_channels():
    fw, out, clock, _ = vehicle(**RC_PASSTHROUGH)
    send(fw, clock, make_route("ardusub-rc", VEH).command(U, True, 0))
    send(fw, clock, [mavlink2.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0)])  # sticks centred
    assert fw.pwm_of(1, clock()) == 1500 and fw.pwm_of(3, clock()) == 1500  # our commands are gone


def test_do_set_servo_refused_on_motor_outputs_accepted_and_persistent_on_disabled():
    fw, out, clock, _ = vehicle()  # stock BlueROV: SERVO1-6_FUNCTION = motors 33-38
    r = send(fw, clock, make_route("ardusub-servo", VEH).command(U, True, 0))
    acks = [m for m in r if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 6 and all(a.result == mavlink2.MAV_RESULT_FAILED for a in acks)
    assert any("already in use" in m.text for m in r if m.get_type() == "STATUSTEXT")
    fw, out, clock, link = vehicle(**{f"SERVO{c}_FUNCTION": 0.0 for c in CH})
    r = send(fw, clock, make_route("ardusub-servo", VEH).command(U, True, 0))
    assert [m.result for m in r if m.get_type() == "COMMAND_ACK"] == [mavlink2.MAV_RESULT_ACCEPTED] * 6
    clock.t += 3600.0  # no timeout, not gated by arming or the pilot-input failsafe
    send(fw, clock, [])
    assert out.target(0, False) == pytest.approx(U)


def test_do_set_servo_on_a_passthrough_output_until_the_rc_input_moves():
    fw, out, clock, _ = vehicle(**RC_PASSTHROUGH)
    send(fw, clock, make_route("ardusub-servo", VEH).command(U, True, 0))
    assert fw.pwm_of(1, clock()) == 1700
    m = mavlink2.MAVLink_rc_channels_override_message(1, 1, 1505, *[65535] * 7, *[0] * 10)
    send(fw, clock, [m])
    assert fw.pwm_of(1, clock()) == 1700  # within the dead zone: still the servo value
    m = mavlink2.MAVLink_rc_channels_override_message(1, 1, 1600, *[65535] * 7, *[0] * 10)
    send(fw, clock, [m])
    assert fw.pwm_of(1, clock()) == 1600


LUA = {"SCR_ENABLE": 1.0, "FS_PILOT_INPUT": 1.0}


def test_lua_script_drives_outputs_with_its_timeout_then_holds_neutral():
    fw, out, clock, link = vehicle(**LUA, NNT_TIMEOUT=300.0)
    fw.mixer_pwm = lambda ch, now_s: 1580 if link.armed else 1500  # a mode in which the mixer thrusts by itself
    route = make_route("ardusub-lua", VEH)
    assert send(fw, clock, route.command(U, True, 0)) == [] and out.target(0, False) is None  # disarmed: ignored
    assert fw.counters["lua_ignored_disarmed"] == 1
    link.armed = True
    r = send(fw, clock, route.command(U, True, 0))
    assert not [m for m in r if m.get_type() == "COMMAND_ACK"]  # blocked by the script: not acknowledged
    assert out.target(0, True) == pytest.approx(U)
    clock.t += 0.29
    assert out.target(0, True) == pytest.approx(U)
    clock.t += 0.02  # NNT_TIMEOUT passed: the script holds neutral (NNT_FALLBACK 0), not the mixer's 1580
    assert out.target(0, True) == pytest.approx(np.zeros(6))
    clock.t += 1.0
    nv = [m for m in send(fw, clock, []) if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert nv and nv[0].name == "NNT_RX" and nv[0].value == 1
    assert out.target(0, True) == pytest.approx(np.zeros(6))
    link.armed = False  # NNT_ARMREQ 1: released, and a disarmed mixer is neutral
    assert fw.pwm_of(1, clock()) == 1500 and not fw.lua
    link.armed = True  # re-armed: the outputs are the mixer's again (the script holds nothing)
    assert fw.pwm_of(1, clock()) == 1580


def test_lua_script_filters_sysid_mask_and_refuses_whole_commands():
    fw, out, clock, link = vehicle(**LUA, NNT_CHMASK=float(0b111110), NNT_ARMREQ=0.0)
    route = make_route("ardusub-lua", VEH, system_id=42)
    send(fw, clock, route.command(U, True, 0), sysid=42)
    assert fw.counters["lua_ignored"] == 1 and out.target(0, False) is None  # NNT_SYSID 255
    (m,) = make_route("ardusub-lua", VEH).command(U, True, 0)
    send(fw, clock, [m])  # output 1 not in NNT_CHMASK: nothing of the command is applied
    assert fw.counters["lua_refused"] == 1 and out.target(0, False) is None
    m.param7 = float(0b111110)  # outputs 2..6: slots 1..5 = 1700 1300 1600 1400 1540 (1500 + 400 U)
    send(fw, clock, [m])
    assert [fw.pwm_of(c, clock()) for c in CH] == [1500, 1700, 1300, 1600, 1400, 1540]
    m.param1, m.param3 = 999999.0, math.nan  # slots 1, 2: 1999 (clamped); param3 carries slot 5: refused
    send(fw, clock, [m])
    assert fw.counters["lua_refused"] == 2 and fw.pwm_of(2, clock()) == 1700
    m.param3 = 540460.0
    send(fw, clock, [m])
    assert fw.pwm_of(2, clock()) == 1900 and fw.pwm_of(3, clock()) == 1900


def test_lua_old_layout_is_not_for_the_script():
    fw, out, clock, link = vehicle(**LUA)
    link.armed = True
    old = mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_USER_1, 0, 1900.0, *[1500.0] * 5,
                                                float(0x543210))
    assert fw.handle(wire([old])[0], clock()) is None  # not the script's: ArduSub answers UNSUPPORTED
    assert out.target(0, True) is None


def test_px4_actuator_set_persists_while_armed_disarmed_value_otherwise():
    fw, out, clock, link = vehicle(Px4Firmware, "px4", **{f"PWM_MAIN_FUNC{c}": 300.0 + c for c in CH})
    link.armed = True
    r = send(fw, clock, make_route("px4-actuator", VEH).command(U, True, 0))
    assert [m.result for m in r if m.get_type() == "COMMAND_ACK"] == [mavlink2.MAV_RESULT_ACCEPTED]
    clock.t += 3600.0
    assert out.target(0, True) == pytest.approx(U)  # no timeout
    link.armed = False
    assert out.target(0, False) == pytest.approx(np.zeros(6))  # PWM_MAIN_DIS 1500
    fw2, out2, clock2, link2 = vehicle(Px4Firmware, "px4")  # motors (101..): the actuator set does not reach them
    link2.armed = True
    send(fw2, clock2, make_route("px4-actuator", VEH).command(U, True, 0))
    assert out2.target(0, True) is None and fw2.pwm_of(1, clock2()) == 1500  # never left neutral


def test_param_table_read_list_remove_and_px4_bytewise():
    t = ParamTable("ardusub", {"SERVO1_FUNCTION": 33.0, "FS_GCS_ENABLE": None, "SCR_ENABLE": 1.0})
    assert "FS_GCS_ENABLE" not in t.values and t.get("NNT_TIMEOUT") == 300.0
    (rd,) = wire([mavlink2.MAVLink_param_request_read_message(1, 1, b"SERVO1_FUNCTION", -1)])
    (pv,) = t.answer(rd)
    assert pv.param_id == "SERVO1_FUNCTION" and pv.param_value == 33.0 and pv.param_count == len(t.names)
    (unknown,) = wire([mavlink2.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1)])
    assert t.answer(unknown) == []
    (lst,) = wire([mavlink2.MAVLink_param_request_list_message(1, 1)])
    assert len(t.answer(lst)) == len(t.names)
    px = ParamTable("px4")
    (pv,) = px.answer(wire([mavlink2.MAVLink_param_request_read_message(1, 1, b"PWM_MAIN_FUNC1", -1)])[0])
    assert pv.param_type == mavlink2.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 101  # the int32's bytes
    assert parse_param("servo1_function=33") == ("SERVO1_FUNCTION", 33.0)
    assert parse_param("FS_GCS_ENABLE=none") == ("FS_GCS_ENABLE", None)
    with pytest.raises(ValueError):
        parse_param("SERVO1_FUNCTION")


def test_firmware_personalities_run_lockstep_on_the_clock_they_are_given():
    """Lockstep: the firmware's millis() is plant time (the server passes it), so the RC override
    timeout and the pilot-input failsafe count frames, not wall seconds."""
    class Cfg:
        personality, mode, params, signing_key = "ardusub", "lockstep", {}, None
    t = [0.0]

    class Inner:
        armed, intervals, system_id = True, {}, 1

        def _set_hz(self, name, hz):
            self.intervals[name] = hz

    link, esc = attach(Cfg(), Inner(), None, CH, now=lambda: t[0])
    fw = link.firmware
    assert fw.boot_s == 0.0
    t[0] = 2.9
    assert not fw.tick(t[0])  # FS_PILOT_TIMEOUT 3 s of plant time: not yet
    t[0] = 3.0
    assert any(m.get_type() == "STATUSTEXT" for m in fw.tick(t[0])) and fw.pilot_failsafe
