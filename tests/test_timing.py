"""Timing measured online (autopilot/timing/, autopilot/loop/timing.py): clock offset, sensor age, command delay.

Synthetic links with known delays on simulated time: the estimators must recover what was put in.
"""
import dataclasses
import math

import numpy as np
import pytest

from autopilot.timing.clock_sync import ClockSync
from autopilot.timing.delays import CommandDelay, LoopDelay


def _exchange(sync, t_ours_s, offset_s, up_s, down_s, answer_wait_s=0.0):
    """One TIMESYNC round trip: request at our t, vehicle answers after ``up`` (+ ``wait``), back after ``down``."""
    ts1 = round(t_ours_s * 1e9)
    tc1 = round((t_ours_s + up_s + answer_wait_s + offset_s) * 1e9)
    return sync.answer(tc1, ts1, round((t_ours_s + up_s + answer_wait_s + down_s) * 1e9))


def test_clock_offset_within_half_the_best_round_trip():
    rng = np.random.default_rng(1)
    sync = ClockSync()
    offset = 1234.5678
    for k in range(40):
        _exchange(sync, 10.0 + 0.5 * k, offset, 2e-4 + rng.exponential(2e-3), 2e-4 + rng.exponential(2e-3))
    e = sync.estimate()
    assert abs(e.offset_s - offset) <= e.uncertainty_s + 1e-9
    assert e.uncertainty_s < 1e-3  # the best of 16 exchanges (queueing adds up to a few ms to a leg)
    assert sync.to_local_s(offset + 20.0) == pytest.approx(20.0, abs=e.uncertainty_s)


def test_clock_sync_ignores_stale_answers_and_restarts_on_a_jump():
    sync = ClockSync(max_rtt_s=0.5)
    assert not sync.answer(5_000_000_000, 1_000_000_000, 2_000_000_000)  # 1 s round trip: stale
    assert not sync.answer(0, 1, 2)  # tc1 = 0 is a request, not an answer
    for k in range(5):
        _exchange(sync, 1.0 + k, 100.0, 1e-4, 1e-4)
    for k in range(3):  # the vehicle rebooted: its clock is 100 s behind now
        _exchange(sync, 10.0 + k, 0.0, 1e-4, 1e-4)
    assert sync.resets == 1
    assert sync.estimate().offset_s == pytest.approx(0.0, abs=1e-4)


def _pwm(k: int) -> dict[int, float]:
    return {1: 1500.0 + 37 * math.sin(0.3 * k), 2: 1500.0 + 29 * math.cos(0.21 * k), 3: 1480.0 + (k % 7)}


@pytest.mark.parametrize("delay_s, report_period_s", [(0.0023, None), (0.031, None), (0.0504, None),
                                                      (0.012, 0.02)])
def test_command_delay_recovered_within_2_ms(delay_s, report_period_s):
    """Commands every 10 ms; the vehicle applies each ``delay`` later and reports on change (the HIL plant) or
    every ``report_period`` (ArduSub streams SERVO_OUTPUT_RAW at a fixed rate)."""
    cd = CommandDelay()
    dt = 0.01
    times = [k * dt for k in range(400)]
    for k, t in enumerate(times):
        cd.sent(t, _pwm(k))
        if report_period_s is None:
            cd.reported(t + delay_s, {c: round(v) for c, v in _pwm(k).items()})  # the vehicle rounds to 1 µs
    if report_period_s is not None:
        for j in range(int(4.0 / report_period_s)):
            tr = 0.0013 + j * report_period_s
            k = math.floor((tr - delay_s) / dt + 1e-9)  # the command acting at tr
            if k >= 0:
                cd.reported(tr, {c: round(v) for c, v in _pwm(k).items()})
    est, half = cd.estimate()
    if report_period_s is None:  # reported on change: the ±2 ms of issue 12, and a tight spread
        assert cd.reports_on_change
        assert abs(est - delay_s) <= 0.002 and half <= 0.001
    else:  # a fixed report rate locked to ours: the delay is known to a command period; the range holds it
        assert not cd.reports_on_change
        assert est - half <= delay_s <= est + half and half <= 0.0101
    assert cd.matched >= 100


