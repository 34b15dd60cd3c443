"""``autopilot tune --vehicle FILE``: gains for a vehicle (docs/tuning.md).

Imported by ``autopilot --help`` (the parser): nothing heavy at the top; the tune package, the campaign and
optuna are imported when the command runs. ``add_arguments(parser)`` adds the options, ``main(args)`` runs it.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["add_arguments", "main", "DESCRIPTION", "EPILOG", "EXIT_OK", "EXIT_NONE_FLEW", "EXIT_BAD_INPUT",
           "EXIT_BACKEND"]

EXIT_OK = 0
EXIT_NONE_FLEW = 1
EXIT_BAD_INPUT = 2
EXIT_BACKEND = 3

DESCRIPTION = """\
Gains for your vehicle: a first design from its model (the rate loop at a fifth of its sampled-loop critical
gain for the rate, thruster lag and delay; the velocity loop a factor 5 below it and the thrusters' bandwidth,
the position loop at half the velocity loop's; rho for the sensor noise), then a seeded search (optuna, the
'tune' extra) over lambda1, lambda2, lambda3 and rho1 minimising a robust cost over a campaign: the 90th percentile over the cases of the true position error (max over
the last half), plus saturation and energy terms. A diverging candidate is rejected; one the stability analysis
gives less than a gain margin of 2 in any loop at the delay is pruned without a simulation. The starting point
is flown first, so the result is never worse than it on its own campaign. --controller pid searches the PID
baseline's four loop gains the same way (kp_pos, kd_pos, kp_att, kp_rate; its integrators and vertical loops
by its rule), from its rule, gated by its rate loop's margin. docs/tuning.md has the rule, the cost and the
output."""

EPILOG = """\
examples:
  autopilot tune --vehicle bluerov                                  # on bluerov-helix, 30 campaigns of 8 x 60 s
  autopilot tune --vehicle my-rov.toml --scenario my-mission.toml --delay 0.05 --budget 40 --out runs/tune-my-rov
  autopilot tune --vehicle bluerov --budget 4 --cases 2 --duration 20 --json          # a quick look
  autopilot tune --vehicle bluerov --start runs/tune-bluerov/gains.toml --seed 1       # go on from a result
  autopilot tune --vehicle bluerov --campaign docs/campaigns/bluerov-montecarlo.toml --cases 16 --ray local
  autopilot tune --vehicle bluerov --controller pid --budget 8 --cases 4 --duration 60      # the PID baseline

