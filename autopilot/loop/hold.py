"""Latest-sample hold with a staleness limit per input. Pure (times are passed in).

Each sensor message kind (``"ATTITUDE_QUATERNION"``, ``"LOCAL_POSITION_NED"``, …)
keeps its newest sample and the time it was stamped with (``stamp_s``: arrival
on the loop clock live, the message's own time in lockstep). An *input group*
(``"attitude"``, ``"position"``, ``"rates"``) lists the kinds that can provide it in
order of preference; the group is fresh while one of its kinds is younger than
its staleness limit, and :meth:`SampleHold.best` returns the preferred fresh one.

Staleness limits, per group, one of two rules:

* fixed: ``staleness_s[group]`` (s);
* from the stream's measured interval (groups in ``stale_intervals``): a kind's limit
  is ``k × Δ`` with ``k = stale_intervals[group]`` and ``Δ`` the median of the last
  :data:`INTERVAL_WINDOW` intervals between its samples in *vehicle* time
  (``sample.time_s``: what the vehicle meant to send, not how the network delivered
  it; a dropped message makes one interval double, which the median ignores), at
  least ``staleness_s[group]`` (the floor) and at most ``max(floor, max_stale_s)``.
  Before a kind's first interval is measured, ``Δ = interval_guess_s``. So a 50 Hz
  attitude in a 100 Hz loop is fresh for 50 ms (``k = 2.5``), and a stream that stops
  is stale ``k`` intervals after its last sample.

Timestamps: a sample whose vehicle time is older than the held one of the same
kind is rejected (``time_backwards``) while the held one is fresh; once the held
one is stale anything is accepted again (a vehicle reboot resets its clock). A
sample more than ``max_future_s`` ahead of the caller's estimate of vehicle time
is rejected (``time_future``), so one corrupt timestamp cannot block the stream.
"""
from __future__ import annotations

from bisect import bisect_left, insort
from collections import deque
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from auv.wire.mavlink import SampleRejected

__all__ = ["Held", "SampleHold", "INTERVAL_WINDOW"]

INTERVAL_WINDOW = 15
"""Intervals per kind in the median (odd): a rate change is followed within 8 samples, up to 7 dropped
messages in a row of 15 leave the median alone."""


@dataclass(frozen=True)
class Held:
    kind: str
    sample: Any
    stamp_s: float

    @property
    def time_s(self) -> float:
        return self.sample.time_s


