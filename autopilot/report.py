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

How the run flew, for ``autopilot run`` and ``autopilot demo`` alike, from the autopilot's own
per-cycle log (:func:`flight_figures`): time ACTIVE (s and fraction of the run), the number of
FAILSAFEs, the cycles the law ran; ``run`` adds UB and RMSE of ‖e1‖, ‖e2‖, ‖e3‖ and the saturated
fraction (:func:`run_tracking`; the demo has them from :func:`run_summary`). Then the verdict,
:func:`path_verdict` (key ``path``): the run **left the path** when its position error over the last
half (the true one from the plant's truth log when there is one, else the autopilot's estimated
‖e1‖) is above ``max(LEFT_PATH_MIN_M, LEFT_PATH_FLOOR_FACTOR × floor)``, ``floor = ‖M ρ‖/λ1`` the
law's designed floor (:func:`autopilot.metrics.designed_floor_m`); it **diverged** when the runner
stopped on divergence, that error is at or above :data:`DIVERGE_POS_ERR_M` (or not finite), or the
plant's state diverged. :func:`exit_status` maps the verdict to the commands' exit status
(:data:`EXIT_DIVERGED`, :data:`EXIT_LEFT_PATH`), :func:`format_table` and :func:`format_run_table`
print it (``LEFT THE PATH: …``).
"""
from __future__ import annotations

import numpy as np

from autopilot.loop.state import Mode
from autopilot.metrics import (CONVERGED_POS_ERR_M, designed_floor_m, mode_entries, rmse, time_in_mode_s,
                               time_to_converge, ultimate_bound)

__all__ = ["run_summary", "summarize", "finish_summary", "format_table", "format_run_table", "flight_figures",
           "run_tracking", "run_tracking_long",
           "path_verdict", "path_line", "law_floor_m", "path_threshold_m", "exit_status", "DIVERGE_POS_ERR_M",
           "LEFT_PATH_MIN_M", "LEFT_PATH_FLOOR_FACTOR", "EXIT_DIVERGED", "EXIT_LEFT_PATH"]

DIVERGE_POS_ERR_M = 1e3
"""A true position error (m) at or above this, or a non-finite one, counts as divergence: the offline
simulator stops there (:func:`autopilot.sim.offline.simulate`), so does the demo's runner (its
``diverge_limit_m``), and :func:`summarize` looks for it in the plant's truth log."""

LEFT_PATH_MIN_M = 1.0
"""The smallest "left the path" threshold (m): a position error over the last half above
``max(LEFT_PATH_MIN_M, LEFT_PATH_FLOOR_FACTOR × designed floor)`` is a run that left the path."""

LEFT_PATH_FLOOR_FACTOR = 10.0
"""How many designed floors (``‖M ρ‖/λ1``) of position error over the last half count as leaving the
path. paper-helix: floor 0.0818 m, lockstep 0.082 m, so the threshold is 1 m; bluerov-helix: floor
0.066 m, lockstep 0.068–0.110 m, threshold 1 m."""

EXIT_DIVERGED = 1
"""``autopilot run`` / ``demo`` exit status: the run diverged (the runner stopped on divergence, the
position error reached :data:`DIVERGE_POS_ERR_M` or is not finite, or the plant's state diverged)."""

EXIT_LEFT_PATH = 4
"""``autopilot run`` / ``demo`` exit status: the run left the path (above the threshold, not diverged)."""


def _floats(a) -> list[float]:
    return [float(v) for v in a]


def _error_figures(e_norms: np.ndarray) -> dict:
    """``ub``, ``rmse`` of ‖e1‖, ‖e2‖, ‖e3‖ (:mod:`autopilot.metrics`); None each without samples."""
    n = e_norms.shape[0]
    return {"ub": _floats(ultimate_bound(e_norms)) if n else [None] * 3,
            "rmse": _floats(rmse(e_norms)) if n else [None] * 3}


def _saturated_fraction(saturated_any: np.ndarray) -> float:
    return float(np.mean(saturated_any))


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
        **_error_figures(e_norms),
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
        out["thruster_saturation_fraction"] = _saturated_fraction(saturated_any)
    if thrust_N is not None and thrust_N.shape[0]:
        out["max_abs_thrust_N"] = _floats(np.abs(thrust_N).max(axis=0))
    return out


