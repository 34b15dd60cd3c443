"""Clocks for the control loop: the only place the autopilot reads time.

Every clock counts integer nanoseconds on a monotonic time base (no wall-clock
jumps). :class:`MonotonicClock` is the live one (``time.monotonic_ns``);
:class:`SimulatedClock` is advanced explicitly by tests, replay and the lockstep
loop (where time is the plant's frame time), so no test sleeps to pass time.
"""
from __future__ import annotations

import time
from typing import Protocol

__all__ = ["Clock", "MonotonicClock", "SimulatedClock", "StampingClock", "NS_PER_S"]

NS_PER_S = 1_000_000_000


class Clock(Protocol):
    def now_ns(self) -> int:
        """Current time, ns (monotonic, arbitrary origin)."""

    def sleep_until_ns(self, deadline_ns: int) -> None:
        """Return once ``now_ns() >= deadline_ns`` (at once if it already is)."""


class MonotonicClock:
    """``time.monotonic_ns`` with an absolute-deadline sleep.

    Parameters
    ----------
    spin_ns : int
        The last ``spin_ns`` before a deadline are busy-waited instead of slept, to
        cut the wake-up latency of the OS sleep (~50–100 µs on Linux). 0 = always
        sleep (the default: a busy core steals time from the plant on a 2-core box).
    """

    def __init__(self, spin_ns: int = 0):
        self.spin_ns = int(spin_ns)

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until_ns(self, deadline_ns: int) -> None:
        remaining = deadline_ns - time.monotonic_ns()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) / NS_PER_S)
        while time.monotonic_ns() < deadline_ns:
            pass


class SimulatedClock:
    """A clock that moves only when told to; sleeping jumps straight to the deadline."""

    def __init__(self, start_ns: int = 0):
        self._now = int(start_ns)

    def now_ns(self) -> int:
        return self._now

    def sleep_until_ns(self, deadline_ns: int) -> None:
        self._now = max(self._now, int(deadline_ns))

    def advance_ns(self, dt_ns: int) -> None:
        if dt_ns < 0:
            raise ValueError(f"a simulated clock does not go backwards (dt = {dt_ns} ns)")
        self._now += int(dt_ns)

    def advance(self, dt_s: float) -> None:
        self.advance_ns(round(dt_s * NS_PER_S))

    def set_ns(self, t_ns: int) -> None:
        """Move to ``t_ns`` (never backwards: an earlier time leaves the clock where it is)."""
        self._now = max(self._now, int(t_ns))


class StampingClock:
    """``time.monotonic_ns`` quantised down to whole µs; :attr:`last_ns` is the last value returned.

    The clock of a recorded run (:class:`autopilot.logs.recorder.RunRecorder`): the runner's loop clock
    in realtime and its watchdog clock in lockstep; the tlog's µs stamps then hold the loop's times exactly.
    """

    def __init__(self, inner=None):
        self._inner = inner or MonotonicClock()
        self.last_ns = self.now_ns()

    def now_ns(self) -> int:
        t = self._inner.now_ns() // 1000 * 1000
        self.last_ns = t
        return t

    def sleep_until_ns(self, deadline_ns: int) -> None:
        self._inner.sleep_until_ns(-(-int(deadline_ns) // 1000) * 1000)  # until the quantised clock reads it
