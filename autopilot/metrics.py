"""Tracking metrics, defined once and used by every tool and test.

* **UB** (ultimate bound) of a signal ``‖e(t)‖``: its maximum over the last half
  of the run, ``max_{t ≥ T/2} ‖e(t)‖`` (after the initial transient).
* **RMSE**: root mean square over the whole run, ``sqrt(mean_t ‖e(t)‖²)``.

Both are taken over the controller's samples (one per control period).
"""
from __future__ import annotations

import numpy as np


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


def time_to_converge(t: np.ndarray, pos_err: np.ndarray, threshold_m: float = 0.2) -> float | None:
    """First time after which ``pos_err`` stays below ``threshold_m`` to the end; None if never."""
    above = np.nonzero(pos_err >= threshold_m)[0]
    if above.size == 0:
        return float(t[0]) if t.size else None
    last = int(above[-1])
    if last + 1 >= t.size:
        return None
    return float(t[last + 1])
