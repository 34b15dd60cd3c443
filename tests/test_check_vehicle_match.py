"""The vehicle file against the vehicle (:mod:`autopilot.preflight.vehicle_match`) and ``run``'s gate
(:mod:`autopilot.preflight.gate`), against the plant's ArduSub / PX4 personalities (realtime) and on published facts.

The oracles: ``tests/data/published/autopilot-parameters.toml`` (ArduSub's FRAME_CONFIG values and the motors each
frame sets up, its flight modes, ArduPilot's and PX4's motor output functions, copied from their source), the
vehicle file's own thruster count and channels, and MAVLink's HEARTBEAT flags. The mismatches are made by
``--param`` on the plant (a frame or output the vehicle file does not describe), never by the code under test.
"""
import time

import pytest

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from autopilot.io.mavlink_link import MavlinkLink
from autopilot.preflight.check import params_of
from autopilot.preflight.gate import preflight_gate
from autopilot.preflight.vehicle_match import ARDUSUB_FRAMES, ARDUSUB_MODES, ardusub_motor, compare, px4_motor
from autopilot.routes.base import ERROR, OK, UNSAFE
from autopilot.routes.registry import make_route
from hil_plant.firmware.params import ParamTable
from hil_plant.firmware.personalities import ARDUSUB_MODES as PLANT_ARDUSUB_MODES
from tests.test_autopilot_bad_input import VEH
from tests.test_check import PUBLISHED, PX4, SF, SUB, _ardusub_names, end, plant, setup_params

N = len(VEH.thrusters)
CHANNELS = [t.channel for t in VEH.thrusters]
MODES = {k: v for k, v in SUB["modes"].items() if k != "source"}
FRAME_MOTORS = {int(k): v for k, v in SUB["frame_config"]["motors"].items()}
GATE_S = 5.0  # measured 1.0-2.3 s against the plant (first HEARTBEAT ≤ 1 s, then one round of answers; the
# rc route's two names ArduSub 4.5 does not have cost the 1.75 s retry window): bound with a margin for a loaded CI


def gate(route_name, personality, *params, accept=False, before=None, flight_mode=None):
    """``preflight_gate`` of ``route_name`` against a realtime plant with ``params``; ``before(link)`` runs first."""
    link = MavlinkLink("udpin:127.0.0.1:0", 255, 191, peer_system=1)
    extra = () if flight_mode is None else ("--flight-mode", str(flight_mode))
    p = plant(link.local_address[1], personality, *params, extra=extra)
    try:
        route = make_route(route_name, VEH)
        if before is not None:
            before(link)
        return preflight_gate(link, route, "vehicle file paper", accept_non_neutral_stop=accept, timeout_s=8.0,
                              thruster_names=[t.name for t in VEH.thrusters])
    finally:
        end(p)
        link.close()


def errors(readiness):
    return {f.what: f.detail for f in readiness.report.findings if f.level == ERROR}


# ------------------------------------------------------------------ published facts, no plant


def test_published_frames_and_modes_are_ardusubs():
    """FRAME_CONFIG → motors and the mode numbers as ArduSub defines them (the plant's table too)."""
    for fc, motors in FRAME_MOTORS.items():
        assert ARDUSUB_FRAMES[fc][1] == motors
    assert {v: k for k, v in ARDUSUB_MODES.items()} == MODES
    assert PLANT_ARDUSUB_MODES == ARDUSUB_MODES


def test_published_motor_functions():
    """SRV_Channel::is_motor: 33..40 and 82..85; PX4 output_functions.yaml: Motor 101.. (12)."""
    assert [ardusub_motor(f) for f in (SF["motor1"], SF["motor8"], SF["motor9"], SF["motor12"])] == [1, 8, 9, 12]
    assert ardusub_motor(SF["motor1"] - 1) is None and ardusub_motor(SF["rcin1"]) is None and ardusub_motor(0) is None
    assert px4_motor(PX4["motor1"]) == 1 and px4_motor(PX4["motor1"] + PX4["motors"] - 1) == PX4["motors"]
    assert px4_motor(PX4["motor1"] + PX4["motors"]) is None and px4_motor(PX4["actuator_set1"]) is None


