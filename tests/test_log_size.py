"""Long runs must not grow on disk: the default log's size, full-rate logging on request, segments, replay.

Before (issue 12): every cycle's row (945 B with eight thrusters) and a plain tlog, 7.2 MB a minute of
bluerov-helix at 100 Hz. Now (autopilot.logs): every row of the first 20 s, then 2 a second, every
cycle's times, the tlog in xz-compressed segments; target: the run directory under 1 MB a minute.
The oracles: the replay of the recording (every command and logged row bit for bit), pymavlink's
reader, and :func:`autopilot.report.summarize` over the complete logs of the same run.
"""
import lzma
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

import autopilot.logs.recorder as recorder_module
from autopilot.logs.cycle_log import LogRate, load_cycles
from autopilot.logs.run_dir import open_run_dir
from autopilot.logs.tlog import read_tlog_all
from autopilot.replay.run import replay_run
from autopilot.report import summarize
from autopilot.sim.demo import Demo, DemoOptions
from hil_plant.truth_log import load_truth

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
FIGURES = ("ub", "rmse", "max_abs_T_N", "max_abs_tau_Nm", "thruster_saturation_fraction", "max_pos_err_last_half_m",
           "time_to_converge_s", "converged", "diverged_at_s", "max_abs_thrust_N", "pos_err_rmse_m", "active_s",
           "active_fraction", "failsafes", "law_cycles", "path")
TARGET_BYTES_PER_CYCLE = 1e6 / 6000  # 1 MB a minute at 100 Hz


def _dir_bytes(d: Path) -> int:
    return sum(p.stat().st_size for p in d.iterdir())


def _demo(run_dir: Path, monkeypatch, segment_bytes: int, **kw) -> dict:
    monkeypatch.setattr(recorder_module, "SEGMENT_BYTES", segment_bytes)
    return Demo(DemoOptions(run_dir=str(run_dir), **kw)).run()


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """paper-helix, lockstep, 45 s, every cycle logged (--log-rate full), segments of 256 kB: longer than the
    autopilot's ring of 4096 rows, so the summary comes from the running statistics."""
    mp = pytest.MonkeyPatch()
    try:
        d = tmp_path_factory.mktemp("full") / "run"
        s = _demo(d, mp, 256 << 10, scenario="paper-helix", controller="mlnn", duration_s=45.0, log_rate="full")
    finally:
        mp.undo()
    return d, s


def test_full_rate_on_request_keeps_every_row_and_the_whole_tlog_compressed(full_run):
    d, s = full_run
    names = {p.name for p in d.iterdir()}
    assert {"autopilot.npz", "mavlink.tlog.xz", "truth.npz", "summary.json"} <= names
    assert not {n for n in names if re.search(r"\.\d{6}\.|\.npy$|^mavlink\.tlog$", n)}, names  # parts merged
    cyc, _ = load_cycles(d)
    n = cyc["all_t_clock_ns"].shape[0]
    assert n == 4500 and cyc["t_clock"].shape == (n,)
    np.testing.assert_array_equal(cyc["cycle"], np.arange(n))
    np.testing.assert_array_equal(cyc["all_t_clock_ns"], cyc["t_clock_ns"])
    # pymavlink reads the decompressed tlog: every record our reader finds
    recs, st = read_tlog_all(d / "mavlink.tlog")
    plain = d.parent / "plain.tlog"
    plain.write_bytes(lzma.decompress((d / "mavlink.tlog.xz").read_bytes()))
    conn = mavutil.mavlink_connection(str(plain))
    k = 0
    while conn.recv_match() is not None:
        k += 1
    assert k == len(recs) > 4 * n and st.resyncs == 0 and st.truncated_tail_bytes == 0


def test_long_run_summary_equals_the_summary_of_the_complete_logs(full_run):
    """The summary of a run longer than the autopilot's ring (running statistics, every cycle's times, every
    frame's error) is the summary summarize() gives from every row and frame of the same run: every key."""
    d, s = full_run
    cyc, _ = load_cycles(d)
    truth, meta = load_truth(d / "truth.npz")
    assert meta["complete"] and truth["t"].shape == (4500,)
    ref = summarize(cyc, truth, scenario="paper-helix", controller="mlnn", rate_hz=100.0, duration_s=45.0,
                    wall_s=s["wall_s"], weights_within_bounds=s["weights_within_bounds"], loop=s["loop"],
                    messages_in=s["messages_in"], messages_out=s["messages_out"], run_dir=s["run_dir"],
                    floor_m=s["path"]["floor_m"], plant_diverged=s["plant_diverged"])
    assert set(FIGURES) <= set(ref)
    for k, v in ref.items():
        assert s[k] == v, k
    np.testing.assert_array_equal(truth["all_pos_err_m"],  # the plant's per-frame error, as report computes it
                                  np.linalg.norm(truth["x"][:, 0:3] - truth["eta_d"], axis=1))


