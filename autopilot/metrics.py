"""Tracking metrics, defined once and used by every tool and test.

* **UB** (ultimate bound) of a signal ``‖e(t)‖``: its maximum over the last half
  of the run, ``max_{t ≥ T/2} ‖e(t)‖`` (after the initial transient).
* **RMSE**: root mean square over the whole run, ``sqrt(mean_t ‖e(t)‖²)``.

Both are taken over the controller's samples (one per control period).

* **Time to converge**: the first time after which the true position error stays below
  :data:`CONVERGED_POS_ERR_M` to the end of the run.
* **Designed floor** of the position error, ``‖M ρ‖ / λ1`` (m; ``M ρ1 / λ1`` with ``ρ = (ρ1, 0, 0)``):
  where the law's ``e1`` settles by construction (:mod:`autopilot.core.law`, eq. 9), not a learning
  result; the ruler of "left the path" (:func:`autopilot.report.path_verdict`).
* **Time in a mode** from a per-cycle log: each cycle's mode holds from that cycle to the next
  (one control period after the last cycle); **entries** into a mode: the cycles whose mode is it
  and whose previous cycle's is not.

The run summaries built from these (and the divergence threshold) are in :mod:`autopilot.report`.
"""
from __future__ import annotations

import numpy as np

CONVERGED_POS_ERR_M = 0.2
"""A run has converged once its true position error (m) stays below this to the end."""


def ultimate_bound(norms: np.ndarray) -> np.ndarray:
    """Max over the last half of the samples. ``norms``: (N,) or (N, k) → scalar or (k,)."""
    n = norms.shape[0]
    if n == 0:
        return np.full(norms.shape[1:], np.nan)
    return norms[n // 2 :].max(axis=0)


def rmse(norms: np.ndarray) -> np.ndarray:
    """Root mean square over all samples."""
    if norms.shape[0] == 0:
        return np.full(norms.shape[1:], np.nan)
    return np.sqrt(np.mean(norms**2, axis=0))


def designed_floor_m(M_kg, rho_mps, lambda1: float) -> float:
    """The law's designed position-error floor ``‖M ⊙ ρ‖ / λ1`` (m).

    Parameters
    ----------
    M_kg : (3,) sequence
        Diagonal of the law's mass matrix (kg, added mass included).
    rho_mps : (3,) sequence
        The law's ρ (m/s, body FRD).
    lambda1 : float
        λ1 (kg/s).
    """
    return float(np.linalg.norm(np.asarray(M_kg, float) * np.asarray(rho_mps, float))) / float(lambda1)


def time_in_mode_s(t_s: np.ndarray, mode: np.ndarray, value: int, period_s: float) -> tuple[float, float]:
    """Time (s) spent in mode ``value`` and the run's length (s), from per-cycle times and modes.

    Cycle ``i``'s mode holds from ``t_s[i]`` to ``t_s[i + 1]``, the last one for ``period_s``
    (so skipped periods of a late realtime loop count in the mode that was held through them).
    """
    if t_s.size == 0:
        return 0.0, 0.0
    held = np.append(np.diff(t_s), period_s)
    return float(held[mode == value].sum()), float(held.sum())


def mode_entries(mode: np.ndarray, value: int) -> int:
    """How many times the per-cycle ``mode`` enters ``value`` (a run that starts in it counts one)."""
    inside = np.asarray(mode) == value
    if inside.size == 0:
        return 0
    return int(inside[0]) + int(np.count_nonzero(inside[1:] & ~inside[:-1]))


def time_to_converge(t: np.ndarray, pos_err: np.ndarray, threshold_m: float = CONVERGED_POS_ERR_M) -> float | None:
    """First time after which ``pos_err`` stays below ``threshold_m`` to the end; None if never."""
    above = np.nonzero(pos_err >= threshold_m)[0]
    if above.size == 0:
        return float(t[0]) if t.size else None
    last = int(above[-1])
    if last + 1 >= t.size:
        return None
    return float(t[last + 1])
