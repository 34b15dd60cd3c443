"""Golden runs: recorded HIL flights replay bit for bit through the real loop.

Each directory under ``tests/data/golden/`` is the run directory of a short
``autopilot demo`` (lockstep and realtime). Replaying it must reproduce every
outbound command byte for byte and every per-cycle row bit for bit. When this
test fails after a change you *meant* to make to the loop's behaviour (gains,
law, filter, runner logic, message encoding), regenerate the fixtures and commit
them with the change, saying why the outputs moved::

    python tools/make_golden.py

(``python -m autopilot replay tests/data/golden/NAME`` shows the first divergence.)
"""
import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv.wire import mavlink as codec
from auv.wire.mavlink import new_codec, pack
from autopilot.replay.link import Pacer
from autopilot.logs.numerics import can_pin, fingerprint
from autopilot.loop.clock import SimulatedClock
from autopilot.logs.tlog import packet_header
from autopilot.replay.compare import Command, compare_commands
from autopilot.replay.run import replay_run

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "golden"
FIXTURES = sorted(p.name for p in GOLDEN.iterdir() if p.is_dir())
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def test_there_are_lockstep_and_realtime_fixtures_and_they_are_small():
    assert {"lockstep-mlnn-helix", "lockstep-pid-far", "realtime-mlnn-helix", "realtime-pid-sigint"} <= set(FIXTURES)
    for name in FIXTURES:
        assert sum(p.stat().st_size for p in (GOLDEN / name).iterdir()) <= 300 * 1024, name


CROSS_PLATFORM_TOL = 1e-8
"""Rows and commands recorded on another numerical platform (``versions.numerics`` differs: another CPU family,
numpy version or BLAS): the most a field may differ. Measured: 3.5e-11 N (a thrust) between an AVX-512 and an
AVX2 machine over these runs (autopilot/logs/numerics.py); a change of behaviour moves fields by far more."""


def _tolerance(name: str) -> float:
    recorded = json.loads((GOLDEN / name / "config.json").read_text())["versions"].get("numerics")
    return 0.0 if recorded == fingerprint() else CROSS_PLATFORM_TOL


@pytest.mark.parametrize("name", FIXTURES)
def test_golden_run_replays_identically(name):
    tol = _tolerance(name)  # 0 on any x86-64 machine with AVX2 (tests/conftest.py pins the kernels)
    r = replay_run(GOLDEN / name, tolerance=tol).result
    assert r["first_divergence"] is None, r["first_divergence"]
    assert r["identical"] == r["compared"] == r["recorded_commands"] == r["replayed_commands"] > 100
    assert r["first_row_divergence"] is None, r["first_row_divergence"]
    assert r["rows_identical"] == r["rows_compared"] == r["recorded_cycles"] == r["cycles"]
    assert r["max_abs_diff"] <= tol and not r["truncated"] and r["undecodable"] == 0
    cfg = json.loads((GOLDEN / name / "config.json").read_text())
    assert r["mode"] == ("realtime" if "--realtime" in cfg["golden"]["demo_options"] else "lockstep")


def test_the_goldens_are_compared_bit_for_bit_where_the_kernels_are_pinned():
    if can_pin():
        assert all(_tolerance(n) == 0.0 for n in FIXTURES), (fingerprint(), "regenerate: python tools/make_golden.py")


