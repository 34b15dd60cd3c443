#!/usr/bin/env python3
"""The paper's Table 3, reproduced: mlnn, slnn-l and slnn-s on paper-helix.

Prints the paper's numbers and the measured ones side by side (markdown).
UB = max of ‖e‖ over the last half of the run; RMSE over the whole run
(autopilot/metrics.py), the same for every controller.

    python tools/table3.py                 # 600 s, three runs (about a minute)
    python tools/table3.py --json
    python tools/table3.py --plots runs/table3
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from autopilot.sim.offline import simulate  # noqa: E402
from auv.config import load_scenario  # noqa: E402

PAPER = {
    "mlnn": {"ub": [0.0852, 0.0034, 0.0115], "rmse": [0.0845, 0.0024, 0.0045]},
    "slnn-l": {"ub": [0.1095, 0.1150, 0.0197], "rmse": [0.0894, 0.0796, 0.0107]},
    "slnn-s": {"ub": [0.1893, 0.3704, 0.1200], "rmse": [0.1254, 0.2516, 0.0728]},
}
LABEL = {"mlnn": "Proposed (MLNN)", "slnn-l": "SLNN-L", "slnn-s": "SLNN-S"}


def comparisons(measured: dict) -> dict:
    """Which of the six numbers the proposed controller beats (paper row; both baselines)."""
    m = measured["mlnn"]
    six = lambda d: d["ub"] + d["rmse"]  # noqa: E731
    out = {
        "mlnn_at_or_below_paper": [a <= b for a, b in zip(six(m), six(PAPER["mlnn"]))],
    }
    for base in ("slnn-l", "slnn-s"):
        if base in measured:
            out[f"mlnn_below_{base}"] = [a < b for a, b in zip(six(m), six(measured[base]))]
    return out


def markdown(measured: dict) -> str:
    hdr = "| method | source | UB ‖e1‖ | UB ‖e2‖ | UB ‖e3‖ | RMSE ‖e1‖ | RMSE ‖e2‖ | RMSE ‖e3‖ |"
    rows = [hdr, "|" + "---|" * 8]
    for c in ("mlnn", "slnn-l", "slnn-s"):
        rows.append(f"| {LABEL[c]} | paper | " + " | ".join(f"{v:.4f}" for v in PAPER[c]["ub"] + PAPER[c]["rmse"]) + " |")
        if c in measured:
            m = measured[c]
            if m.get("diverged_at_s") is not None:
                rows.append(f"| {LABEL[c]} | measured | diverged at {m['diverged_at_s']:.1f} s |||||| ")
            else:
                rows.append(f"| {LABEL[c]} | measured | " + " | ".join(f"{v:.4g}" for v in m["ub"] + m["rmse"]) + " |")
    cmp = comparisons(measured)
    names = ["UB e1", "UB e2", "UB e3", "RMSE e1", "RMSE e2", "RMSE e3"]
    rows.append("")
    for key, flags in cmp.items():
        miss = [n for n, f in zip(names, flags) if not f]
        rows.append(f"{key}: {sum(flags)}/6" + (f" (not: {', '.join(miss)})" if miss else ""))
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-helix")
    ap.add_argument("--duration", type=float, default=None, metavar="S", help="override the scenario's 600 s")
    ap.add_argument("--json", action="store_true", help="one JSON object: {paper, measured, comparisons}")
    ap.add_argument("--plots", default=None, metavar="DIR", help="write the paper-style figures (PNG) to DIR")
    args = ap.parse_args(argv)
    results = {}
    measured = {}
    # The paper's law as it is: the gain schedule (which lowers λ3 to keep a gain margin of 2 in the sampled
    # loop, autopilot/core/schedule.py), the roll/pitch attitude feedback and the weights' leakage are for
    # flying, not for reproducing the paper's study.
    paper = load_scenario(args.scenario).with_paper_law()
    for c in ("mlnn", "slnn-l", "slnn-s"):
        if not args.json:
            print(f"running {c} ...", file=sys.stderr, flush=True)
        res = simulate(paper, c, duration_s=args.duration, record=args.plots is not None)
        results[c] = res
        s = res.summary()
        measured[c] = {"ub": s["ub"], "rmse": s["rmse"], "diverged_at_s": s["diverged_at_s"],
                       "weights_within_bounds": s["weights_within_bounds"], "wall_s": s["wall_s"]}
    plots = []
    if args.plots:
        from figures import plot_table3

        noisy = simulate(load_scenario("paper-helix-noise").with_paper_law(), "mlnn", duration_s=args.duration, record=True)
        plots = [str(p) for p in plot_table3(results, noisy, Path(args.plots))]
    if args.json:
        print(json.dumps({"paper": PAPER, "measured": measured, "comparisons": comparisons(measured), "plots": plots}))
    else:
        print(markdown(measured))
        for p in plots:
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
