"""The HIL plant trips each failsafe in the vehicle's own messages, and ``autopilot run`` acts on it.

Unit part: :class:`hil_plant.link.vehicle_link.VehicleEvents` on plant time (messages, their fields,
when). End to end (lockstep, loopback UDP): ``hil-plant --leak-at`` / ``--battery-v`` / ``--ekf-bad-at``
/ ``--disarm-at`` against ``autopilot run`` with its default failsafes: the run's events name the
failsafe, and after the pilot's disarm the plant is never armed again.
"""
import json
import subprocess
import sys

import pytest

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from hil_plant.link.vehicle_link import VehicleEvents
from tests.test_hil_faults import ENV, _end, _plant
from tests.procs import free_udp_port as _port


def test_vehicle_events_on_plant_time():
    ev = VehicleEvents(battery_v=(16.0, 0.5), battery_pct=(50.0, 1.0), leak_at_s=3.0, ekf_bad=(2.0, 4.0),
                       disarm_at_s=5.0)
    seen = {}
    for k in range(0, 2600):  # 26 s at 100 Hz
        t = k / 100
        msgs, disarm = ev.step(t)
        for m in msgs:
            seen.setdefault(m.get_type(), []).append((t, m))
        if disarm:
            seen.setdefault("disarm", []).append((t, None))
    bat = seen["BATTERY_STATUS"]
    assert [t for t, _ in bat[:3]] == [0.0, 1.0, 2.0]  # 1 Hz
    assert bat[2][1].voltages[0] == 15000 and bat[2][1].battery_remaining == 48  # 16 − 0.5·2 V, 50 − 2 %
    ekf = {t: m.flags for t, m in seen["EKF_STATUS_REPORT"]}
    assert ekf[1.0] & mavlink2.EKF_POS_HORIZ_REL and ekf[2.0] & mavlink2.EKF_CONST_POS_MODE
    assert not ekf[3.0] & mavlink2.EKF_POS_HORIZ_REL and ekf[4.0] == codec.EKF_FLAGS_GOOD
    assert [t for t, _ in seen["STATUSTEXT"]] == [3.0, 23.0]  # ArduSub repeats it every 20 s
    assert seen["STATUSTEXT"][0][1].text == "Leak Detected"
    assert seen["STATUSTEXT"][0][1].severity == mavlink2.MAV_SEVERITY_CRITICAL
    assert seen["disarm"] == [(5.0, None)]  # once
    assert ev.sys_status(2.0).voltage_battery == 15000
    assert VehicleEvents().sys_status(1.0) is None and not VehicleEvents().any


CASES = {
    "leak": (["--leak-at", "1"], "vehicle leak: Leak Detected"),
    "battery": (["--battery-v", "13.5:0.5"], "13.00 V < 13.2 V"),  # 13.0 V in the 1 Hz reports at t = 1 s
    "ekf": (["--ekf-bad-at", "1:2"], "stale vehicle EKF (no VELOCITY_HORIZ, no POS_HORIZ_REL, CONST_POS_MODE)"),
    "disarm": (["--disarm-at", "1"], "pilot took over: vehicle disarmed"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_plant_trigger_through_autopilot_run(tmp_path, name):
    plant_args, words = CASES[name]
    port = _port()
    duration = "4" if name != "battery" else "3"
    # the debounce is on the wall clock (as the heartbeat timeout), and lockstep runs faster than that: 0 here
    extra = ["--battery-debounce", "0"] if name == "battery" else []
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                           "--lockstep", "--duration", duration, "--controller", "pid", "--exit-on-peer-loss",
                           "--log-dir", str(tmp_path / "ap"), *extra], env=ENV, stdin=subprocess.DEVNULL,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    plant = None
    try:
        assert "lockstep" in ap.stderr.readline()
        plant = _plant(port, "--mode", "lockstep", "--duration", duration, *plant_args)
        ap.wait(timeout=90)
        plant_log = plant.communicate(timeout=30)[1]
        s = json.loads((tmp_path / "ap" / "summary.json").read_text())
        events = [e[1] for e in s["events"]]
        assert any(words in e for e in events), events
        assert any(e.startswith("FAILSAFE") for e in events)
        if name == "ekf":  # recoverable: it flies again once the EKF is good
            assert any(e.startswith("ACTIVE: sensors resumed") for e in events), events
        if name == "disarm":
            after = plant_log.split("disarmed by the pilot", 1)[1]
            assert "armed" not in after.replace("disarmed", ""), plant_log  # never re-armed over the pilot
    finally:
        _end(ap, *([plant] if plant else []))


def test_mode_change_event_once_at_its_time():
    ev = VehicleEvents(mode_at=(2.5, 2))
    got = [(k / 100, m) for k in range(500) if (m := ev.mode_change(k / 100)) is not None]
    assert got == [(2.5, 2)] and ev.any


@pytest.mark.realtime
def test_a_pilot_mode_switch_on_the_ardusub_personality_stops_the_run_commanding(tmp_path):
    """The plant as ArduSub (a real vehicle to `run`: preflight, hold), the Lua route; the pilot switches
    MANUAL → ALT_HOLD at 3 s of plant time. The takeover failsafe latches: the events name the switch and
    the commands sent after it are all neutral (the route's neutral: 1500 µs on every slot)."""
    from auv.config import load_vehicle
    from autopilot.routes.ardusub_lua import LUA_COMMAND, decode_slots
    from autopilot.routes.registry import demo_plan

    port = _port()
    # the script obeys `run`'s id: the vehicle's system (1) with component 191 (autopilot.gcs.identity)
    setup = demo_plan("ardusub-lua", load_vehicle("bluerov"), system_id=1).route.vehicle_setup()
    params = [a for k, v in setup.items() for a in ("--param", f"{k}={v:g}")]
    plant = subprocess.Popen([sys.executable, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{port}", "--scenario",
                              "bluerov-helix", "--mode", "realtime", "--personality", "ardusub", "--duration", "12",
                              "--mode-change-at", "3:2", "--exit-with-parent", "--run-dir", str(tmp_path / "plant"),
                              *params], env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                           "--scenario", "bluerov-helix", "--vehicle", "bluerov", "--output", "ardusub-lua",
                           "--duration", "8", "--log-dir", str(tmp_path / "ap")], env=ENV,
                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        ap.wait(timeout=90)
        s = json.loads((tmp_path / "ap" / "summary.json").read_text())
        events = [e[1] for e in s["events"]]
        assert any("pilot took over: mode MANUAL -> ALT_HOLD" in e for e in events), events
        assert s["mode"] == "FAILSAFE"
        from autopilot.replay.recording import _load_recording
        rec = _load_recording(tmp_path / "ap")
        t_fs = next(t for t, e in s["events"] if "pilot took over" in e)
        lua = [c for c in rec.recorded if c.msgid == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG]
        after = [c for c in lua if c.stamp_ns / 1e9 > t_fs + 0.03]
        assert after, "the route keeps sending (neutral)"
        cmds = [c.msg for c in after if c.msg is not None and c.msg.command == LUA_COMMAND]
        assert cmds
        for m in cmds:
            slots = decode_slots([m.param1, m.param2, m.param3, m.param4, m.param5, m.param6], m.param7)
            assert slots and all(v == 1500 for v in slots.values()), slots
    finally:
        _end(ap, plant)
