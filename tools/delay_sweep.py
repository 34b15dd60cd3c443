#!/usr/bin/env python3
"""Command-delay sweep: how the law copes with a transport delay, with and without compensation.

For each delay ``d`` the offline simulator applies every thruster command ``d``
seconds late (``[plant] command_delay_s``, whole control periods) and the
controller runs either uncompensated or with its state predictor set to ``d``
(``[controller] delay_compensation_s``, see autopilot/core/predictor.py).
Reported: the true position error (max over the last half of the run, m),
divergence time, and the fraction of periods with a saturated thruster.

Examples
--------
    python tools/delay_sweep.py --scenario bluerov-helix
    python tools/delay_sweep.py --scenario paper-helix --delays 0,10,20,50,100 --duration 60 --json
    python tools/delay_sweep.py --scenario paper-helix --set lambda3=500 --compensation off
    python tools/delay_sweep.py --scenario bluerov-helix --delays 30,50,70 --compensation-s 0.05

Exit status: 0 done (whatever the runs did), 2 bad arguments or configuration.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv.config.validate import ConfigError
from auv.config import builtin_scenarios, load_scenario  # noqa: E402
from autopilot.core.controllers import CONTROLLERS, OverrideError  # noqa: E402
from autopilot.sim.offline import simulate  # noqa: E402


def parse_delays(text: str) -> list[float]:
    """``"0,10,50"`` (milliseconds) → ``[0.0, 0.01, 0.05]`` (seconds)."""
    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        ms = float(part)
        if not 0.0 <= ms <= 2000.0:
            raise ValueError(f"delay {part} ms out of range [0, 2000]")
        out.append(ms / 1000.0)
    if not out:
        raise ValueError("no delays given")
    return out


def parse_set(items: list[str]) -> dict:
    """``["lambda3=500", "rho=[0.1, 0, 0]"]`` → gain overrides (TOML values) for ``[controller.all]``."""
    over: dict = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        try:
            over[key.strip()] = tomllib.loads(f"v = {val.strip()}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"--set {item!r}: value is not a TOML value ({exc})") from None
    return over


def run_one(base, controller: str, over: dict, delay_s: float, comp_s: float, duration_s: float | None,
            actuators: str) -> dict:
    ctrl = {k: dict(v) for k, v in base.controller.items()}
    if over:
        ctrl.setdefault("all", {}).update(over)
    sc = dataclasses.replace(base, plant_command_delay_s=delay_s, controller=ctrl).with_delay_compensation(comp_s)
    res = simulate(sc, controller, duration_s=duration_s, record=False, actuators=actuators)
    s = res.summary()
    return {
        "delay_s": delay_s,
        "compensation_s": comp_s,
        "max_pos_err_last_half_m": s["max_pos_err_last_half_m"],
        "diverged_at_s": s["diverged_at_s"],
        "thruster_saturation_fraction": s.get("thruster_saturation_fraction"),
        "ub": s["ub"],
        "wall_s": s["wall_s"],
    }


def format_rows(rows: list[dict]) -> str:
    lines = ["| delay (ms) | compensation (ms) | max pos. error, last half (m) | diverged at (s) | saturated (%) |",
             "|---|---|---|---|---|"]
    for r in rows:
        div = r["diverged_at_s"]
        err = r["max_pos_err_last_half_m"]
        err_txt = "-" if err is None or div is not None else f"{err:.4g}"
        sat = r["thruster_saturation_fraction"]
        lines.append(f"| {1000 * r['delay_s']:.0f} | {1000 * r['compensation_s']:.0f} | {err_txt} | "
                     f"{'-' if div is None else f'{div:.2f}'} | {'-' if sat is None else f'{100 * sat:.1f}'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="bluerov-helix",
                    help=f"built-in name ({', '.join(builtin_scenarios())}) or path to a scenario TOML")
    ap.add_argument("--controller", default="mlnn", choices=CONTROLLERS)
    ap.add_argument("--delays", default="0,10,20,50,100", metavar="MS",
                    help="comma-separated command delays in milliseconds (default: 0,10,20,50,100)")
    ap.add_argument("--duration", type=float, default=60.0, metavar="S", help="duration of each run (default 60)")
    ap.add_argument("--compensation", default="both", choices=("off", "on", "both", "scenario"),
                    help="off: no predictor; on: predictor set to each delay; both (default); "
                         "scenario: the scenario's own delay_compensation_s")
    ap.add_argument("--compensation-s", type=float, default=None, metavar="S",
                    help="a fixed predictor delay for every run (to test a wrong delay estimate; overrides "
                         "--compensation)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="gain override for [controller.all], TOML value (repeatable): --set lambda3=500")
    ap.add_argument("--actuators", default="thrusters", choices=("ideal", "thrusters"),
                    help="thrusters (default; the delay applies to thruster commands only)")
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of the table")
    args = ap.parse_args(argv)
    try:
        delays = parse_delays(args.delays)
        over = parse_set(args.set)
    except ValueError as exc:
        ap.error(str(exc))
    if not args.duration > 0:
        ap.error("--duration must be > 0")
    if args.compensation_s is not None and not 0.0 <= args.compensation_s <= 2.0:
        ap.error("--compensation-s must be within [0, 2] s")
    try:
        base = load_scenario(args.scenario)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    plan: list[tuple[float, float]] = []
    for d in delays:
        if args.compensation_s is not None:
            plan.append((d, args.compensation_s))
            continue
        if args.compensation in ("off", "both"):
            plan.append((d, 0.0))
        if args.compensation == "on" or (args.compensation == "both" and d > 0.0):
            plan.append((d, d))
        if args.compensation == "scenario":
            plan.append((d, base.delay_compensation_s))
    rows = []
    t0 = time.perf_counter()
    for i, (d, c) in enumerate(plan):
        print(f"[{i + 1}/{len(plan)}] {base.name}: delay {1000 * d:.0f} ms, compensation {1000 * c:.0f} ms ...",
              file=sys.stderr, flush=True)
        try:
            row = run_one(base, args.controller, over, d, c, args.duration, args.actuators)
        except (ConfigError, OverrideError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        div = row["diverged_at_s"]
        print(f"      {'diverged at %.2f s' % div if div is not None else 'error %.4g m' % row['max_pos_err_last_half_m']}"
              f" ({row['wall_s']:.1f} s wall)", file=sys.stderr, flush=True)
        rows.append(row)
    out = {"scenario": base.name, "controller": args.controller, "duration_s": args.duration,
           "actuators": args.actuators, "gains": over, "runs": rows, "wall_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(out))
    else:
        gains = ", ".join(f"{k}={v}" for k, v in over.items()) or "scenario's"
        print(f"scenario {base.name}  controller {args.controller}  {args.duration:.0f} s per run  gains: {gains}")
        print()
        print(format_rows(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
