#!/usr/bin/env python3
"""Benchmarks (not tests): what this machine measures, printed with the targets.

    python tools/bench.py            # a table
    python tools/bench.py --json     # one JSON object
    python tools/bench.py --quick    # fewer samples (a smoke run)

* controller step: ``ControlPipeline.step`` (filter + law + NN updates, ideal actuators, paper-helix), median
  and p99 in µs, on the measurements of a closed-loop run, with the reference classes and with
  ``engine="fast"`` (the compiled law, filter and allocation); the same through the thrusters on bluerov-helix;
* allocation: ``Allocator.allocate`` median µs, unsaturated and saturated wrenches;
* offline simulator: real-time factor of paper-helix (100 Hz, ideal actuators) and bluerov-helix (thrusters,
  realistic plant), 600 s each, with the fast engine (``simulate(engine="auto")``, the default) and the
  reference loop (a shorter run), and the start-up of a fresh process to its first simulated period (numba's
  cache warm);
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

TARGETS = {  # issue 15 (the fast core), on the 2-core machine
    "controller_step_fast_median_us": 20.0,
    "alloc_unsaturated_median_us": 20.0,
    "alloc_saturated_median_us": 100.0,
    "sim_rtf_paper_helix": 300.0,
    "sim_rtf_bluerov_helix": 150.0,
    "sim_startup_s": 2.0,
}


def _step_times(scenario: str, actuators: str, engine: str, n: int) -> np.ndarray:
    sc = load_scenario(scenario)
    veh = load_vehicle(sc.vehicle)
    run = simulate(sc, "mlnn", duration_s=n / sc.rate_hz, record=True, actuators=actuators)
    a = run.arrays
    pipe = ControlPipeline(veh, sc, "mlnn", 1.0 / sc.rate_hz, actuators=actuators, engine=engine)
    x0 = initial_state(sc, pipe.ref)
    from hil_plant.physics.dynamics import unpack

    _, R0, _, _ = unpack(x0)
    times = np.empty(len(a["t"]))
    for k in range(len(a["t"])):
        t0 = time.perf_counter_ns()
        pipe.step(float(a["t"][k]), a["eta1_meas"][k], R0, a["v1_meas"][k], a["v2_meas"][k])
        times[k] = (time.perf_counter_ns() - t0) / 1e3
    return times[min(100, len(times) // 10):]  # the first periods pay for caches (and numba's first call)


def bench_controller_step(n: int) -> dict:
    """Time ``ControlPipeline.step`` on the measurements of a closed-loop run, both engines."""
    out = {}
    for label, scenario, act in (("", "paper-helix", "ideal"), ("_bluerov_thrusters", "bluerov-helix", "thrusters")):
        for engine, tag in (("reference", ""), ("fast", "_fast")):
            t = _step_times(scenario, act, engine, n)
            out[f"controller_step{tag}{label}_median_us"] = float(np.median(t))
            out[f"controller_step{tag}{label}_p99_us"] = float(np.percentile(t, 99))
    out["controller_step_samples"] = n
    return out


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


def bench_sim(duration_s: float, reference_s: float) -> dict:
    """Real-time factors: the fast engine over ``duration_s`` (the best of three), the reference over
    ``reference_s``; the start-up of a fresh process to the end of a 0.1 s run (imports, numba's cache)."""
    import subprocess

    out = {}
    for key, sc, act in (("paper_helix", "paper-helix", "ideal"), ("bluerov_helix", "bluerov-helix", "thrusters")):
        simulate(sc, "mlnn", duration_s=0.1, record=False, actuators=act)  # compiled or loaded from the cache
        walls = [simulate(sc, "mlnn", duration_s=duration_s, record=False, actuators=act).wall_s for _ in range(3)]
        out[f"sim_rtf_{key}"] = duration_s / min(walls)
        r = simulate(sc, "mlnn", duration_s=reference_s, record=False, actuators=act, engine="reference")
        out[f"sim_rtf_{key}_reference"] = reference_s / r.wall_s
    code = ("import time; t=time.perf_counter(); from autopilot.sim.offline import simulate; "
            "simulate('bluerov-helix', duration_s=0.1, actuators='thrusters'); print(time.perf_counter()-t)")
    root = Path(__file__).resolve().parents[1]
    starts = [float(subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True,
                                   check=True).stdout) for _ in range(3)]
    out["sim_startup_s"] = min(starts)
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
    res.update(bench_sim(60.0 if args.quick else 600.0, 10.0 if args.quick else 60.0))
    if not args.only_core:
        res.update(bench_sections(["loop", "can", "replay"]))
    res["targets"] = TARGETS
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"machine: {res['machine']}")
    rows = [
        ("controller step median, reference (µs)", res["controller_step_median_us"], ""),
        ("controller step median, fast (µs)", res["controller_step_fast_median_us"], "≤ 20"),
        ("controller step p99, fast (µs)", res["controller_step_fast_p99_us"], ""),
        ("step through the thrusters, bluerov, fast (µs)", res["controller_step_fast_bluerov_thrusters_median_us"], ""),
        ("allocation unsaturated median (µs)", res["alloc_unsaturated_median_us"], "≤ 20"),
        ("allocation saturated median (µs)", res["alloc_saturated_median_us"], "≤ 100"),
        ("offline sim, paper-helix ideal (× real time)", res["sim_rtf_paper_helix"], "≥ 300"),
        ("offline sim, bluerov-helix thrusters (× real time)", res["sim_rtf_bluerov_helix"], "≥ 150"),
        ("  the same, reference loop: paper-helix", res["sim_rtf_paper_helix_reference"], ""),
        ("  the same, reference loop: bluerov-helix", res["sim_rtf_bluerov_helix_reference"], ""),
        ("offline sim start-up to the first run, warm cache (s)", res["sim_startup_s"], "≤ 2"),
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
