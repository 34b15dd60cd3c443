"""How a run flew: ``autopilot run`` and ``demo`` report their tracking and exit non-zero when the run left the path.

The oracles are independent of :mod:`autopilot.report`: the figures are recomputed here with numpy from the
run directory's ``autopilot.npz`` (‖e‖ from the ``e1``–``e3`` columns, not the logged ``e_norms``; saturation
from the per-thruster flags, not ``saturated_any``; FAILSAFEs from the runner's announcements) and the
plant's ``truth.npz``; the designed floor from the vehicle file's numbers. Everything runs in lockstep or
on a simulated clock (deterministic); the runs that leave the path have a plant whose port surge thruster
gives half its thrust, or Table 2's disturbances ×100 (the plant's state diverges in 8 periods).
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autopilot.loop.state import Mode
from autopilot.metrics import designed_floor_m, mode_entries, time_in_mode_s
from autopilot.report import (EXIT_DIVERGED, EXIT_LEFT_PATH, LEFT_PATH_MIN_M, exit_status, law_floor_m, path_line,
                              path_verdict, run_tracking)
from tests.test_autopilot_bad_input import PERIOD_NS, feed, frame_msgs, make_runner
from tests.procs import free_udp_port as _free_port

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
PAPER_HELIX = (ROOT / "auv" / "config" / "scenarios" / "paper-helix.toml").read_text()

# The paper vehicle: mass 54.54 kg, X_udot = −7.6e-3 kg (vehicles/paper.toml); the shipped λ1 = 32, ρ1 = 0.048.
PAPER_FLOOR_M = (54.54 + 7.6e-3) * 0.048 / 32.0  # 0.08182 m
# bluerov: 11 kg, X_udot = −5.5 kg; bluerov-helix's [controller.all] λ1 = 50, ρ1 = 0.2.
BLUEROV_FLOOR_M = (11.0 + 5.5) * 0.2 / 50.0  # 0.066 m


def _autopilot(*args, cwd=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "autopilot", *args], cwd=cwd or ROOT, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def _scenario(tmp_path: Path, name: str, *, extra: str = "", replace: tuple[str, str] | None = None) -> Path:
    """paper-helix under another name, with ``replace`` done on its text and ``extra`` appended."""
    text = PAPER_HELIX.replace('name = "paper-helix"', f'name = "{name}"')
    if replace is not None:
        assert replace[0] in text
        text = text.replace(*replace)
    path = tmp_path / f"{name}.toml"
    path.write_text(text + extra)
    return path


PAPER_LAW = """
[controller]
gain_schedule = "off"
[controller.all]
attitude_gain = [0.0, 0.0]
[controller.all.nn1]
leakage = "none"
[controller.all.nn2]
leakage = "none"
"""


def _weak_surge(tmp_path: Path) -> Path:
    """The port surge thruster at half its thrust, flown with the paper's law (Scenario.with_paper_law: its gains,
    no attitude feedback, no leakage), which leaves the path on it. (The shipped law holds it: 0.078 m over 8 s,
    and 0.103 m with the thruster at a tenth.)"""
    return _scenario(tmp_path, "weak-surge", extra="\n[plant.thruster_gains]\nsurge_port = 0.5\n" + PAPER_LAW)


def _figures_from_npz(path: Path, rate_hz: float = 100.0) -> dict:
    """UB/RMSE of ‖e1‖, ‖e2‖, ‖e3‖ over the cycles the law ran, the saturated fraction and time ACTIVE in lockstep."""
    a = np.load(path)
    stepped = a["stepped"] == 1
    en = np.stack([np.linalg.norm(a[k][stepped], axis=1) for k in ("e1", "e2", "e3")], axis=1)
    half = en[en.shape[0] // 2:]
    return {"ub": half.max(axis=0), "rmse": np.sqrt((en ** 2).mean(axis=0)),
            "sat": a["saturated"][stepped].any(axis=1).mean(), "law_cycles": int(stepped.sum()),
            "active_s": np.count_nonzero(a["mode"] == 1) / rate_hz,  # lockstep: every cycle is one period
            "cycles": a["mode"].size, "t_last": float(a["t_ref"][stepped][-1])}


# ---------------------------------------------------------------- the rule, on its own


def test_designed_floor_is_m_rho_over_lambda1():
    assert designed_floor_m((54.5476, 54.555, 54.78), (0.048, 0.0, 0.0), 32.0) == pytest.approx(PAPER_FLOOR_M, 1e-12)
    from auv.config import load_scenario, load_vehicle
    from autopilot.pipeline import ControlPipeline

    for scenario, floor in (("paper-helix", PAPER_FLOOR_M), ("bluerov-helix", BLUEROV_FLOOR_M)):
        sc = load_scenario(scenario)
        veh = load_vehicle(sc.vehicle)
        for controller in ("mlnn", "pid"):  # the PID shares λ1, ρ (its error definitions)
            law = ControlPipeline(veh, sc, controller, 0.01, actuators="thrusters").law
            assert law_floor_m(law) == pytest.approx(floor, rel=1e-9), (scenario, controller)


@pytest.mark.parametrize("error_m, verdict, status", [
    (0.5, "on_path", 0), (1.9, "on_path", 0), (2.1, "left_path", EXIT_LEFT_PATH),
    (999.0, "left_path", EXIT_LEFT_PATH), (1e3, "diverged", EXIT_DIVERGED), (float("nan"), "diverged", EXIT_DIVERGED),
])
def test_verdict_threshold_is_the_larger_of_1_m_and_ten_floors(error_m, verdict, status):
    p = path_verdict(error_m=error_m, true_error=True, floor_m=0.2, diverged_at_s=None, law_cycles=10)
    assert p["threshold_m"] == 2.0 and p["verdict"] == verdict
    assert exit_status({"path": p, "diverged_at_s": None}) == status
    small = path_verdict(error_m=0.9, true_error=False, floor_m=0.05, diverged_at_s=None, law_cycles=10)
    assert small["threshold_m"] == LEFT_PATH_MIN_M and small["verdict"] == "on_path"


def test_divergence_the_plant_and_runs_without_law_cycles():
    kw = dict(error_m=0.1, true_error=True, floor_m=0.08, law_cycles=10)
    d = path_verdict(diverged_at_s=5.1, **kw)
    assert d["verdict"] == "diverged" and "5.10 s" in d["reason"]
    plant = path_verdict(diverged_at_s=0.07, plant_diverged='hil-plant exited with status 3: "x"', **kw)
    assert plant["verdict"] == "diverged" and "plant's state diverged" in plant["reason"]
    none = path_verdict(error_m=None, true_error=False, floor_m=0.08, diverged_at_s=None, law_cycles=0)
    assert none["verdict"] == "not_judged" and exit_status({"path": none}) == 0
    assert path_line({"path": plant}).startswith("LEFT THE PATH: ")


def test_mode_time_and_entries_on_a_hand_made_log():
    mode = np.array([0, 1, 1, 2, 2, 1, 1, 1, 2, 1])
    t = np.array([0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.08, 0.09, 0.10, 0.11])  # a late cycle at 0.05 → 0.08
    active, total = time_in_mode_s(t, mode, 1, 0.01)
    assert active == pytest.approx(0.01 + 0.01 + 0.03 + 0.01 + 0.01 + 0.01) and total == pytest.approx(0.12)
    assert mode_entries(mode, 2) == 2 and mode_entries(np.array([2, 2, 1]), 2) == 1 and mode_entries(mode[:0], 2) == 0


# ---------------------------------------------------------------- the live loop on a simulated clock


def test_run_figures_on_a_simulated_clock_failsafes_and_an_offset_vehicle():
    """Realtime loop, simulated clock, a vehicle played by the test: on the helix, two sensor gaps of 5 and
    15 periods (two FAILSAFEs, recovered), then 3 m north of the helix. The run's own figures say it left the path."""
    runner, link, clock = make_runner("mlnn", recover_cycles=5)  # the figures, not the recovery time

    def cycles(n, inject=True, offset_m=0.0):
        for _ in range(n):
            t = clock.now_ns() / 1e9
            if inject:
                if offset_m:
                    for m in frame_msgs(t):
                        if m.get_type() == "LOCAL_POSITION_NED":
                            m.x += offset_m
                        link.inject_msg(m)
                else:
                    feed(link, t)
            runner.cycle()
            clock.advance_ns(PERIOD_NS)

    cycles(100)
    cycles(5, inject=False)
    cycles(100)
    cycles(15, inject=False)  # longer than the first (a gap as long as one seen is allowed for: hold.py)
    cycles(100)  # recovered (re-engaged on the path: a re-engage blends from wherever the vehicle is)
    cycles(300, offset_m=3.0)
    recs = runner.log.records()
    s = run_tracking(recs, rate_hz=100.0, floor_m=law_floor_m(runner.pipeline.law), diverged_at_s=None)
    failsafe_events = [text for _, text in runner.events if text.startswith("FAILSAFE")]
    assert s["failsafes"] == len(failsafe_events) == 2
    assert s["active_s"] == pytest.approx(np.count_nonzero(recs["mode"] == int(Mode.ACTIVE)) * 0.01, abs=1e-9)
    assert s["active_fraction"] == pytest.approx(s["active_s"] / (recs.size * 0.01), abs=1e-9)
    assert 0.9 < s["active_fraction"] < 0.99 and s["law_cycles"] == np.count_nonzero(recs["stepped"] == 1)
    # The vehicle sits 3 m off a path it does not follow: the estimated ‖e1‖ over the last half is 3 m
    # (float32 on the wire: within 1 mm).
    assert abs(s["ub"][0] - 3.0) < 1e-3
    assert s["path"]["verdict"] == "left_path" and s["path"]["error"] == "estimated"
    assert exit_status(s) == EXIT_LEFT_PATH
    assert "estimated ‖e1‖" in path_line(s) and "3 m > 1 m" in path_line(s)
    dry = run_tracking(recs, rate_hz=100.0, floor_m=0.08, diverged_at_s=None, not_judged="dry run")
    assert dry["path"]["verdict"] == "not_judged" and exit_status(dry) == 0


