"""Tracking metrics, defined once and used by every tool and test.

* **UB** (ultimate bound) of a signal ``‖e(t)‖``: its maximum over the last half
  of the run, ``max_{t ≥ T/2} ‖e(t)‖`` (after the initial transient).
* **RMSE**: root mean square over the whole run, ``sqrt(mean_t ‖e(t)‖²)``.

Both are taken over the controller's samples (one per control period).

* **Time to converge**: the first time after which the true position error stays below
  :data:`CONVERGED_POS_ERR_M` to the end of the run.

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


def time_to_converge(t: np.ndarray, pos_err: np.ndarray, threshold_m: float = CONVERGED_POS_ERR_M) -> float | None:
    """First time after which ``pos_err`` stays below ``threshold_m`` to the end; None if never."""
    above = np.nonzero(pos_err >= threshold_m)[0]
    if above.size == 0:
        return float(t[0]) if t.size else None
    last = int(above[-1])
    if last + 1 >= t.size:
        return None
    return float(t[last + 1])