output (--out DIR, default runs/tune-<vehicle>-<scenario>/): gains.toml ([controller.all], the PID's
[controller.pid]; also printed),
trials.csv (every candidate), tune.json, campaign.toml (the campaign the gains were judged on) and its report
(report.md, report.json, boxplots.png), cases/ (every candidate's rows: a re-run with the same DIR reads them back).

Exit status: 0 done, 1 no candidate flew the campaign without diverging (nothing written but the trial log),
2 bad input (a file, an option, or optuna missing: pip install -e '.[tune]'), 3 the back end failed (Ray missing
or unreachable, a worker process died), 130 interrupted (the same command reads the cases flown back)."""


def _float(text: str) -> float:  # ranges are checked with the other inputs (autopilot.tune.run)
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``autopilot tune``."""
    p.add_argument("--vehicle", required=True, metavar="FILE",
                   help="the vehicle to tune: a built-in name (paper, bluerov, bluerov2, bluerov2-heavy) or a TOML path")
    p.add_argument("--scenario", default=None, metavar="S",
                   help="the scenario the campaign flies, at its control rate (built-in name or path; default: "
                        "--campaign's, else a built-in one flying a vehicle of this name, <name>-helix first, else "
                        "bluerov-helix with this vehicle)")
    p.add_argument("--controller", default="mlnn", choices=("mlnn", "slnn-s", "slnn-l", "pid"),
                   help="the controller whose gains to tune (default mlnn); pid: the cascade's four loop gains "
                        "kp_pos, kd_pos, kp_att, kp_rate, the rest by its rule, starting from the rule")
    p.add_argument("--delay", type=_float, default=None, metavar="S",
                   help="the loop delay (s) the design and the stability gate are for, flown as the campaign's "
                        "command delay (whole periods; default: the scenario's)")
    p.add_argument("--delay-spread", type=_float, default=0.0, metavar="S",
                   help="the margins must hold over delay ± this (s; default 0: the simulator knows the delay)")
    p.add_argument("--budget", type=int, default=30, metavar="N",
                   help="campaigns to fly (candidates simulated, the start included; pruned ones are free; default 30)")
    p.add_argument("--cases", type=int, default=8, metavar="N", help="Monte-Carlo cases per campaign (default 8)")
    p.add_argument("--duration", type=_float, default=60.0, metavar="S", help="each case's length (s; default 60)")
    p.add_argument("--seed", type=int, default=0, metavar="N",
                   help="the sampler's and the campaign's seed: the same budget and seed give the same result")
    p.add_argument("--start", default="design", metavar="design|scenario|FILE",
                   help="the first candidate: the first design (default), the scenario's gains, or a file's "
                        "[controller.all] (the PID's [controller.pid]; e.g. an earlier gains.toml)")
    p.add_argument("--campaign", default=None, metavar="SPEC.toml",
                   help="fly this campaign spec's axes instead of the default ones (its [campaign] scenario, "
                        "vehicle, controllers, cases, duration and seed are the tune's)")
    p.add_argument("--box", type=_float, default=4.0, metavar="F",
                   help="search each gain within a factor F of the start (default 4)")
    p.add_argument("--w-saturation", type=_float, default=None, metavar="M",
                   help="the cost's weight on the 90th percentile of the saturated fraction (m per unit; default 0.05)")
    p.add_argument("--w-energy", type=_float, default=None, metavar="M",
                   help="the cost's weight on the mean fraction of thrust capacity used (m per unit; default 0.01)")
    p.add_argument("--no-baseline", action="store_true",
                   help="do not also fly the scenario's own gains on the campaign (for the comparison)")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default runs/tune-<vehicle>-<scenario>/)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local processes per campaign (default: all cores; 1: in this process)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="local|auto|ADDRESS",
                   help="fly the cases on Ray (the 'cluster' extra), as autopilot campaign --ray")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout (tune.json's)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--verbose", action="store_true", help="also the campaign's line per case on stderr")


def _err(msg: str) -> None:
    print(f"error: {msg}", file=sys.stderr, flush=True)


def _fmt(x, spec: str = ".4g", unit: str = "") -> str:
    return "-" if x is None else f"{x:{spec}}{unit}"


def _progress_line(budget: int):
    def progress(rec, best, evaluated):
        what = (f"cost {rec.cost.value:.4g} m (p90 {rec.cost.error_q_m:.3g} m)" if rec.state == "complete"
                else f"{rec.state}: {rec.reason}")
        b = f"best {best.value:.4g} m (#{best.number})" if best is not None else "best -"
        print(f"tune: #{rec.number} [{evaluated}/{budget}] {rec.gains.label()}: {what}; {b} [{rec.wall_s:.1f} s]",
              file=sys.stderr, flush=True)
    return progress


def _table(outcome) -> str:
    p, r = outcome.prepared, outcome.result
    params = p.start.PARAMS
    nn = hasattr(p.start, "floor_m")
    mx = float(p.ctx.base.M[0])
    rows = [("start", r.start)]
    if outcome.baseline is not None and outcome.baseline is not r.start:
        rows.append(("the scenario's gains", outcome.baseline))
    if r.best is not None:
        rows.append((f"tuned (#{r.best.number})", r.best))
    out = [f"{'':26s} " + " ".join(f"{name:>9s}" for name in params) + (f" {'floor m':>8s}" if nn else "")
           + f" {'cost m':>8s} {'p90 err m':>9s} {'p90 sat':>8s}"]
    for label, t in rows:
        g, c = t.gains, t.cost
        ok = c is not None and t.state == "complete"
        out.append(f"{label[:26]:26s} " + " ".join(f"{getattr(g, name):9.4g}" for name in params)
                   + (f" {g.floor_m(mx):8.3g}" if nn else "")
                   + f" {(_fmt(c.value) if ok else t.state):>8s} "
                   f"{(_fmt(c.error_q_m) if ok else '-'):>9s} "
                   f"{(_fmt(None if c.saturation_q is None else 100 * c.saturation_q, '.3g', ' %') if ok else '-'):>8s}")
    return "\n".join(out)


def main(args: argparse.Namespace) -> int:
    """Run ``autopilot tune`` (exit status in :data:`EPILOG`)."""
    from auv.config.validate import ConfigError
    from autopilot.tune.cost import CostWeights
    from autopilot.tune.gains import GainsError
    from autopilot.tune.run import TuneRequest, default_scenario, prepare, run_tune, scenario_of_spec
    from autopilot.tune.search import MissingExtra, import_optuna
    from concurrent.futures.process import BrokenProcessPool
    from autopilot.campaign.backends import RayUnavailable

    try:
        import_optuna()  # before anything is loaded or flown
        if args.scenario:
            scenario, note = args.scenario, ""
        elif args.campaign:
            scenario, note = scenario_of_spec(args.campaign), ""
        else:
            scenario, note = default_scenario(args.vehicle)
        if note and not args.quiet:
            print(f"tune: {note}", file=sys.stderr, flush=True)
        w = CostWeights()
        weights = CostWeights(quantile=w.quantile,
                              saturation_m=w.saturation_m if args.w_saturation is None else args.w_saturation,
                              energy_m=w.energy_m if args.w_energy is None else args.w_energy)
        req = TuneRequest(scenario=scenario, vehicle=args.vehicle, controller=args.controller,
                          delay_s=args.delay, spread_s=args.delay_spread, budget=args.budget, cases=args.cases,
                          duration_s=args.duration, seed=args.seed, start=args.start, campaign=args.campaign,
                          box=args.box, weights=weights, baseline=not args.no_baseline)
        if args.workers is not None and args.workers < 1:
            raise ConfigError(f"--workers {args.workers}: expected an integer >= 1")
        prep = prepare(req)
    except MissingExtra as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    except (ConfigError, GainsError, ValueError) as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out else Path("runs") / f"tune-{prep.vehicle.name}-{prep.scenario.name}"
    if not args.quiet:
        d = prep.design
        print(f"tune: {req.controller} on {prep.vehicle.name}, scenario {prep.scenario.name}, "
              f"{1.0 / prep.ctx.dt:g} Hz, delay {1e3 * prep.ctx.timing.delay_s:g} ms, lag {1e3 * prep.ctx.timing.lag_s:g} ms; "
              f"{req.budget} campaigns of {req.cases} x {req.duration_s:g} s -> {out}", file=sys.stderr, flush=True)
        for n in (d.notes if d is not None else ()):
            print(f"tune: design: {n}", file=sys.stderr, flush=True)
        print(f"tune: start: {prep.start_note}", file=sys.stderr, flush=True)
    progress = None if args.quiet else _progress_line(req.budget)
    try:
        outcome = run_tune(prep, out, workers=args.workers, ray=args.ray, progress=progress,
                           case_progress=bool(args.verbose and not args.quiet))
    except KeyboardInterrupt:
        _err(f"interrupted: the cases flown so far are in {out / 'cases'}; the same command reads them back")
        return 130
    except (BrokenProcessPool, RayUnavailable) as exc:
        _err(f"the back end failed: {exc}")
        return EXIT_BACKEND
    summary = outcome.summary()
    best = outcome.result.best
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        from autopilot.tune.output import gains_section
        from autopilot.tune.run import header_of

        if best is not None:
            print(gains_section(best.gains, header_of(outcome)))
        print(_table(outcome))
        for k, v in outcome.files.items():
            print(f"{k}: {v}")
    if best is None:
        _err("no candidate flew the campaign without diverging (trials.csv says why each failed)")
        return EXIT_NONE_FLEW
    edge = outcome.result.at_box_edge()
    if edge and not args.quiet:
        print(f"tune: the best is at the edge of the search box ({', '.join(edge)}): go on with --start "
              f"{outcome.files.get('gains', out / 'gains.toml')} (and a smaller --box, e.g. 2)", file=sys.stderr,
              flush=True)
    return EXIT_OK