def test_full_rate_run_replays_bit_for_bit(full_run):
    d, _ = full_run
    r = replay_run(d).result
    assert r["first_divergence"] is None and r["identical"] == r["compared"] >= 4500
    assert r["first_row_divergence"] is None and r["rows_identical"] == r["rows_compared"] == r["cycles"] == 4500


def test_default_log_bytes_per_cycle_below_the_target(tmp_path, monkeypatch):
    """bluerov-helix at 100 Hz (the issue's case), lockstep, default log rate: two runs past the 20 s head; the
    difference of their run directories over the difference of their cycles is what a minute more costs.

    Measured: 144 B a cycle (0.87 MB a minute, most of it the compressed tlog); before, 1085 B a cycle (a
    10-minute run's directory over its cycles). Bound: the target, 1 MB a minute (167 B a cycle). Segments of
    512 kB (the default is 2 MiB; smaller segments compress slightly worse, so this errs on the large side).
    """
    sizes, cycles = [], []
    for dur in (33.0, 48.0):
        d = tmp_path / f"run{dur:.0f}"
        s = _demo(d, monkeypatch, 512 << 10, scenario="bluerov-helix", controller="mlnn", duration_s=dur)
        assert s["diverged_at_s"] is None
        cyc, _ = load_cycles(d)
        n = cyc["all_t_clock_ns"].shape[0]
        assert cyc["t_clock"].shape == (2000 + math.ceil((n - 2000) / 50),)  # the head, then one in 50
        sizes.append(_dir_bytes(d))
        cycles.append(n)
    per_cycle = (sizes[1] - sizes[0]) / (cycles[1] - cycles[0])
    assert per_cycle < TARGET_BYTES_PER_CYCLE, f"{per_cycle:.0f} B a cycle"


@pytest.mark.realtime
def test_realtime_run_at_a_low_log_rate_replays_bit_for_bit(tmp_path, monkeypatch):
    """Realtime, 5 s, rows at 5 Hz after a 1 s head, segments of 64 kB: replay runs every cycle at its recorded
    time (from every cycle's times), every command identical, every logged row identical at its cycle."""
    d = tmp_path / "rt"
    s = _demo(d, monkeypatch, 64 << 10, scenario="paper-helix", controller="mlnn", duration_s=5.0, realtime=True,
              log_rate=LogRate(5.0, head_s=1.0))
    assert s["diverged_at_s"] is None
    cyc, _ = load_cycles(d)
    n = cyc["all_t_clock_ns"].shape[0]
    assert n > 400 and cyc["t_clock"].shape[0] < n / 2 and (d / "mavlink.tlog.xz").is_file()
    r = replay_run(d).result
    assert r["first_divergence"] is None and r["identical"] == r["compared"] >= n
    assert r["first_row_divergence"] is None and r["rows_identical"] == r["rows_compared"] == cyc["t_clock"].shape[0]
    assert r["cycles"] == n


_CHILD = ("import sys; import autopilot.logs.recorder as r; r.SEGMENT_BYTES = 128 << 10; "
          "from autopilot.cli import main; sys.exit(main(sys.argv[1:]))")


def test_killed_long_run_with_segments_opens_and_replays(tmp_path):
    """SIGKILL after 42 s of a lockstep flight (past the head, segments sealed): the segments and the live files
    read as one log, and replay is identical as far as the recording goes."""
    run_dir = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-c", _CHILD, "demo", "--controller", "pid", "--duration", "60",
                          "--run-dir", str(run_dir)], cwd=ROOT, env=ENV, stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    plant = None
    try:
        for line in p.stderr:
            m = re.search(r"plant pid (\d+)", line)
            if m:
                plant = int(m.group(1))
            m = re.search(r"(\d+\.\d)/\d+ s$", line.strip())
            if m and float(m.group(1)) >= 40.0:
                break
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        p.stderr.close()
        if plant is not None:  # it stops within a frame timeout once its parent is gone
            deadline = time.monotonic() + 15.0
            while time.monotonic() < deadline:
                try:
                    os.kill(plant, 0)
                except ProcessLookupError:
                    break
                time.sleep(0.05)
            else:
                os.killpg(plant, signal.SIGKILL)
                pytest.fail("the plant outlived its killed parent")
    rd = open_run_dir(run_dir)
    assert not rd.complete
    names = set(rd.files())
    assert any(re.match(r"mavlink\.\d{6}\.tlog", n) for n in names) and "mavlink.tlog" in names
    assert any(re.match(r"cycles\.\d{6}\.npy", n) for n in names) and "cycles.npy" in names
    cyc, meta = load_cycles(run_dir)
    n = cyc["all_t_clock_ns"].shape[0]
    assert meta["journal"] and n >= 4000 and 2000 < cyc["t_clock"].shape[0] < 2000 + (n - 2000) / 40
    assert cyc["cycle"][-1] < n
    recs, st = rd.tlog()
    assert len(recs) > 4 * n and st.resyncs == 0
    r = replay_run(run_dir).result
    assert r["truncated"] and r["first_divergence"] is None and r["identical"] == r["compared"] >= 4000
    assert r["first_row_divergence"] is None and r["rows_identical"] == r["rows_compared"] >= 2000
