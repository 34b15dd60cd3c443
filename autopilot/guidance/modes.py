"""The guidance modes HOLD, GUIDED and AUTO: one object that is the law's reference and takes the commands.

:class:`Guidance` is what the pipeline's ``reference = "guidance"`` flies (:mod:`autopilot.pipeline`): a
pure object (no clock, no I/O; every time is an argument) whose ``__call__(t) -> (η_d, η̇_d, η̈_d)`` (NED, m,
m/s, m/s², (3,) arrays) is a pure function of ``t`` between two calls of ``engage``, ``update`` or a command,
so that the delay predictor may evaluate it ahead. Every mode change and every new target re-plans *from the
reference's own state at that instant* (position, velocity, acceleration), so the reference is C² across it:
no step in η_d, η̇_d or η̈_d, hence none in the command (tests/test_guidance_modes.py checks it by finite
differences at the switch instants).

Modes (:class:`Mode`; the lead maps them to HEARTBEAT ``custom_mode``):

* ``HOLD``: a loiter circle (:func:`autopilot.guidance.station.loiter_through`, the vehicle file's
  ``[guidance] loiter_radius_m`` at ``loiter_speed_mps``). At the first :meth:`Guidance.engage` it passes
  through the engage pose (position, depth, heading), entered with the C² blend from the vehicle's position
  and velocity (:meth:`ApproachBlend.engage_moving`); :meth:`Guidance.hold` from a moving reference slows it
  to the loiter speed and curves it onto the circle where it is (:func:`autopilot.guidance.goto.plan_settle`).
  Why a loiter and not a point: see :mod:`autopilot.guidance.station` (a point is kept but the vehicle spins).
* ``GUIDED``: :meth:`Guidance.goto`, the planner of :mod:`autopilot.guidance.goto` (the path leaves tangent to
  the reference's velocity and turns with bounded curvature, the vehicle has no sway; it passes through the
  target at the loiter speed and loiters there). An event ``("arrived", target)`` when the measured position
  first comes within ``acceptance_m`` of the target.
* ``AUTO``: :meth:`Guidance.start_mission` over :mod:`autopilot.guidance.legs`
  (:class:`autopilot.guidance.executor.MissionExecutor`: events ``current``, ``reached``, ``done``); at the
  end ``("mode", "HOLD")`` and the reference keeps loitering through the last point.

A re-engage after a FAILSAFE (a later :meth:`Guidance.engage`) blends from the vehicle's state back onto the
reference of the CURRENT mode, which kept running in the meantime: a mission continues where its reference is
now (and its executor where it was: a waypoint the reference passed while the vehicle was not there is waited
for), a go-to continues to its target, a hold keeps its circle. Chosen over a fresh HOLD because the
operator's intent has not changed, and the blend makes the return as smooth as the first engage.

The law's heading: not regulated. ``goto``'s ``yaw`` and a waypoint's ``yaw_rad`` are accepted, stored
(:attr:`Guidance.target_yaw_rad`, for a POSITION_TARGET report) and not flown: the vehicle points where the
reference goes.

Measured (``python tools/guidance_measure.py``: offline, thrusters with their limits, Table 2, noise, seeded;
the vehicle starts on its scenario's helix, moving; true position error to the reference):

=====================================  ==============================  ==============================
run                                    bluerov-helix                   paper-helix
=====================================  ==============================  ==============================
GUIDED 20 m, new target at 75° midway  0.108 m max, 4.2 % saturated,   0.082 m, none saturated,
                                       none in the 2 s after either    arrival 0.006 m, 37.7 s after
                                       command; arrival 0.025 m, 38 s  the switch
GUIDED 10 m behind (turn round)        0.110 m (0.070 m in the turn),  0.082 m, arrival 0.006 m, 58 s
                                       arrival 0.004 m, 58 s
mission, 4 waypoints (hold 10 s, one   all reached; legs 37, 36, 36,   all reached; legs 37, 36, 37,
behind and 2 m deeper, back home)      55 s; closest 0.21, 0.03, 0.29, 54 s; closest 0.15, 0.007, 0.31,
                                       0.03 m; 0.082 m max, 0.6 % sat  0.03 m; 0.082 m, none saturated
HOLD, 0.3 m/s surge push at 20 s       0.109 m, 0.067 m 20 s later,    0.44 m, 70 % saturated after
                                       within 1.99 m of the engage     (the scenario's helix after the
                                       point                           same push: 3.4 m, 99.98 %)
=====================================  ==============================  ==============================

The pass-through waypoints' closest approaches (0.2–0.3 m) are the corner cut at the 1 m acceptance radius.
"""
from __future__ import annotations

import math
from enum import Enum

import numpy as np

