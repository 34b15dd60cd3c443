"""``autopilot check`` against plant personalities: a good configuration, misconfigurations, the exit status.

The plant's personalities are the project's own emulation of ArduSub and PX4, so they cannot show that the check
asks for the right things. The tests marked "published" stand on what the firmware itself defines:
``tests/data/published/autopilot-parameters.toml`` (parameter names, enum values and their meaning, copied from
ArduPilot's and PX4's source with the commit) and the MAVLink definitions (pymavlink's dialect, generated from
common.xml).
"""
import json
import os
import re
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from auv.wire.mavlink import mavlink2
from autopilot.preflight.check import firmware_version, run_check
from autopilot.io.mavlink_link import MavlinkLink
from autopilot.routes.ardusub_lua import SCRIPT_PARAMS, script_text
from autopilot.routes.base import ERROR, OK, UNSAFE, CheckContext
from autopilot.routes.registry import demo_plan, make_route
from tests.test_autopilot_bad_input import VEH

ROOT = Path(__file__).resolve().parents[1]
PUBLISHED = tomllib.loads((ROOT / "tests" / "data" / "published" / "autopilot-parameters.toml").read_text())
SUB, AP, PX4 = PUBLISHED["ardusub"], PUBLISHED["ardupilot"], PUBLISHED["px4"]
SF = AP["servo_function"]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
LISTEN = 0.8