@pytest.mark.parametrize("route_name", ["ardusub-rc", "ardusub-servo", "ardusub-lua"])
def test_published_every_parameter_the_comparison_reads_exists_in_ardusub(route_name):
    unknown = set(params_of(make_route(route_name, VEH))) - _ardusub_names() - {
        "NNT_ENABLE", "NNT_TIMEOUT", "NNT_SYSID", "NNT_CHMASK", "NNT_ARMREQ", "NNT_FALLBACK"}  # thrusters.lua's
    assert not unknown, sorted(unknown)


def test_published_every_parameter_the_comparison_reads_exists_in_px4():
    names = set(PX4["scalars"]) | {p.format(n=n) for p in PX4["output_patterns"] for n in range(1, PX4["outputs"] + 1)}
    assert not set(params_of(make_route("px4-actuator", VEH))) - names


def test_plant_frame_follows_its_vehicle_file():
    """The emulated firmware is set up for the plant's thrusters: FRAME_CONFIG with that many motors, Motor i + 1
    on thruster i's output, nothing else on a motor function; PX4 likewise."""
    for channels in ((1, 2, 3, 4, 5, 6), (1, 2, 3, 4, 5, 6, 7, 8), (2, 4, 6)):
        sub = ParamTable("ardusub", {}, channels=channels).values
        assert FRAME_MOTORS.get(int(sub["FRAME_CONFIG"]), 3) == len(channels)  # SIMPLEROV_3 (4) is not published
        motors = {n: ardusub_motor(sub[f"SERVO{n}_FUNCTION"]) for n in range(1, 17)}
        assert {n: m for n, m in motors.items() if m} == {c: i + 1 for i, c in enumerate(channels)}
        px4 = ParamTable("px4", {}, channels=channels).values
        assert px4["CA_ROTOR_COUNT"] == len(channels)
        assert {n: px4_motor(px4[f"PWM_MAIN_FUNC{n}"]) for n in range(1, 9) if px4_motor(px4[f"PWM_MAIN_FUNC{n}"])} \
            == {c: i + 1 for i, c in enumerate(channels)}


def _sub_params(**over):
    p = {"FRAME_CONFIG": float(SUB["frame_config"]["default"])}
    d = SUB["servo_range_defaults_us"]
    for n in range(1, 17):
        p[f"SERVO{n}_FUNCTION"] = float(SF["motor1"] + n - 1 if n <= N else SF["none"])
        p.update({f"SERVO{n}_MIN": float(d["min"]), f"SERVO{n}_MAX": float(d["max"]), f"SERVO{n}_TRIM": float(d["trim"])})
    p.update({"NNT_TIMEOUT": 300.0, "NNT_FALLBACK": 0.0})
    p.update(over)
    return p


def _compare(route_name, params, mode=MODES["MANUAL"], autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, **kw):
    found, stop = compare(make_route(route_name, VEH), params, autopilot=autopilot,
                          base_mode=mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode=mode, **kw)
    return {f.what: f for f in found}, stop


def test_compare_counts_every_published_frame():
    """Each published frame against the 6-thruster file: an error exactly when its motor count is not 6."""
    for fc, motors in FRAME_MOTORS.items():
        found, _ = _compare("ardusub-lua", _sub_params(FRAME_CONFIG=float(fc)))
        assert (found["FRAME_CONFIG"].level == ERROR) == (motors != N), (fc, found["FRAME_CONFIG"])
        if motors != N:
            assert f"{motors} motors" in found["FRAME_CONFIG"].detail and f"{N} thrusters" in found["FRAME_CONFIG"].detail


# ------------------------------------------------------------------ against the plant