def summarize(cycles: dict[str, np.ndarray], truth: dict[str, np.ndarray] | None, *, scenario: str,
              controller: str, rate_hz: float, duration_s: float, wall_s: float, weights_within_bounds: bool,
              loop: dict, messages_in: int, messages_out: int, diverged_at_s: float | None = None,
              run_dir: str | None = None, floor_m: float | None = None, plant_diverged: str | None = None) -> dict:
    """The demo's summary: :func:`run_summary` of its logs, the HIL keys, how it flew and the verdict.

    Parameters
    ----------
    cycles : autopilot per-cycle arrays (:class:`autopilot.logs.cycle_log.CycleLog`).
    truth : plant truth arrays (:mod:`hil_plant.truth_log`), or None when there is no plant log.
        The position errors are taken from it up to the last cycle in which the law ran; the first
        one at or above :data:`DIVERGE_POS_ERR_M` dates the divergence if the runner did not.
    loop : the runner's loop statistics (``rate_hz``, ``overruns``, ``jitter_p50_us``, ``jitter_p99_us``…).
    floor_m : the law's designed floor (m, :func:`law_floor_m`) for the verdict; None: unknown
        (the threshold is then :data:`LEFT_PATH_MIN_M`).
    plant_diverged : None, or what the plant said when its state diverged (it exited with its
        "diverged" status); the run is then dated by the plant's last logged state, if not before.

    Returns
    -------
    dict
        :func:`run_summary`'s keys; ``messages_in``, ``messages_out``, ``loop``, ``run_dir``;
        ``pos_err_rmse_m`` (true position error, RMSE over the same samples as
        ``max_pos_err_last_half_m``; None without them); :func:`flight_figures`' keys; ``path``
        (:func:`path_verdict`, on the true position error when there is one).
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
    if plant_diverged is not None and diverged_at_s is None and truth is not None and truth["t"].size:
        diverged_at_s = float(truth["t"][-1])
    out = run_summary(scenario=scenario, controller=controller, rate_hz=rate_hz, duration_s=duration_s,
                      wall_s=wall_s, weights_within_bounds=weights_within_bounds, actuators="thrusters",
                      e_norms=en, wrench=cycles["wrench"][stepped], t_s=t_truth, pos_err_m=pe,
                      diverged_at_s=diverged_at_s, saturated_any=cycles["saturated_any"][stepped] > 0.5,
                      thrust_N=truth["thrust_N"] if truth is not None else None)
    return finish_summary(out, cycles, pe, rate_hz=rate_hz, loop=loop, messages_in=messages_in,
                          messages_out=messages_out, run_dir=run_dir, floor_m=floor_m, plant_diverged=plant_diverged)


def finish_summary(out: dict, cycles, pos_err_m: np.ndarray, *, rate_hz: float, loop: dict, messages_in: int,
                   messages_out: int, run_dir: str | None, floor_m: float | None, plant_diverged: str | None) -> dict:
    """The keys :func:`summarize` and the demo's long-run summary (``autopilot.sim.demo``) both add to
    :func:`run_summary`'s, in place: ``messages_in``, ``messages_out``, ``loop``, ``run_dir``,
    ``pos_err_rmse_m``, :func:`flight_figures`' keys, ``plant_diverged`` and ``path``.

    Parameters
    ----------
    out : :func:`run_summary`'s dict (its ``max_pos_err_last_half_m``, ``ub``, ``diverged_at_s`` and
        ``law_cycles`` feed the verdict).
    cycles : per-cycle times for :func:`flight_figures` (``t_clock``, ``mode``, ``stepped``, or their ``all_*``).
    pos_err_m : the true position errors the RMSE is taken over (empty: ``pos_err_rmse_m`` is None).
    The other parameters as :func:`summarize`'s.

    Returns
    -------
    dict
        ``out``.
    """
    out["messages_in"] = int(messages_in)
    out["messages_out"] = int(messages_out)
    out["loop"] = {k: loop[k] for k in ("rate_hz", "overruns", "jitter_p50_us", "jitter_p99_us")}
    out["run_dir"] = run_dir
    out["pos_err_rmse_m"] = float(rmse(pos_err_m)) if pos_err_m.size else None
    out.update(flight_figures(cycles, rate_hz))
    true = out["max_pos_err_last_half_m"]
    out["plant_diverged"] = plant_diverged
    out["path"] = path_verdict(error_m=true if true is not None else out["ub"][0], true_error=true is not None,
                               floor_m=floor_m, diverged_at_s=out["diverged_at_s"], plant_diverged=plant_diverged,
                               law_cycles=out["law_cycles"])
    return out


def flight_figures(cycles, rate_hz: float) -> dict:
    """How the loop spent the run, from its per-cycle log (``autopilot run`` and ``demo``).

    Parameters
    ----------
    cycles : mapping of field → per-cycle array (:class:`autopilot.logs.cycle_log.CycleLog`'s
        ``arrays()`` or ``records()``, or ``np.load`` of ``autopilot.npz``): uses ``t_clock``,
        ``mode`` and ``stepped``.
    rate_hz : control rate (Hz): the last cycle's mode holds one period.

    Returns
    -------
    dict
        ``law_cycles`` (cycles in which the law ran), ``active_s`` and ``active_fraction`` (time
        ACTIVE, s and fraction of the run, :func:`autopilot.metrics.time_in_mode_s`; loop-clock time:
        plant time in lockstep), ``failsafes`` (entries into FAILSAFE, :func:`autopilot.metrics.mode_entries`).
    """
    mode = np.asarray(cycles["mode"])
    active_s, total_s = time_in_mode_s(np.asarray(cycles["t_clock"], float), mode, int(Mode.ACTIVE), 1.0 / rate_hz)
    return {"law_cycles": int(np.count_nonzero(np.asarray(cycles["stepped"]) > 0.5)),
            "active_s": active_s, "active_fraction": active_s / total_s if total_s > 0 else None,
            "failsafes": mode_entries(mode, int(Mode.FAILSAFE))}


def run_tracking(cycles, *, rate_hz: float, floor_m: float | None, diverged_at_s: float | None,
                 not_judged: str | None = None) -> dict:
    """``autopilot run``'s tracking figures, from the autopilot's own estimates (no truth live).

    Parameters
    ----------
    cycles : per-cycle log (see :func:`flight_figures`); uses also ``e_norms`` and ``saturated_any``.
    rate_hz : control rate (Hz).
    floor_m : the law's designed floor (m, :func:`law_floor_m`), None if unknown.
    diverged_at_s : when the runner stopped on divergence (None: it did not).
    not_judged : why the run is not to be judged (e.g. a dry run: nothing moved the thrusters), or None.

    Returns
    -------
    dict
        ``ub``, ``rmse`` (‖e1‖ m, ‖e2‖ m/s, ‖e3‖ rad/s over the cycles the law ran, as in
        :func:`run_summary`), ``thruster_saturation_fraction`` (of those cycles; None without any),
        :func:`flight_figures`' keys and ``path`` (:func:`path_verdict` on UB ‖e1‖).
    """
    stepped = np.asarray(cycles["stepped"]) > 0.5
    en = np.asarray(cycles["e_norms"])[stepped]
    out = _error_figures(en)
    out["thruster_saturation_fraction"] = (_saturated_fraction(np.asarray(cycles["saturated_any"])[stepped] > 0.5)
                                           if en.shape[0] else None)
    out.update(flight_figures(cycles, rate_hz))
    out["path"] = path_verdict(error_m=out["ub"][0], true_error=False, floor_m=floor_m, diverged_at_s=diverged_at_s,
                               law_cycles=out["law_cycles"], not_judged=not_judged)
    return out


def run_tracking_long(figures: dict, times: dict, *, rate_hz: float, floor_m: float | None,
                      diverged_at_s: float | None, not_judged: str | None = None) -> dict:
    """:func:`run_tracking` of a run whose rows are no longer all in memory (a recorded run longer than the
    cycle log's ring, :mod:`autopilot.logs.cycle_log`): the error figures from the recorder's running
    statistics of every row (:meth:`autopilot.logs.cycle_stats.CycleStats.figures`, the same numbers), the
    flight figures from every cycle's times (:func:`autopilot.logs.cycle_log.load_times`)."""
    out = {"ub": figures["ub"], "rmse": figures["rmse"],
           "thruster_saturation_fraction": figures["thruster_saturation_fraction"]}
    out.update(flight_figures(times, rate_hz))
    out["path"] = path_verdict(error_m=out["ub"][0], true_error=False, floor_m=floor_m, diverged_at_s=diverged_at_s,
                               law_cycles=out["law_cycles"], not_judged=not_judged)
    return out


def law_floor_m(law) -> float | None:
    """The designed floor ``‖M ρ‖/λ1`` (m) of a controller of :mod:`autopilot.core.controllers` (None: none)."""
    cfg = getattr(law, "cfg", None)
    if hasattr(cfg, "lambda1"):  # the NN laws
        lambda1, rho = cfg.lambda1, cfg.rho
    elif hasattr(law, "_lambda1"):  # CascadedPID keeps the λ1, ρ of its error definitions (no public name)
        lambda1, rho = law._lambda1, law._rho
    else:
        return None
    return designed_floor_m(law.model.M, rho, lambda1)


def path_threshold_m(floor_m: float | None) -> float:
    """The "left the path" threshold (m): ``max(LEFT_PATH_MIN_M, LEFT_PATH_FLOOR_FACTOR × floor_m)``."""
    return max(LEFT_PATH_MIN_M, LEFT_PATH_FLOOR_FACTOR * floor_m) if floor_m is not None else LEFT_PATH_MIN_M


def path_verdict(*, error_m: float | None, true_error: bool, floor_m: float | None, diverged_at_s: float | None,
                 law_cycles: int, plant_diverged: str | None = None, not_judged: str | None = None) -> dict:
    """Did the run stay on the path? (the rule is in the module docstring)

    Parameters
    ----------
    error_m : the position error over the last half (m): the true one's maximum, or UB ‖e1‖.
    true_error : ``error_m`` is the true position error (from the plant's truth log).
    floor_m : the law's designed floor (m), None if unknown.
    diverged_at_s : when the run diverged (None: it did not).
    law_cycles : cycles in which the law ran (none: nothing to judge).
    plant_diverged : None, or what the plant said when its state diverged.
    not_judged : None, or why the run is not judged (its verdict is then ``"not_judged"`` with this reason).

    Returns
    -------
    dict
        ``verdict`` (``"on_path"``, ``"left_path"``, ``"diverged"`` or ``"not_judged"``), ``reason``
        (one line), ``error_m``, ``error`` (``"true"`` or ``"estimated"``), ``threshold_m``, ``floor_m``.
    """
    threshold = path_threshold_m(floor_m)
    what = ("true position error" if true_error else "estimated ‖e1‖") + " (max over the last half)"
    rule = f"max({LEFT_PATH_MIN_M:g} m, {LEFT_PATH_FLOOR_FACTOR:g} × designed floor {floor_m:.3g} m)" \
        if floor_m is not None else "the minimum"
    out = {"error_m": None if error_m is None else float(error_m), "error": "true" if true_error else "estimated",
           "threshold_m": threshold, "floor_m": floor_m}
    if plant_diverged is not None:
        when = f" after t = {diverged_at_s:.2f} s" if diverged_at_s is not None else ""
        verdict, reason = "diverged", f"the plant's state diverged{when}; {plant_diverged}"
    elif diverged_at_s is not None:
        verdict, reason = "diverged", f"diverged at t = {diverged_at_s:.2f} s"
    elif not_judged is not None:
        verdict, reason = "not_judged", not_judged
    elif law_cycles == 0 or error_m is None:
        verdict, reason = "not_judged", "the law never ran"
    elif not error_m < DIVERGE_POS_ERR_M:
        verdict, reason = "diverged", f"{what} {error_m:.4g} m, at or above {DIVERGE_POS_ERR_M:g} m"
    elif error_m > threshold:
        verdict, reason = "left_path", f"{what} {error_m:.3g} m > {threshold:.3g} m = {rule}"
    else:
        verdict, reason = "on_path", f"{what} {error_m:.3g} m ≤ {threshold:.3g} m = {rule}"
    out.update(verdict=verdict, reason=reason)
    return out


def exit_status(s: dict) -> int:
    """The exit status of ``autopilot run`` / ``demo`` for summary ``s``: :data:`EXIT_DIVERGED`,
    :data:`EXIT_LEFT_PATH`, or 0 (on the path, or nothing to judge)."""
    verdict = (s.get("path") or {}).get("verdict")
    if verdict == "diverged" or s.get("diverged_at_s") is not None:
        return EXIT_DIVERGED
    return EXIT_LEFT_PATH if verdict == "left_path" else 0


def path_line(s: dict) -> str | None:
    """The verdict as the tables print it (``LEFT THE PATH: …``), None without one."""
    p = s.get("path")
    if not p:
        return None
    head = {"on_path": "on the path", "not_judged": "path not judged"}.get(p["verdict"], "LEFT THE PATH")
    return f"{head}: {p['reason']}"


def _flight_lines(s: dict) -> list[str]:
    if "active_s" not in s:
        return []
    frac = s["active_fraction"]
    return [f"ACTIVE {s['active_s']:.2f} s ({'-' if frac is None else f'{100 * frac:.1f}'} % of the run), "
            f"FAILSAFE {s['failsafes']} time{'' if s['failsafes'] == 1 else 's'}, the law ran {s['law_cycles']} cycles"]


def _closing_lines(s: dict) -> list[str]:
    """The last lines of both tables: the run directory and the verdict, each where the summary has it."""
    lines = [f"run directory: {s['run_dir']}"] if s.get("run_dir") else []
    verdict = path_line(s)
    return lines + ([verdict] if verdict is not None else [])


def _fmt(values, spec: str) -> str:
    return ", ".join("-" if v is None else format(v, spec) for v in values)


def format_table(s: dict) -> str:
    """The metrics table (``tools/sim.py``, ``autopilot demo``), plus the HIL lines when present."""
    lines = [
        f"scenario {s['scenario']}  controller {s['controller']}  {s['duration_s']:.0f} s at {s['rate_hz']:.0f} Hz",
        "",
        *_error_rows(s, "metric"),
        "",
        "max position error, last half: "
        + ("-" if s["max_pos_err_last_half_m"] is None else f"{s['max_pos_err_last_half_m']:.4g} m")
        + (f"; RMSE {s['pos_err_rmse_m']:.4g} m (true, from the plant's log)"
           if s.get("pos_err_rmse_m") is not None else ""),
        f"max |T| (N): {_fmt(s['max_abs_T_N'], '.1f')}   max |tau| (N·m): {_fmt(s['max_abs_tau_Nm'], '.1f')}",
        f"weights within bounds: {s['weights_within_bounds']}   "
        f"wall {s['wall_s']:.1f} s ({(s['rtf'] or 0):.0f}x real time)",
    ]
    if s.get("thruster_saturation_fraction") is not None:
        lines.append(f"thrusters: saturated in {100 * s['thruster_saturation_fraction']:.2f} % of periods; "
                     f"max |thrust| (N): {_fmt(s['max_abs_thrust_N'], '.0f')}")
    if s.get("converged"):
        lines.append(f"converged (true position error < {CONVERGED_POS_ERR_M:g} m for good) "
                     f"at t = {s['time_to_converge_s']:.1f} s")
    lines += _flight_lines(s)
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
    return "\n".join(lines + _closing_lines(s))


def format_run_table(s: dict) -> str:
    """``autopilot run``'s end-of-run table: the summary of :class:`~autopilot.loop.runner.Runner` with
    :func:`run_tracking`'s keys and ``scenario``, ``controller``, ``run_dir``."""
    cfg = s["config"]
    lp = s["loop"]
    sat = s.get("thruster_saturation_fraction")
    lines = [
        f"scenario {s['scenario']}  controller {s['controller']}  "
        f"{'lockstep' if cfg['lockstep'] else 'realtime'} at {cfg['rate_hz']:.0f} Hz, "
        f"stopped in {s['mode']} after {s['cycles']} cycles",
        "",
        *_error_rows(s, "metric (autopilot's estimates)"),
        "",
        *_flight_lines(s),
        "thrusters: saturated in " + ("-" if sat is None else f"{100 * sat:.2f}") + " % of the law's cycles",
        f"messages in {s['messages_in']}, out {s['messages_out']}   loop {lp['rate_hz']:.0f} Hz, overruns "
        f"{lp['overruns']}, jitter p99 {lp['jitter_p99_us']:.0f} µs",
    ]
    return "\n".join(lines + _closing_lines(s))


def _error_rows(s: dict, head: str) -> list[str]:
    return [f"| {head} | ‖e1‖ (m) | ‖e2‖ (m/s) | ‖e3‖ (rad/s) |",
            "|---|---|---|---|",
            "| UB (max, last half) | " + " | ".join("-" if v is None else f"{v:.4g}" for v in s["ub"]) + " |",
            "| RMSE (whole run) | " + " | ".join("-" if v is None else f"{v:.4g}" for v in s["rmse"]) + " |"]