from auv.config import GuidanceLimits
from autopilot.guidance.approach import ApproachBlend
from autopilot.guidance.executor import MissionExecutor
from autopilot.guidance.goto import plan_goto, plan_settle
from autopilot.guidance.station import loiter_through

__all__ = ["Mode", "Guidance", "ENGAGE_ACCEL_SHARE"]

ENGAGE_ACCEL_SHARE = 0.5
"""The engage blend's acceleration scale as a share of ``max_accel_mps2`` (its added acceleration is of this
order; the blend lasts longer for a larger offset or velocity mismatch)."""


class Mode(str, Enum):
    """The guidance modes (their values are what a ground station is told)."""

    HOLD = "HOLD"
    GUIDED = "GUIDED"
    AUTO = "AUTO"


_NAN3 = np.full(3, math.nan)


class Guidance:
    """HOLD / GUIDED / AUTO over a vehicle's :class:`auv.config.GuidanceLimits`.

    Attributes
    ----------
    mode : Mode
    limits : GuidanceLimits
    mission : MissionExecutor or None (the last mission started; kept across mode changes)
    target_ned_m : the GUIDED target (None otherwise)
    target_yaw_rad : the yaw given with it (stored, not flown)
    """

    def __init__(self, limits: GuidanceLimits):
        self.limits = limits
        self.mode = Mode.HOLD
        self.mission: MissionExecutor | None = None
        self.target_ned_m: tuple[float, float, float] | None = None
        self.target_yaw_rad: float | None = None
        self._cruise = float(limits.speed_mps)
        self._speed_override: float | None = None
        self._ref = None
        self._heading = 0.0
        self._arrived = False
        self._replan_speed = False
        self.engagements = 0

    # ------------------------------------------------------------------ the reference

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._ref is None:  # not engaged: no reference (the pipeline outputs neutral before a finite fix)
            return _NAN3.copy(), _NAN3.copy(), _NAN3.copy()
        return self._ref(t)

    def speed_mps(self) -> float:
        """The cruise speed (m/s): the gain schedule linearises about it."""
        return self._speed_override if self._speed_override is not None else self._cruise

    @property
    def engaged(self) -> bool:
        return self._ref is not None

    # ------------------------------------------------------------------ engage and the period

    def engage(self, t: float, eta1, v_ned, yaw: float) -> None:
        """The loop engages (first time: HOLD through this pose) or re-engages after a FAILSAFE (the current
        mode's reference, blended onto from this state). ``eta1`` NED m, ``v_ned`` m/s, ``yaw`` rad."""
        eta1 = np.asarray(eta1, float)
        v_ned = np.asarray(v_ned, float)
        if self._ref is None:
            self._heading = float(yaw)
            self.mode = Mode.HOLD
            base = loiter_through(tuple(eta1), float(yaw), t, self.limits.loiter_radius_m, self.limits.loiter_speed_mps)
        else:
            base = self._ref
        self._ref = ApproachBlend.engage_moving(base, t, eta1, v_ned, self.limits.speed_mps,
                                                ENGAGE_ACCEL_SHARE * self.limits.max_accel_mps2)
        self.engagements += 1

    def update(self, t: float, eta1) -> list:
        """Once per period with the measured position (NED, m): events (see the module docstring)."""
        if self._ref is None:
            return []
        if isinstance(self._ref, ApproachBlend) and t >= self._ref.t0_s + self._ref.duration_s:
            self._ref = self._ref.base  # the blend is over: drop it (re-engages would otherwise nest)
        if self._replan_speed:
            self.set_speed(self._speed_override, t)
        events: list = []
        if self.mode is Mode.GUIDED and not self._arrived and self.target_ned_m is not None:
            if float(np.linalg.norm(np.asarray(eta1, float) - self.target_ned_m)) <= self.limits.acceptance_m:
                self._arrived = True
                events.append(("arrived", self.target_ned_m))
        elif self.mode is Mode.AUTO and self.mission is not None:
            before = self.mission.plan
            events = self.mission.update(t, eta1, self._ref, self._heading)
            if self.mission.plan is not before:
                self._ref = self.mission.plan
            if self.mission.done:
                self.mode = Mode.HOLD
                events.append(("mode", Mode.HOLD.value))
        return events

    # ------------------------------------------------------------------ commands

    def _need_engaged(self) -> None:
        if self._ref is None:
            raise RuntimeError("the guidance is not engaged yet (no reference to re-plan from)")

    def hold(self, t: float) -> None:
        """HOLD from the current reference state: slow to the loiter speed and loiter where that ends."""
        self._need_engaged()
        self._ref = plan_settle(t, self._ref(t), self._heading, self.limits)
        self.mode = Mode.HOLD
        self.target_ned_m = None

    def goto(self, t: float, target_ned_m, yaw: float | None = None, speed: float | None = None) -> None:
        """GUIDED to ``target_ned_m`` (NED, m) at ``speed`` (m/s, default the cruise speed; at most
        ``max_speed_mps``), re-planned from the current reference state. ``yaw`` is stored, not flown."""
        self._need_engaged()
        target = tuple(float(c) for c in target_ned_m)
        if len(target) != 3 or not all(map(math.isfinite, target)):
            raise ValueError(f"target must be 3 finite NED coordinates (got {target_ned_m!r})")
        if yaw is not None and not math.isfinite(float(yaw)):
            yaw = None  # MAVLink's NaN: no yaw given
        sp = self._check_speed(speed)
        self._ref = plan_goto(t, self._ref(t), self._heading, target, self.limits,
                              sp if sp is not None else self.speed_mps())
        self.mode = Mode.GUIDED
        self.target_ned_m = target
        self.target_yaw_rad = None if yaw is None else float(yaw)
        self._arrived = False

    def _check_speed(self, speed: float | None) -> float | None:
        if speed is None:
            return None
        speed = float(speed)
        if not (math.isfinite(speed) and 0.0 < speed <= self.limits.max_speed_mps):
            raise ValueError(f"speed {speed!r} m/s out of range (0, {self.limits.max_speed_mps}]")
        return speed

    def start_mission(self, t: float, legs, start: int = 0) -> list:
        """AUTO over ``legs`` from the first leg whose seq is at least ``start``; events (``current``)."""
        self._need_engaged()
        mission = MissionExecutor(legs, self.limits)
        index = mission.index_of(start)
        if self._speed_override is not None:
            mission.speed_mps = self._speed_override
        events = mission.start(t, self._ref, self._heading, index)
        self.mission = mission
        self._ref = mission.plan
        self.mode = Mode.AUTO
        self.target_ned_m = None
        if mission.done:
            self.mode = Mode.HOLD
            events.append(("mode", Mode.HOLD.value))
        return events

    def set_current(self, t: float, seq: int) -> list:
        """MISSION_SET_CURRENT: fly from the first leg whose seq is at least ``seq`` (in AUTO at once, from the
        reference state; otherwise when AUTO is next entered with :meth:`resume`)."""
        if self.mission is None:
            raise ValueError("no mission")
        index = self.mission.index_of(seq)
        if self.mode is Mode.AUTO:
            self._need_engaged()
            events = self.mission.start(t, self._ref, self._heading, index)
            self._ref = self.mission.plan
            return events
        self.mission.index = index
        self.mission.done = False
        return []

    def resume(self, t: float) -> list:
        """AUTO on the mission already loaded, from its current leg (from the first if it was done)."""
        self._need_engaged()
        if self.mission is None:
            raise ValueError("no mission")
        index = 0 if self.mission.done else self.mission.index
        events = self.mission.start(t, self._ref, self._heading, index)
        self._ref = self.mission.plan
        self.mode = Mode.AUTO
        self.target_ned_m = None
        return events

    def set_speed(self, speed: float | None, t: float | None = None) -> None:
        """DO_CHANGE_SPEED: the cruise speed from now on (None: the vehicle's); the current go-to or leg is
        re-planned from the reference state at ``t``, or at the next :meth:`update` when ``t`` is None."""
        sp = self._check_speed(speed)
        self._speed_override = sp
        if self._ref is None:
            return
        if t is None:
            self._replan_speed = True
            return
        self._replan_speed = False
        if self.mode is Mode.GUIDED and self.target_ned_m is not None:
            self._ref = plan_goto(t, self._ref(t), self._heading, self.target_ned_m, self.limits, self.speed_mps())
        elif self.mode is Mode.AUTO and self.mission is not None and not self.mission.done:
            self.mission.speed_mps = sp
            self.mission.start(t, self._ref, self._heading, self.mission.index)
            self._ref = self.mission.plan

    def set_mode(self, t: float, mode) -> str | None:
        """A mode request (SET_MODE / DO_SET_MODE): ``None`` if done, else the reason it is refused. GUIDED
        without a target holds (in GUIDED) until one comes; AUTO resumes the loaded mission."""
        try:
            mode = Mode(mode)
        except ValueError:
            return f"unknown mode {mode!r} (HOLD, GUIDED, AUTO)"
        if self._ref is None:
            return "not engaged: the loop has no position yet"
        if mode is Mode.HOLD:
            if self.mode is not Mode.HOLD:
                self.hold(t)
        elif mode is Mode.GUIDED:
            if self.mode is not Mode.GUIDED:
                self.hold(t)
                self.mode = Mode.GUIDED
        else:
            if self.mission is None:
                return "no mission loaded"
            if self.mode is not Mode.AUTO:
                self.resume(t)
        return None
