"""Running a campaign: the same rows serially and on a process pool, resumption after a real kill, the results
files (a partial last line survives), the report's figures against a hand computation."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot.campaign.report import summarise
from autopilot.campaign.results import ResultStore
from autopilot.campaign.run import run_campaign
from autopilot.campaign.spec import parse_spec
from tests.procs import end_processes

ROOT = Path(__file__).resolve().parents[1]


def mc_spec(cases=3, controllers=("mlnn", "pid"), duration_s=1.0, name="t"):
    return parse_spec({
        "campaign": {"name": name, "scenario": "bluerov-helix", "duration_s": duration_s,
                     "controllers": list(controllers), "mode": "montecarlo", "cases": cases, "seed": 5},
        "axes": {"mass": {"range": [0.7, 1.3]}, "thruster": {"values": ["all"]}, "thruster_gain": {"range": [0, 1]},
                 "delay_s": {"range": [0, 0.03]}, "seed": {"range": [0, 100]}},
    }, "t.toml")


def same(row):
    return {k: v for k, v in row.items() if k != "wall_s"}


def test_serial_and_the_process_pool_give_the_same_rows():
    spec = mc_spec()
    serial = run_campaign(spec, workers=1)
    pool = run_campaign(spec, workers=2)
    assert (serial.ran, serial.resumed, pool.ran, pool.resumed) == (6, 0, 6, 0)
    assert [r["key"] for r in serial.rows] == [c.key for c in spec.cases()] == [r["key"] for r in pool.rows]
    assert [same(r) for r in serial.rows] == [same(r) for r in pool.rows]
    assert len({r["max_pos_err_last_half_m"] for r in serial.rows}) == 6  # the cases differ from each other


def test_a_session_keeps_one_pool_for_many_campaigns():
    """``backend_session`` (a tune's trials): the same worker processes run every campaign (they import the
    simulator and load the compiled kernels once), the rows are the serial ones, the pool ends with the session."""
    from autopilot.campaign.backends import backend_session

    spec = mc_spec(cases=2, controllers=("mlnn",))
    other = spec.with_overrides({"all": {"lambda1": 40.0}})
    serial = [run_campaign(sp, workers=1) for sp in (spec, other)]
    with backend_session(2) as session:
        pids = None
        for sp, ref in zip((spec, other), serial):
            res = run_campaign(sp, workers=2, session=session)
            now = sorted(p.pid for p in session.pool._processes.values())
            assert pids is None or now == pids, (pids, now)
            pids = now
            assert [same(r) for r in res.rows] == [same(r) for r in ref.rows]
        procs = list(session.pool._processes.values())
    assert len(pids) == 2 and not any(p.is_alive() for p in procs)


def test_rows_are_written_as_they_finish_and_read_back(tmp_path):
    spec = mc_spec(cases=2, controllers=("pid",))
    seen = []

    def progress(done, total, row, ran):
        lines = (tmp_path / "results.jsonl").read_text().splitlines()
        seen.append((done, total, ran, len(lines), json.loads(lines[-1])["key"] == row["key"]))

    first = run_campaign(spec, tmp_path, workers=1, progress=progress, report=False)
    assert seen == [(1, 2, 1, 1, True), (2, 2, 2, 2, True)]  # each row on disk before the next case
    again = run_campaign(spec, tmp_path, workers=1, report=False)
    assert (again.ran, again.resumed) == (0, 2)
    assert [same(r) for r in again.rows] == [same(r) for r in first.rows]
    csv_lines = (tmp_path / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 3 and csv_lines[0].startswith("index,key,controller,")


def test_a_partial_last_line_is_dropped_and_the_files_mended(tmp_path):
    rows = [{"key": "a", "x": 1.5}, {"key": "b", "x": None}]
    (tmp_path / "results.jsonl").write_text(json.dumps(rows[0]) + "\n" + json.dumps(rows[1]) + "\n{\"key\": \"c\", \"x")
    store = ResultStore(tmp_path, ["key", "x"])
    assert store.dropped == 1 and list(store.latest()) == ["a", "b"]
    store.append({"key": "d", "x": 2.0})
    store.close()
    lines = (tmp_path / "results.jsonl").read_text().splitlines()
    assert [json.loads(line)["key"] for line in lines] == ["a", "b", "d"]
    assert (tmp_path / "results.csv").read_text().splitlines() == ["key,x", "a,1.5", "b,", "d,2.0"]


def test_a_killed_campaign_runs_only_its_missing_cases(tmp_path):
    """A real ``autopilot campaign`` process killed (SIGKILL: no clean-up) after a few rows; the same command
    again runs the others, says how many it read back, and ends with one row per case."""
    spec_file = tmp_path / "kill.toml"
    spec_file.write_text("""
