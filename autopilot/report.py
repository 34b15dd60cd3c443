"""Run summaries and the metrics table, from the autopilot's and the plant's logs.

The autopilot's per-cycle log (``CycleLog``, schema ``autopilot_cycles/1``) lives in
:mod:`autopilot.logs.cycle_log`. The summary has the keys of ``tools/sim.py --json`` (same definitions, from
:mod:`autopilot.metrics`): UB and RMSE of ‖e1‖, ‖e2‖, ‖e3‖ from the autopilot's
per-cycle log (the cycles in which the law ran), position errors
``‖η1_true − η_d‖`` and the time to converge from the plant's truth log, plus
the HIL keys ``messages_in``, ``messages_out``, ``loop`` and ``run_dir``.
"""
from __future__ import annotations

import numpy as np

from autopilot.metrics import rmse, time_to_converge, ultimate_bound

__all__ = ["summarize", "format_table", "DIVERGE_POS_ERR_M"]

DIVERGE_POS_ERR_M = 1e3
"""A position error at or above this counts as divergence (as in :func:`autopilot.sim.offline.simulate`)."""


def _floats(a) -> list[float]:
    return [float(v) for v in a]


def summarize(cycles: dict[str, np.ndarray], truth: dict[str, np.ndarray] | None, *, scenario: str,
              controller: str, rate_hz: float, duration_s: float, wall_s: float, weights_within_bounds: bool,
              loop: dict, messages_in: int, messages_out: int, diverged_at_s: float | None = None,
              run_dir: str | None = None) -> dict:
    """The run's summary dict (see the module docstring).

    Parameters
    ----------
    cycles : autopilot per-cycle arrays (:class:`autopilot.logs.cycle_log.CycleLog`).
    truth : plant truth arrays (:mod:`hil_plant.truth_log`), or None when there is no plant log.
    loop : the runner's loop statistics (``rate_hz``, ``overruns``, ``jitter_p50_us``, ``jitter_p99_us``…).
    """
    stepped = cycles["stepped"] > 0.5
    en = cycles["e_norms"][stepped]
    wrench = cycles["wrench"][stepped]
    n = en.shape[0]
    pe = np.zeros(0)
    t_truth = np.zeros(0)
    if truth is not None and n:
        t_last = float(cycles["t_ref"][stepped][-1])
        keep = truth["t"] <= t_last + 0.5 / rate_hz
        t_truth = truth["t"][keep]
        pe = np.linalg.norm(truth["x"][keep, 0:3] - truth["eta_d"][keep], axis=1)
        bad = np.nonzero(~(pe < DIVERGE_POS_ERR_M))[0]
        if bad.size and diverged_at_s is None:
            diverged_at_s = float(t_truth[bad[0]])
    ttc = time_to_converge(t_truth, pe) if pe.size else None
    out = {
        "scenario": scenario,
        "controller": controller,
        "duration_s": float(duration_s),
        "rate_hz": float(rate_hz),
        "ub": _floats(ultimate_bound(en)) if n else [None] * 3,
        "rmse": _floats(rmse(en)) if n else [None] * 3,
        "max_pos_err_last_half_m": float(ultimate_bound(pe)) if pe.size else None,
        "max_abs_T_N": _floats(np.abs(wrench[:, :2]).max(axis=0)) if n else [None, None],
        "max_abs_tau_Nm": _floats(np.abs(wrench[:, 2:]).max(axis=0)) if n else [None] * 3,
        "weights_within_bounds": bool(weights_within_bounds),
        "diverged_at_s": diverged_at_s,
        "converged": bool(diverged_at_s is None and ttc is not None),
        "time_to_converge_s": ttc,
        "wall_s": float(wall_s),
        "rtf": (duration_s / wall_s) if wall_s > 0 else None,
        "actuators": "thrusters",
    }
    if n:
        out["thruster_saturation_fraction"] = float(np.mean(cycles["saturated_any"][stepped] > 0.5))
    if truth is not None and truth["thrust_N"].shape[0]:
        out["max_abs_thrust_N"] = _floats(np.abs(truth["thrust_N"]).max(axis=0))
    out["messages_in"] = int(messages_in)
    out["messages_out"] = int(messages_out)
    out["loop"] = {k: loop[k] for k in ("rate_hz", "overruns", "jitter_p50_us", "jitter_p99_us")}
    out["run_dir"] = run_dir
    return out


def _fmt(values, spec: str) -> str:
    return ", ".join("-" if v is None else format(v, spec) for v in values)


def format_table(s: dict) -> str:
    """The metrics table (``tools/sim.py``, ``autopilot demo``), plus the HIL lines when present."""
    lines = [
        f"scenario {s['scenario']}  controller {s['controller']}  {s['duration_s']:.0f} s at {s['rate_hz']:.0f} Hz",
        "",
        "| metric | ‖e1‖ (m) | ‖e2‖ (m/s) | ‖e3‖ (rad/s) |",
        "|---|---|---|---|",
        "| UB (max, last half) | " + " | ".join("-" if v is None else f"{v:.4g}" for v in s["ub"]) + " |",
        "| RMSE (whole run) | " + " | ".join("-" if v is None else f"{v:.4g}" for v in s["rmse"]) + " |",
        "",
        "max position error, last half: "
        + ("-" if s["max_pos_err_last_half_m"] is None else f"{s['max_pos_err_last_half_m']:.4g} m"),
        f"max |T| (N): {_fmt(s['max_abs_T_N'], '.1f')}   max |tau| (N·m): {_fmt(s['max_abs_tau_Nm'], '.1f')}",
        f"weights within bounds: {s['weights_within_bounds']}   "
        f"wall {s['wall_s']:.1f} s ({(s['rtf'] or 0):.0f}x real time)",
    ]
    if s.get("thruster_saturation_fraction") is not None:
        lines.append(f"thrusters: saturated in {100 * s['thruster_saturation_fraction']:.2f} % of periods; "
                     f"max |thrust| (N): {_fmt(s['max_abs_thrust_N'], '.0f')}")
    if s.get("time_to_converge_s") is not None:
        lines.append(f"converged (true position error < 0.2 m for good) at t = {s['time_to_converge_s']:.1f} s")
    if s.get("diverged_at_s") is not None:
        lines.append(f"DIVERGED at t = {s['diverged_at_s']:.2f} s")
    if "messages_in" in s:
        lp = s["loop"]
        loop = (f"loop {lp['rate_hz']:.0f} Hz lockstep (simulated clock: no jitter)" if s.get("mode") == "lockstep"
                else f"loop {lp['rate_hz']:.0f} Hz, overruns {lp['overruns']}, jitter p50 {lp['jitter_p50_us']:.0f} µs, "
                     f"p99 {lp['jitter_p99_us']:.0f} µs")
        lines.append(f"messages in {s['messages_in']}, out {s['messages_out']}   {loop}")
    c = s.get("can")
    if c:  # --output can
        plant = c.get("plant") or {}
        lines.append(f"CAN: frames out {c.get('frames_tx', 0)}, in {c.get('frames_rx', 0)}, esc.Status "
                     f"{c.get('esc_status_rx', 0)}, errors {c.get('errors', 0)}, link errors {c.get('link_errors', 0)}"
                     + (f"; plant ESCs obeyed {plant['esc_commands_rx']} commands, sync timeouts "
                        f"{plant.get('can_sync_timeouts', 0)}" if "esc_commands_rx" in plant else ""))
    if s.get("run_dir"):
        lines.append(f"run directory: {s['run_dir']}")
    return "\n".join(lines)