class _Interval:
    """Median interval (s) of one kind's samples in vehicle time, over the last ``INTERVAL_WINDOW``."""

    __slots__ = ("window", "ordered", "median_s")

    def __init__(self):
        self.window: deque = deque()  # in arrival order
        self.ordered: list[float] = []  # the same, sorted
        self.median_s: float | None = None

    def add(self, dt_s: float) -> bool:
        """Add one interval; whether the median changed."""
        w, o = self.window, self.ordered
        if len(w) == INTERVAL_WINDOW:
            del o[bisect_left(o, w.popleft())]
        w.append(dt_s)
        insort(o, dt_s)
        n = len(o)
        old, self.median_s = self.median_s, (o[n // 2] if n % 2 else 0.5 * (o[n // 2 - 1] + o[n // 2]))
        return self.median_s != old


class SampleHold:
    """Parameters
    ----------
    groups : mapping group → kinds, most preferred first.
    staleness_s : mapping group → limit (s): the limit of a fixed group, the floor of a derived one.
    required : the groups :meth:`missing` reports (default: all).
    max_future_s : tolerance on timestamps ahead of the vehicle-time estimate (s).
    stale_intervals : mapping group → ``k`` for the groups whose limit is ``k`` measured intervals
        (see the module docstring); groups not in it (default: all) have the fixed limit.
    interval_guess_s : a kind's interval (s) until its first one is measured.
    max_stale_s : the most a derived limit may be (s), unless its floor is more.
    """

    def __init__(self, groups: Mapping[str, Sequence[str]], staleness_s: Mapping[str, float],
                 required: Sequence[str] | None = None, max_future_s: float = 1.0,
                 stale_intervals: Mapping[str, float] | None = None, interval_guess_s: float = 0.25,
                 max_stale_s: float = 1.0):
        unknown = set(staleness_s) - set(groups)
        if unknown or set(groups) - set(staleness_s):
            raise ValueError(f"staleness limits {sorted(staleness_s)} do not match groups {sorted(groups)}")
        stale_intervals = dict(stale_intervals or {})
        if set(stale_intervals) - set(groups):
            raise ValueError(f"stale_intervals {sorted(stale_intervals)}: not all in groups {sorted(groups)}")
        if any(not k > 0.0 for k in stale_intervals.values()) or not interval_guess_s > 0.0:
            raise ValueError(f"stale_intervals {stale_intervals} and interval_guess_s {interval_guess_s} must be > 0")
        self.groups = {g: tuple(k) for g, k in groups.items()}
        self.staleness_s = dict(staleness_s)
        self.stale_intervals = stale_intervals
        self.interval_guess_s = interval_guess_s
        self.max_stale_s = max_stale_s
        self.required = tuple(groups if required is None else required)
        self.max_future_s = max_future_s
        self._kinds: set[str] = {k for kinds in self.groups.values() for k in kinds}
        self._held: dict[str, Held] = {}
        self._iv: dict[str, _Interval] = {k: _Interval() for k in self._kinds}
        self._groups_of = {k: tuple(g for g, kinds in self.groups.items() if k in kinds) for k in self._kinds}
        # group → kind → limit (s), updated when a kind's median interval changes (best() runs ~10 times a cycle)
        self._lim: dict[str, dict[str, float]] = {g: {} for g in self.groups}
        for k in self._kinds:
            self._update_limits(k)

    def accepts(self, kind: str) -> bool:
        return kind in self._kinds

    def interval_s(self, kind: str) -> float | None:
        """The measured median interval of ``kind`` (s, vehicle time), None before the first."""
        return self._iv[kind].median_s

    def limit_s(self, group: str, kind: str) -> float:
        """Staleness limit (s) of ``kind`` as a provider of ``group``, now."""
        return self._lim[group][kind]

    def _update_limits(self, kind: str) -> None:
        """The limits of ``kind`` in each of its groups, from its median interval now."""
        iv = self._iv[kind].median_s
        for g in self._groups_of[kind]:
            floor, k = self.staleness_s[g], self.stale_intervals.get(g)
            if k is None:
                self._lim[g][kind] = floor
            else:
                self._lim[g][kind] = max(floor, min(k * (self.interval_guess_s if iv is None else iv),
                                                    self.max_stale_s))

    def _kind_limit(self, kind: str) -> float:
        """The smallest limit of ``kind`` over the groups it provides."""
        return min(self._lim[g][kind] for g in self._groups_of[kind])

    def put(self, kind: str, sample: Any, stamp_s: float, vehicle_now_s: float | None = None) -> None:
        """Hold ``sample`` (anything with ``time_s``). Raises :class:`SampleRejected` on a bad timestamp."""
        old = self._held.get(kind)
        if old is not None and sample.time_s < old.time_s and stamp_s - old.stamp_s <= self._kind_limit(kind):
            raise SampleRejected("time_backwards", f"{kind}: {sample.time_s:.6f} s < held {old.time_s:.6f} s")
        if vehicle_now_s is not None and sample.time_s > vehicle_now_s + self.max_future_s:
            raise SampleRejected("time_future", f"{kind}: {sample.time_s:.6f} s ahead of {vehicle_now_s:.6f} s")
        if old is not None and sample.time_s > old.time_s and self._iv[kind].add(sample.time_s - old.time_s):
            self._update_limits(kind)
        self._held[kind] = Held(kind, sample, stamp_s)

    def get(self, kind: str) -> Held | None:
        return self._held.get(kind)

    def best(self, group: str, now_s: float) -> Held | None:
        """The preferred fresh sample of ``group`` at ``now_s``, or None."""
        lim = self._lim[group]
        for k in self.groups[group]:
            h = self._held.get(k)
            if h is not None and now_s - h.stamp_s <= lim[k]:
                return h
        return None

    def missing(self, now_s: float) -> list[str]:
        """Required groups with no fresh sample at ``now_s``."""
        return [g for g in self.required if self.best(g, now_s) is None]

    def newest_stamp_s(self) -> float | None:
        return max((h.stamp_s for h in self._held.values()), default=None)
