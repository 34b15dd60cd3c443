"""The figures a user looks at first, from a run directory (``autopilot run``, ``demo`` or ``replay``).

    python tools/plot_run.py RUN_DIR [--out DIR]

PNGs into ``RUN_DIR/plots`` (or ``--out``):

``trajectory_3d.png``    the vehicle's path in 3-D (north, east, up) against the reference
``trajectory_plan.png``  the same in plan view (east right, north up)
``errors.png``           ‖e1‖ (m), ‖e2‖ (m/s), ‖e3‖ (rad/s) over the reference time, log scale
``thrusters.png``        each thruster's thrust (N) with its limits, and the normalised command
``f_vs_fhat.png``        the unknown terms f1 (N), f2 (N·m) against the NN estimates f̂1, f̂2
``jitter.png``           loop jitter histogram (realtime) and the cycle's compute time

The vehicle's path is the plant's true state when the directory has the HIL
plant's ``truth.npz`` (and then f1, f2 are the Table 2 disturbance at the true
state, as in the offline simulator's figures), otherwise the position the law was
given. Works on a run whose autopilot was killed (the ``cycles.npy`` journal and its
segments) and on a long run logged at the default rate (every cycle of the first 20 s,
then 2 rows a second: the curves are drawn through the logged rows; ``--log-rate
full`` logs every cycle, and ``autopilot replay RUN --out DIR`` rebuilds every row).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from autopilot.logs.cycle_log import load_cycles  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from figures import _plt, _save  # noqa: E402 (tools/figures.py: the same matplotlib set-up as sim.py's figures)


def _title(cfg: dict) -> str:
    sc = (cfg.get("scenario") or {}).get("name", "?")
    ctl = (cfg.get("pipeline") or {}).get("controller", "?")
    mode = "lockstep" if (cfg.get("runner") or {}).get("lockstep") else "realtime"
    return f"{sc} / {ctl} ({mode})"


def _vehicle(run_dir: Path, cfg: dict):
    from auv.config import load_vehicle

    for p in (run_dir / "vehicle.toml", Path((cfg.get("vehicle") or {}).get("source", "")), None):
        if p is not None and p.is_file():
            return load_vehicle(str(p))
    return None


def _truth(run_dir: Path):
    """The plant's truth log (``truth.npz``, or the journals of a plant that was killed), or None."""
    from hil_plant.truth_log import ROWS_NAME, load_truth

    if not ((run_dir / "truth.npz").is_file() or (run_dir / ROWS_NAME).is_file()):
        return None
    return load_truth(run_dir)[0]


def _disturbance(run_dir: Path, cfg: dict, truth: dict):
    """(t, f1, f2) of the Table 2 disturbance at the true state, or None."""
    from auv.config import load_scenario
    from hil_plant.physics.disturbances import Table2Disturbance

    p = run_dir / "scenario.toml"
    if truth is None or not p.is_file():
        return None
    sc = load_scenario(str(p))
    if sc.disturbance != "table2":
        return None
    d = Table2Disturbance(sc.disturbance_scale)
    x = truth["x"]
    f = [d(x[k, 7:10], x[k, 10:13], float(truth["t"][k])) for k in range(x.shape[0])]
    return truth["t"], np.array([a for a, _ in f]), np.array([b for _, b in f])