@pytest.mark.realtime
def test_gate_match_is_ready_and_fast():
    t0 = time.monotonic()
    r = gate("ardusub-lua", "ardusub", *setup_params("ardusub-lua"))
    assert r.ready, r.text()
    assert not r.is_hil_plant
    assert r.elapsed_s < GATE_S and time.monotonic() - t0 < GATE_S + 3.0  # + the plant's start
    found = {f.what: f.level for f in r.report.findings}
    assert found["FRAME_CONFIG"] == OK and found["flight mode"] == OK and found["on link loss"] == OK
    print(f"gate {r.elapsed_s:.2f} s")


@pytest.mark.realtime
def test_gate_six_thruster_file_on_an_eight_motor_frame_is_not_ready():
    """A BlueROV2 Heavy (FRAME_CONFIG 2, Motor 7 and 8 on outputs 7 and 8) with the 6-thruster paper file."""
    heavy = PUBLISHED["ardusub"]["frame_config"]["motors"]["2"]
    r = gate("ardusub-lua", "ardusub", *setup_params("ardusub-lua"), "FRAME_CONFIG=2",
             f"SERVO7_FUNCTION={SF['motor1'] + 6}", f"SERVO8_FUNCTION={SF['motor1'] + 7}")
    assert not r.ready
    e = errors(r)
    assert f"{heavy} motors" in e["FRAME_CONFIG"] and f"{N} thrusters" in e["FRAME_CONFIG"]
    assert "Motor 7" in e["SERVO7_FUNCTION"] and "SERVO7_FUNCTION = 0" in e["SERVO7_FUNCTION"]
    assert any(r_.startswith("FRAME_CONFIG:") for r_ in r.reasons)


@pytest.mark.realtime
def test_gate_thruster_on_a_non_motor_output_and_a_pwm_range_mismatch():
    """Thruster 3 on an output that is disabled (SERVO3_FUNCTION 0) and thruster 2's ESC range 1000-2000."""
    r = gate("ardusub-lua", "ardusub", *setup_params("ardusub-lua"), "SERVO3_FUNCTION=0", "SERVO2_MIN=1000",
             "SERVO2_MAX=2000")
    e = errors(r)
    assert not r.ready
    assert f"set SERVO3_FUNCTION = {SF['motor1'] + 2}" in e["SERVO3_FUNCTION"] and VEH.thrusters[2].name in e["SERVO3_FUNCTION"]
    assert "1000/2000/1500" in e["SERVO2_MIN/MAX/TRIM"] and "SERVO2_MIN = 1100" in e["SERVO2_MIN/MAX/TRIM"]
    assert set(e) == {"SERVO3_FUNCTION", "SERVO2_MIN/MAX/TRIM"}, e


@pytest.mark.realtime
def test_gate_wrong_flight_mode_set_over_mavlink():
    """ALT_HOLD through MAV_CMD_DO_SET_MODE (the plant acknowledges it and reports the mode in its HEARTBEAT)."""
    acks = []

    def set_alt_hold(link):
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline and not acks:  # the plant sends to us once it runs
            link.send(codec._command_long(1, 1, mavlink2.MAV_CMD_DO_SET_MODE,
                                          float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(MODES["ALT_HOLD"])))
            if link.poll(0.2):
                acks.extend(m for m in link.read(200) if m.get_type() == "COMMAND_ACK"
                            and m.command == mavlink2.MAV_CMD_DO_SET_MODE)

    r = gate("ardusub-lua", "ardusub", *setup_params("ardusub-lua"), before=set_alt_hold)
    assert acks and acks[0].result == mavlink2.MAV_RESULT_ACCEPTED
    assert r.report.vehicle["custom_mode"] == MODES["ALT_HOLD"]
    assert not r.ready and "ALT_HOLD" in errors(r)["flight mode"] and "MANUAL" in errors(r)["flight mode"]


@pytest.mark.realtime
def test_gate_motor_detect_mode_refused_on_every_ardusub_route():
    r = gate("ardusub-rc", "ardusub", *setup_params("ardusub-rc"), flight_mode=MODES["MOTOR_DETECT"])
    assert not r.ready and "MOTOR_DETECT" in errors(r)["flight mode"]


