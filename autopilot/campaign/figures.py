"""The report's box plots (``boxplots.png``): the error per controller, and per bin of each axis.

matplotlib (the ``plots`` extra) is imported here only, when the figure is drawn, with the Agg back end (no
display); without it :func:`boxplots` returns why and the report says so. The error is
``max_pos_err_last_half_m`` of the cases that did not diverge, on a log scale; the bins are the report's
(:mod:`autopilot.campaign.report`).
"""
from __future__ import annotations

import math
from pathlib import Path

__all__ = ["boxplots"]

ERR = "max_pos_err_last_half_m"


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def boxplots(rows: list[dict], path: Path) -> str | None:
    """Draw the box plots of ``rows`` into ``path`` (PNG); None when drawn, else why not (one line)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib is not installed (pip install 'nnauv-autopilot[plots]')"
    from autopilot.campaign.axes import AXES
    from autopilot.campaign.report import axis_bins

    finished = [r for r in rows if not r.get("diverged") and _finite(r.get(ERR))]
    if not finished:
        return "no case finished without diverging"
    controllers = list(dict.fromkeys(r.get("controller") for r in rows))
    axes = [a for a in AXES if any(a in r and r[a] is not None for r in finished)]
    n = 1 + len(axes)
    cols = min(n, 3)
    nrows = math.ceil(n / cols)
    fig, grid = plt.subplots(nrows, cols, figsize=(5.0 * cols, 3.6 * nrows), squeeze=False)
    panels = [ax for line in grid for ax in line]
    first = panels[0]
    data = [[r[ERR] for r in finished if r.get("controller") == c] or [math.nan] for c in controllers]
    first.boxplot(data, tick_labels=controllers)
    first.set_yscale("log")
    first.set_ylabel("max true position error, last half (m)")
    first.set_title("per controller")
    width = 0.8 / max(1, len(controllers))
    for ax, a in zip(panels[1:], axes):
        bins = axis_bins([r[a] for r in finished if a in r and r[a] is not None])
        for j, c in enumerate(controllers):
            pos = [i + (j - (len(controllers) - 1) / 2) * width for i in range(len(bins))]
            d = [[r[ERR] for r in finished if r.get("controller") == c and a in r and member(r[a])] or [math.nan]
                 for _, member in bins]
            bp = ax.boxplot(d, positions=pos, widths=width * 0.9, patch_artist=True, manage_ticks=False,
                            medianprops={"color": "black"})
            for patch in bp["boxes"]:
                patch.set_facecolor(f"C{j}")
            ax.plot([], [], color=f"C{j}", label=c, linewidth=6)
        ax.set_xticks(range(len(bins)), [label for label, _ in bins], rotation=30, fontsize=7)
        ax.set_yscale("log")
        ax.set_title(f"{a} ({AXES[a].unit})" if AXES[a].unit else a)
        if len(controllers) > 1:
            ax.legend(fontsize=7)
    for ax in panels[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return None
