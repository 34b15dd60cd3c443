"""Run summaries and the metrics table, from the offline simulator's arrays or the autopilot's and the plant's logs.

One summary, :func:`run_summary`, gives the keys of ``tools/sim.py --json`` and ``autopilot demo --json``
from per-period arrays, with the metrics of :mod:`autopilot.metrics`: UB and RMSE of ‖e1‖, ‖e2‖, ‖e3‖,
the true position error ``‖η1_true − η_path‖`` (UB, time to converge), the largest wrench and thrust,
the saturated fraction. Its two callers:

* :meth:`autopilot.sim.offline.SimResult.summary`: the simulator's own per-period arrays;
* :func:`summarize` (the demo): the autopilot's per-cycle log (``CycleLog``, schema
  ``autopilot_cycles/1``, :mod:`autopilot.logs.cycle_log`; the cycles in which the law ran) and the
  plant's truth log for the position errors and the thrust, plus the HIL keys ``messages_in``,
  ``messages_out``, ``loop`` and ``run_dir``.
"""
from __future__ import annotations

import numpy as np

from autopilot.metrics import CONVERGED_POS_ERR_M, rmse, time_to_converge, ultimate_bound

__all__ = ["run_summary", "summarize", "format_table", "DIVERGE_POS_ERR_M"]

DIVERGE_POS_ERR_M = 1e3
"""A true position error (m) at or above this, or a non-finite one, counts as divergence: the offline
simulator stops there (:func:`autopilot.sim.offline.simulate`), so does the demo's runner (its
``diverge_limit_m``), and :func:`summarize` looks for it in the plant's truth log."""


def _floats(a) -> list[float]:
    return [float(v) for v in a]


def run_summary(*, scenario: str, controller: str, rate_hz: float, duration_s: float, wall_s: float,
                weights_within_bounds: bool, actuators: str, e_norms: np.ndarray, wrench: np.ndarray,
                t_s: np.ndarray, pos_err_m: np.ndarray, diverged_at_s: float | None,
                saturated_any: np.ndarray | None = None, thrust_N: np.ndarray | None = None) -> dict:
    """The summary dict of one run (the keys of ``tools/sim.py --json``).

    Parameters
    ----------
    e_norms : (N, 3) array
        ‖e1‖ (m), ‖e2‖ (m/s), ‖e3‖ (rad/s), one row per control period in which the law ran.
    wrench : (N, 5) array
        The law's command ``[T_x (N), T_z (N), τ (N·m, body FRD)]`` in the same periods.
    t_s, pos_err_m : (K,) arrays
        Times (s) and true position errors (m) for the position metrics (K may differ from N:
        the plant's truth log has its own samples); empty when there is no truth.
    diverged_at_s : float or None
        When the run diverged (None: it did not).
    saturated_any : (N,) bool array or None
        Per period, whether any thruster saturated (None: no thrusters, the key is left out).
    thrust_N : (K', n_thrusters) array or None
        Per-thruster thrust (N) for ``max_abs_thrust_N`` (None or empty: the key is left out).

    Returns
    -------
    dict
        Lists of Python floats, None where a run has no samples (a run that diverged in its first period).
    """
    n = e_norms.shape[0]
    ttc = time_to_converge(t_s, pos_err_m) if pos_err_m.size else None
    out = {
        "scenario": scenario,
        "controller": controller,
        "duration_s": float(duration_s),
        "rate_hz": float(rate_hz),
        "ub": _floats(ultimate_bound(e_norms)) if n else [None] * 3,
        "rmse": _floats(rmse(e_norms)) if n else [None] * 3,
        "max_pos_err_last_half_m": float(ultimate_bound(pos_err_m)) if pos_err_m.size else None,
        "max_abs_T_N": _floats(np.abs(wrench[:, :2]).max(axis=0)) if n else [None, None],
        "max_abs_tau_Nm": _floats(np.abs(wrench[:, 2:]).max(axis=0)) if n else [None] * 3,
        "weights_within_bounds": bool(weights_within_bounds),
        "diverged_at_s": diverged_at_s,
        "converged": bool(diverged_at_s is None and ttc is not None),
        "time_to_converge_s": ttc,
        "wall_s": float(wall_s),
        "rtf": (float(duration_s) / float(wall_s)) if wall_s > 0 else None,
        "actuators": actuators,
    }
    if saturated_any is not None and n:
        out["thruster_saturation_fraction"] = float(np.mean(saturated_any))
    if thrust_N is not None and thrust_N.shape[0]:
        out["max_abs_thrust_N"] = _floats(np.abs(thrust_N).max(axis=0))
    return out


def summarize(cycles: dict[str, np.ndarray], truth: dict[str, np.ndarray] | None, *, scenario: str,
              controller: str, rate_hz: float, duration_s: float, wall_s: float, weights_within_bounds: bool,
              loop: dict, messages_in: int, messages_out: int, diverged_at_s: float | None = None,
              run_dir: str | None = None) -> dict:
    """The demo's summary: :func:`run_summary` of its logs, plus the HIL keys (see the module docstring).

    Parameters
    ----------
    cycles : autopilot per-cycle arrays (:class:`autopilot.logs.cycle_log.CycleLog`).
    truth : plant truth arrays (:mod:`hil_plant.truth_log`), or None when there is no plant log.
        The position errors are taken from it up to the last cycle in which the law ran; the first
        one at or above :data:`DIVERGE_POS_ERR_M` dates the divergence if the runner did not.
    loop : the runner's loop statistics (``rate_hz``, ``overruns``, ``jitter_p50_us``, ``jitter_p99_us``…).
    """
    stepped = cycles["stepped"] > 0.5
    en = cycles["e_norms"][stepped]
    pe = np.zeros(0)
    t_truth = np.zeros(0)
    if truth is not None and en.shape[0]:
        t_last = float(cycles["t_ref"][stepped][-1])
        keep = truth["t"] <= t_last + 0.5 / rate_hz
        t_truth = truth["t"][keep]
        pe = np.linalg.norm(truth["x"][keep, 0:3] - truth["eta_d"][keep], axis=1)
        bad = np.nonzero(~(pe < DIVERGE_POS_ERR_M))[0]
        if bad.size and diverged_at_s is None:
            diverged_at_s = float(t_truth[bad[0]])
    out = run_summary(scenario=scenario, controller=controller, rate_hz=rate_hz, duration_s=duration_s,
                      wall_s=wall_s, weights_within_bounds=weights_within_bounds, actuators="thrusters",
                      e_norms=en, wrench=cycles["wrench"][stepped], t_s=t_truth, pos_err_m=pe,
                      diverged_at_s=diverged_at_s, saturated_any=cycles["saturated_any"][stepped] > 0.5,
                      thrust_N=truth["thrust_N"] if truth is not None else None)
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
        lines.append(f"converged (true position error < {CONVERGED_POS_ERR_M:g} m for good) "
                     f"at t = {s['time_to_converge_s']:.1f} s")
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
