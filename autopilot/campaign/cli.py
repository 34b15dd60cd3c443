"""``autopilot campaign SPEC.toml``: the command line of a campaign (options, output, exit status).

Imported by ``autopilot --help`` (the parser): nothing heavy at the top; the spec, the runner and the report
are imported when the command runs.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

__all__ = ["add_arguments", "main", "DESCRIPTION", "EPILOG", "EXIT_BAD_SPEC", "EXIT_BACKEND", "EXIT_INTERRUPTED"]

EXIT_BAD_SPEC = 2
EXIT_BACKEND = 3
EXIT_INTERRUPTED = 130

DESCRIPTION = """\
Many offline runs of one scenario over axes (model mismatch, disturbances, current, noise, command delay, a weak
or dead thruster, start offsets, seeds), a grid or a seeded Monte-Carlo, for each controller; results and a
report in the output directory. docs/campaigns.md has every key of a spec."""

EPILOG = """\
example spec (docs/campaigns/bluerov-grid-small.toml):

  [campaign]
  name = "bluerov-grid-small"
  scenario = "bluerov-helix"        # built-in name, or a path (relative to the spec)
  duration_s = 120.0                # default: the scenario's
  controllers = ["mlnn", "pid"]
  actuators = "thrusters"           # or "ideal"
  mode = "grid"                     # or "montecarlo" (with cases = N per controller, seed = S)

  [axes.mass]                       # plant mass x value (the controller keeps the nominal model)
  values = [0.7, 1.0, 1.3]
  [axes.thruster]                   # a weak or dead thruster of the plant
  values = ["none", "heave_front_port"]
  [axes.thruster_gain]
  values = [0.0]                    # a Monte-Carlo takes range = [lo, hi] instead

  [success]                         # optional: default max(1 m, 10 x the designed floor)
  max_pos_err_m = 0.5

examples:
  autopilot campaign docs/campaigns/bluerov-grid-small.toml --dry-run     # the cases, nothing run
  autopilot campaign docs/campaigns/bluerov-grid-small.toml               # all local cores
  autopilot campaign docs/campaigns/bluerov-montecarlo.toml --workers 2 --out runs/mc
  autopilot campaign docs/campaigns/bluerov-montecarlo.toml --out runs/mc # again: only the missing cases
  autopilot campaign docs/campaigns/bluerov-montecarlo.toml --only 1a2b3c4d5e6f7a8b --out runs/mc/only-1a2b
  autopilot campaign docs/campaigns/bluerov-montecarlo.toml --ray local   # on a local Ray (loopback only)
  autopilot campaign docs/campaigns/bluerov-montecarlo.toml --ray auto    # on the Ray cluster of this machine

Exit status: 0 the campaign ran (whatever its success rate), 2 a bad spec or option (the message names the
file and the field), 3 the back end failed (Ray not installed or not reachable, a worker process died),
130 interrupted (the rows written so far are kept: the same command resumes)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC.toml", help="the campaign spec (docs/campaigns.md)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory: results.csv, results.jsonl, report.md, report.json, boxplots.png "
                        "(default runs/campaign-<name>/). A directory with results resumes: only the missing "
                        "cases run")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local processes (default: all cores; 1 runs the cases in this process); with --ray local, "
                        "the local Ray's CPUs")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="local|auto|ADDRESS",
                   help="run the cases on Ray (pip install 'nnauv-autopilot[cluster]'): local (the default of a bare "
                        "--ray) starts one on this machine, loopback only; auto or ADDRESS joins a cluster")
    p.add_argument("--only", action="append", default=None, metavar="KEY",
                   help="run only this case (its key from --dry-run or the report, or a unique prefix; repeat or "
                        "separate with commas for more), whatever --out holds, and print its row")
    p.add_argument("--dry-run", action="store_true", help="list the cases and their count; run nothing")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object on stdout (the summary; with --only the row; with --dry-run the cases)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def _err(text: str) -> None:
    print(f"autopilot: {text}", file=sys.stderr, flush=True)


def _axes_text(config: dict) -> str:
    return " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in config.get("axes", {}).items())


