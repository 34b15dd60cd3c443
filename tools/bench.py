#!/usr/bin/env python3
"""Benchmarks (not tests): what this machine measures, printed with the targets.

    python tools/bench.py            # a table
    python tools/bench.py --json     # one JSON object
    python tools/bench.py --quick    # fewer samples (a smoke run)

* controller step: filters + law + NN updates (``ControlPipeline.step`` with ideal
  actuators), median and p99 in µs, on states from a closed-loop run;
* allocation: ``Allocator.allocate`` median µs, unsaturated and saturated wrenches;
* offline simulator: real-time factor on paper-helix at 100 Hz (ideal actuators
  and through the thrusters);
* the MAVLink loop (jitter, latency, lockstep speed), CAN (latency, encode cost) and replay speed,
  from tools/bench_loop.py, bench_can.py and bench_replay.py.

The machine is shared and noisy: figures are medians of repeated runs.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv.config import load_scenario, load_vehicle  # noqa: E402
from hil_plant.physics.build import initial_state
from autopilot.sim.offline import simulate  # noqa: E402
from autopilot.pipeline import ControlPipeline  # noqa: E402
from mixers.allocation import Allocator  # noqa: E402

TARGETS = {
    "controller_step_median_us": 50.0,
    "alloc_unsaturated_median_us": 20.0,
    "alloc_saturated_median_us": 100.0,
    "sim_rtf_ideal": 100.0,
}


def bench_controller_step(n: int) -> dict:
    """Time ``ControlPipeline.step`` (ideal actuators) on the states of a closed-loop run."""
    sc = load_scenario("paper-helix")
    veh = load_vehicle(sc.vehicle)
    run = simulate(sc, "mlnn", duration_s=n / sc.rate_hz, record=True)
    a = run.arrays
    pipe = ControlPipeline(veh, sc, "mlnn", 1.0 / sc.rate_hz, actuators="ideal")
    x0 = initial_state(sc, pipe.ref)
    from hil_plant.physics.dynamics import unpack

    _, R0, _, _ = unpack(x0)
    times = np.empty(len(a["t"]))
    for k in range(len(a["t"])):
        t0 = time.perf_counter_ns()
        pipe.step(float(a["t"][k]), a["eta1"][k], R0, a["v1"][k], a["v2"][k])
        times[k] = (time.perf_counter_ns() - t0) / 1e3
    return {"controller_step_median_us": float(np.median(times)), "controller_step_p99_us": float(np.percentile(times, 99)),
            "controller_step_samples": int(times.size)}


def bench_allocation(n: int) -> dict:
    veh = load_vehicle("paper")
    alloc = Allocator(veh.thrusters)
    rng = np.random.default_rng(0)
    B = np.array(alloc.B)
    lo, hi = np.array(alloc.lower_N), np.array(alloc.upper_N)
    unsat = [B @ rng.uniform(0.5 * lo, 0.5 * hi) for _ in range(n)]
    sat = []
    P = np.array(alloc.P)
    while len(sat) < n:
        w = 4.0 * (B @ rng.uniform(lo, hi))
        f = P @ w
        if np.any(f > hi) or np.any(f < lo):
            sat.append(w)
    out = {}
    for name, ws in (("unsaturated", unsat), ("saturated", sat)):
        t = np.empty(len(ws))
        for i, w in enumerate(ws):
            t0 = time.perf_counter_ns()
            alloc.allocate(w)
            t[i] = (time.perf_counter_ns() - t0) / 1e3
        out[f"alloc_{name}_median_us"] = float(np.median(t))
        out[f"alloc_{name}_p99_us"] = float(np.percentile(t, 99))
    return out


def bench_sim(duration_s: float) -> dict:
    out = {}
    for act in ("ideal", "thrusters"):
        r = simulate("paper-helix", "mlnn", duration_s=duration_s, record=False, actuators=act)
        out[f"sim_rtf_{act}"] = duration_s / r.wall_s
    out["sim_duration_s"] = duration_s
    return out


def bench_sections(names: list[str]) -> dict:
    """The other benchmark scripts in tools/ (MAVLink loop, CAN, replay), each a section of the result."""
    import contextlib
    import importlib
    import io

    out = {}
    for section, module in (("loop", "bench_loop"), ("can", "bench_can"), ("replay", "bench_replay")):
        if section not in names:
            continue
        try:
            mod = importlib.import_module(module)
        except ImportError:
            continue
        with contextlib.redirect_stdout(io.StringIO()):  # they print their own report
            out[section] = mod.run(json_out=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="fewer samples (a smoke run, not a measurement)")
    ap.add_argument("--only-core", action="store_true",
                    help="skip the MAVLink loop, CAN and replay benchmarks (tools/bench_loop.py, bench_can.py, bench_replay.py)")
    args = ap.parse_args(argv)
    n = 2000 if args.quick else 20000
    res: dict = {"machine": f"{platform.machine()} {platform.processor() or ''} {platform.python_version()}".strip()}
    res.update(bench_controller_step(n))
    res.update(bench_allocation(n))
    res.update(bench_sim(20.0 if args.quick else 120.0))
    if not args.only_core:
        res.update(bench_sections(["loop", "can", "replay"]))
    res["targets"] = TARGETS
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"machine: {res['machine']}")
    rows = [
        ("controller step median (µs)", res["controller_step_median_us"], "≤ 50"),
        ("controller step p99 (µs)", res["controller_step_p99_us"], ""),
        ("allocation unsaturated median (µs)", res["alloc_unsaturated_median_us"], "≤ 20"),
        ("allocation saturated median (µs)", res["alloc_saturated_median_us"], "≤ 100"),
        ("offline sim real-time factor, ideal", res["sim_rtf_ideal"], "≥ 100"),
        ("offline sim real-time factor, thrusters", res["sim_rtf_thrusters"], ""),
    ]
    print("| benchmark | measured | target |\n|---|---|---|")
    for name, v, tgt in rows:
        print(f"| {name} | {v:.1f} | {tgt} |")
    for section in ("loop", "can", "replay"):
        if section in res:
            print(f"\n{section} (tools/bench_{section}.py):")
            print(json.dumps(res[section], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
