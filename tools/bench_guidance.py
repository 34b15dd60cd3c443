#!/usr/bin/env python3
"""The CPU time of a guidance re-plan (autopilot/guidance/goto.py), the fast planner against the reference.

Cases: the go-tos of tests/test_guidance_trajectory.py (bluerov limits: ahead, abeam, behind, behind-close,
deeper, rest), a HOLD from a moving reference (``settle``), six seeded random go-tos with faster limits
(``rand0``..``rand5``: 0.4 m/s cruise, 0.15 m/s², 0.2 m/s³, random start speed and heading, targets within
15 m), and a LOITER_TIME mission leg (``loiter-time``: the executor plans once at the leg's start and once in
each of the next two updates; its figure is the longest of those three calls). Each case is planned
``--repeats`` times with ``time.thread_time`` (this thread's CPU, not the wall clock: the machine is shared);
the report gives, per case, the median and the largest of the repeats, then the median and the largest of
the per-case medians. The goal (issue 14): a re-plan at most 2 ms median and 5 ms at worst, so that one fits
in a 100 Hz period.

``python tools/bench_guidance.py [--repeats 7] [--json] [--no-reference]``
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np

from _bench import machine, machine_line  # first: this checkout on sys.path (tools/_bench.py)
from auv.config import GuidanceLimits, load_vehicle
from autopilot.guidance.executor import MissionExecutor
from autopilot.guidance.goto import plan_goto, plan_goto_reference, plan_settle, plan_settle_reference
from autopilot.guidance.legs import LoiterTime

BLUEROV = load_vehicle("bluerov").guidance
FAST = GuidanceLimits(speed_mps=0.4, max_speed_mps=0.6, max_accel_mps2=0.15, max_jerk_mps3=0.2)
CASES = {  # name: (start (η, η̇, η̈), heading, target, limits); as tests/test_guidance_trajectory.py
    "ahead": (([0, 0, 5], [0.2, 0, 0], [0, 0, 0]), 0.0, (20, 0, 5), BLUEROV),
    "abeam": (([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), 0.0, (0, 20, 5), BLUEROV),
    "behind": (([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), 0.0, (-20, 0, 5), BLUEROV),
    "behind-close": (([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), 0.0, (-2, 0.5, 5), BLUEROV),
    "deeper": (([0, 0, 5], [0.3, 0, 0], [0, 0.02, 0]), 0.0, (10, 3, 12), BLUEROV),
    "rest": (([0, 0, 5], [0, 0, 0], [0, 0, 0]), 0.0, (5, 5, 5), BLUEROV),
}
SETTLE = ([0, 0, 5], [0.4, 0, 0.1], [0, 0.05, 0])


def random_cases(n: int = 6, seed: int = 7) -> dict:
    """``n`` seeded random go-tos (the draws of tests/test_guidance_trajectory.py's random test)."""
    rng = np.random.default_rng(seed)
    out = {}
    for i in range(n):
        sp = rng.uniform(0.0, 0.4)
        psi = rng.uniform(-math.pi, math.pi)
        state = ([0, 0, 5], [sp * math.cos(psi), sp * math.sin(psi), rng.uniform(-0.1, 0.1)], [0, 0, 0])
        target = tuple(float(c) for c in rng.uniform(-15, 15, 3) + np.array([0, 0, 5]))
        out[f"rand{i}"] = (state, psi, target, FAST)
    return out


def _cpu(fn) -> float:
    t0 = time.thread_time()
    fn()
    return time.thread_time() - t0


def _loiter_time_calls() -> list[float]:
    """The CPU time of each planning call of a LOITER_TIME leg: its start, then the two corrections."""
    leg = LoiterTime(1, (12.0, -6.0, 6.0), time_s=30.0, radius_m=2.0)
    state = tuple(np.asarray(x, float) for x in ([0, 0, 5], [0.3, 0, 0], [0, 0, 0]))
    ex = MissionExecutor([leg], BLUEROV)
    far = np.array([1e3, 0.0, 0.0])  # the vehicle far away: no "reached" in these updates
    calls = [_cpu(lambda: ex.start(0.0, lambda t: state, 0.0))]
    for k in (1, 2):
        calls.append(_cpu(lambda: ex.update(0.01 * k, far, ex.plan, 0.0)))
    return calls


def _stats(xs: list[float]) -> dict:
    return {"median_ms": 1e3 * statistics.median(xs), "max_ms": 1e3 * max(xs)}


def run(repeats: int = 7, reference: bool = True) -> dict:
    cases = dict(CASES, **random_cases())
    impls = {"fast": (plan_goto, plan_settle)}
    if reference:
        impls["reference"] = (plan_goto_reference, plan_settle_reference)
    res: dict = {"machine": machine(), "repeats": repeats, "cases": {}}
    for which, (goto, settle) in impls.items():
        for name, (state, psi, target, lim) in cases.items():
            xs = [_cpu(lambda: goto(0.0, state, psi, target, lim)) for _ in range(repeats)]
            res["cases"].setdefault(name, {})[which] = _stats(xs)
        xs = [_cpu(lambda: settle(0.0, SETTLE, 0.0, BLUEROV)) for _ in range(repeats)]
        res["cases"].setdefault("settle", {})[which] = _stats(xs)
    xs = [max(_loiter_time_calls()) for _ in range(repeats)]
    res["cases"]["loiter-time"] = {"fast": _stats(xs)}
    for which in impls:
        med = [c[which]["median_ms"] for c in res["cases"].values() if which in c]
        res[which] = {"median_of_medians_ms": statistics.median(med), "max_of_medians_ms": max(med),
                      "max_ms": max(c[which]["max_ms"] for c in res["cases"].values() if which in c)}
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--no-reference", action="store_true", help="time the fast planner only")
    a = ap.parse_args(argv)
    res = run(a.repeats, not a.no_reference)
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    print(machine_line(res["machine"]) + f"; CPU time per re-plan (ms), {a.repeats} repeats: median / max")
    ref = not a.no_reference
    print(f"{'case':14s} {'fast':>15s}" + (f" {'reference':>15s} {'speed-up':>8s}" if ref else ""))
    for name, c in res["cases"].items():
        f = c["fast"]
        line = f"{name:14s} {f['median_ms']:7.2f} / {f['max_ms']:5.2f}"
        if ref and "reference" in c:
            r = c["reference"]
            line += f" {r['median_ms']:7.2f} / {r['max_ms']:5.2f} {r['median_ms'] / f['median_ms']:7.1f}x"
        print(line)
    for which in ("fast", "reference") if ref else ("fast",):
        s = res[which]
        print(f"{which}: median of the cases' medians {s['median_of_medians_ms']:.2f} ms, largest median "
              f"{s['max_of_medians_ms']:.2f} ms, largest single call {s['max_ms']:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
