#!/usr/bin/env python3
"""Replay benchmark: replay speed in multiples of real time, and the size of a run's logs per minute.

Records short HIL flights with ``autopilot demo`` (lockstep mlnn and pid, 20 s;
realtime mlnn, 3 s), then replays each through the real loop
(:func:`autopilot.replay.run.replay_run`, no output files) and reports

* ``replay_speed_x``: simulated seconds per wall second of the replay (whole
  replay: reading and decoding the tlog, the loop, the comparison); target ≥ 50×;
  ``loop_only_speed_x``: the same for the replayed loop alone (``Runner.run``);
* ``cycle_log_kB_per_min``: ``autopilot.npz`` (compressed), per minute of flight;
  also the tlog's and the uncompressed journal's (``cycles.npy``, what a killed run leaves);
* whether each replay was bit-identical.

Bounded to about 15 s on a 2-core machine (≤ 30 s).

Examples
--------
    python tools/bench_replay.py
    python tools/bench_replay.py --json
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _bench import machine, machine_line  # first: this checkout on sys.path (tools/_bench.py)
from autopilot.sim.demo import Demo, DemoOptions
from autopilot.logs.cycle_log import CycleLog
from autopilot.replay.run import replay_run

TARGET_SPEED_X = 50.0
CASES = (("lockstep_mlnn", "mlnn", False, 20.0), ("lockstep_pid", "pid", False, 20.0),
         ("realtime_mlnn", "mlnn", True, 3.0))


def _case(d: Path, controller: str, realtime: bool, duration_s: float) -> dict:
    Demo(DemoOptions(scenario="paper-helix", controller=controller, duration_s=duration_s, realtime=realtime,
                     run_dir=str(d))).run()
    best = None
    for _ in range(2):  # the better of two: the first also pays for imports and caches
        t0 = time.perf_counter()
        r = replay_run(d).result
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, r)
    wall, r = best
    minutes = r["sim_s"] / 60.0
    with np.load(d / "autopilot.npz") as z:
        n_thr = int(z["thrust_N"].shape[1])
    row_bytes = CycleLog(n_thr).dtype.itemsize
    return {
        "controller": controller, "mode": "realtime" if realtime else "lockstep", "flight_s": r["sim_s"],
        "cycles": r["cycles"], "replay_wall_s": wall, "replay_speed_x": r["sim_s"] / wall,
        "loop_only_speed_x": r["loop_speed_x"], "loop_us_per_cycle": 1e6 * r["loop_wall_s"] / max(1, r["cycles"]),
        "identical": r["first_divergence"] is None and r["identical"] == r["compared"],
        "commands": r["compared"], "rows_identical": r["rows_identical"] == r["rows_compared"],
        "cycle_log_kB_per_min": (d / "autopilot.npz").stat().st_size / 1024 / minutes,
        "tlog_kB_per_min": (d / "mavlink.tlog").stat().st_size / 1024 / minutes,
        "journal_kB_per_min": row_bytes * r["cycles"] / 1024 / minutes, "row_bytes": row_bytes,
        "thrusters": n_thr,
    }


def run(json_out: bool) -> dict:
    """Run the benchmark; print a report (``json_out``: one JSON object) and return the results."""
    t0 = time.perf_counter()
    out: dict = {**machine(), "target_speed_x": TARGET_SPEED_X}
    with tempfile.TemporaryDirectory(prefix="bench_replay-") as tmp:
        for name, ctl, rt, dur in CASES:
            out[name] = _case(Path(tmp) / name, ctl, rt, dur)
    out["replay_speed_x"] = {name: out[name]["replay_speed_x"] for name, *_ in CASES}
    out["cycle_log_kB_per_min"] = out["lockstep_mlnn"]["cycle_log_kB_per_min"]
    out["all_identical"] = all(out[name]["identical"] for name, *_ in CASES)
    out["speed_target_met"] = {name: v >= TARGET_SPEED_X for name, v in out["replay_speed_x"].items()}
    out["bench_wall_s"] = time.perf_counter() - t0
    if json_out:
        print(json.dumps(out))
    else:
        print(machine_line(out))
        for name, *_ in CASES:
            r = out[name]
            print(f"{name}: {r['flight_s']:.1f} s of flight replayed in {r['replay_wall_s']:.2f} s = "
                  f"{r['replay_speed_x']:.0f}x real time (target {TARGET_SPEED_X:.0f}x: "
                  f"{'OK' if r['replay_speed_x'] >= TARGET_SPEED_X else 'MISSED'}); "
                  f"{'identical' if r['identical'] else 'DIVERGED'} ({r['commands']} commands)")
            print(f"  the loop alone (without reading the logs): {r['loop_only_speed_x']:.0f}x, "
                  f"{r['loop_us_per_cycle']:.0f} µs per cycle")
            print(f"  logs per minute of flight: autopilot.npz {r['cycle_log_kB_per_min']:.0f} kB, "
                  f"mavlink.tlog {r['tlog_kB_per_min']:.0f} kB, journal cycles.npy {r['journal_kB_per_min']:.0f} kB "
                  f"({r['row_bytes']} B per cycle)")
        print(f"bench wall time {out['bench_wall_s']:.1f} s")
    return out


if __name__ == "__main__":
    run("--json" in sys.argv[1:])
