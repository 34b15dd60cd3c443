"""The mission executor: which leg of an AUTO mission is flown, when it is reached and when the next begins.

Legs are :mod:`autopilot.guidance.legs` (local NED, m, s, rad). The executor is pure: it is told the time, the
vehicle's MEASURED position (never the reference's) and the current reference, and answers with a new plan
(:mod:`autopilot.guidance.goto`, started from the reference's state, so every leg change is C²) and events:

* ``("current", seq)``: a navigation leg starts (MISSION_CURRENT);
* ``("reached", seq)``: the vehicle is within the leg's acceptance radius of its point (MISSION_ITEM_REACHED);
  for a LoiterTime, within ``radius + acceptance`` of the centre once the reference is on the circle;
* ``("done", seq)``: the last leg is complete; the reference is then the loiter through the last point (HOLD).

Waypoints. A waypoint with no hold time that another navigation leg follows is flown *through* at the cruise
speed, and the next leg starts as soon as the vehicle is within the acceptance radius (it cuts the corner,
as ArduPilot does). If the reference reaches the point first (the vehicle lags or was pushed off), the
reference *waits*: it turns back and loiters through the point until the vehicle arrives; the leg completes
then. A waypoint with a hold time, and the last one, is flown to at the loiter speed and the reference
loiters through it; the leg completes when the vehicle has been reached ``hold_s`` ago and the reference has
arrived. Waypoint yaw (param4) is accepted and not flown: the law does not regulate heading (it points the
vehicle where the reference goes), and on the loiter the vehicle turns through every heading each lap.

LoiterTime: flown to the point of its circle (about ``pos``, radius ``radius_m`` or the vehicle's loiter
radius, turning to starboard) where a straight approach meets it, then loitered for ``time_s`` from when both
the vehicle has reached it and the reference is on it. ChangeSpeed: the cruise speed of the following legs
(None: the vehicle's), applied when the executor gets to it; it emits no event (it is not a navigation item).
"""
from __future__ import annotations

import math

import numpy as np

from auv.config import GuidanceLimits
from autopilot.guidance.goto import Plan, min_loiter_radius, plan_goto
from autopilot.guidance.legs import ChangeSpeed, LoiterTime, Waypoint

__all__ = ["MissionExecutor"]

_LOITER_FIXES = 2
"""Corrections of a LoiterTime's entry point (one per :meth:`MissionExecutor.update` after the leg starts)."""


