"""A campaign's report: success rates and error percentiles per controller and per axis, the worst cases.

:func:`summarise` (rows → dict) is what ``report.json`` holds under ``summary`` and ``autopilot campaign --json``
prints; :func:`write_report` writes ``report.md``, ``report.json`` and ``boxplots.png``
(:mod:`autopilot.campaign.figures`, when matplotlib is importable) with, for every case, the one command that
reproduces it. :func:`format_summary` is the table printed on stdout.

The error is ``max_pos_err_last_half_m`` (the true position error, max over the last half). Its percentiles
(p50, p90, max) are over the cases that did not diverge (a diverged case's error ends where it stopped); the
diverged ones are counted beside them. An axis of a few values (at most :data:`MAX_VALUE_BINS`, e.g. a grid's)
gets one bin per value; a drawn one :data:`N_BINS` equal bins between its smallest and largest value (the last
one closed).
"""
from __future__ import annotations

import json
import math
import shlex
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.campaign.axes import AXES

__all__ = ["summarise", "write_report", "format_summary", "reproduce_command", "axis_bins", "MAX_VALUE_BINS",
           "N_BINS", "N_WORST"]

MAX_VALUE_BINS = 6
N_BINS = 4
N_WORST = 5
ERR = "max_pos_err_last_half_m"


def _pct(values: list) -> dict:
    """p50, p90 and max of the numbers in ``values`` (None and non-finite left out); None each without any."""
    v = np.array([x for x in values if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)],
                 float)
    if v.size == 0:
        return {"p50": None, "p90": None, "max": None}
    return {"p50": float(np.percentile(v, 50)), "p90": float(np.percentile(v, 90)), "max": float(v.max())}


def _group(rows: list[dict]) -> dict:
    """n, successes, success rate, diverged, errors, and the percentiles of the error, the saturated fraction
    and the energy of ``rows``."""
    n = len(rows)
    ok = sum(1 for r in rows if r.get("success"))
    finished = [r for r in rows if not r.get("diverged")]
    return {"n": n, "successes": ok, "success_rate": ok / n if n else None,
            "diverged": n - len(finished), "errors": sum(1 for r in rows if r.get("error")),
            ERR: _pct([r.get(ERR) for r in finished]),
            "saturated_fraction": _pct([r.get("saturated_fraction") for r in finished]),
            "energy_Ns": _pct([r.get("energy_Ns") for r in finished])}


def axis_bins(values: list) -> list[tuple[str, Callable]]:
    """(label, membership test) of each bin of an axis' values."""
    distinct = sorted(set(values), key=lambda x: (isinstance(x, str), x))
    if len(distinct) <= MAX_VALUE_BINS or any(isinstance(x, str) for x in distinct):
        return [(f"{x:g}" if isinstance(x, float) else str(x), (lambda x0: lambda x: x == x0)(x)) for x in distinct]
    lo, hi = float(distinct[0]), float(distinct[-1])
    edges = np.linspace(lo, hi, N_BINS + 1)
    out = []
    for i in range(N_BINS):
        a, b = float(edges[i]), float(edges[i + 1])
        last = i == N_BINS - 1
        label = f"[{a:.3g}, {b:.3g}{']' if last else ')'}"
        out.append((label, (lambda a, b, last: lambda x: a <= x <= b if last else a <= x < b)(a, b, last)))
    return out


def _worst(rows: list[dict], command: Callable | None) -> list[dict]:
    """The :data:`N_WORST` worst cases: the diverged ones first (earliest first), then by error, largest first."""
    def badness(r):
        if r.get("diverged"):
            return (0, r.get("diverged_at_s") if r.get("diverged_at_s") is not None else -1.0)
        e = r.get(ERR)
        return (1, -(e if e is not None else math.inf))

    out = []
    for r in sorted(rows, key=badness)[:N_WORST]:
        item = {"key": r["key"], "controller": r.get("controller"), "verdict": r.get("verdict"), ERR: r.get(ERR),
                "diverged_at_s": r.get("diverged_at_s"), "error": r.get("error"),
                "axes": {a: r[a] for a in AXES if a in r}}
        if command is not None:
            item["command"] = command(r["key"])
        out.append(item)
    return out


