"""The HIL plant trips each failsafe in the vehicle's own messages, and ``autopilot run`` acts on it.

Unit part: :class:`hil_plant.link.vehicle_link.VehicleEvents` on plant time (messages, their fields,
when). End to end (lockstep, loopback UDP): ``hil-plant --leak-at`` / ``--battery-v`` / ``--ekf-bad-at``
/ ``--disarm-at`` against ``autopilot run`` with its default failsafes: the run's events name the
failsafe, and after the pilot's disarm the plant is never armed again.
"""
import json
import socket
import subprocess
import sys

import pytest

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from hil_plant.link.vehicle_link import VehicleEvents
from tests.test_hil_faults import ENV, _end, _plant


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


def _port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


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
