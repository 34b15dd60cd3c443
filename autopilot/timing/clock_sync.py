"""The vehicle's clock on ours: offset from MAVLink TIMESYNC exchanges.

We send ``TIMESYNC(tc1 = 0, ts1 = our time, ns)``; the vehicle (ArduPilot, PX4, the HIL plant) answers
``TIMESYNC(tc1 = its time, ns, ts1 = ours echoed)``. With ``t_rx`` our time at the answer, the round trip is
``t_rx − ts1`` and, the two legs taken equal, the vehicle read its clock at our ``(ts1 + t_rx)/2``: the offset
``vehicle − ours = tc1 − (ts1 + t_rx)/2``, uncertain by at most half the round trip (asymmetric legs). The
estimate is the offset of the exchange with the smallest round trip among the recent ones (queueing only ever
adds to a leg); a vehicle whose clock restarts or jumps (a reboot; the HIL plant holding its clock at 0 until
it is armed) is noticed by an offset inconsistent with the recent ones beyond their round trips, and the
window restarts.

Pure: the caller passes every time (ns on our loop clock).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

__all__ = ["ClockSync", "OffsetEstimate"]


@dataclass(frozen=True)
class OffsetEstimate:
    """``vehicle − ours`` (s), its uncertainty (s, half the best round trip) and the best round trip (s)."""

    offset_s: float
    uncertainty_s: float
    rtt_s: float
    samples: int


class ClockSync:
    """Offset of the vehicle's clock from ours (see the module docstring).

    Parameters
    ----------
    window : exchanges kept (the best of them is used).
    max_rtt_s : answers slower than this are ignored (a stale answer).
    """

    def __init__(self, window: int = 16, max_rtt_s: float = 0.5):
        self.window = window
        self.max_rtt_s = max_rtt_s
        self._samples: deque[tuple[float, float]] = deque(maxlen=window)  # (offset, rtt) s
        self.resets = 0
        self.answers = 0
        self.ignored = 0

    def request(self, now_ns: int) -> int:
        """The ``ts1`` to send in a TIMESYNC request now (our time, ns, never 0)."""
        return max(1, int(now_ns))

    def answer(self, tc1_ns: int, ts1_ns: int, now_ns: int) -> bool:
        """A TIMESYNC answer (``tc1`` the vehicle's time, ``ts1`` our request's time) received at ``now_ns``.

        Returns True if it was used.
        """
        rtt = (now_ns - ts1_ns) / 1e9
        if not (tc1_ns > 0 and 0.0 <= rtt <= self.max_rtt_s):
            self.ignored += 1
            return False
        self.answers += 1
        off = (tc1_ns - 0.5 * (ts1_ns + now_ns)) / 1e9
        if self._samples:
            best_off, best_rtt = min(self._samples, key=lambda s: s[1])
            if abs(off - best_off) > 0.5 * (rtt + best_rtt) + 0.002:  # the vehicle's clock jumped
                self._samples.clear()
                self.resets += 1
        self._samples.append((off, rtt))
        return True

    def estimate(self) -> OffsetEstimate | None:
        if not self._samples:
            return None
        off, rtt = min(self._samples, key=lambda s: s[1])
        return OffsetEstimate(off, 0.5 * rtt, rtt, len(self._samples))

    def to_local_s(self, t_vehicle_s: float) -> float | None:
        """A vehicle time (s) on our clock, or None before the first answer."""
        e = self.estimate()
        return None if e is None else t_vehicle_s - e.offset_s
