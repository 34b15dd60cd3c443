"""Latest-sample hold with a staleness limit per input. Pure (times are passed in).

Each sensor message kind (``"ATTITUDE_QUATERNION"``, ``"LOCAL_POSITION_NED"``, …)
keeps its newest sample and the time it was stamped with (``stamp_s``: arrival
on the loop clock live, the message's own time in lockstep). An *input group*
(``"attitude"``, ``"position"``, ``"rates"``) lists the kinds that can provide it in
order of preference; the group is fresh while one of its kinds is younger than
the group's staleness limit, and :meth:`SampleHold.best` returns the preferred
fresh one.

Timestamps: a sample whose vehicle time is older than the held one of the same
kind is rejected (``time_backwards``) while the held one is fresh; once the held
one is stale anything is accepted again (a vehicle reboot resets its clock). A
sample more than ``max_future_s`` ahead of the caller's estimate of vehicle time
is rejected (``time_future``), so one corrupt timestamp cannot block the stream.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from auv.wire.mavlink import SampleRejected

__all__ = ["Held", "SampleHold"]


@dataclass(frozen=True)
class Held:
    kind: str
    sample: Any
    stamp_s: float

    @property
    def time_s(self) -> float:
        return self.sample.time_s


class SampleHold:
    """Parameters
    ----------
    groups : mapping group → kinds, most preferred first.
    staleness_s : mapping group → limit (s); a kind in several groups uses the smallest.
    required : the groups :meth:`missing` reports (default: all).
    max_future_s : tolerance on timestamps ahead of the vehicle-time estimate (s).
    """

    def __init__(self, groups: Mapping[str, Sequence[str]], staleness_s: Mapping[str, float],
                 required: Sequence[str] | None = None, max_future_s: float = 1.0):
        unknown = set(staleness_s) - set(groups)
        if unknown or set(groups) - set(staleness_s):
            raise ValueError(f"staleness limits {sorted(staleness_s)} do not match groups {sorted(groups)}")
        self.groups = {g: tuple(k) for g, k in groups.items()}
        self.staleness_s = dict(staleness_s)
        self.required = tuple(groups if required is None else required)
        self.max_future_s = max_future_s
        self._limit: dict[str, float] = {}
        for g, kinds in self.groups.items():
            for k in kinds:
                self._limit[k] = min(self._limit.get(k, float("inf")), self.staleness_s[g])
        self._held: dict[str, Held] = {}

    def accepts(self, kind: str) -> bool:
        return kind in self._limit

    def put(self, kind: str, sample: Any, stamp_s: float, vehicle_now_s: float | None = None) -> None:
        """Hold ``sample`` (anything with ``time_s``). Raises :class:`SampleRejected` on a bad timestamp."""
        old = self._held.get(kind)
        if old is not None and sample.time_s < old.time_s and stamp_s - old.stamp_s <= self._limit[kind]:
            raise SampleRejected("time_backwards", f"{kind}: {sample.time_s:.6f} s < held {old.time_s:.6f} s")
        if vehicle_now_s is not None and sample.time_s > vehicle_now_s + self.max_future_s:
            raise SampleRejected("time_future", f"{kind}: {sample.time_s:.6f} s ahead of {vehicle_now_s:.6f} s")
        self._held[kind] = Held(kind, sample, stamp_s)

    def get(self, kind: str) -> Held | None:
        return self._held.get(kind)

    def best(self, group: str, now_s: float) -> Held | None:
        """The preferred fresh sample of ``group`` at ``now_s``, or None."""
        limit = self.staleness_s[group]
        for k in self.groups[group]:
            h = self._held.get(k)
            if h is not None and now_s - h.stamp_s <= limit:
                return h
        return None

    def missing(self, now_s: float) -> list[str]:
        """Required groups with no fresh sample at ``now_s``."""
        return [g for g in self.required if self.best(g, now_s) is None]

    def newest_stamp_s(self) -> float | None:
        return max((h.stamp_s for h in self._held.values()), default=None)