[campaign]
name = "kill"
scenario = "bluerov-helix"
duration_s = 1.0
controllers = ["pid"]
mode = "montecarlo"
cases = 16
seed = 3
[axes.mass]
range = [0.8, 1.2]
""")
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "autopilot", "campaign", str(spec_file), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd + ["--quiet"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    results = out / "results.jsonl"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if results.exists() and len(results.read_text().splitlines()) >= 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the campaign finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        end_processes(proc)
    kept = []
    for line in results.read_text().splitlines():
        try:
            kept.append(json.loads(line)["key"])
        except json.JSONDecodeError:  # the kill may cut a line
            pass
    assert 3 <= len(kept) < 16
    again = subprocess.run(cmd + ["--json"], env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    doc = json.loads(again.stdout)
    assert (doc["resumed"], doc["ran"], doc["cases"]) == (len(kept), 16 - len(kept), 16)
    assert f"{len(kept)} of 16 cases read back" in again.stderr
    final = [json.loads(line) for line in results.read_text().splitlines()]
    assert sorted(r["key"] for r in final) == sorted({r["key"] for r in final}) and len(final) == 16
    assert [r["key"] for r in final[:len(kept)]] == kept  # the rows of the killed run kept as they were


def test_the_summary_against_a_hand_computation():
    def row(key, ctrl, err, ok, mass, diverged=False, sat=0.1, energy=10.0):
        return {"key": key, "controller": ctrl, "max_pos_err_last_half_m": err, "success": ok, "diverged": diverged,
                "diverged_at_s": 0.5 if diverged else None, "saturated_fraction": sat, "energy_Ns": energy,
                "verdict": "diverged" if diverged else ("on_path" if ok else "left_path"), "mass": mass}

    rows = [row("a", "mlnn", 0.1, True, 0.7), row("b", "mlnn", 0.2, True, 0.8), row("c", "mlnn", 0.3, True, 0.9),
            row("d", "mlnn", 0.4, True, 1.1), row("e", "mlnn", 1.5, False, 1.2),
            row("f", "mlnn", 9e9, False, 1.3, diverged=True),
            row("g", "pid", 0.5, True, 1.0, sat=0.3, energy=20.0)]
    s = summarise(rows, command=lambda k: f"again {k}")
    m = s["controllers"]["mlnn"]
    assert (m["n"], m["successes"], m["diverged"]) == (6, 4, 1) and m["success_rate"] == pytest.approx(4 / 6)
    # over the 5 that did not diverge: 0.1 0.2 0.3 0.4 1.5; p50 the 3rd, p90 at 0.9 × 4 = 3.6 → 0.4 + 0.6 × 1.1
    e = m["max_pos_err_last_half_m"]
    assert e["p50"] == pytest.approx(0.3) and e["p90"] == pytest.approx(1.06) and e["max"] == 1.5
    assert s["controllers"]["pid"]["energy_Ns"] == {"p50": 20.0, "p90": 20.0, "max": 20.0}
    assert s["n"] == 7 and s["success_rate"] == pytest.approx(5 / 7)
    # 7 distinct masses: 4 equal bins over [0.7, 1.3], the last one closed
    bins = s["axes"]["mass"]
    assert [b["bin"] for b in bins] == ["[0.7, 0.85)", "[0.85, 1)", "[1, 1.15)", "[1.15, 1.3]"]
    assert [b["n"] for b in bins] == [2, 1, 2, 2]
    assert bins[3]["controllers"]["mlnn"]["diverged"] == 1 and bins[3]["controllers"]["mlnn"]["successes"] == 0
    worst = s["worst"]["mlnn"]
    assert [w["key"] for w in worst] == ["f", "e", "d", "c", "b"]  # diverged first, then the largest error
    assert worst[0]["command"] == "again f" and worst[0]["axes"] == {"mass": 1.3}


def test_the_report_files(tmp_path):
    spec = mc_spec(cases=2, controllers=("pid",))
    res = run_campaign(spec, tmp_path, workers=1)
    for name in ("report.md", "report.json", "results.csv", "results.jsonl"):
        assert (tmp_path / name).is_file()
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["summary"]["n"] == 2 and doc["ran"] == 2
    for c, r in zip(doc["cases"], res.rows):
        assert c["key"] == r["key"]
        assert c["command"] == f"autopilot campaign t.toml --only {r['key']} --out {tmp_path / ('only-' + r['key'])}"
    md = (tmp_path / "report.md").read_text()
    assert "## Per controller" in md and "## Worst cases" in md and res.rows[0]["key"] in md
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        assert "No box plots: matplotlib is not installed" in md
    else:
        assert (tmp_path / "boxplots.png").stat().st_size > 1000 and "](boxplots.png)" in md


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        out |= {int(x) for x in (task / "children").read_text().split()}
    return out


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux's /proc")
def test_a_killed_pool_campaign_leaves_no_worker_behind(tmp_path):
    """SIGKILL gives the campaign no time to stop its pool: the workers end on their own (parent-death signal)."""
    spec_file = tmp_path / "pool.toml"
    spec_file.write_text('[campaign]\nname = "pool"\nscenario = "bluerov-helix"\nduration_s = 2.0\n'
                         'controllers = ["pid"]\nmode = "montecarlo"\ncases = 30\n[axes.mass]\nrange = [0.8, 1.2]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "autopilot", "campaign", str(spec_file), "--out", str(out), "--workers", "2",
           "--quiet"]
    proc = subprocess.Popen(cmd, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "results.jsonl").exists() and (out / "results.jsonl").read_text().count("\n") >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the campaign finished before it could be killed"
        workers = _children(proc.pid)
        assert len(workers) >= 2  # the two workers (and multiprocessing's resource tracker)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        end_processes(proc)
    def running(pid: int) -> bool:  # a zombie (ended, not yet reaped by whoever adopted it) is not running
        try:
            return "\tZ" not in Path(f"/proc/{pid}/status").read_text().split("State:")[1].split("\n")[0]
        except (FileNotFoundError, IndexError, ProcessLookupError):
            return False

    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(map(running, workers)):
        time.sleep(0.1)
    alive = [p for p in workers if running(p)]
    for p in alive:  # do not leave them running if the test fails
        os.kill(p, signal.SIGKILL)
    assert not alive


def test_two_campaigns_do_not_write_into_one_directory(tmp_path):
    from auv.config.validate import ConfigError

    first = ResultStore(tmp_path, ["key"])
    try:
        with pytest.raises(ConfigError, match="another campaign is writing"):
            ResultStore(tmp_path, ["key"])
    finally:
        first.close()
    ResultStore(tmp_path, ["key"]).close()  # free again once the first is closed