@pytest.mark.realtime
def test_gate_lua_handing_back_to_the_mixer_needs_acceptance():
    r = gate("ardusub-lua", "ardusub", *setup_params("ardusub-lua"), "NNT_FALLBACK=1")
    assert not r.ready and set(errors(r)) == {"on link loss"}
    assert "ArduSub's mixer" in errors(r)["on link loss"] and "NNT_FALLBACK = 0" in errors(r)["on link loss"]
    assert r.report.stop["neutral"] is False and r.report.stop["after_s"] == pytest.approx(0.3)
    r = gate("ardusub-lua", "ardusub", *setup_params("ardusub-lua"), "NNT_FALLBACK=1", accept=True)
    assert r.ready, r.text()
    assert any(f.what == "on link loss" and f.level == UNSAFE for f in r.report.findings)


@pytest.mark.realtime
def test_gate_hil_route_on_ardusub_is_not_ready_and_on_the_plant_is():
    r = gate("hil", "ardusub")
    assert not r.ready and not r.is_hil_plant
    assert "ardusub-lua" in errors(r)["output route"] and "arm" in errors(r)["output route"]
    assert not any(f.what == "HIL vehicle" for f in r.report.findings)  # the route's own OK is replaced
    assert r.report.vehicle["hil"] is False  # the HEARTBEAT's MAV_MODE_FLAG_HIL_ENABLED
    r = gate("hil", "px4-hil")
    assert r.ready and r.is_hil_plant and r.report.vehicle["hil"] is True, r.text()


@pytest.mark.realtime
def test_gate_px4_extra_motor_and_rotor_count():
    r = gate("px4-actuator", "px4", *setup_params("px4-actuator"), f"PWM_MAIN_FUNC7={PX4['motor1'] + 6}",
             "CA_ROTOR_COUNT=8", accept=True)
    e = errors(r)
    assert set(e) == {"PWM_MAIN_FUNC7", "CA_ROTOR_COUNT"}, e
    assert "Motor 7" in e["PWM_MAIN_FUNC7"] and f"{N} thrusters" in e["CA_ROTOR_COUNT"]
    r = gate("px4-actuator", "px4", *setup_params("px4-actuator"), "PWM_MAIN_MIN3=1000")
    e = errors(r)
    assert "PWM_MAIN_MIN/MAX3" in e and "stop is 1450" in e["PWM_MAIN_MIN/MAX3"]  # (1000 + 1900) / 2
    assert "on link loss" in e  # no timeout, not accepted


def test_gate_takes_the_heartbeat_run_already_heard():
    """``run`` waited for the vehicle's HEARTBEAT before the gate: handed over (``heard``), the gate does not wait
    for another (it did: up to 1 s at ArduSub's rate). Oracle: on a silent link with a simulated clock, the gate
    without it is NOT READY for want of a heartbeat; with it, it asks for the route's parameters (what comes after
    the heartbeat) and has no heartbeat finding; a heartbeat from another component is not taken."""
    from autopilot.io.mavlink_link import FakeLink
    from autopilot.loop.clock import SimulatedClock

    route = make_route("ardusub-rc", VEH)
    hb = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19, 3, 3)
    for heard, waits in (([], True), ([hb], False), (["other"], True)):
        clock = SimulatedClock()
        link = FakeLink(clock=clock)
        msgs = []
        for h in heard:  # packed and parsed as a real link would give them
            link.inject_msg(hb, 1, 1 if h is hb else 2)
            msgs.extend(link.read())
        r = preflight_gate(link, route, "vehicle file paper", timeout_s=2.0, retries=1,
                           clock=lambda: clock.now_ns() * 1e-9, heard=msgs)
        kinds = [f.what for f in r.report.findings]
        assert ("heartbeat" in kinds) == waits, (heard, kinds)
        asked = [m for m in link.sent if m.get_type() in ("PARAM_REQUEST_READ", "PARAM_REQUEST_LIST")]
        assert bool(asked) != waits, (heard, len(asked))
