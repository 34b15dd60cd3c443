"""Running statistics of the per-cycle log: the tracking figures of a run of any length in constant memory.

A recorded run (:class:`autopilot.logs.recorder.RunRecorder`) keeps only its newest
rows in memory and logs every k-th row after its first seconds
(:mod:`autopilot.logs.cycle_log`), so a summary of the whole run cannot be taken from
the rows afterwards. :class:`CycleStats` sees every completed row once, in order,
and keeps what the summary's figures (:mod:`autopilot.metrics`,
:func:`autopilot.report.run_summary`) need, over the cycles in which the law ran:

* UB of ‖e1‖, ‖e2‖, ‖e3‖: the maximum over the last half of those cycles
  (``norms[n // 2:].max(axis=0)``), for the ``n`` seen so far, exactly: for each
  norm a monotonic queue of the values that can still be the maximum of a window
  whose start moves on by one every second cycle (its length is the number of
  values larger than every later one: a few dozen on a noisy error; it would be
  half the run only for an error that decreases at every cycle without noise);
* RMSE: the sum of squares accumulated in row order, as numpy's column sum of
  ``norms ** 2`` adds them, so that it equals ``sqrt(mean(norms ** 2, axis=0))``
  bit for bit;
* max |T|, max |τ| (the commanded wrench), the saturated fraction, the
  reference time of the last such cycle; and over every cycle: the count, the
  cycles ACTIVE.

NaN propagates as numpy's ``max`` and ``sum`` propagate it.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

__all__ = ["RunningMaxLastHalf", "CycleStats"]

_ACTIVE = 1  # autopilot.loop.state.Mode.ACTIVE, as the log stores it


class RunningMaxLastHalf:
    """``x[n // 2:].max(axis=0)`` of a growing sequence of ``k``-vectors, for the ``n`` added so far (exact)."""

    def __init__(self, k: int):
        self.k = k
        self.n = 0
        self._q = [deque() for _ in range(k)]  # (index, value), values decreasing from the front
        self._nan_at = [-1] * k  # latest index of a NaN (numpy's max is NaN if the window holds one)

    def add(self, rows: np.ndarray) -> None:
        """Append the rows of ``rows`` (``(m, k)``)."""
        for r in np.asarray(rows, float).reshape(-1, self.k).tolist():
            i = self.n
            self.n += 1
            lo = self.n // 2
            for j, v in enumerate(r):
                q = self._q[j]
                if v != v:  # NaN
                    self._nan_at[j] = i
                else:
                    while q and q[-1][1] <= v:
                        q.pop()
                    q.append((i, v))
                while q and q[0][0] < lo:
                    q.popleft()

    def value(self) -> list[float] | None:
        """The maximum of each column over the last half (None before the first row)."""
        if self.n == 0:
            return None
        lo = self.n // 2
        out = []
        for j in range(self.k):
            if self._nan_at[j] >= lo:
                out.append(math.nan)
            else:
                out.append(self._q[j][0][1])
        return out

    @property
    def held(self) -> int:
        """Values held in the queues (the memory this takes)."""
        return sum(len(q) for q in self._q)


class CycleStats:
    """Statistics of every row :meth:`update` is given (see the module docstring)."""

    def __init__(self):
        self.cycles = 0
        self.cycles_active = 0
        self.stepped = 0
        self.saturated = 0
        self.t_last_stepped: float | None = None
        self.ub = RunningMaxLastHalf(3)
        self._sumsq = np.zeros(3)
        self._wmax: np.ndarray | None = None

    def update(self, rows: np.ndarray) -> None:
        """Count the completed rows ``rows`` (a structured array of the cycle log's row type), in cycle order."""
        if rows.shape[0] == 0:
            return
        self.cycles += int(rows.shape[0])
        self.cycles_active += int(np.count_nonzero(rows["mode"] == _ACTIVE))
        st = rows[rows["stepped"] > 0.5]
        if st.shape[0] == 0:
            return
        en = st["e_norms"]
        self.stepped += int(st.shape[0])
        self.ub.add(en)
        # in row order, one row after the other: numpy's sum over axis 0 of an (N, 3) array does the same
        self._sumsq = np.cumsum(np.concatenate([self._sumsq[None, :], en ** 2]), axis=0)[-1]
        w = np.abs(st["wrench"]).max(axis=0)
        self._wmax = w if self._wmax is None else np.maximum(self._wmax, w)
        self.saturated += int(np.count_nonzero(st["saturated_any"] > 0.5))
        self.t_last_stepped = float(st["t_ref"][-1])

    def figures(self) -> dict:
        """``ub``, ``rmse``, ``max_abs_T_N``, ``max_abs_tau_Nm``, ``thruster_saturation_fraction`` (the keys of
        :func:`autopilot.report.run_summary`; None where the law never ran) plus ``cycles``, ``cycles_active``,
        ``cycles_stepped`` and ``t_last_stepped_s``."""
        n = self.stepped
        out = {"cycles": self.cycles, "cycles_active": self.cycles_active, "cycles_stepped": n,
               "t_last_stepped_s": self.t_last_stepped}
        if n == 0:
            out.update(ub=[None] * 3, rmse=[None] * 3, max_abs_T_N=[None, None], max_abs_tau_Nm=[None] * 3,
                       thruster_saturation_fraction=None)
            return out
        out["ub"] = [float(v) for v in self.ub.value()]
        out["rmse"] = [float(v) for v in np.sqrt(self._sumsq / n)]
        out["max_abs_T_N"] = [float(v) for v in self._wmax[:2]]
        out["max_abs_tau_Nm"] = [float(v) for v in self._wmax[2:]]
        out["thruster_saturation_fraction"] = self.saturated / n
        return out