# ---------------------------------------------------------------- the commands, end to end


def test_healthy_demo_exits_0_and_its_summary_matches_its_logs(tmp_path):
    rd = tmp_path / "ok"
    r = _autopilot("demo", "--duration", "3", "--json", "--run-dir", str(rd))
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s == json.loads((rd / "summary.json").read_text())
    f = _figures_from_npz(rd / "autopilot.npz")
    assert np.allclose(s["ub"], f["ub"], rtol=1e-12, atol=0) and np.allclose(s["rmse"], f["rmse"], rtol=1e-12, atol=0)
    assert s["thruster_saturation_fraction"] == pytest.approx(f["sat"], abs=1e-15)
    assert s["law_cycles"] == f["law_cycles"] == 300 and s["failsafes"] == 0
    assert s["active_s"] == pytest.approx(f["active_s"], abs=1e-9) and s["active_fraction"] == pytest.approx(1.0)
    truth = np.load(rd / "truth.npz")
    keep = truth["t"] <= f["t_last"] + 0.005
    pe = np.linalg.norm(truth["x"][keep, :3] - truth["eta_d"][keep], axis=1)
    assert s["max_pos_err_last_half_m"] == pytest.approx(pe[pe.size // 2:].max(), rel=1e-12)
    assert s["pos_err_rmse_m"] == pytest.approx(np.sqrt(np.mean(pe ** 2)), rel=1e-12)
    p = s["path"]
    assert p["verdict"] == "on_path" and p["error"] == "true" and p["threshold_m"] == 1.0
    assert p["floor_m"] == pytest.approx(PAPER_FLOOR_M, rel=1e-9)
    assert p["error_m"] < 0.1  # measured 0.079 m over 3 s (the floor is 0.082 m)


def test_demo_that_leaves_the_path_exits_4_and_says_why(tmp_path):
    sc = _weak_surge(tmp_path)
    r = _autopilot("demo", "--scenario", str(sc), "--duration", "8", "--run-dir", str(tmp_path / "weak"))
    assert r.returncode == EXIT_LEFT_PATH == 4, r.stderr
    last = r.stdout.strip().splitlines()[-1]
    # measured: true position error 3.71 m over the last half, 59.5 % of the law's cycles saturated
    assert last.startswith("LEFT THE PATH: true position error (max over the last half)") and "> 1 m" in last, last
    s = json.loads((tmp_path / "weak" / "summary.json").read_text())
    assert s["path"]["verdict"] == "left_path" and 2.0 < s["path"]["error_m"] < 10.0
    assert s["diverged_at_s"] is None and s["plant_returncode"] == 0


def test_demo_whose_plant_diverges_exits_1_and_says_so(tmp_path):
    sc = _scenario(tmp_path, "storm", replace=("scale = 1.0", "scale = 100.0"))
    r = _autopilot("demo", "--scenario", str(sc), "--duration", "2", "--json", "--run-dir", str(tmp_path / "storm"))
    assert r.returncode == EXIT_DIVERGED == 1, r.stderr
    s = json.loads(r.stdout)
    # measured: the plant stops at t = 0.08 s ("plant state diverged"), exit status 3, before the autopilot
    # sees a position error it would call divergence (0.044 m at its last law cycle)
    assert s["plant_returncode"] == 3 and s["converged"] is False and s["diverged_at_s"] is not None
    assert s["path"]["verdict"] == "diverged" and "plant state diverged at t =" in s["plant_diverged"]
    assert "LEFT THE PATH: the plant's state diverged" in r.stderr  # --json: said on stderr


def test_run_that_leaves_the_path_exits_4_and_its_summary_matches_its_log(tmp_path):
    """``autopilot run --lockstep`` against a plant with a weak surge thruster the autopilot does not know of."""
    port = _free_port()
    sc = _weak_surge(tmp_path)  # the autopilot flies its law; its vehicle model does not know of the weak thruster
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                           "--scenario", str(sc), "--lockstep", "--duration", "8", "--exit-on-peer-loss", "--json",
                           "--max-tracking-error", "off",  # it is meant to leave the path (no latch at 2 m)
                           "--log-dir", str(tmp_path / "ap")], env=ENV, cwd=ROOT, stdin=subprocess.DEVNULL,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    plant = None
    try:
        assert "lockstep 100 Hz on udpin" in ap.stderr.readline()  # listening
        plant = subprocess.Popen([sys.executable, "-m", "hil_plant", "--scenario", str(sc),
                                  "--url", f"udpout:127.0.0.1:{port}", "--mode", "lockstep", "--duration", "8",
                                  "--run-dir", str(tmp_path / "plant")], env=ENV, cwd=ROOT,
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out, err = ap.communicate(timeout=90)
        assert plant.wait(timeout=30) == 0
    finally:
        for p in (ap, plant):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert ap.returncode == EXIT_LEFT_PATH, err
    s = json.loads(out)
    assert s == json.loads((tmp_path / "ap" / "summary.json").read_text())
    f = _figures_from_npz(tmp_path / "ap" / "autopilot.npz")
    assert np.allclose(s["ub"], f["ub"], rtol=1e-12, atol=0) and np.allclose(s["rmse"], f["rmse"], rtol=1e-12, atol=0)
    assert s["thruster_saturation_fraction"] == pytest.approx(f["sat"], abs=1e-15)
    assert s["law_cycles"] == f["law_cycles"] == s["cycles"] == 800 and s["failsafes"] == 0
    assert s["active_s"] == pytest.approx(f["active_s"], abs=1e-9)
    # measured: estimated ‖e1‖ 3.71 m over the last half (the demo's true error on the same plant: 3.71 m)
    assert s["path"]["verdict"] == "left_path" and s["path"]["error"] == "estimated"
    assert s["path"]["error_m"] == s["ub"][0] and 2.0 < s["ub"][0] < 10.0
    assert "LEFT THE PATH: estimated ‖e1‖ (max over the last half)" in err


def test_a_run_longer_than_the_in_memory_log_reports_every_cycle(tmp_path):
    """50 s at 100 Hz: more cycles than the cycle log keeps in memory (4096); the figures come from the
    recorder's statistics of every row and every cycle's times, and equal those of the full-rate log."""
    port = _free_port()
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                           "--lockstep", "--duration", "50", "--exit-on-peer-loss", "--json", "--log-rate", "full",
                           "--log-dir", str(tmp_path / "ap")], env=ENV, cwd=ROOT, stdin=subprocess.DEVNULL,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    plant = None
    try:
        assert "lockstep 100 Hz on udpin" in ap.stderr.readline()
        plant = subprocess.Popen([sys.executable, "-m", "hil_plant", "--scenario", "paper-helix",
                                  "--url", f"udpout:127.0.0.1:{port}", "--mode", "lockstep", "--duration", "50"],
                                 env=ENV, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        out, err = ap.communicate(timeout=240)
        assert plant.wait(timeout=30) == 0
    finally:
        for p in (ap, plant):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert ap.returncode == 0, err
    s = json.loads(out)
    f = _figures_from_npz(tmp_path / "ap" / "autopilot.npz")
    assert f["cycles"] == s["cycles"] == 5000 > 4096
    assert np.allclose(s["ub"], f["ub"], rtol=1e-12, atol=0) and np.allclose(s["rmse"], f["rmse"], rtol=1e-12, atol=0)
    assert s["law_cycles"] == f["law_cycles"] and s["active_s"] == pytest.approx(f["active_s"], abs=1e-9)