def test_a_run_replays_bit_for_bit_on_the_machine_that_recorded_it(tmp_path):
    """Whatever the platform: record a short lockstep demo here and replay it with no tolerance."""
    d = tmp_path / "here"
    p = subprocess.run([sys.executable, "-m", "autopilot", "demo", "--scenario", "paper-helix", "--duration", "1",
                        "--run-dir", str(d), "--json"], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    r = replay_run(d).result
    assert r["first_divergence"] is None and r["identical"] == r["compared"] > 50
    assert r["first_row_divergence"] is None and r["rows_identical"] == r["rows_compared"] == r["cycles"] >= 100


def test_cli_replay_json_keys(tmp_path):
    out = tmp_path / "replayed"
    p = subprocess.run([sys.executable, "-m", "autopilot", "replay", str(GOLDEN / "lockstep-pid-far"), "--json",
                        "--out", str(out)], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert {"cycles", "compared", "identical", "max_abs_diff", "first_divergence"} <= set(r)
    assert r["identical"] == r["compared"] > 0 and r["first_divergence"] is None
    assert {"mavlink.tlog", "autopilot.npz", "replay.json", "config.json"} <= {f.name for f in out.iterdir()}
    # the replay's own tlog holds the same commands as the recording's
    from autopilot.logs.tlog import read_tlog

    def commands(path):
        recs, _ = read_tlog(path)
        heads = [(packet_header(x.data), x.data) for x in recs]
        return [(h.msgid, h.payload(d)) for h, d in heads if h.src_system == 255 and h.msgid == 93]

    assert commands(out / "mavlink.tlog") == commands(GOLDEN / "lockstep-pid-far" / "mavlink.tlog")


def test_a_change_of_behaviour_shows_up_as_a_divergence(tmp_path):
    """Same inputs, one setting changed (no lag compensation): the first differing command is reported."""
    d = tmp_path / "changed"
    shutil.copytree(GOLDEN / "lockstep-mlnn-helix", d)
    cfg = json.loads((d / "config.json").read_text())
    cfg["pipeline"]["lag_compensation"] = False
    (d / "config.json").write_text(json.dumps(cfg))
    r = replay_run(d).result
    fd = r["first_divergence"]
    assert fd is not None and fd["field"].startswith("HIL_ACTUATOR_CONTROLS.controls[")
    assert fd["cycle"] is not None and fd["recorded"] != fd["replayed"]
    assert r["identical"] < r["compared"] and r["max_abs_diff"] > 0
    assert r["first_row_divergence"] is not None
    p = subprocess.run([sys.executable, "-m", "autopilot", "replay", str(d), "--no-out"], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and "first divergence" in p.stdout


def _cmd(controls, t_s=1.0) -> Command:
    mav = new_codec(255, 191)
    m = codec.encode_actuator_controls(t_s, controls, True, True)
    buf = pack(mav, m)
    h = packet_header(buf)
    return Command(h.msgid, h.payload(buf), buf, 0, 3)


def test_tolerance_accepts_small_float_differences_only():
    a = [_cmd([0.5, -0.25] + [0.0] * 14)]
    b = [_cmd([0.5 + 1e-6, -0.25] + [0.0] * 14)]  # one float32 step is ~6e-8 at 0.5
    exact = compare_commands(a, b)
    assert exact["identical"] == 0 and exact["first_divergence"]["field"] == "HIL_ACTUATOR_CONTROLS.controls[0]"
    assert exact["first_divergence"]["cycle"] == 3 and 0 < exact["max_abs_diff"] < 2e-6
    assert compare_commands(a, b, tolerance=1e-5)["identical"] == 1
    assert compare_commands(a, b, tolerance=1e-7)["identical"] == 0
    assert compare_commands(a, [_cmd([0.5, -0.25] + [0.0] * 14, t_s=1.001)], tolerance=1e-5)["identical"] == 0
    # a missing command is a divergence of a complete recording, not of a killed one
    assert compare_commands(a + a, a)["first_divergence"]["field"] == "count"
    assert compare_commands(a + a, a, complete=False)["first_divergence"] is None


def test_pacing_runs_the_replay_clock_at_the_requested_speed():
    wall = SimulatedClock(0)
    pace = Pacer(10.0, wall=wall)
    pace(5_000_000_000)  # origin
    pace(6_000_000_000)  # 1 s of replay at 10x = 0.1 s of wall time
    assert wall.now_ns() == 100_000_000
    pace(6_500_000_000)
    assert wall.now_ns() == 150_000_000


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_autopilot_run_writes_a_run_directory_that_replays_identically(tmp_path):
    """``autopilot run`` (lockstep, against the HIL plant over loopback) records; replay reproduces it."""
    port = _free_udp_port()
    run_dir = tmp_path / "run"
    ap = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                           "--lockstep", "--duration", "1", "--controller", "pid", "--exit-on-peer-loss",
                           "--heartbeat-timeout", "off", "--log-dir", str(run_dir), "--quiet"],
                          cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    plant = subprocess.Popen([sys.executable, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{port}", "--mode",
                              "lockstep", "--duration", "1", "--on-peer-loss", "exit", "--peer-timeout", "10"],
                             cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _, err = ap.communicate(timeout=60)
        assert ap.returncode == 0, err
        plant.wait(timeout=30)
    finally:
        for p in (ap, plant):
            if p.poll() is None:
                p.kill()
                p.wait()
    names = {f.name for f in run_dir.iterdir()}
    assert {"config.json", "scenario.toml", "vehicle.toml", "mavlink.tlog", "autopilot.npz", "summary.json"} <= names
    assert "cycles.npy" not in names  # the journal is replaced by autopilot.npz at the end
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["command"] == "run" and cfg["options"]["controller"] == "pid" and cfg["seeds"]["controller"] == 1
    assert cfg["options"]["connect"] == f"udpin:127.0.0.1:{port}" and cfg["runner"]["lockstep"] is True
    r = replay_run(run_dir).result
    assert r["first_divergence"] is None and r["identical"] == r["compared"] >= 100
    assert r["rows_identical"] == r["rows_compared"] == r["cycles"]
    cyc = np.load(run_dir / "autopilot.npz")
    assert (cyc["mode"] == 1).sum() > 50  # it flew


def test_plot_run_makes_the_first_figures(tmp_path):
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import plot_run
    finally:
        sys.path.remove(str(ROOT / "tools"))
    paths = plot_run.plot_run(GOLDEN / "realtime-mlnn-helix", tmp_path / "plots")
    assert {p.name for p in paths} == {"trajectory_3d.png", "trajectory_plan.png", "errors.png", "thrusters.png",
                                       "f_vs_fhat.png", "jitter.png"}
    assert all(p.stat().st_size > 10_000 for p in paths)
