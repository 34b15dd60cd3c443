"""``autopilot check`` against plant personalities: a good configuration, misconfigurations, the exit status."""
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.preflight.check import firmware_version, run_check
from autopilot.io.mavlink_link import MavlinkLink
from autopilot.routes.registry import demo_plan, make_route
from tests.test_autopilot_bad_input import VEH

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
LISTEN = 0.8


def plant(port, personality, *params, duration=30):
    args = [a for p in params for a in ("--param", p)]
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


def check(route_name, personality, *params, system_id=255):
    link = MavlinkLink("udpin:127.0.0.1:0", system_id, 191, peer_system=1)
    p = plant(link.local_address[1], personality, *params)
    try:
        route = make_route(route_name, VEH, system_id=system_id)
        return run_check(link, route, 100.0, LISTEN, True, system_id=system_id)
    finally:
        end(p)
        link.close()


def setup_params(route_name):
    return [a for a in demo_plan(route_name, VEH).plant_args[2:] if a != "--param"]


def errors(rep):
    return {f.what: f.detail for f in rep.findings if f.level == "error"}


def test_firmware_version_decoding():
    assert firmware_version((4 << 24) | (5 << 16) | (7 << 8) | 255) == "4.5.7 official"
    assert firmware_version(0) == "unknown"


def test_check_good_ardusub_rc():
    rep = check("ardusub-rc", "ardusub", *setup_params("ardusub-rc"))
    assert rep.ok, rep.text()
    assert rep.vehicle["autopilot"] == "ArduPilot" and rep.vehicle["type"] == "submarine"
    assert rep.vehicle["firmware"] == "4.5.7 official"
    assert rep.local_position
    # ArduSub's slow defaults, then the loop rate once requested
    assert rep.streams_default_hz["ATTITUDE"] < 20 and "HIGHRES_IMU" not in rep.streams_default_hz
    assert rep.inputs["attitude"]["hz"] > 90 and rep.inputs["position"]["hz"] > 90
    assert rep.params["SERVO1_FUNCTION"] == 51 and rep.params["SYSID_MYGCS"] == 255
    assert rep.vehicle_timeout_s == 1.0  # FS_PILOT_TIMEOUT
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
    rep = check("px4-actuator", "px4", *setup_params("px4-actuator"))
    assert rep.ok, rep.text()
    assert rep.params["PWM_MAIN_FUNC1"] == 301  # decoded from PX4's bytewise integer encoding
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
