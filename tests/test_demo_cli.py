"""``autopilot demo`` end to end: output keys, run directory, no child left behind, Ctrl-C, bad arguments."""
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.sim.offline import simulate

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _autopilot(*args, cwd=None, **kw):
    return subprocess.run([sys.executable, "-m", "autopilot", *args], cwd=cwd or ROOT, env=ENV,
                          capture_output=True, text=True, timeout=120, **kw)


def _plant_pid(stderr: str) -> int:
    return int(re.search(r"plant pid (\d+)", stderr).group(1))


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_demo_json_keys_and_run_directory(tmp_path):
    r = _autopilot("demo", "--duration", "2", "--controller", "pid", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    sim_keys = set(simulate("paper-helix", "pid", duration_s=0.05, actuators="thrusters").summary())
    assert sim_keys <= set(s)  # the keys of tools/sim.py --json …
    assert {"messages_in", "messages_out", "loop", "run_dir"} <= set(s)  # … and the HIL ones
    assert set(s["loop"]) == {"rate_hz", "overruns", "jitter_p50_us", "jitter_p99_us"}
    assert s["messages_in"] > 3 * 200 and s["messages_out"] >= 200
    run_dir = Path(s["run_dir"])
    if not run_dir.is_absolute():
        run_dir = tmp_path / run_dir
    assert run_dir.parent == tmp_path / "runs" and run_dir.name.endswith("-paper-helix-pid")
    for f in ("autopilot.npz", "truth.npz", "summary.json", "config.json", "plant.log"):
        assert (run_dir / f).is_file(), f
    assert json.loads((run_dir / "summary.json").read_text())["ub"] == s["ub"]
    cfg = json.loads((run_dir / "config.json").read_text())
    assert "[scenario]" in cfg["scenario_toml"] and "lockstep" in cfg["plant_command"]
    assert _gone(_plant_pid(r.stderr))


def test_demo_prints_the_metrics_table(tmp_path):
    r = _autopilot("demo", "--duration", "1", "--controller", "pid", "--run-dir", str(tmp_path / "d"))
    assert r.returncode == 0, r.stderr
    assert "| UB (max, last half) |" in r.stdout and "messages in" in r.stdout
    assert "ACTIVE" in r.stderr


def test_ctrl_c_stops_the_demo_and_its_plant(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "autopilot", "demo", "--duration", "600", "--controller", "pid",
                          "--run-dir", str(tmp_path / "d")], cwd=ROOT, env=ENV, stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pid = None
    try:
        for line in p.stderr:  # wait until it flies (no sleep)
            if pid is None and "plant pid" in line:
                pid = _plant_pid(line)
            if "ACTIVE" in line:
                break
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=30)
        assert p.returncode in (0, 1)
        assert "| UB (max, last half) |" in out  # the partial run is still reported
        assert pid is not None and _gone(pid)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.mark.parametrize("args", [["--duration", "-1"], ["--scenario", "no-such-scenario"], ["--rate", "0"],
                                  ["--controller", "nope"]])
def test_bad_arguments_exit_2(args):
    r = _autopilot("demo", *args)
    assert r.returncode == 2
    assert "error" in r.stderr


def test_delay_compensation_option_is_recorded_and_replayed(tmp_path):
    """--delay-compensation overrides the scenario's setting, goes into config.json, and replay rebuilds it."""
    rd = tmp_path / "dc"
    r = _autopilot("demo", "--duration", "2", "--delay-compensation", "0.02", "--json", "--run-dir", str(rd))
    assert r.returncode == 0, r.stderr
    cfg = json.loads((rd / "config.json").read_text())
    assert cfg["pipeline"]["delay_compensation_s"] == 0.02
    plain = _autopilot("demo", "--duration", "2", "--json", "--run-dir", str(tmp_path / "plain"))
    assert json.loads(plain.stdout)["rmse"] != json.loads(r.stdout)["rmse"]  # the predictor did act
    rep = _autopilot("replay", str(rd), "--json", cwd=tmp_path)
    assert rep.returncode == 0, rep.stderr
    d = json.loads(rep.stdout)
    assert d["compared"] > 0 and d["identical"] == d["compared"]
    bad = _autopilot("demo", "--delay-compensation", "-1")
    assert bad.returncode == 2 and "--delay-compensation" in bad.stderr
