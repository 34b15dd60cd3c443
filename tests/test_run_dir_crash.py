"""A killed autopilot (SIGKILL mid-run) leaves a run directory that opens and replays; the CAN log hook.

The demo is started as a child, killed once its progress line says it has flown
a few seconds, and its plant (which exits when its parent is gone) is waited for
and, failing that, killed: no process outlives the test.
"""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from autopilot.logs.cycle_log import load_cycles
from autopilot.logs.recorder import RunRecorder
from autopilot.loop.clock import StampingClock
from autopilot.logs.run_dir import open_run_dir
from autopilot.logs.tlog import read_tlog
from autopilot.replay.run import replay_run
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _kill_demo_mid_run(run_dir: Path, extra: list[str], after_s: float) -> None:
    """Start ``autopilot demo``, SIGKILL it once its progress passes ``after_s`` of flight; end its plant."""
    p = subprocess.Popen([sys.executable, "-m", "autopilot", "demo", "--controller", "pid", "--run-dir", str(run_dir),
                          *extra], cwd=ROOT, env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    plant = None
    try:
        for line in p.stderr:  # no sleep: the demo's own progress says when it has flown
            m = re.search(r"plant pid (\d+)", line)
            if m:
                plant = int(m.group(1))
            m = re.search(r"(\d+\.\d)/\d+ s$", line.strip())
            if m and float(m.group(1)) >= after_s:
                break
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
        assert p.returncode == -signal.SIGKILL
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        p.stderr.close()
        if plant is not None:  # it notices its parent is gone within a frame timeout; bounded wait
            deadline = time.monotonic() + 15.0
            while _alive(plant) and time.monotonic() < deadline:
                time.sleep(0.05)
            if _alive(plant):
                os.killpg(plant, signal.SIGKILL)
                pytest.fail("the plant outlived its killed parent")


@pytest.mark.parametrize("mode,extra,after_s", [
    ("lockstep", ["--duration", "30"], 5.5),
    ("realtime", ["--duration", "20", "--realtime"], 1.5),
])
def test_killed_run_directory_opens_and_replays(tmp_path, mode, extra, after_s):
    run_dir = tmp_path / "run"
    _kill_demo_mid_run(run_dir, extra, after_s)
    rd = open_run_dir(run_dir)
    assert not rd.complete and rd.summary() is None
    files = set(rd.files())
    assert {"config.json", "mavlink.tlog", "cycles.npy", "scenario.toml", "vehicle.toml"} <= files
    assert "autopilot.npz" not in files
    # the journal: one numpy call, and the tolerant reader
    a = np.load(run_dir / "cycles.npy")
    cycles, meta = load_cycles(run_dir)
    assert meta["journal"] and cycles["t_clock"].shape[0] >= a.shape[0] >= 100
    assert (cycles["mode"] == 1).sum() > 50
    # the tlog: our reader and pymavlink's
    recs, st = read_tlog(rd.tlog_path)
    assert len(recs) > 300 and st.resyncs == 0
    conn = mavutil.mavlink_connection(str(rd.tlog_path))
    n = 0
    while conn.recv_match() is not None:
        n += 1
    assert n == len(recs)
    # replay handles it: identical as far as the recording goes
    r = replay_run(run_dir).result
    assert r["mode"] == mode and r["truncated"]
    assert r["first_divergence"] is None, r["first_divergence"]
    assert r["identical"] == r["compared"] >= 100
    assert r["first_row_divergence"] is None and r["rows_identical"] == r["rows_compared"] >= 100


def test_can_log_hook_writes_blf_that_python_can_reads_while_open(tmp_path):
    rec = RunRecorder(tmp_path / "run", lockstep=False, clock=StampingClock())
    log = rec.can_log()
    for i in range(40):
        log.log(can.Message(arbitration_id=0x1E0000 + i, data=bytes([i] * 8), is_extended_id=True),
                stamp_ns=rec.clock.now_ns())
    rec.flush()  # what the recorder does every second: a kill now loses nothing of this
    frames = list(can.LogReader(str(tmp_path / "run" / "can.blf")))
    assert len(frames) == 40 and frames[5].arbitration_id == 0x1E0005 and frames[5].data == bytes([5] * 8)
    assert abs(frames[0].timestamp - time.time()) < 60  # epoch seconds, from the loop clock
    rec.finish({}, {"ok": True})
    assert len(list(can.LogReader(str(tmp_path / "run" / "can.blf")))) == 40
