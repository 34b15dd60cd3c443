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
* plus the stream's **arrival spread** ``J`` (groups in ``stale_intervals``, live only):
  the limit is ``k × Δ + J``. ``J`` is the largest excess of a gap between two
  arrivals of the kind over its median interval ``Δ`` in the last
  :data:`SPREAD_WINDOW_S` of vehicle time, at least ``spread_floor_s`` and at most
  ``max_spread_s``. The excess is what the link added: a change of the transport delay
  (a router or a loaded host holding the stream back and delivering it in a burst) and
  the messages it lost on the way (MAVProxy on a 2-core machine: 100 Hz streams quiet
  for 60–190 ms every 15 s, messages lost in the gap). A stream that has shown a gap once is
  allowed as long a gap again for a minute; a clock drift or a slowly changing
  delay adds nothing; a stream that really stops is stale ``k × Δ + J`` after its last
  arrival. In lockstep ``stamp_s = time_s`` and the loop sets neither floor nor cap
  (``J = 0``). A cycle whose sample is older than ``k × Δ`` but within the limit is a
  coast (:meth:`SampleHold.coasting`): the loop counts it and keeps its age out of
  the delay estimate (a gap is not the loop's delay).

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

__all__ = ["Held", "SampleHold", "INTERVAL_WINDOW", "SPREAD_WINDOW_S"]

INTERVAL_WINDOW = 15
"""Intervals per kind in the median (odd): a rate change is followed within 8 samples, up to 7 dropped
messages in a row of 15 leave the median alone."""
SPREAD_WINDOW_S = 60.0
"""Vehicle time (s) over which the arrival spread is the largest excess gap: a router that stalls once a minute
keeps its allowance."""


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


class _Spread:
    """Arrival spread (s) of one kind: the largest excess of an arrival gap over the median interval in the
    last :data:`SPREAD_WINDOW_S` of vehicle time (a sliding maximum)."""

    __slots__ = ("peaks",)

    def __init__(self):
        self.peaks: deque = deque()  # (vehicle time, excess), excesses decreasing: the window's maximum first

    @property
    def spread_s(self) -> float:
        return self.peaks[0][1] if self.peaks else 0.0

    def add(self, interval_s: float, gap_stamp_s: float, t_s: float) -> float:
        """The median interval, the gap between the arrivals of the newest two samples, the newest one's vehicle
        time; the spread after it."""
        q, excess = self.peaks, gap_stamp_s - interval_s
        if q and t_s < q[-1][0]:  # the vehicle's clock restarted
            q.clear()
        while q and q[-1][1] <= excess:
            q.pop()
        q.append((t_s, excess))
        while q[0][0] < t_s - SPREAD_WINDOW_S:
            q.popleft()
        return q[0][1]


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
    spread_floor_s, max_spread_s : the least and the most arrival spread a derived limit allows for (s).
    """

    def __init__(self, groups: Mapping[str, Sequence[str]], staleness_s: Mapping[str, float],
                 required: Sequence[str] | None = None, max_future_s: float = 1.0,
                 stale_intervals: Mapping[str, float] | None = None, interval_guess_s: float = 0.25,
                 max_stale_s: float = 1.0, spread_floor_s: float = 0.0, max_spread_s: float = 0.0):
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
        if not (spread_floor_s >= 0.0 and max_spread_s >= 0.0):
            raise ValueError(f"spread_floor_s {spread_floor_s} and max_spread_s {max_spread_s} must be >= 0")
        self.spread_floor_s = spread_floor_s
        self.max_spread_s = max(spread_floor_s, max_spread_s)
        self.required = tuple(groups if required is None else required)
        self.max_future_s = max_future_s
        self._kinds: set[str] = {k for kinds in self.groups.values() for k in kinds}
        self._held: dict[str, Held] = {}
        self._iv: dict[str, _Interval] = {k: _Interval() for k in self._kinds}
        self._sp: dict[str, _Spread] = {k: _Spread() for k in self._kinds}
        self._jitter = self.max_spread_s > 0.0  # measure the spread (off: no floor and no cap, J = 0)
        self._groups_of = {k: tuple(g for g, kinds in self.groups.items() if k in kinds) for k in self._kinds}
        # group → kind → limit (s), updated when a kind's median interval changes (best() runs ~10 times a cycle)
        self._lim: dict[str, dict[str, float]] = {g: {} for g in self.groups}
        self._lim0: dict[str, dict[str, float]] = {g: {} for g in self.groups}  # the same without the spread
        for k in self._kinds:
            self._update_limits(k)

    def accepts(self, kind: str) -> bool:
        return kind in self._kinds

    def interval_s(self, kind: str) -> float | None:
        """The measured median interval of ``kind`` (s, vehicle time), None before the first."""
        return self._iv[kind].median_s

    def spread_s(self, kind: str) -> float:
        """The arrival spread ``J`` of ``kind`` (s) its limits allow for now (module docstring)."""
        return min(max(self._sp[kind].spread_s, self.spread_floor_s), self.max_spread_s)

    def limit_s(self, group: str, kind: str) -> float:
        """Staleness limit (s) of ``kind`` as a provider of ``group``, now."""
        return self._lim[group][kind]

    def _update_limits(self, kind: str) -> None:
        """The limits of ``kind`` in each of its groups, from its median interval now."""
        iv = self._iv[kind].median_s
        jitter = self.spread_s(kind)
        for g in self._groups_of[kind]:
            floor, k = self.staleness_s[g], self.stale_intervals.get(g)
            if k is None:
                self._lim[g][kind] = self._lim0[g][kind] = floor
            else:
                base = k * (self.interval_guess_s if iv is None else iv)
                self._lim[g][kind] = max(floor, min(base + jitter, self.max_stale_s))
                self._lim0[g][kind] = max(floor, min(base, self.max_stale_s))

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
        if old is not None and sample.time_s > old.time_s:
            gap = sample.time_s - old.time_s
            changed = self._iv[kind].add(gap)
            if self._jitter:
                sp = self._sp[kind]
                before = sp.spread_s
                changed = sp.add(self._iv[kind].median_s, stamp_s - old.stamp_s, sample.time_s) != before or changed
            if changed:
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

    def coasting(self, now_s: float) -> bool:
        """Whether a required group is fresh only thanks to its stream's arrival spread: its sample is older
        than ``k`` intervals (the loop rides through a gap the link has shown before)."""
        for g in self.required:
            h = self.best(g, now_s)
            if h is not None and now_s - h.stamp_s > self._lim0[g][h.kind]:
                return True
        return False

    def missing(self, now_s: float) -> list[str]:
        """Required groups with no fresh sample at ``now_s``."""
        return [g for g in self.required if self.best(g, now_s) is None]

    def streams(self) -> dict[str, dict]:
        """Per kind heard: its median interval, arrival spread and limit in each group it provides (ms), for the
        run's summary."""
        out = {}
        for k in sorted(self._held):
            iv = self._iv[k].median_s
            out[k] = {"interval_ms": None if iv is None else round(1e3 * iv, 3),
                      "spread_ms": round(1e3 * self.spread_s(k), 3),
                      "limit_ms": {g: round(1e3 * self._lim[g][k], 3) for g in self._groups_of[k]}}
        return out

    def newest_stamp_s(self) -> float | None:
        return max((h.stamp_s for h in self._held.values()), default=None)