def _dry_run(spec, as_json: bool) -> int:
    cases = spec.cases()
    if as_json:
        print(json.dumps({"campaign": spec.name, "spec": spec.source, "count": len(cases),
                          "cases": [{"index": c.index, "key": c.key, "controller": c.controller, "config": c.config}
                                    for c in cases]}))
        return 0
    per = ("" if spec.mode == "grid" else f", {spec.cases_per_controller} draws each, seed {spec.seed}")
    print(f"campaign {spec.name}: {len(cases)} cases ({spec.mode}, {len(spec.controllers)} "
          f"controller{'s' if len(spec.controllers) != 1 else ''}{per}; {spec.duration_s:g} s each); nothing run")
    for c in cases:
        print(f"{c.index:5d}  {c.key}  {c.controller:7s} {_axes_text(c.config)}")
    return 0


def _print_rows(rows: list[dict], as_json: bool) -> None:
    if as_json:
        print(json.dumps(rows[0] if len(rows) == 1 else {"rows": rows}))
        return
    for r in rows:
        width = max(len(k) for k in r)
        print("\n".join(f"{k:{width}s}  {json.dumps(v) if isinstance(v, (dict, list)) else v}" for k, v in r.items()))
        print()


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def main(args) -> int:
    """Run ``autopilot campaign`` with parsed ``args``; the exit status (module :data:`EPILOG`)."""
    from auv.config.validate import ConfigError
    from autopilot.campaign.spec import load_spec

    if args.workers is not None and args.workers < 1:
        _err("error: --workers must be at least 1")
        return EXIT_BAD_SPEC
    try:
        spec = load_spec(args.spec)
    except ConfigError as exc:
        _err(f"error: {exc}")
        return EXIT_BAD_SPEC
    if args.dry_run:
        try:
            return _dry_run(spec, args.json)
        except ConfigError as exc:
            _err(f"error: {exc}")
            return EXIT_BAD_SPEC
    from concurrent.futures.process import BrokenProcessPool

    from autopilot.campaign.backends import RayUnavailable
    from autopilot.campaign.report import format_summary
    from autopilot.campaign.run import run_campaign

    out = Path(args.out) if args.out else Path("runs") / f"campaign-{spec.name}"
    only = [k for item in args.only for k in item.split(",") if k] if args.only else None
    previous = signal.signal(signal.SIGTERM, _sigterm)  # stop the workers and keep the rows, as on Ctrl-C
    try:
        res = run_campaign(spec, out, workers=args.workers, ray=args.ray, progress=not args.quiet, only=only)
    except ConfigError as exc:
        _err(f"error: {exc}")
        return EXIT_BAD_SPEC
    except (RayUnavailable, BrokenProcessPool) as exc:
        _err(f"error: {exc or type(exc).__name__}; the rows written so far are in {out} (the same command resumes)")
        return EXIT_BACKEND
    except KeyboardInterrupt:
        _err(f"interrupted: the rows written so far are in {out}; the same command runs only the missing cases")
        return EXIT_INTERRUPTED
    finally:
        signal.signal(signal.SIGTERM, previous)
    if only is not None:
        _print_rows(res.rows, args.json)
        return 0
    rep = res.report
    files = {k: str(rep[k]) for k in ("md", "json", "boxplots", "parquet") if k in rep}
    if args.json:
        print(json.dumps({"campaign": spec.name, "spec": spec.source, "out_dir": str(res.out_dir),
                          "cases": len(res.rows), "ran": res.ran, "resumed": res.resumed, "wall_s": res.wall_s,
                          "summary": rep["summary"], "files": files, "plot_note": rep.get("plot_note")}))
        return 0
    s = rep["summary"]
    print(f"campaign {spec.name}: {len(res.rows)} cases ({res.ran} run now, {res.resumed} read back) in "
          f"{res.wall_s:.1f} s; success {100 * (s['success_rate'] or 0):.0f} %")
    print()
    print(format_summary(s))
    print()
    if rep.get("plot_note"):
        print(f"no box plots: {rep['plot_note']}")
    print(f"results: {res.out_dir / 'results.csv'}; report: {', '.join(files.values())}")
    return 0
