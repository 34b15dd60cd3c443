"""Replay link: recorded inbound messages delivered at their recorded times, on a simulated clock.

The same small interface as :class:`autopilot.io.mavlink_link.MavlinkLink` and
``FakeLink`` (``poll``, ``read``, ``send``, ``close``, ``stats``), so the replayed
loop is the real :class:`autopilot.loop.runner.Runner`. Time is a
:class:`ReplayClock` (a :class:`~autopilot.loop.clock.SimulatedClock` with an
optional pacing hook) that the link moves forward as a live wait would:

* ``poll(timeout)`` — if the next record is due within the timeout, the clock
  jumps to its time and the call returns True; otherwise the clock advances by
  the timeout and the call returns False (nothing ever blocks);
* ``read()`` — every record stamped at or before the clock's time, in file order.

With :attr:`ReplayLink.next_cycle_ns` set (replay of the autopilot's own realtime
run, see :mod:`autopilot.replay.run`), ``poll`` returns True for every record stamped
before the next recorded cycle, whatever the timeout: those are exactly the
records the live loop read while waiting between cycles (records stamped at a
cycle's own time were read at its start).

``send`` packs the message with our ids (as the live link would) and keeps it,
with the cycle that sent it, for the comparison; nothing goes anywhere.
Pacing (``--speed``) is a separate wrapper: :class:`Pacer` sleeps on the wall
clock so that the replay clock moves at a given multiple of real time.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

from auv.wire.mavlink import new_codec
from autopilot.io.mavlink_link import LinkStats, MemoryLink
from autopilot.loop.clock import NS_PER_S, MonotonicClock, SimulatedClock

__all__ = ["ReplayClock", "ReplayLink", "Pacer", "SentMessage"]


class Pacer:
    """Sleep on the wall clock so that simulated time runs ``speed`` × real time (first call sets the origin)."""

    def __init__(self, speed: float, wall=None):
        if not speed > 0:
            raise ValueError(f"speed must be > 0 (got {speed})")
        self.speed = float(speed)
        self.wall = wall or MonotonicClock()
        self._origin: tuple[int, int] | None = None

    def __call__(self, sim_ns: int) -> None:
        if self._origin is None:
            self._origin = (sim_ns, self.wall.now_ns())
            return
        s0, w0 = self._origin
        self.wall.sleep_until_ns(w0 + round((sim_ns - s0) / self.speed))


class ReplayClock(SimulatedClock):
    """A simulated clock that calls ``pace(now_ns)`` after every move (None: as fast as possible)."""

    def __init__(self, start_ns: int = 0, pace: Callable[[int], None] | None = None):
        super().__init__(start_ns)
        self.pace = pace

    def _moved(self) -> None:
        if self.pace is not None:
            self.pace(self._now)

    def sleep_until_ns(self, deadline_ns: int) -> None:
        super().sleep_until_ns(deadline_ns)
        self._moved()

    def advance_ns(self, dt_ns: int) -> None:
        super().advance_ns(dt_ns)
        self._moved()

    def set_ns(self, t_ns: int) -> None:
        super().set_ns(t_ns)
        self._moved()

    def jump_to_ns(self, t_ns: int) -> None:
        """Set the time exactly, also backwards (replay only: the recorded time of a clock reading)."""
        self._now = int(t_ns)


@dataclass
class SentMessage:
    """One message the replayed loop sent: ``cycle`` (index of the cycle being run, −1 before the first)."""

    cycle: int
    stamp_ns: int
    msg: object
    packet: bytes


class ReplayLink(MemoryLink):
    """Inbound records ``(stamp_ns, message)`` replayed on ``clock`` (see the module docstring).

    Parameters
    ----------
    records : inbound messages with their loop-clock times (ns), in file order.
    clock : the clock ``poll`` moves (the loop clock realtime, the watchdog in lockstep).
    system_id, component_id : our ids, for packing what is sent.
    cycle_of : returns the index of the cycle being run (for :class:`SentMessage`).
    on_send : called with each :class:`SentMessage` (e.g. to write a tlog).
    """

    what = "replay link"

    def __init__(self, records: Sequence[tuple[int, object]], clock: SimulatedClock, system_id: int = 255,
                 component_id: int = 191, cycle_of: Callable[[], int] | None = None,
                 on_send: Callable[[SentMessage], None] | None = None):
        self._stamps = [int(t) for t, _ in records]
        self._msgs = [m for _, m in records]
        self._i = 0
        self.clock = clock
        self.mav = new_codec(system_id, component_id)
        self.stats = LinkStats()
        self.sent: list[SentMessage] = []
        self.cycle_of = cycle_of or (lambda: -1)
        self.on_send = on_send
        self.next_cycle_ns: int | None = None
        self.closed = False

    @property
    def exhausted(self) -> bool:
        """Every record has been read."""
        return self._i >= len(self._stamps)

    @property
    def remaining(self) -> int:
        return len(self._stamps) - self._i

    def next_stamp_ns(self) -> int | None:
        return self._stamps[self._i] if self._i < len(self._stamps) else None

    def poll(self, timeout_s: float) -> bool:
        clock = self.clock
        t = self.next_stamp_ns()
        if t is not None:
            if self.next_cycle_ns is not None:
                if t < self.next_cycle_ns:
                    clock.set_ns(t)
                    return True
            elif t <= clock.now_ns() + round(max(0.0, timeout_s) * NS_PER_S):
                clock.set_ns(t)
                return True
        clock.advance_ns(round(max(0.0, timeout_s) * NS_PER_S))
        return False

    def read(self, max_datagrams: int = 1000) -> list:
        now = self.clock.now_ns()
        i, n = self._i, len(self._stamps)
        j = i
        while j < n and self._stamps[j] <= now:
            j += 1
        out = self._msgs[i:j]
        self._i = j
        if out:
            self.stats.datagrams_in += len(out)
            self.stats.messages_in += len(out)
        return out

    def _kept(self, msg, buf: bytes) -> SentMessage:
        return SentMessage(self.cycle_of(), self.clock.now_ns(), msg, buf)
