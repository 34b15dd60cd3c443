"""Figures for tools/sim.py and tools/table3.py (matplotlib, PNG). Only tools import this."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def _time_plots(res, rows: int, cols: int, size: tuple[float, float]):
    """``(res.arrays, fig, axs)``: a figure of rows × cols axes over the run's time (shared t axis)."""
    fig, axs = _plt().subplots(rows, cols, figsize=size, sharex=True)
    return res.arrays, fig, axs


def plot_trajectory(res, out: Path, name: str = "trajectory.png") -> Path:
    plt = _plt()
    a = res.arrays
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(a["eta_d"][:, 1], a["eta_d"][:, 0], -a["eta_d"][:, 2], "k--", lw=1, label="reference")
    ax.plot(a["eta1"][:, 1], a["eta1"][:, 0], -a["eta1"][:, 2], "C0", lw=1, label="vehicle")
    ax.set_xlabel("east (m)"); ax.set_ylabel("north (m)"); ax.set_zlabel("up (m)")
    ax.legend(loc="upper left")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(a["eta_d"][:, 1], a["eta_d"][:, 0], "k--", lw=1, label="reference")
    ax2.plot(a["eta1"][:, 1], a["eta1"][:, 0], "C0", lw=1, label="vehicle")
    ax2.plot(a["eta1"][0, 1], a["eta1"][0, 0], "C0o")
    ax2.set_xlabel("east (m)"); ax2.set_ylabel("north (m)"); ax2.set_aspect("equal", "datalim"); ax2.legend()
    fig.suptitle(f"{res.scenario} / {res.controller}: trajectory (NED shown as north/east/up)")
    return _save(fig, out / name)


def plot_errors(res, out: Path, name: str = "errors.png") -> Path:
    """Components of e1, e2, e3 over time (paper Fig. 4)."""
    a, fig, axs = _time_plots(res, 3, 1, (9, 7))
    for ax, key, unit in zip(axs, ("e1", "e2", "e3"), ("m", "m/s", "rad/s")):
        for j in range(3):
            ax.plot(a["t"], a[key][:, j], lw=0.8, label=f"{key}[{j + 1}]")
        ax.set_ylabel(f"{key} ({unit})"); ax.legend(loc="upper right", ncol=3); ax.grid(alpha=0.3)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle(f"{res.scenario} / {res.controller}: tracking errors (body frame)")
    return _save(fig, out / name)


def plot_estimates(res, out: Path, name: str = "f_vs_fhat.png") -> Path:
    """Unknown terms and their NN estimates (paper Figs. 5, 6): f1 = d1 and d2 against f̂1, f̂2."""
    a, fig, axs = _time_plots(res, 3, 2, (11, 7))
    for j in range(3):
        axs[j, 0].plot(a["t"], a["f1"][:, j], "k", lw=0.8, label=f"f1[{j + 1}] = d1")
        axs[j, 0].plot(a["t"], a["f1_hat"][:, j], "C1", lw=0.8, label="f̂1")
        axs[j, 1].plot(a["t"], a["f2"][:, j], "k", lw=0.8, label=f"d2[{j + 1}]")
        axs[j, 1].plot(a["t"], a["f2_hat"][:, j], "C2", lw=0.8, label="f̂2")
        axs[j, 0].legend(loc="upper right"); axs[j, 1].legend(loc="upper right")
    axs[0, 0].set_title("NN1: force (N)"); axs[0, 1].set_title("NN2: moment (N·m); f2 also absorbs I(ν − v̇2d)")
    axs[-1, 0].set_xlabel("t (s)"); axs[-1, 1].set_xlabel("t (s)")
    return _save(fig, out / name)


def plot_single(res, out: Path) -> list[Path]:
    out = Path(out)
    return [plot_trajectory(res, out), plot_errors(res, out), plot_estimates(res, out)]


def plot_table3(results: dict, noisy, out: Path) -> list[Path]:
    """Figures in the spirit of the paper's Figs. 4–6, 9–10 and 11–14."""
    plt = _plt()
    out = Path(out)
    files = [plot_errors(results["mlnn"], out, "fig4_errors_mlnn.png"),
             plot_estimates(results["mlnn"], out, "fig5_6_f_vs_fhat.png"),
             plot_trajectory(results["mlnn"], out, "trajectory_mlnn.png")]
    for base, fig_no in (("slnn-s", 9), ("slnn-l", 10)):
        fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        for i, (ax, lab) in enumerate(zip(axs, ("‖e1‖ (m)", "‖e2‖ (m/s)", "‖e3‖ (rad/s)"))):
            for c, col in (("mlnn", "C0"), (base, "C3")):
                r = results[c]
                ax.semilogy(r.arrays["t"], np.maximum(r.arrays["e_norms"][:, i], 1e-9), col, lw=0.8, label=c)
            ax.set_ylabel(lab); ax.legend(loc="upper right"); ax.grid(alpha=0.3)
        axs[-1].set_xlabel("t (s)")
        fig.suptitle(f"Fig. {fig_no}: error norms, proposed vs {base}")
        files.append(_save(fig, out / f"fig{fig_no}_norms_vs_{base}.png"))
    a = noisy.arrays
    for key, fig_no, unit in (("eta1", 11, "m"), ("v1", 12, "m/s"), ("v2", 13, "rad/s")):
        fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        n = min(len(a["t"]), int(30 * noisy.rate_hz))  # the first 30 s, where the noise is visible
        for j, ax in enumerate(axs):
            ax.plot(a["t"][:n], a[f"{key}_meas"][:n, j], "C7", lw=0.5, label="measured (noisy)")
            ax.plot(a["t"][:n], a[f"{key}_filt"][:n, j], "C0", lw=1.0, label="filtered")
            ax.plot(a["t"][:n], a[key][:n, j], "k--", lw=0.8, label="true")
            ax.set_ylabel(f"{key}[{j + 1}] ({unit})"); ax.legend(loc="upper right", ncol=3)
        axs[-1].set_xlabel("t (s)")
        fig.suptitle(f"Fig. {fig_no}: {key} with noise and filtered ({noisy.scenario})")
        files.append(_save(fig, out / f"fig{fig_no}_{key}_noisy_filtered.png"))
    files.append(plot_errors(noisy, out, "fig14_errors_with_noise.png"))
    return files
