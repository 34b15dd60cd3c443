"""The realtime replay's schedule: :class:`ReplayScheduler` wakes the loop at the recorded cycle times.

Used by :func:`autopilot.replay.run.replay_run` for a realtime run (a lockstep run
needs none: its frame markers set the loop clock); see :mod:`autopilot.replay.run`.
"""
from __future__ import annotations

from autopilot.replay.link import ReplayLink
from autopilot.loop.clock import NS_PER_S
from autopilot.loop.scheduler import Scheduler, Wake

__all__ = ["ReplayScheduler"]


class ReplayScheduler(Scheduler):
    """Wakes the realtime loop at the recorded cycle times (``t_clock_ns``), serving the recorded deadlines.

    Between cycles it calls ``idle(deadline)`` as the live scheduler did (not after
    a recorded overrun), with the link told when the next cycle starts, so the
    messages the live loop read while waiting are read again with their stamps.
    After the last recorded cycle :attr:`exhausted` is set (the loop then stops). If the live
    loop was stopped while waiting (Ctrl-C, the plant exiting), it went on reading until it
    noticed; those messages are delivered too, up to ``end_ns()`` (the recorded time of the
    shutdown's first command, or None), since the shutdown's command time depends on them.
    """

    def __init__(self, clock, period_ns: int, stats, *, t_clock_ns, deadline_ns, overrun, link: ReplayLink,
                 end_ns=lambda: None):
        super().__init__(clock, period_ns, stats)
        self._t = [int(v) for v in t_clock_ns]
        self._dl = [int(v) for v in deadline_ns]
        self._ov = [bool(v) for v in overrun]
        self._k = 0
        self.link = link
        self.exhausted = not self._t
        self._end_ns = end_ns

    def start(self) -> Wake:
        if self.exhausted:
            return Wake(self.clock.now_ns(), self.clock.now_ns(), False, 0)
        self._k = 0
        return self._wake()

    def _wake(self) -> Wake:
        k = self._k
        self.link.next_cycle_ns = self._t[k]
        self._next = self._dl[k] or self._t[k]
        w = Wake(self._next, self._t[k], self._ov[k], 0)
        self.clock.set_ns(self._t[k])
        self.stats.record(w)
        return w

    def shift(self, delta_ns: int) -> None:
        if delta_ns:
            self.stats.shifts += 1  # the recorded cycle times already carry the live shifts

    def wait_next(self, idle=None) -> Wake:
        self._k += 1
        k = self._k
        if k >= len(self._t):
            self.exhausted = True
            end = self._end_ns()
            self.link.next_cycle_ns = end
            if end is not None and idle is not None:
                idle(end + NS_PER_S)  # reads everything stamped before the shutdown (then the clock is put back)
            self.link.next_cycle_ns = None
            return Wake(self.clock.now_ns(), self.clock.now_ns(), False, 0)
        self.link.next_cycle_ns = self._t[k]
        if idle is not None and not self._ov[k]:
            idle(self._dl[k] or self._t[k])
        return self._wake()