class MissionExecutor:
    """One mission's progress. ``legs``: a sequence of Waypoint / LoiterTime / ChangeSpeed."""

    def __init__(self, legs, limits: GuidanceLimits):
        self.legs = tuple(legs)
        for leg in self.legs:
            if not isinstance(leg, (Waypoint, LoiterTime, ChangeSpeed)):
                raise ValueError(f"not a mission leg: {leg!r}")
        if not any(isinstance(leg, (Waypoint, LoiterTime)) for leg in self.legs):
            raise ValueError("a mission needs at least one Waypoint or LoiterTime")
        self.limits = limits
        self.index = 0  #: the leg being flown (an index into legs)
        self.speed_mps: float | None = None  #: the cruise speed ChangeSpeed set (None: the vehicle's)
        self.done = False
        self.plan: Plan | None = None
        self._reached_at: float | None = None
        self._waiting = False
        self._loiter_fix: tuple | None = None  # (entry, corrections left) while a LoiterTime's entry is refined

    def index_of(self, seq: int) -> int:
        """The index of the first leg whose ``seq`` is at least ``seq`` (ValueError if none)."""
        for i, leg in enumerate(self.legs):
            if leg.seq >= seq:
                return i
        raise ValueError(f"no mission leg at or after seq {seq} (last seq {self.legs[-1].seq})")

    @property
    def current_seq(self) -> int:
        return self.legs[min(self.index, len(self.legs) - 1)].seq

    def _last_nav(self, i: int) -> bool:
        return not any(isinstance(leg, (Waypoint, LoiterTime)) for leg in self.legs[i + 1:])

    def _acceptance(self, leg) -> float:
        return leg.acceptance_m if getattr(leg, "acceptance_m", 0.0) > 0.0 else self.limits.acceptance_m

    def start(self, t: float, ref, heading_rad: float, index: int = 0) -> list:
        """Begin (or resume) at leg ``index`` from the reference ``ref`` at ``t``; events."""
        if not 0 <= index < len(self.legs):
            raise ValueError(f"leg index {index} out of range (0..{len(self.legs) - 1})")
        self.index = index
        self.done = False
        return self._begin(t, ref, heading_rad)

    def _begin(self, t: float, ref, heading_rad: float) -> list:
        events: list = []
        while self.index < len(self.legs) and isinstance(self.legs[self.index], ChangeSpeed):
            sp = self.legs[self.index].speed_mps
            self.speed_mps = None if sp is None or not sp > 0.0 else float(sp)
            self.index += 1
        if self.index >= len(self.legs):  # ended on a ChangeSpeed: the previous leg's loiter holds
            self.done = True
            events.append(("done", self.legs[-1].seq))
            return events
        leg = self.legs[self.index]
        self._reached_at = None
        self._waiting = False
        self._loiter_fix = None
        state = ref(t)
        if isinstance(leg, Waypoint):
            arrive = "loiter" if (leg.hold_s > 0.0 or self._last_nav(self.index)) else "pass"
            self.plan = plan_goto(t, state, heading_rad, leg.pos_ned_m, self.limits, self.speed_mps, arrive)
        else:
            self.plan = self._plan_loiter(t, state, heading_rad, leg)
        events.append(("current", leg.seq))
        return events

    def _loiter_radius(self, leg: LoiterTime) -> float:
        return max(leg.radius_m if leg.radius_m > 0.0 else self.limits.loiter_radius_m, min_loiter_radius(self.limits))

    def _plan_loiter(self, t: float, state, heading_rad: float, leg: LoiterTime) -> Plan:
        r = self._loiter_radius(leg)
        c = np.asarray(leg.pos_ned_m, float)
        p = np.asarray(state[0], float)
        d = c[:2] - p[:2]
        psi = math.atan2(d[1], d[0]) if float(np.hypot(*d)) > 1e-6 else heading_rad
        # the circle turns to starboard: its centre is r to the right of the heading where it is entered
        entry = np.array([c[0] + r * math.sin(psi), c[1] - r * math.cos(psi), c[2]])
        # the settle onto the circle (curvature ramped) moves its centre off the point: the entry is shifted by
        # that offset and planned again, twice (measured 0.39 m of centre error on a 2 m circle without, 0.056 m
        # with). One plan per call (a re-plan is the most a control period can afford): the corrections are made
        # by the next two calls of update, each from the reference at that time (C² as every re-plan).
        self._loiter_fix = (entry, _LOITER_FIXES)
        return plan_goto(t, state, heading_rad, tuple(entry), self.limits, self.speed_mps, "loiter", loiter_radius_m=r)

    def _refine_loiter(self, t: float, ref, heading_rad: float, leg: LoiterTime) -> None:
        entry, left = self._loiter_fix
        off = np.asarray(leg.pos_ned_m, float) - np.asarray(self.plan.loiter.centre_ned_m)
        off[2] = 0.0
        entry = entry + off
        self._loiter_fix = (entry, left - 1) if left > 1 else None
        self.plan = plan_goto(t, ref(t), heading_rad, tuple(entry), self.limits, self.speed_mps, "loiter",
                              loiter_radius_m=self._loiter_radius(leg))

    def _arrived(self, t: float) -> bool:
        p = self.plan
        return t >= (p.t_arrive_s if p.t_arrive_s is not None else p.t_loiter_s)

    def update(self, t: float, eta1, ref, heading_rad: float) -> list:
        """One period: the measured position ``eta1`` (NED, m); returns events (``self.plan`` may change)."""
        if self.done:
            return []
        leg = self.legs[self.index]
        events: list = []
        pos = np.asarray(eta1, float)
        if isinstance(leg, Waypoint):
            if self._reached_at is None and float(np.linalg.norm(pos - np.asarray(leg.pos_ned_m))) <= self._acceptance(leg):
                self._reached_at = t
                events.append(("reached", leg.seq))
            loiters = leg.hold_s > 0.0 or self._last_nav(self.index)
            if self._reached_at is not None:
                if not loiters or self._waiting:
                    complete = not loiters or (t >= self._reached_at + leg.hold_s)
                else:
                    complete = t >= self._reached_at + leg.hold_s and self._arrived(t)
                if complete:
                    return events + self._next(t, ref, heading_rad)
            elif not loiters and not self._waiting and self._arrived(t):
                # the reference is at the point before the vehicle: it turns back and waits there
                self._waiting = True
                self.plan = plan_goto(t, ref(t), heading_rad, leg.pos_ned_m, self.limits, self.speed_mps, "loiter")
            return events
        # LoiterTime
        if self._loiter_fix is not None:
            self._refine_loiter(t, ref, heading_rad, leg)
        r = self._loiter_radius(leg)
        d = float(np.linalg.norm(pos - np.asarray(leg.pos_ned_m)))
        if self._reached_at is None and self._arrived(t) and d <= r + self.limits.acceptance_m:
            self._reached_at = t
            events.append(("reached", leg.seq))
        if self._reached_at is not None and t >= self._reached_at + leg.time_s:
            return events + self._next(t, ref, heading_rad)
        return events

    def _next(self, t: float, ref, heading_rad: float) -> list:
        if self._last_nav(self.index):
            self.done = True
            self.index = len(self.legs) - 1
            return [("done", self.legs[-1].seq)]
        self.index += 1
        return self._begin(t, ref, heading_rad)
