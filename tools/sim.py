#!/usr/bin/env python3
"""Offline simulator: controller and plant in one process, a metrics table at the end.

Examples
--------
    python tools/sim.py --scenario paper-helix --controller mlnn
    python tools/sim.py --scenario paper-helix-noise --duration 60 --json
    python tools/sim.py --scenario paper-helix --plots runs/plots

UB = max of ‖e‖ over the last half of the run; RMSE over the whole run
(autopilot/metrics.py). Exit status: 0 ok, 1 the run diverged, 2 bad arguments/config.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv.config.validate import ConfigError
from auv.config import builtin_scenarios  # noqa: E402
from autopilot.core.controllers import CONTROLLERS, OverrideError  # noqa: E402
from autopilot.sim.offline import simulate  # noqa: E402
from autopilot.report import format_table  # noqa: E402


class Progress:
    """A one-line progress bar on stderr (silent when stderr is not a terminal)."""

    def __init__(self, label: str, enabled: bool):
        self.label = label
        self.enabled = enabled and sys.stderr.isatty()

    def __call__(self, t: float, dur: float) -> None:
        if self.enabled:
            frac = min(1.0, t / dur) if dur else 1.0
            n = int(frac * 30)
            sys.stderr.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {t:7.1f}/{dur:.0f} s")
            sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 80 + "\r")
            sys.stderr.flush()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-helix",
                    help=f"built-in name ({', '.join(builtin_scenarios())}) or path to a scenario TOML")
    ap.add_argument("--controller", default="mlnn", choices=CONTROLLERS)
    ap.add_argument("--vehicle", default=None, help="vehicle name or TOML path (default: the scenario's)")
    ap.add_argument("--rate", type=float, default=None, metavar="HZ", help="control rate (default: the scenario's)")
    ap.add_argument("--duration", type=float, default=None, metavar="S", help="duration (default: the scenario's)")
    ap.add_argument("--actuators", default="ideal", choices=("ideal", "thrusters"),
                    help="ideal: the plant gets the law's wrench (the paper's setting); thrusters: mixer, limits, lag")
    ap.add_argument("--no-lag-compensation", action="store_true",
                    help="do not invert the thrusters' first-order lag (thrusters only)")
    ap.add_argument("--anti-windup", default="compensate", choices=("compensate", "freeze", "none"),
                    help="how NN adaptation treats saturation (see autopilot/pipeline.py)")
    ap.add_argument("--engine", default="auto", choices=("auto", "reference", "fast"),
                    help="fast: the compiled kernels (autopilot/sim/fast.py; 10-100x faster, the same run to ~1e-12 "
                         "relative); reference: the readable loop; auto (default): fast where it covers the run")
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of the table")
    ap.add_argument("--plots", default=None, metavar="DIR", help="write PNG figures to DIR")
    args = ap.parse_args(argv)
    if args.rate is not None and not 1.0 <= args.rate <= 10000.0:
        ap.error("--rate must be between 1 and 10000 Hz")
    if args.duration is not None and not args.duration > 0:
        ap.error("--duration must be > 0")
    prog = Progress(f"{args.scenario}/{args.controller}", not args.json)
    try:
        res = simulate(args.scenario, args.controller, vehicle=args.vehicle, rate_hz=args.rate,
                       duration_s=args.duration, progress=prog, record=args.plots is not None,
                       actuators=args.actuators, lag_compensation=not args.no_lag_compensation,
                       anti_windup=args.anti_windup, engine=args.engine)
    except (ConfigError, OverrideError, ValueError) as exc:
        prog.done()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    prog.done()
    s = res.summary()
    s["engine"] = res.engine
    if args.plots:
        from figures import plot_single

        files = plot_single(res, Path(args.plots))
        s["plots"] = [str(f) for f in files]
    if args.json:
        print(json.dumps(s))
    else:
        print(format_table(s))
        for f in s.get("plots", []):
            print(f"wrote {f}")
    return 1 if s.get("diverged_at_s") is not None else 0


if __name__ == "__main__":
    sys.exit(main())
