#!/usr/bin/env python3
"""Benchmarks of the HIL loop on UDP loopback (about 15 s in all).

* Loop jitter in ``realtime`` at 100 Hz (controller mlnn) and 1 kHz (pid: the
  loop, not the law, is measured), p50 / p99 / max of ``wake − deadline``.
* Latency from a sensor frame on the wire to the next command on the wire,
  both stamped by the plant on CLOCK_MONOTONIC (system-wide on Linux), plus the
  autopilot's own view: age of the inputs when the law ran, and compute time.
* Lockstep speed at 100 Hz in multiples of real time (steady state, from the
  plant's frame timestamps; and end to end including process start-up).

Each realtime case runs twice: at normal priority, and under SCHED_FIFO
(priority 20, when permitted; the plant child inherits it), because on a shared
2-core machine the wake-up delays of an ordinary process dominate the jitter.

Targets (issue #4): p99 jitter ≤ 5 % of the period at 100 Hz; lockstep ≥ 20×.

Examples
--------
    python tools/bench_loop.py
    python tools/bench_loop.py --json
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from _bench import machine, machine_line  # first: this checkout on sys.path (tools/_bench.py)
from autopilot.sim.demo import Demo, DemoOptions
from autopilot.logs.cycle_log import load_cycles
from hil_plant.truth_log import load_truth


def _pct(a: np.ndarray) -> dict:
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(a.max())}


def _wire_latency_us(truth: dict) -> np.ndarray:
    """Per frame: first command received after the frame was sent, minus the send time (µs)."""
    sent, rx = truth["sent_ns"], np.sort(truth["cmd_rx_ns"])
    i = np.searchsorted(rx, sent)
    ok = i < rx.size
    return (rx[i[ok]] - sent[ok]) / 1e3


def _run(tmp: Path, name: str, **opts) -> tuple[dict, Demo]:
    # every cycle's row and every frame's truth row, whatever the duration (the statistics below need them)
    d = Demo(DemoOptions(run_dir=str(tmp / name), log_rate="full", **opts))
    return d.run(), d


def _realtime(tmp: Path, rate: float, controller: str, duration: float) -> dict:
    s, d = _run(tmp, f"rt{rate:g}", controller=controller, rate_hz=rate, duration_s=duration, realtime=True)
    loop = d.runner.loop_stats.summary(rate)
    cyc, _ = load_cycles(Path(s["run_dir"]) / "autopilot.npz")
    truth, _ = load_truth(Path(s["run_dir"]) / "truth.npz")
    active = cyc["stepped"] > 0.5
    period_us = 1e6 / rate
    jit = _pct(cyc["jitter_us"][active])  # steady state: the cycles in ACTIVE (not the plant's start-up)
    return {
        "rate_hz": rate, "controller": controller, "duration_s": duration,
        "jitter_us": jit,
        "jitter_all_cycles_us": {"p50": loop["jitter_p50_us"], "p99": loop["jitter_p99_us"],
                                 "max": loop["jitter_max_us"]},
        "jitter_p99_pct_of_period": 100.0 * jit["p99"] / period_us,
        "overruns": loop["overruns"], "cycles": loop["cycles"], "realignments": s["counters"].get("realignments", 0),
        "wire_latency_us": _pct(_wire_latency_us(truth)),
        "input_age_us": _pct(cyc["input_age_us"][active]),
        "compute_us": _pct(cyc["compute_us"][active]),
        "max_pos_err_last_half_m": s["max_pos_err_last_half_m"],
    }


def _lockstep(tmp: Path, duration: float, controller: str) -> dict:
    s, _ = _run(tmp, "lockstep", controller=controller, duration_s=duration)
    truth, _ = load_truth(Path(s["run_dir"]) / "truth.npz")
    sent = truth["sent_ns"]
    steady = (sent.size - 1) / 100.0 / ((sent[-1] - sent[0]) / 1e9) if sent.size > 1 else None
    return {"rate_hz": 100.0, "controller": controller, "duration_s": duration, "rtf_steady": steady,
            "rtf_end_to_end": s["rtf"],
            "wall_s": s["wall_s"], "frame_us": 1e6 / 100.0 / steady if steady else None}


class _Fifo:
    """SCHED_FIFO for the duration of a ``with`` block (no-op, ``ok = False``, when refused)."""

    def __init__(self, priority: int = 20):
        self.priority, self.ok = priority, False

    def __enter__(self):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            self.ok = True
        except (OSError, AttributeError):
            pass
        return self

    def __exit__(self, *exc):
        if self.ok:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def run(json_out: bool) -> dict:
    """Run the benchmarks; print a report (``json_out``: one JSON object) and return the results."""
    out: dict = machine()
    with tempfile.TemporaryDirectory(prefix="bench_loop-") as tmp:
        t = Path(tmp)
        out["realtime_100hz"] = _realtime(t / "a", 100.0, "mlnn", 5.0)
        out["realtime_1khz"] = _realtime(t / "b", 1000.0, "pid", 2.5)
        with _Fifo() as fifo:
            if fifo.ok:
                out["realtime_100hz_fifo"] = _realtime(t / "c", 100.0, "mlnn", 5.0)
                out["realtime_1khz_fifo"] = _realtime(t / "d", 1000.0, "pid", 2.5)
        out["lockstep_100hz"] = _lockstep(t / "e", 20.0, "mlnn")
        out["lockstep_100hz_pid"] = _lockstep(t / "f", 20.0, "pid")
    r100 = out.get("realtime_100hz_fifo", out["realtime_100hz"])
    ls = out["lockstep_100hz"]
    out["targets"] = {"jitter_p99_le_5pct_at_100hz": r100["jitter_p99_pct_of_period"] <= 5.0,
                      "lockstep_ge_20x": bool(ls["rtf_steady"] and ls["rtf_steady"] >= 20.0)}
    if json_out:
        print(json.dumps(out))
    else:
        print(machine_line(out))
        for key in ("realtime_100hz", "realtime_1khz", "realtime_100hz_fifo", "realtime_1khz_fifo"):
            if key not in out:
                continue
            r = out[key]
            j, w, a, c = r["jitter_us"], r["wire_latency_us"], r["input_age_us"], r["compute_us"]
            print(f"{key}: jitter p50/p99/max {j['p50']:.0f}/{j['p99']:.0f}/{j['max']:.0f} µs "
                  f"(p99 = {r['jitter_p99_pct_of_period']:.1f} % of the period), overruns {r['overruns']}/{r['cycles']}")
            print(f"  frame → command on the wire p50/p99/max {w['p50']:.0f}/{w['p99']:.0f}/{w['max']:.0f} µs; "
                  f"input age p50 {a['p50']:.0f} µs, compute p50 {c['p50']:.0f} µs")
        for key in ("lockstep_100hz", "lockstep_100hz_pid"):
            r = out[key]
            print(f"{key} ({r['controller']}): {r['rtf_steady']:.1f}x real time steady ({r['frame_us']:.0f} µs per "
                  f"frame), {r['rtf_end_to_end']:.1f}x end to end incl. start-up")
        print("targets: " + ", ".join(f"{k} {'OK' if v else 'MISSED'}" for k, v in out["targets"].items()))
    return out


if __name__ == "__main__":
    run("--json" in sys.argv[1:])
