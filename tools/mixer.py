#!/usr/bin/env python3
"""Inspect a vehicle's thruster geometry and allocation.

Prints the thruster table, the 6×n effectiveness matrix [X, Y, Z, K, M, N] and its
rank, the 5×n controlled-DOF matrix B [X, Z, K, M, N] and its rank, the allocation
(pseudo-inverse) matrix, and the largest wrench reachable along each controlled
axis alone (the other four controlled components held at zero, thrusts within
their limits). Frames: body FRD; units: N, N·m, m.

Exit status: 0 on success, 2 on a bad command line or a bad vehicle file.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

_REPO_ROOT = Path(__file__).resolve().parents[1]
if str(_REPO_ROOT) not in sys.path:  # so that `python tools/mixer.py` works from any directory
    sys.path.insert(0, str(_REPO_ROOT))

from mixers.geometry import (
    CONTROLLED_LABELS,
    DOF_LABELS,
    ThrusterConfigError,
    effectiveness_matrix,
    parse_thrusters,
)
from mixers.allocation import Allocator

VEHICLES_DIR = _REPO_ROOT / "auv/config/vehicles"
_UNITS = {"X": "N", "Y": "N", "Z": "N", "K": "N·m", "M": "N·m", "N": "N·m"}
_BISECTION_STEPS = 60  # halvings of the bracket: below 1e-15 of the bound


class VehicleFileError(Exception):
    """The vehicle file cannot be read (message names the file and, where known, the field)."""


def resolve_vehicle(vehicle: str) -> Path:
    """A vehicle name (``paper`` → ``auv/config/vehicles/paper.toml``) or a TOML path."""
    candidate = Path(vehicle)
    if candidate.suffix == ".toml" or candidate.exists() or "/" in vehicle:
        return candidate
    return VEHICLES_DIR / f"{vehicle}.toml"


def load_thrusters(path: Path) -> tuple:
    """Read ``[[thrusters]]`` from a vehicle TOML file, validated."""
    try:
        with open(path, "rb") as handle:
            data = tomllib.load(handle)
    except FileNotFoundError:
        known = ", ".join(sorted(p.stem for p in VEHICLES_DIR.glob("*.toml")))
        raise VehicleFileError(f"{path}: no such file (known vehicles: {known})") from None
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise VehicleFileError(f"{path}: cannot read TOML: {exc}") from None
    try:
        return parse_thrusters(data.get("thrusters"), source=str(path))
    except ThrusterConfigError as exc:
        raise VehicleFileError(str(exc)) from None


def reachable_along(allocator: Allocator, axis: int, sign: float) -> float:
    """Largest ``s >= 0`` with ``sign * s * e_axis`` allocatable exactly (bisection).

    The reachable set ``{B f : f in the box}`` is convex and contains 0, so
    feasibility along a ray from 0 holds on an interval [0, s*]: bisection on the
    allocator's ``feasible`` flag converges to s*.
    """
    bound = float(np.abs(allocator.B[axis]) @ np.maximum(allocator.upper_N, -allocator.lower_N))
    direction = np.zeros(5)
    direction[axis] = sign
    if allocator.allocate(bound * direction).feasible:
        return bound
    low, high = 0.0, bound
    for _ in range(_BISECTION_STEPS):
        middle = 0.5 * (low + high)
        if allocator.allocate(middle * direction).feasible:
            low = middle
        else:
            high = middle
    return low


def report(path: Path, limit_scale: float = 1.0) -> dict[str, Any]:
    """Everything the tool prints, as a JSON-ready dictionary."""
    thrusters = load_thrusters(path)
    allocator = Allocator(thrusters, limit_scale=limit_scale)
    effectiveness = effectiveness_matrix(thrusters)
    controlled = allocator.B
    rank6 = int(np.linalg.matrix_rank(effectiveness))
    rank5 = int(np.linalg.matrix_rank(controlled))
    warnings = []
    if rank5 < 5:
        warnings.append(f"controlled-DOF matrix has rank {rank5} < 5: some of "
                        f"{', '.join(CONTROLLED_LABELS)} cannot be produced independently")
    reachable = {
        label: {"positive": reachable_along(allocator, i, 1.0),
                "negative": -reachable_along(allocator, i, -1.0),
                "unit": _UNITS[label]}
        for i, label in enumerate(CONTROLLED_LABELS)
    }
    names = [t.name for t in thrusters]
    return {
        "source": str(path),
        "limit_scale": limit_scale,
        "thrusters": [
            {"name": t.name, "position_m": t.position_m.tolist(), "axis": t.axis.tolist(),
             "max_forward_N": t.max_forward_N, "max_reverse_N": t.max_reverse_N,
             "channel": t.channel, "esc_index": t.esc_index, "curve": t.curve,
             "time_constant_s": t.time_constant_s}
            for t in thrusters
        ],
        "effectiveness": {"rows": list(DOF_LABELS), "columns": names,
                          "matrix": effectiveness.tolist(), "rank": rank6},
        "controlled": {"rows": list(CONTROLLED_LABELS), "columns": names,
                       "matrix": controlled.tolist(), "rank": rank5},
        "allocation": {"rows": names, "columns": list(CONTROLLED_LABELS),
                       "matrix": allocator.P.tolist()},
        "reachable": reachable,
        "warnings": warnings,
    }


def _matrix_text(title: str, rows: Sequence[str], columns: Sequence[str], matrix: Any) -> list[str]:
    width = max(9, *(len(c) for c in columns)) + 1
    label_width = max(len(r) for r in rows) + 1
    lines = [title, " " * label_width + "".join(f"{c:>{width}}" for c in columns)]
    for label, values in zip(rows, matrix):
        lines.append(f"{label:<{label_width}}" + "".join(f"{v:>{width}.4f}" for v in values))
    return lines


def format_text(data: dict[str, Any]) -> str:
    """Human-readable rendering of :func:`report`."""
    lines = [f"vehicle file: {data['source']}   (body FRD, SI units; limit scale {data['limit_scale']:g})", ""]
    header = f"{'name':<24}{'position_m':>27}{'axis':>27}{'fwd N':>8}{'rev N':>8}{'ch':>4}{'esc':>4}  curve      tau s"
    lines.append(header)
    for t in data["thrusters"]:
        position = "[" + ", ".join(f"{v:+.3f}" for v in t["position_m"]) + "]"
        axis = "[" + ", ".join(f"{v:+.3f}" for v in t["axis"]) + "]"
        lines.append(f"{t['name']:<24}{position:>27}{axis:>27}{t['max_forward_N']:>8.2f}"
                     f"{t['max_reverse_N']:>8.2f}{t['channel']:>4}{t['esc_index']:>4}  "
                     f"{t['curve']:<10} {t['time_constant_s']:.3f}")
    for key, title in (("effectiveness", "effectiveness matrix E (6×n, wrench per N)"),
                       ("controlled", "controlled-DOF matrix B (5×n)")):
        block = data[key]
        lines += ["", *_matrix_text(f"{title}, rank {block['rank']}",
                                    block["rows"], block["columns"], block["matrix"])]
    block = data["allocation"]
    lines += ["", *_matrix_text("allocation matrix P = B⁺ (n×5, N per N or N·m)",
                                block["rows"], block["columns"], block["matrix"])]
    lines += ["", "largest wrench along each controlled axis alone (others held at 0):"]
    for label, value in data["reachable"].items():
        lines.append(f"  {label}: {value['negative']:+10.3f} .. {value['positive']:+10.3f} {value['unit']}")
    for warning in data["warnings"]:
        lines += ["", f"WARNING: {warning}"]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="mixer.py",
        description="Show a vehicle's thruster table, effectiveness matrix (rows X Y Z K M N, "
                    "body FRD), controlled-DOF matrix (X Z K M N) with ranks, the allocation "
                    "(pseudo-inverse) matrix and the largest wrench reachable along each "
                    "controlled axis. Exit status 2 on a bad vehicle file.")
    parser.add_argument("vehicle", metavar="VEHICLE",
                        help=f"vehicle name (resolved to {VEHICLES_DIR}/NAME.toml) or path to a vehicle TOML file")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument("--limit-scale", type=float, default=1.0, metavar="S",
                        help="scale every thrust limit by S in (0, 1] (first-dive limits); default 1")
    args = parser.parse_args(argv)
    if not 0.0 < args.limit_scale <= 1.0:
        parser.error(f"--limit-scale must be in (0, 1], got {args.limit_scale}")
    path = resolve_vehicle(args.vehicle)
    try:
        data = report(path, args.limit_scale)
    except VehicleFileError as exc:
        print(f"mixer.py: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        print(format_text(data))
        for warning in data["warnings"]:
            print(f"mixer.py: warning: {warning}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