def test_a_steady_output_is_not_attributed():
    cd = CommandDelay()
    for k in range(50):
        cd.sent(0.01 * k, {1: 1500.0, 2: 1500.0})
    assert cd.reported(0.45, {1: 1500, 2: 1500}) is None
    assert cd.ambiguous == 1 and cd.matched == 0


def test_loop_delay_adds_age_and_command_and_keeps_the_largest_seen():
    ld = LoopDelay(command_prior_s=0.02, min_samples=5)
    e0 = ld.estimate()
    assert not e0.converged and e0.delay_s == pytest.approx(0.02) and e0.max_seen_s == 0.0  # the prior: not seen
    for k in range(30):
        ld.age.add(0.004 + 0.001 * (k % 3))
        ld.command.sent(0.01 * k, _pwm(k))
        ld.command.reported(0.01 * k + 0.010, _pwm(k))
    e = ld.estimate()
    assert e.converged
    assert e.delay_s == pytest.approx(0.005 + 0.010, abs=1e-9)
    assert e.spread_s == pytest.approx(0.5 * 0.0018, abs=2e-4)  # age p90 − p10 = 1.8 ms
    assert e.max_seen_s == pytest.approx(e.delay_s + e.spread_s) and e.min_seen_s <= e.delay_s - e.spread_s + 1e-9


# ----------------------------------------------------------------- in the loop (lockstep: deterministic)

import subprocess  # noqa: E402
import sys  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _scenario(tmp_path, plant_extra: str = "", controller_extra: str = "") -> Path:
    text = (ROOT / "auv/config/scenarios/paper-helix.toml").read_text()
    text = text.replace('name = "paper-helix"', 'name = "paper-helix-test"')
    text = text.replace('[plant]\nprofile = "paper"', '[plant]\nprofile = "paper"\n' + plant_extra)
    if controller_extra:
        text += "\n" + controller_extra
    p = tmp_path / "scenario.toml"
    p.write_text(text)
    return p


def _demo(tmp_path, scenario: Path, *extra: str, duration: float = 8.0) -> tuple[int, dict]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), NNAUV_CACHE_DIR=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-m", "autopilot", "demo", "--scenario", str(scenario), "--duration",
                        str(duration), "--json", "--run-dir", str(tmp_path / "run"), *extra], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=300)
    return r.returncode, json.loads(r.stdout) if r.stdout.strip() else {"stderr": r.stderr}


def test_lockstep_measures_the_plants_command_delay_and_predicts_over_it(tmp_path):
    """The plant delays every command by 30 ms (3 frames); nothing is typed: the loop measures 30 ms from the
    plant's output reports, sets the predictor to it, and tracks as the offline simulator with a fixed 30 ms."""
    from auv.config import load_scenario
    from autopilot.sim.offline import simulate

    sc_path = _scenario(tmp_path, "command_delay_s = 0.03")
    rc, s = _demo(tmp_path, sc_path)
    assert rc == 0, s
    t = s["timing"]
    assert t["converged"] and t["command_s"] == pytest.approx(0.03, abs=1e-6) and t["sensor_age_s"] == 0.0
    assert t["predictor_s"] == pytest.approx(0.03, abs=1e-9)
    offline = simulate(load_scenario(str(sc_path)).with_delay_compensation(0.03), "mlnn", duration_s=8.0,
                       actuators="thrusters", record=False).summary()
    # measured: 0.0883 m (lockstep, auto) against 0.0881 m (offline, fixed): the first 4 frames fly unpredicted
    assert s["max_pos_err_last_half_m"] == pytest.approx(offline["max_pos_err_last_half_m"], rel=0.05)
    # what the prediction buys, for the paper's law (schedule on): without it the schedule has to lower λ3 for
    # 30 ms and the error grows (measured 0.376 m against 0.071 m; over 60 s 664 m against 0.084 m). The shipped
    # law's attitude feedback holds the lowered gains without it (0.055 m; 60 s: 0.069 m, where the prediction
    # gives 0.090 m: issue 12's note).
    paper = dataclasses.replace(load_scenario(str(sc_path)).with_paper_law(), gain_schedule="auto")
    runs = [simulate(paper.with_delay_compensation(d), "mlnn", duration_s=8.0, actuators="thrusters",
                     record=False).summary()["max_pos_err_last_half_m"] for d in (0.0, 0.03)]
    assert runs[0] > 3.0 * runs[1]