def reproduce_command(spec, key: str, out_dir: Path | str | None) -> str:
    """The one command that re-runs case ``key`` of ``spec`` (:class:`~autopilot.campaign.spec.CampaignSpec`)
    alone and prints its row; its output goes to ``OUT/only-KEY`` (``OUT``: the campaign's directory)."""
    base = Path(out_dir) if out_dir is not None else Path("runs") / f"campaign-{spec.name}"
    out = shlex.quote(str(base / f"only-{key}"))
    return f"autopilot campaign {shlex.quote(spec.source)} --only {key} --out {out}"


def summarise(rows: list[dict], command: Callable[[str], str] | None = None) -> dict:
    """The campaign's figures from its rows.

    Parameters
    ----------
    rows : result rows (:func:`autopilot.campaign.case.run_case`).
    command : key → the command that reproduces the case (the worst cases carry it), or None.

    Returns
    -------
    dict
        ``n``, ``success_rate``, ``all`` (the group figures of every row), ``controllers`` (name → group
        figures: ``n``, ``successes``, ``success_rate``, ``diverged``, ``errors``, and ``p50``/``p90``/``max``
        of ``max_pos_err_last_half_m``, ``saturated_fraction`` and ``energy_Ns``), ``axes`` (axis → list of
        bins, each ``bin`` and ``controllers``: name → group figures), ``worst`` (name → worst cases).
    """
    controllers = list(dict.fromkeys(r.get("controller") for r in rows))
    by_ctrl = {c: [r for r in rows if r.get("controller") == c] for c in controllers}
    axes = {}
    for a in AXES:
        vals = [r[a] for r in rows if a in r and r[a] is not None]
        if not vals:
            continue
        bins = []
        for label, member in axis_bins(vals):
            inside = [r for r in rows if a in r and r[a] is not None and member(r[a])]
            bins.append({"bin": label, "n": len(inside),
                         "controllers": {c: _group([r for r in inside if r.get("controller") == c])
                                         for c in controllers}})
        axes[a] = bins
    everything = _group(rows)
    return {"n": len(rows), "success_rate": everything["success_rate"], "all": everything,
            "controllers": {c: _group(by_ctrl[c]) for c in controllers},
            "axes": axes, "worst": {c: _worst(by_ctrl[c], command) for c in controllers}}


def _m(x, spec: str = ".3g") -> str:
    return "-" if x is None else format(x, spec)


def _rate(g: dict) -> str:
    return "-" if g["success_rate"] is None else f"{100 * g['success_rate']:.0f} %"