def plant(port, personality, *params, duration=30, extra=()):
    args = [a for p in params for a in ("--param", p)] + list(extra)
    return subprocess.Popen([sys.executable, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{port}", "--mode",
                             "realtime", "--personality", personality, "--duration", str(duration),
                             "--exit-with-parent", "--no-wait-arm", *args],  # --no-wait-arm: a real vehicle does not hold
                            env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def end(p):
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def check(route_name, personality, *params, system_id=255, accept=False):
    link = MavlinkLink("udpin:127.0.0.1:0", system_id, 191, peer_system=1)
    p = plant(link.local_address[1], personality, *params)
    try:
        route = make_route(route_name, VEH, system_id=system_id)
        return run_check(link, route, 100.0, LISTEN, True, system_id=system_id, accept_non_neutral_stop=accept)
    finally:
        end(p)
        link.close()


def setup_params(route_name):
    """The route's vehicle setup as plant ``--param`` values; ardusub-lua with NNT_FALLBACK = 0 (neutral after
    NNT_TIMEOUT), which a thrusters.lua with that parameter has by default."""
    out = [a for a in demo_plan(route_name, VEH).plant_args[2:] if a != "--param"]
    if route_name == "ardusub-lua" and not any(a.startswith("NNT_FALLBACK=") for a in out):
        out.append("NNT_FALLBACK=0")
    return out


def errors(rep):
    return {f.what: f.detail for f in rep.findings if f.level == "error"}


def test_firmware_version_decoding():
    """AUTOPILOT_VERSION.flight_sw_version (common.xml): bytes major, minor, patch, FIRMWARE_VERSION_TYPE."""
    assert mavlink2.FIRMWARE_VERSION_TYPE_OFFICIAL == 255 and mavlink2.FIRMWARE_VERSION_TYPE_DEV == 0
    official = (4 << 24) | (5 << 16) | (7 << 8) | mavlink2.FIRMWARE_VERSION_TYPE_OFFICIAL
    assert firmware_version(official) == "4.5.7 official"
    assert firmware_version((1 << 24) | (14 << 16) | (3 << 8) | mavlink2.FIRMWARE_VERSION_TYPE_OFFICIAL) == \
        "1.14.3 official"
    assert firmware_version(0) == "unknown"


# ------------------------------------------------------------------ published: what ArduSub and PX4 define


def _ardusub_names() -> set[str]:
    names = set(SUB["scalars"]) | set(SUB["group_params"]) | set(SUB["renamed_in_4_7"])
    patterns = [SUB["servo_function_pattern"], *SUB["servo_range_patterns"]]
    return names | {p.format(n=n) for p in patterns for n in range(1, SUB["servo_channels"] + 1)}


def _script_param_names() -> set[str]:
    """The parameters thrusters.lua creates, read from the script: param:add_table(key, prefix, n) and
    param:add_param(key, index, name, default) (ArduPilot's scripting bindings)."""
    text = script_text()
    (prefix,) = re.findall(r'param:add_table\([^,]+,\s*"([A-Z_]+)"', text)
    return {prefix + name for name in re.findall(r'param:add_param\([^,]+,\s*\d+,\s*"([A-Z_]+)"', text)}


def _levels(route_name: str, params: dict) -> dict[str, set]:
    route = make_route(route_name, VEH)
    out: dict[str, set] = {}
    for f in route.check_params(params, CheckContext(system_id=255, autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA)):
        out.setdefault(f.what, set()).add(f.level)
    return out


@pytest.mark.parametrize("route_name", ["ardusub-rc", "ardusub-servo", "ardusub-lua"])
def test_published_every_parameter_an_ardusub_route_reads_exists_in_ardusub(route_name):
    """The names are ArduSub's (ArduSub/Parameters.cpp and its groups), or those thrusters.lua creates itself."""
    script = _script_param_names()
    assert script == set(SCRIPT_PARAMS)  # the Python side knows the script's parameters
    unknown = set(make_route(route_name, VEH).params_to_read()) - _ardusub_names() - script
    assert not unknown, f"{route_name} reads parameters ArduSub does not have: {sorted(unknown)}"


def test_published_every_parameter_the_px4_route_reads_exists_in_px4():
    names = set(PX4["scalars"]) | {p.format(n=n) for p in PX4["output_patterns"] for n in range(1, PX4["outputs"] + 1)}
    unknown = set(make_route("px4-actuator", VEH).params_to_read()) - names
    assert not unknown, sorted(unknown)


def test_published_rc_route_wants_the_rcin_passthrough_functions():
    """ardusub-rc sends RC_CHANNELS_OVERRIDE: thruster i must be on k_rcin<i> (51 + i − 1, SRV_Channel.h)."""
    route = make_route("ardusub-rc", VEH)
    setup = route.vehicle_setup()
    for i, c in enumerate(route.channels):
        assert setup[f"SERVO{c}_FUNCTION"] == SF["rcin1"] + i
    good = {f"SERVO{c}_FUNCTION": float(SF["rcin1"] + i) for i, c in enumerate(route.channels)}
    motors = {f"SERVO{c}_FUNCTION": float(SF["motor1"] + i) for i, c in enumerate(route.channels)}  # BlueROV stock
    assert all(_levels("ardusub-rc", good)[k] == {OK} for k in good)
    assert all(_levels("ardusub-rc", motors)[k] == {ERROR} for k in motors)


def test_published_pilot_input_failsafe_levels_follow_ardusub():
    """FS_PILOT_INPUT 0 (Disabled) leaves the outputs as they are after a link loss: unsafe; 1 (Warn Only) and
    2 (Disarm) both neutralise the controls after FS_PILOT_TIMEOUT (failsafe.cpp), whose published range ends at
    3.0 s: above it the check warns as unsafe."""
    fs = SUB["fs_pilot_input"]
    base = {"FS_PILOT_TIMEOUT": fs["timeout_default_s"]}
    assert UNSAFE in _levels("ardusub-rc", {**base, "FS_PILOT_INPUT": float(fs["disabled"])})["FS_PILOT_INPUT"]
    for v in (fs["warn_only"], fs["disarm"]):
        lv = _levels("ardusub-rc", {**base, "FS_PILOT_INPUT": float(v)})
        assert lv["FS_PILOT_INPUT"] == {OK} and "FS_PILOT_TIMEOUT" not in lv
    lv = _levels("ardusub-rc", {"FS_PILOT_INPUT": float(fs["disarm"]), "FS_PILOT_TIMEOUT": fs["timeout_max_s"] + 1})
    assert lv["FS_PILOT_TIMEOUT"] == {UNSAFE}
    assert make_route("ardusub-rc", VEH).vehicle_timeout_s({"FS_PILOT_INPUT": 2.0, "FS_PILOT_TIMEOUT": 1.5}) == 1.5
    assert make_route("ardusub-rc", VEH).vehicle_timeout_s({"FS_PILOT_INPUT": 0.0, "FS_PILOT_TIMEOUT": 1.5}) is None


def test_published_rc_override_time_zero_disables_overrides():
    """RC_OVERRIDE_TIME: "0 will disable RC overrides" (an error for this route); the default 3.0 s is fine."""
    rot = AP["rc_override_time"]
    assert _levels("ardusub-rc", {"RC_OVERRIDE_TIME": rot["disables"]})["RC_OVERRIDE_TIME"] == {ERROR}
    assert ERROR not in _levels("ardusub-rc", {"RC_OVERRIDE_TIME": rot["default_s"]})["RC_OVERRIDE_TIME"]


def test_published_lua_route_needs_lua_scripting():
    """SCR_ENABLE: 0 None, 1 Lua Scripts."""
    assert make_route("ardusub-lua", VEH).vehicle_setup()["SCR_ENABLE"] == AP["scr_enable"]["lua"]
    assert ERROR in _levels("ardusub-lua", {"SCR_ENABLE": float(AP["scr_enable"]["none"])})["SCR_ENABLE"]


def _do_set_servo_accepted() -> set[int]:
    out = set()
    for name in AP["do_set_servo"]["accepted"]:
        if ".." in name:
            a, b = name.split("..")
            out |= set(range(SF[a], SF[b] + 1))
        else:
            out.add(SF[name])
    return out


def _servo_route_refuses(function: int) -> bool:
    return ERROR in _levels("ardusub-servo", {"SERVO1_FUNCTION": float(function)})["SERVO1_FUNCTION"]


def test_published_servo_route_refuses_motor_outputs_and_accepts_passthrough():
    """ArduPilot's do_set_servo refuses the motor functions (33–40) and accepts 0, 1 and RCIN1–16 (51–66)."""
    for f in range(SF["motor1"], SF["motor8"] + 1):
        assert _servo_route_refuses(f), f
    for f in [SF["none"], SF["manual"], *range(SF["rcin1"], SF["rcin16"] + 1)]:
        assert not _servo_route_refuses(f), f
    assert make_route("ardusub-servo", VEH).vehicle_setup()["SERVO1_FUNCTION"] == SF["none"]


@pytest.mark.xfail(strict=True, reason="autopilot/routes/ardusub_servo.py SERVO_ALLOWED_FUNCTIONS = {0, 1, 51..66} "
                                       "misses SprayerPump 22, SprayerSpinner 23 and Gripper 28, on which ArduPilot's "
                                       "AP_ServoRelayEvents::do_set_servo accepts DO_SET_SERVO")
def test_published_servo_route_refuses_exactly_what_ardupilot_refuses():
    accepted = _do_set_servo_accepted()
    wrong = [f for f in range(SF["last"] + 1) if _servo_route_refuses(f) == (f in accepted)]
    assert not wrong, f"check disagrees with do_set_servo on SERVOn_FUNCTION {wrong}"


def test_published_px4_route_wants_the_actuator_set_functions():
    """px4-actuator sends MAV_CMD_DO_SET_ACTUATOR (187, common.xml): output c must carry Actuator Set i + 1,
    PWM_MAIN_FUNCc = 301 + i (output_functions.yaml: start 301, count 6)."""
    assert mavlink2.MAV_CMD_DO_SET_ACTUATOR == 187
    route = make_route("px4-actuator", VEH)
    assert len(route.channels) <= PX4["actuator_sets"]
    setup = route.vehicle_setup()
    for i, c in enumerate(route.channels):
        assert setup[f"PWM_MAIN_FUNC{c}"] == PX4["actuator_set1"] + i
    wrong = {f"PWM_MAIN_FUNC{c}": 101.0 + i for i, c in enumerate(route.channels)}  # Motor 1.. (PX4 101+)
    assert all(_levels("px4-actuator", wrong)[k] == {ERROR} for k in wrong)


def test_check_good_ardusub_rc():
    rep = check("ardusub-rc", "ardusub", *setup_params("ardusub-rc"))
    assert rep.ok, rep.text()
    assert rep.vehicle["autopilot"] == "ArduPilot" and rep.vehicle["type"] == "submarine"
    assert rep.vehicle["firmware"] == "4.5.7 official"
    assert rep.local_position
    # ArduSub's slow defaults, then the loop rate once requested
    assert rep.streams_default_hz["ATTITUDE"] < 20 and "HIGHRES_IMU" not in rep.streams_default_hz
    assert rep.inputs["attitude"]["hz"] > 90 and rep.inputs["position"]["hz"] > 90
    assert rep.params["SERVO1_FUNCTION"] == SF["rcin1"] and rep.params["SYSID_MYGCS"] == 255
    assert rep.vehicle_timeout_s == 1.0  # FS_PILOT_TIMEOUT
    # The emulated ArduSub 4.5.7 answers only parameters ArduSub has, and not the 4.7 names
    answered = {k for k, v in rep.params.items() if v is not None}
    assert answered <= _ardusub_names() and not answered & set(SUB["renamed_in_4_7"])
    print(rep.text())


def test_check_misconfigured_ardusub_rc_wrong_sysid_no_passthrough_no_position():
    rep = check("ardusub-rc", "ardusub", *setup_params("ardusub-rc"), "SERVO1_FUNCTION=33", "SYSID_MYGCS=200",
                "POSITION_SOURCE=0", "FS_PILOT_INPUT=0")
    assert not rep.ok
    e = errors(rep)
    assert "must be 51" in e["SERVO1_FUNCTION"]
    assert "ignores RC_CHANNELS_OVERRIDE from us" in e["ground-station id"] and "200" in e["ground-station id"]
    assert "position source" in e["LOCAL_POSITION_NED"]
    unsafe = {f.what for f in rep.findings if f.level == "unsafe"}
    assert "FS_PILOT_INPUT" in unsafe and rep.vehicle_timeout_s is None
    print(rep.text())


def test_check_ardusub_servo_refused_function_and_no_timeout():
    rep = check("ardusub-servo", "ardusub")  # stock: motor functions on the thruster outputs
    e = errors(rep)
    assert all(f"SERVO{c}_FUNCTION" in e for c in range(1, 7)) and "refuses DO_SET_SERVO" in e["SERVO1_FUNCTION"]
    assert any(f.what == "output timeout" and f.level == "unsafe" for f in rep.findings)


def test_check_lua_script_missing_then_good():
    rep = check("ardusub-lua", "ardusub")
    assert "SCR_ENABLE" in errors(rep) and "not running" in errors(rep)["thrusters.lua"]
    rep = check("ardusub-lua", "ardusub", *setup_params("ardusub-lua"))
    assert rep.ok, rep.text()
    assert rep.vehicle_timeout_s == pytest.approx(0.3)


def test_check_px4_actuator_good_and_wrong_firmware():
    rep = check("px4-actuator", "px4", *setup_params("px4-actuator"), accept=True)  # no timeout: accepted
    assert rep.ok, rep.text()
    assert any(f.what == "on link loss" and f.level == UNSAFE for f in rep.findings)
    assert rep.params["PWM_MAIN_FUNC1"] == PX4["actuator_set1"]  # decoded from PX4's bytewise integer encoding
    rep = check("px4-actuator", "ardusub")
    assert "needs PX4" in errors(rep)["firmware"]


def test_check_cli_exit_status_and_json():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    p = plant(port, "ardusub", *setup_params("ardusub-rc"), "SERVO3_FUNCTION=35")
    try:
        r = subprocess.run([sys.executable, "-m", "autopilot", "check", "--connect", f"udpin:127.0.0.1:{port}",
                            "--output", "ardusub-rc", "--listen", str(LISTEN), "--json"], env=ENV, cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    finally:
        end(p)
    assert r.returncode == 1, r.stderr
    d = json.loads(r.stdout)
    assert not d["ok"] and any(e.startswith("SERVO3_FUNCTION: is 35, must be 53") for e in d["errors"])