def test_unstable_gains_with_the_schedule_off_are_refused_naming_the_gain(tmp_path):
    """λ3 = 6000 (g = 4.4 at 100 Hz: unstable even at zero delay) with gain_schedule = off: FAILSAFE, and the
    message says which gain to lower to what; with the schedule on the same file flies."""
    sc_path = _scenario(tmp_path, controller_extra="")
    text = sc_path.read_text().replace("[controller.all]", "[controller.all]\nlambda3 = 6000.0")
    if "[controller.all]" not in text:
        text += "\n[controller.all]\nlambda3 = 6000.0\n"
    sc_path.write_text(text)
    rc, s = _demo(tmp_path, sc_path, "--gain-schedule", "off", duration=3.0)
    fault = s["timing"]["fault"]
    assert "rate r" in fault and "lower λ3 6000 → ≤ " in fault
    # a gain margin of 2 behind the 50 ms lag at zero delay: 2λ3 dt/I below 2.07 (tests/test_stability.py's
    # closed form, 1405 for I_x = 13.58 kg·m²; the vehicle's roll damping adds a little)
    limit = float(fault.split("lower λ3 6000 → ≤ ")[1].split()[0])
    assert limit == pytest.approx(1405.0, rel=0.01)
    assert s["max_pos_err_last_half_m"] is None  # it never flew: no cycle ran the law
    rc2, s2 = _demo(tmp_path, sc_path, duration=3.0)
    assert s2["timing"]["fault"] is None and s2["timing"]["gain_scale"][1] == pytest.approx(0.235, abs=0.005)
    assert s2["max_pos_err_last_half_m"] < 0.2


def test_command_delay_arrays_decide_as_the_loop():
    """The array matcher (every command on the same channels) against the loop over the log (the reference):
    the same delay samples, lower bounds and counters over random traffic with steady, repeated and changing
    outputs, reports late, early, lacking a channel, and a channel change mid-way (the loop takes over)."""
    from autopilot.timing.delays import CommandDelay

    rng = np.random.default_rng(7)
    fast, ref = CommandDelay(), CommandDelay()
    t = 0.0
    pwm = {1: 1500.0, 2: 1500.0, 3: 1500.0}
    n_arrays = 0
    for k in range(3000):
        t += 0.01
        if rng.random() < 0.7:  # a new output pattern (else the same: neighbours alike, ambiguous)
            pwm = {c: float(rng.integers(1100, 1900)) for c in pwm}
        if k == 2000:  # another channel set: the arrays restart
            pwm = {1: 1500.0, 2: 1600.0, 3: 1400.0, 4: 1500.0}
        fast.sent(t, pwm)
        ref.sent(t, pwm)
        if rng.random() < 0.8:
            lag = int(rng.integers(0, 150))
            past = ref.sent_log[max(0, len(ref.sent_log) - 1 - lag)]
            report = {c: v + float(rng.uniform(-2.0, 2.0)) for c, v in zip(past[2], past[1])}
            if rng.random() < 0.05:
                report.pop(next(iter(report)))
            tr = t + float(rng.uniform(-0.005, 0.02))
            n_arrays += fast._uniform == len(fast.sent_log)
            assert fast.reported(tr, report) == ref._reported_loop(tr, report)
    for name in ("matched", "ambiguous", "unmatched"):
        assert getattr(fast, name) == getattr(ref, name), name
    assert list(fast.samples) == list(ref.samples) and list(fast.lower) == list(ref.lower)
    assert fast.matched > 100 and fast.ambiguous > 10 and fast.unmatched > 10  # every branch was taken
    assert n_arrays > 2000  # and mostly on the arrays