def format_summary(s: dict) -> str:
    """The per-controller table (markdown, also what ``autopilot campaign`` prints)."""
    lines = ["| controller | n | success | diverged | error p50 (m) | p90 | max | saturated p50 | energy p50 (N·s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c, g in s["controllers"].items():
        e, sat, en = g[ERR], g["saturated_fraction"], g["energy_Ns"]
        lines.append(f"| {c} | {g['n']} | {_rate(g)} ({g['successes']}) | {g['diverged']} | {_m(e['p50'])} | "
                     f"{_m(e['p90'])} | {_m(e['max'])} | {_m(sat['p50'], '.2%') if sat['p50'] is not None else '-'} "
                     f"| {_m(en['p50'], '.4g')} |")
    return "\n".join(lines)


def _markdown(spec, s: dict, rows: list[dict], command: Callable, meta: dict, plot_note: str) -> str:
    out = [f"# Campaign {spec.name}", "", spec.description or "", "",
           f"Spec `{spec.source}`: scenario `{spec.scenario}`, {spec.duration_s:g} s per run, actuators "
           f"{spec.actuators}, {spec.mode}"
           + (f" ({spec.cases_per_controller} draws per controller, seed {spec.seed})" if spec.mode == "montecarlo"
              else "") + f", {s['n']} cases ({meta['ran']} run now, {meta['resumed']} read back, "
           f"{meta['wall_s']:.1f} s).",
           "",
           "Success: not diverged and the true position error over the last half (its max) at or below "
           + (f"{spec.threshold_m:g} m (the spec's)." if spec.threshold_m is not None else
              "the \"left the path\" threshold, max(1 m, 10 × the controller's designed floor) "
              "(autopilot.report.path_threshold_m).")
           + " Error percentiles over the cases that did not diverge.", "",
           "## Per controller", "", format_summary(s), "", plot_note, ""]
    for a, bins in s["axes"].items():
        d = AXES[a]
        out += [f"## {a} ({d.doc}{', ' + d.unit if d.unit and d.unit != '×' else ''})", "",
                "| bin | controller | n | success | error p50 (m) | p90 | max |", "|---|---|---|---|---|---|---|"]
        for b in bins:
            for c, g in b["controllers"].items():
                if g["n"]:
                    e = g[ERR]
                    out.append(f"| {b['bin']} | {c} | {g['n']} | {_rate(g)} | {_m(e['p50'])} | {_m(e['p90'])} | "
                               f"{_m(e['max'])} |")
        out.append("")
    out += ["## Worst cases", ""]
    for c, items in s["worst"].items():
        out += [f"### {c}", "", "| key | verdict | error (m) | diverged at (s) | axes | reproduce |",
                "|---|---|---|---|---|---|"]
        for w in items:
            ax = ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in w["axes"].items())
            out.append(f"| `{w['key']}` | {w['verdict']}{' (' + w['error'] + ')' if w.get('error') else ''} | "
                       f"{_m(w[ERR])} | {_m(w['diverged_at_s'])} | {ax} | `{w['command']}` |")
        out.append("")
    out += ["## Every case", "", "| # | key | controller | verdict | error (m) | reproduce |",
            "|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.get('index')} | `{r['key']}` | {r.get('controller')} | {r.get('verdict')} | "
                   f"{_m(r.get(ERR))} | `{command(r['key'])}` |")
    return "\n".join(out) + "\n"


def write_report(spec, rows: list[dict], out_dir: Path, *, ran: int, resumed: int, wall_s: float) -> dict:
    """Write ``report.md``, ``report.json`` and (matplotlib permitting) ``boxplots.png`` into ``out_dir``.

    Returns
    -------
    dict
        ``md``, ``json`` and, when drawn, ``boxplots``: the paths; ``summary``: :func:`summarise`'s dict;
        ``plot_note``: why there is no figure (None when there is one).
    """
    from autopilot.campaign.figures import boxplots
    out_dir = Path(out_dir)

    def command(key: str) -> str:
        return reproduce_command(spec, key, out_dir)

    s = summarise(rows, command)
    png = out_dir / "boxplots.png"
    note = boxplots(rows, png)
    files: dict = {}
    if note is None:
        files["boxplots"] = png
        plot_note = "![box plots of the error per controller and per axis](boxplots.png)"
    else:
        plot_note = f"No box plots: {note}."
    meta = {"ran": ran, "resumed": resumed, "wall_s": wall_s}
    (out_dir / "report.md").write_text(_markdown(spec, s, rows, command, meta, plot_note), encoding="utf-8")
    doc = {"campaign": spec.name, "spec": spec.source, "out_dir": str(out_dir), **meta, "summary": s,
           "plot": str(png) if note is None else None, "plot_note": note,
           "cases": [{"index": r.get("index"), "key": r["key"], "controller": r.get("controller"),
                      "verdict": r.get("verdict"), "success": r.get("success"), ERR: r.get(ERR),
                      "command": command(r["key"])} for r in rows]}
    (out_dir / "report.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    files.update(md=out_dir / "report.md", json=out_dir / "report.json", summary=s, plot_note=note)
    return files
