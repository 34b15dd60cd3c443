"""Each output route flies paper-helix against its plant personality (``autopilot demo --output ROUTE``).

Lockstep (in CI): every route flies the plant in lockstep, its personality's firmware
emulation on plant time and a sync token ending each answer (autopilot.routes.base).
The route's own message semantics are all there (integer PWM, the ArduSub
override/servo/script handling, PX4's Actuator Set), the scheduling noise is not: every
error is compared with the hil route's within 5 %. (The ArduSub routes' whole-µs PWM
alone raised the peak velocity error 1.4-2.2x until the routes carried the rounding
residual forward: Route.pwm_of.)

Realtime (``-m slow``): the loop sees up to a period of transport and scheduling
delay that the lockstep run does not (the law is delay-sensitive: +5 ms ≈ 10× the
position error). Their bounds are therefore generous (3× the hil RMSE of ‖e1‖); the
measured numbers are printed (``pytest -s``) and reported in docs/first-dive.md.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from tests.procs import free_udp_port as _free_port

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
DURATION = "6"
_HIL = {}


def demo(tmp_path, output, *args, duration=DURATION):
    r = subprocess.run([sys.executable, "-m", "autopilot", "demo", "--duration", duration, "--json", "--output", output,
                        "--run-dir", str(tmp_path / f"{output}{''.join(args)}"), *args], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=180)
    assert r.returncode in (0, 1, 4), r.stderr  # 4: left the path (the flight tests below say how far)
    return json.loads(r.stdout), r.stderr


def hil(tmp_path, duration=DURATION):
    if duration not in _HIL:
        _HIL[duration] = demo(tmp_path, "hil", duration=duration)[0]
    return _HIL[duration]


LOCKSTEP_DURATION = "20"


@pytest.mark.parametrize("output", ["ardusub-rc", "ardusub-servo", "ardusub-lua", "px4-actuator"])
def test_route_flies_the_helix_in_lockstep_within_5_percent_of_hil(tmp_path, output):
    ref = hil(tmp_path, LOCKSTEP_DURATION)
    s, err = demo(tmp_path, output, duration=LOCKSTEP_DURATION)
    assert set(s) == set(ref)  # the same JSON keys as the hil demo
    assert s["mode"] == ref["mode"] == "lockstep"
    assert s["diverged_at_s"] is None, err[-2000:]
    pairs = {"UB e1": (s["ub"][0], ref["ub"][0]), "RMSE e1": (s["rmse"][0], ref["rmse"][0]),
             "UB e2": (s["ub"][1], ref["ub"][1]), "RMSE e2": (s["rmse"][1], ref["rmse"][1]),
             "UB e3": (s["ub"][2], ref["ub"][2]), "RMSE e3": (s["rmse"][2], ref["rmse"][2]),
             "position": (s["max_pos_err_last_half_m"], ref["max_pos_err_last_half_m"])}
    print(f"\n{output} lockstep: " + ", ".join(f"{k} {a:.5g} (hil {b:.5g})" for k, (a, b) in pairs.items()))
    for what, (a, b) in pairs.items():
        assert abs(a - b) <= 0.05 * b, f"{output}: {what} {a:.6g} vs hil {b:.6g}"


SERVO_FLAKY = pytest.mark.xfail(strict=False, reason=(
    "ardusub-servo: six separate DO_SET_SERVO per period (and six ACKs back) arrive at the plant spread over "
    "its 1 kHz sub-steps; at realtime a run can fall into a yaw limit cycle from the start transient and "
    "diverge (measured: 1 of 8 runs; the others RMSE e1 0.064-0.127 m)"))


# Deselected by default (slow): real-time tracking through a personality depends on how this shared
# machine schedules two processes, and the law is delay-sensitive. Measured on the 2-core CI machine,
# 10 s flights: without compensation 3 of 12 route flights left the path (px4-actuator 7 m, can 1.5 and
# 26 m, ardusub-servo 14.5 m); with --delay-compensation 0.0025 (the measured 2.4 ms from frame to
# command at the plant) 11 of 12 held 0.077-0.082 m, and px4-actuator failed once. Run with -m slow.
@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.parametrize("output", ["ardusub-rc", pytest.param("ardusub-servo", marks=SERVO_FLAKY), "ardusub-lua",
                                    "px4-actuator", "can"])
def test_route_flies_the_helix_against_its_personality(tmp_path, output):
    ref = hil(tmp_path)
    s, err = demo(tmp_path, output, "--realtime", "--delay-compensation", "0.0025")
    assert set(s) - {"can"} == set(ref)  # the same JSON keys as the hil demo (and the can route's counters)
    assert s["mode"] == "realtime" and ref["mode"] == "lockstep"
    print(f"\n{output}: RMSE e1 {s['rmse'][0]:.4f} m UB {s['ub'][0]:.4f} m  (hil lockstep {ref['rmse'][0]:.4f} / "
          f"{ref['ub'][0]:.4f}); ratio {s['rmse'][0] / ref['rmse'][0]:.3f}")
    assert s["diverged_at_s"] is None, err[-2000:]
    assert s["rmse"][0] <= 3.0 * ref["rmse"][0]
    assert s["max_pos_err_last_half_m"] <= 1.0


@pytest.mark.realtime
def test_killed_autopilot_ardusub_rc_outputs_neutral_within_fs_pilot_timeout(tmp_path):
    """The link drops mid-run (the autopilot dies, no goodbye): the pilot-input failsafe brings neutral."""
    from auv.config import load_vehicle
    from autopilot.routes.registry import demo_plan
    from hil_plant.truth_log import load_truth

    timeout_s = 0.5
    port = _free_port()
    setup = dict(demo_plan("ardusub-rc", load_vehicle("paper")).route.vehicle_setup(), FS_PILOT_TIMEOUT=timeout_s)
    args = ["--personality", "ardusub", *(a for k, v in setup.items() for a in ("--param", f"{k}={v:g}"))]
    plant = subprocess.Popen([sys.executable, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{port}", "--mode",
                              "realtime", "--duration", "4", "--run-dir", str(tmp_path), "--exit-with-parent", *args],
                             env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                           "--output", "ardusub-rc", "--controller", "pid", "--vehicle", "paper",
                           "--vehicle-is-simulated", "--skip-preflight",  # the plant's ArduSub: no HIL flag
                           "--log-dir", str(tmp_path / "autopilot")], env=ENV, cwd=ROOT,
                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0  # flying (ACTIVE), however long a loaded machine takes to start it
        while time.monotonic() < deadline and "ACTIVE: all sensors fresh" not in ap.stderr.readline():
            pass
        time.sleep(1.0)
        kill_ns = time.monotonic_ns()
        ap.send_signal(signal.SIGKILL)  # no shutdown: nothing says goodbye
        ap.wait(timeout=5)
        plant.wait(timeout=15)
    finally:
        for p in (ap, plant):
            if p.poll() is None:
                p.kill()
                p.wait()
    truth, _ = load_truth(tmp_path / "truth.npz")
    sent, cmd = truth["sent_ns"], truth["command"]
    before = cmd[sent < kill_ns]
    assert np.abs(before[-20:]).max() > 0.05  # it was flying
    after = cmd[sent > kill_ns + (timeout_s + 0.05) * 1e9]
    assert len(after) > 20 and np.abs(after).max() == 0.0  # neutral within FS_PILOT_TIMEOUT (+ one 50 Hz check)
    held = cmd[(sent > kill_ns + 0.05e9) & (sent < kill_ns + (timeout_s - 0.05) * 1e9)]
    assert np.abs(held).max() > 0.05  # until then the last override sticks (ArduSub's behaviour)