def plot_run(run_dir: str | Path, out: str | Path | None = None) -> list[Path]:
    """Write the figures (see the module docstring); returns their paths."""
    plt = _plt()
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "plots"
    cyc, _ = load_cycles(run_dir)
    cfg_path = run_dir / "config.json"
    cfg = json.loads(cfg_path.read_text()) if cfg_path.is_file() else {}
    title = _title(cfg)
    truth = _truth(run_dir)
    st = cyc["stepped"] > 0
    t = cyc["t_ref"]
    paths = []

    # trajectory: true path (plant) or the law's input, against the reference the law tracked
    ref = cyc["eta_d"][st]
    if truth is not None and truth["t"].size:
        pos, label = truth["x"][:, 0:3], "vehicle (plant truth)"
        if "eta_d" in truth:
            ref = truth["eta_d"]
    else:
        pos, label = cyc["eta1"][st], "vehicle (law input)"
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    ax.plot(ref[:, 1], ref[:, 0], -ref[:, 2], "k--", lw=1, label="reference")
    ax.plot(pos[:, 1], pos[:, 0], -pos[:, 2], "C0", lw=1, label=label)
    if pos.shape[0]:
        ax.plot([pos[0, 1]], [pos[0, 0]], [-pos[0, 2]], "C0o")
    ax.set_xlabel("east (m)"); ax.set_ylabel("north (m)"); ax.set_zlabel("up (m)"); ax.legend(loc="upper left")
    ax.set_title(f"{title}: trajectory")
    paths.append(_save(fig, out / "trajectory_3d.png"))
    fig, ax = plt.subplots(figsize=(6.5, 6))
    ax.plot(ref[:, 1], ref[:, 0], "k--", lw=1, label="reference")
    ax.plot(pos[:, 1], pos[:, 0], "C0", lw=1, label=label)
    if pos.shape[0]:
        ax.plot(pos[0, 1], pos[0, 0], "C0o", label="start")
    ax.set_xlabel("east (m)"); ax.set_ylabel("north (m)"); ax.set_aspect("equal", "datalim")
    ax.grid(alpha=0.3); ax.legend(); ax.set_title(f"{title}: plan view")
    paths.append(_save(fig, out / "trajectory_plan.png"))

    # error norms
    fig, axs = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for j, (ax, name, unit) in enumerate(zip(axs, ("‖e1‖", "‖e2‖", "‖e3‖"), ("m", "m/s", "rad/s"))):
        e = cyc["e_norms"][st, j]
        ax.semilogy(t[st], np.maximum(e, 1e-12), lw=0.8)
        ax.set_ylabel(f"{name} ({unit})"); ax.grid(alpha=0.3, which="both")
    axs[-1].set_xlabel("reference time (s)")
    axs[0].set_title(f"{title}: tracking errors")
    paths.append(_save(fig, out / "errors.png"))

    # thrusters: thrust with limits, and the normalised command
    veh = _vehicle(run_dir, cfg)
    thr = cyc["thrust_N"]
    n = thr.shape[1] if thr.ndim == 2 else 0
    fig, axs = plt.subplots(max(n, 1), 1, figsize=(9, 1.6 * max(n, 1) + 1), sharex=True, squeeze=False)
    for i in range(n):
        ax = axs[i, 0]
        ax.plot(t[st], thr[st, i], "C0", lw=0.8, label="thrust (N)")
        name = f"T{i + 1}"
        if veh is not None and i < len(veh.thrusters):
            th = veh.thrusters[i]
            name = th.name
            for lim in (th.max_forward_N, -th.max_reverse_N):
                ax.axhline(lim, color="C3", ls="--", lw=0.8)
        ax2 = ax.twinx()
        ax2.plot(t[st], cyc["controls"][st, i], "C1", lw=0.6, alpha=0.7)
        ax2.set_ylim(-1.05, 1.05); ax2.set_ylabel("u", color="C1")
        ax.set_ylabel(f"{name} (N)"); ax.grid(alpha=0.3)
    axs[-1, 0].set_xlabel("reference time (s)")
    axs[0, 0].set_title(f"{title}: thrusters (blue N with limits dashed; orange normalised command)")
    paths.append(_save(fig, out / "thrusters.png"))

    # f vs f̂
    dist = _disturbance(run_dir, cfg, truth)
    fig, axs = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    for j in range(3):
        for col, (key, unit) in enumerate((("f1", "N"), ("f2", "N·m"))):
            ax = axs[j, col]
            if dist is not None:
                ax.plot(dist[0], dist[1 + col][:, j], "k", lw=0.8, label=f"{key}[{j + 1}] (plant)")
            est = cyc[f"{key}_hat"][st, j]
            if np.isfinite(est).any():
                ax.plot(t[st], est, f"C{col + 1}", lw=0.8, label=f"{key}̂[{j + 1}]")
            ax.set_ylabel(unit); ax.grid(alpha=0.3); ax.legend(loc="upper right", fontsize=7)
    axs[0, 0].set_title("NN1: f1 vs f̂1" + ("" if dist is not None else " (no plant truth: f unknown)"))
    axs[0, 1].set_title("NN2: f2 vs f̂2 (f̂2 also absorbs I(ν − v̇2d))")
    axs[-1, 0].set_xlabel("time (s)"); axs[-1, 1].set_xlabel("time (s)")
    fig.suptitle(title)
    paths.append(_save(fig, out / "f_vs_fhat.png"))

    # loop timing
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    jit = cyc["jitter_us"]
    realtime = not (cfg.get("runner") or {}).get("lockstep", False)
    if realtime and jit.size:
        axs[0].hist(jit, bins=60, color="C0")
        axs[0].set_title(f"wake-up jitter: p50 {np.percentile(jit, 50):.0f} µs, p99 {np.percentile(jit, 99):.0f} µs")
        axs[0].set_yscale("log")
    else:
        axs[0].text(0.5, 0.5, "lockstep: simulated clock, no jitter", ha="center", va="center")
    axs[0].set_xlabel("jitter (µs)")
    comp = cyc["compute_us"]
    if comp.size:
        axs[1].hist(comp, bins=60, color="C2")
        axs[1].set_title(f"compute per cycle: p50 {np.percentile(comp, 50):.0f} µs")
        axs[1].set_yscale("log")
    axs[1].set_xlabel("compute (µs)")
    fig.suptitle(title)
    paths.append(_save(fig, out / "jitter.png"))
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir")
    ap.add_argument("--out", default=None, help="directory for the PNGs (default RUN_DIR/plots)")
    args = ap.parse_args(argv)
    try:
        for p in plot_run(args.run_dir, args.out):
            print(p)
    except (FileNotFoundError, ValueError) as exc:
        print(f"plot_run: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
