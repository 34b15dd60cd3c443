"""What a tune writes: the gains as a ``[controller.all]`` TOML section, the trial log, the result as JSON.

Files in the output directory (docs/tuning.md, "What you get"):

* ``gains.toml``: the tuned gains, ``[controller.all]`` (a scenario's or a campaign spec's table, to paste or to
  pass back as ``--start``), with comments saying what they were tuned on and what they scored;
* ``trials.csv``: one row per candidate (number, state, λ1, λ2, λ3, ρ1, cost and its terms, why pruned or
  rejected, wall time);
* ``tune.json``: everything (the problem, the first design, the start, the best, the scenario's gains on the
  same campaign, every trial, the best's loop margins);
* ``campaign.toml``: the campaign the tuned gains were judged on (``autopilot campaign campaign.toml`` re-runs
  it), and its report (``report.md``, ``report.json``, ``boxplots.png``: :mod:`autopilot.campaign.report`);
* ``cases/``: every candidate's rows (the campaign's results store; a re-run reads them back).
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from autopilot.tune.gains import PARAMS, Gains

__all__ = ["toml_text", "gains_section", "write_trials_csv", "TRIAL_COLUMNS", "trial_columns", "write_json"]


def trial_columns(params: tuple[str, ...] = PARAMS) -> tuple[str, ...]:
    """The trial log's columns for a family's searched gains (the NN laws' by default, the PID's)."""
    return ("number", "state", *params, "cost_m", "error_q_m", "saturation_q", "energy_use", "n", "diverged",
            "reason", "wall_s")


TRIAL_COLUMNS = trial_columns()


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"TOML has no {v!r} here")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a TOML basic string is a JSON string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as a TOML value")


def _key(k: str) -> str:
    ok = k and all(c.isalnum() or c in "_-" for c in k)
    return k if ok else json.dumps(k)


def toml_text(data: dict, header: str = "") -> str:
    """``data`` (nested dicts of str, int, float, bool and lists of them) as TOML: plain keys first, then each
    table (``[a.b]``) in order. ``header``: comment lines on top."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()] if header else []

    def emit(prefix: tuple[str, ...], table: dict) -> None:
        plain = {k: v for k, v in table.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in table.items() if isinstance(v, dict)}
        if prefix and (plain or not subs):
            if lines:
                lines.append("")
            lines.append("[" + ".".join(_key(p) for p in prefix) + "]")
        for k, v in plain.items():
            lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in subs.items():
            emit(prefix + (k,), v)

    emit((), data)
    return "\n".join(lines) + "\n"


def gains_section(g: Gains, header: str = "") -> str:
    """The ``[controller.all]`` section of ``g`` (the PID's ``[controller.pid]``), with ``header`` as comments."""
    return toml_text({"controller": g.overrides()}, header)


def write_trials_csv(path: Path, trials: list[dict], params: tuple[str, ...] = PARAMS) -> None:
    """The trial log: :func:`trial_columns` of ``params``, one row per candidate (``TrialRecord.as_dict``)."""
    cols = trial_columns(params)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(cols), extrasaction="ignore")
        w.writeheader()
        for t in trials:
            w.writerow({k: ("" if t.get(k) is None else t.get(k)) for k in cols})


def write_json(path: Path, obj: dict) -> None:
    with open(path, "w") as f:
        json.dump(obj, f, indent=1, allow_nan=False)
        f.write("\n")
