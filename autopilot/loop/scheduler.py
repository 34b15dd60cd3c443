"""Fixed-rate scheduling on absolute deadlines, with overrun and jitter statistics.

Policy (as ros2_control's periodic loop): deadline ``k`` is ``start + k·period``
(``next += period``, never ``now + period``, so the rate does not drift). After a
cycle, the loop sleeps until the next deadline. If that deadline has already
passed, the cycle overran: it is counted, the next cycle starts at once, and any
whole periods that were missed entirely are skipped (counted in
``skipped_periods``) so that the loop does not burst to catch up.

Jitter is ``wake time − deadline`` (ns, ≥ 0 on a live clock), one sample per cycle.

While waiting, an ``idle(deadline_ns)`` callback may do work that must return
before the deadline (the runner receives sensor messages as they arrive).
:meth:`Scheduler.shift` moves the whole grid forward by less than one period
(to put the deadlines just after the sensor frames arrive); it is counted.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from autopilot.loop.clock import Clock

__all__ = ["Scheduler", "LoopStats", "Wake", "phase_shift_ns"]


@dataclass(frozen=True)
class Wake:
    """One wake-up: the deadline it served, when it woke, and whether the previous cycle overran."""

    deadline_ns: int
    woke_ns: int
    overrun: bool
    skipped: int

    @property
    def jitter_ns(self) -> int:
        return self.woke_ns - self.deadline_ns


class LoopStats:
    """Counters and a ring of the most recent jitter samples (ns).

    Parameters
    ----------
    capacity : int
        Jitter samples kept for the percentiles (the maximum covers the whole run).
    """

    def __init__(self, capacity: int = 1 << 16):
        self.cycles = 0
        self.overruns = 0
        self.skipped_periods = 0
        self.shifts = 0
        self.jitter_max_ns = 0
        self._ring = np.zeros(capacity, dtype=np.int64)

    def record(self, w: Wake) -> None:
        j = w.jitter_ns
        self._ring[self.cycles % self._ring.size] = j
        self.cycles += 1
        self.overruns += int(w.overrun)
        self.skipped_periods += w.skipped
        self.jitter_max_ns = max(self.jitter_max_ns, j)

    def jitter_ns(self) -> np.ndarray:
        return self._ring[: min(self.cycles, self._ring.size)].copy()

    def summary(self, rate_hz: float) -> dict:
        """``{rate_hz, cycles, overruns, skipped_periods, jitter_p50_us, jitter_p99_us, jitter_max_us}``."""
        j = self.jitter_ns()
        p50, p99 = (np.percentile(j, [50, 99]) / 1e3) if j.size else (0.0, 0.0)
        return {"rate_hz": float(rate_hz), "cycles": self.cycles, "overruns": self.overruns,
                "skipped_periods": self.skipped_periods, "shifts": self.shifts, "jitter_p50_us": float(p50),
                "jitter_p99_us": float(p99), "jitter_max_us": self.jitter_max_ns / 1e3}


class Scheduler:
    """Absolute-deadline periodic wake-ups on ``clock``.

    Parameters
    ----------
    clock : Clock
    period_ns : int
        Loop period (ns, > 0).
    """

    def __init__(self, clock: Clock, period_ns: int, stats: LoopStats | None = None):
        if period_ns <= 0:
            raise ValueError(f"period must be > 0 ns (got {period_ns})")
        self.clock = clock
        self.period_ns = int(period_ns)
        self.stats = stats or LoopStats()
        self._next: int | None = None

    def start(self) -> Wake:
        """First deadline = now."""
        now = self.clock.now_ns()
        self._next = now
        w = Wake(now, now, False, 0)
        self.stats.record(w)
        return w

    @property
    def next_deadline_ns(self) -> int | None:
        return self._next

    def shift(self, delta_ns: int) -> None:
        """Move every later deadline by ``delta_ns`` (0 ≤ delta < period): one period is that much longer."""
        if not 0 <= delta_ns < self.period_ns:
            raise ValueError(f"shift must be in [0, {self.period_ns}) ns (got {delta_ns})")
        if self._next is not None and delta_ns:
            self._next += int(delta_ns)
            self.stats.shifts += 1

    def wait_next(self, idle: Callable[[int], None] | None = None) -> Wake:
        """Sleep until the next deadline (or return at once after an overrun).

        ``idle(deadline_ns)``, if given, runs first and must return by the deadline.
        """
        if self._next is None:
            return self.start()
        self._next += self.period_ns
        now = self.clock.now_ns()
        overrun = now > self._next
        skipped = 0
        if overrun:
            skipped = (now - self._next) // self.period_ns
            self._next += skipped * self.period_ns
        else:
            if idle is not None:
                idle(self._next)
            self.clock.sleep_until_ns(self._next)
        w = Wake(self._next, self.clock.now_ns(), overrun, int(skipped))
        self.stats.record(w)
        return w


def phase_shift_ns(arrivals_ns: list[int], deadline_ns: int, period_ns: int, margin_ns: int,
                   tolerance_ns: int = 500_000) -> int | None:
    """Forward shift (ns, in [0, period)) that puts the deadlines ``margin_ns`` after periodic arrivals.

    ``arrivals_ns``: recent arrival times of a message that comes once per period
    (the vehicle's frame marker). Their phase on the deadline grid is the circular
    mean of ``(arrival − deadline) mod period``. Returns None when there is nothing to
    align to (fewer than 8 arrivals, or not at the loop rate within 10 %), 0 when the
    grid is already within ``[−tolerance/2, +tolerance]`` of the target, else the shift.
    """
    P = period_ns
    a = np.asarray(arrivals_ns, dtype=np.int64)
    if a.size < 8 or abs(float(np.median(np.diff(a))) - P) > 0.1 * P:
        return None
    theta = 2.0 * np.pi * ((a - deadline_ns) % P) / P
    arrival = np.arctan2(np.sin(theta).mean(), np.cos(theta).mean()) / (2.0 * np.pi) * P
    delta = int(round(arrival + margin_ns)) % P
    off = delta if delta <= P // 2 else delta - P  # signed distance of the target from the grid
    return 0 if -tolerance_ns // 2 <= off <= tolerance_ns else delta
