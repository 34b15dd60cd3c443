"""The go-to planner: a C² reference from the current reference state to a point, for a vehicle with no sway.

NED world frame, m, s, rad (heading ψ: NED yaw, 0 = north, positive turning to starboard).

How the path is shaped. The law cannot push sideways: it turns the vehicle towards where the reference goes
(docs/design.md §4). So the reference itself is flown like a vehicle with no sway: a *virtual vehicle* whose
velocity is always along its heading, ``η̇ = v (cos ψ, sin ψ)`` horizontally, with its speed ``v``, its
curvature ``κ`` (``ψ̇ = v κ``) and its depth ``z`` each driven through a jerk-limited chain (jerk → acceleration →
speed; curvature rate → curvature), so that ``η_d`` is C² with bounded speed, acceleration and jerk. It
starts from the reference's state at the re-plan (position, velocity, acceleration: heading from the
velocity, curvature from the normal acceleration), so a new target mid-way is C² with no step, and the
reference leaves *tangent to where it was going* and turns towards the target:

* steering: pure pursuit, ``κ = 2 sin α / L`` (the arc through the target tangent to the heading; ``α`` the
  bearing of the target off the heading, ``L`` the distance, floored), within ``|κ| <= min(1/turn_radius,
  a_lat/v²)``; a target inside the tightest circle the reference can fly (behind it, or close to the side) is
  opened up by flying straight until it can be turned onto;
* speed: the cruise speed, lowered in a turn (to the loiter speed when the target is 90° or more off the
  heading: the turn is then flown at low speed, tighter and with a smaller centripetal acceleration for the
  vehicle to follow by turning), when the curvature asks (``v <= sqrt(a_lat/|κ|)``), to arrive at the loiter
  speed (``v <= sqrt(v_l² + 2 a_b d)``), and so that the depth is reached before the point;
* depth: independent (heave is actuated): a square-root braking law on ``z``, jerk-limited.

The horizontal motion gets √3/2 and the depth ½ of each limit of :class:`auv.config.GuidanceLimits`, and the
tangential and normal parts 0.6 each of the horizontal ones, so the 3-D vectors stay within the limits
(checked by sampling in tests/test_guidance_trajectory.py).

Arrival. When the reference reaches the point (within 2 cm, or at its closest approach when that is within
0.5 m with the depth reached) it *passes through it* and settles onto the hold: the loiter circle of
:func:`autopilot.guidance.station.loiter_through` (``loiter_radius_m`` at ``loiter_speed_mps``, turning to
starboard; curvature and speed ramped to the circle's, then a 2 s blend onto the exact circle). Why a loiter
and not a stop: held at a point the vehicle keeps it but spins (8.6 turns/min, Brockett; measured in
:mod:`autopilot.guidance.station`); on the loiter it stays within a diameter of the point and passes over it
every lap. What the vehicle then does is measured by tools/guidance_measure.py (numbers in
:mod:`autopilot.guidance.modes`): the true error stays at the law's floor through the turns (bluerov 0.070 m
while turning round for a target 10 m behind, 0.110 m over the whole run; paper 0.082 m), and the vehicle
passes 0.004–0.025 m from a GUIDED target. The heading is not where one would expect: the law does not
regulate it, and in these runs the vehicles fly crabbing or backwards (bluerov in GUIDED at −0.3 m/s of
surge; the paper vehicle, undamped, with 0.25 m/s of sway), so "behind" means behind the motion.

The plan is integrated once and stored as knots every 0.2 s joined by quintics
(:class:`autopilot.guidance.trajectory.KnotPath`); evaluation is pure.

Cost. A re-plan runs inside the control loop (a GUIDED target, a mission leg, DO_CHANGE_SPEED, HOLD), so it
must fit in a period (10 ms at 100 Hz) beside the law. The first version (kept as :func:`plan_goto_reference`,
readable, with its :class:`_Virtual`) integrates sub-steps of 40 ms with the controls held over each
(third-order Taylor): 5–15 ms of CPU per go-to on this machine (cProfile: all of it in the Python of the
sub-step loop, 6 µs per sub-step, half of it calls, min/max and tuple packing; the numpy knot fit is 2 %).
:func:`plan_goto` integrates the same vehicle, laws and limits with

* one 0.2 s step per knot, the controls (jerk, curvature rate, vertical jerk) evaluated once at the knot and
  extrapolated 0.4 of the step ahead from the last knot's (``_XF``: the reference's 20 ms mean lag of a 40 ms
  hold, reproduced), then clipped to their limits again, so the limits hold as in the reference;
* the reference's own 40 ms hold within 1 m of the target (``_N_NEAR``, ``_NEAR_M``), where the bearing to it
  swings fast and decides the arrival knot;
* everything inlined on floats, the knots' velocity and acceleration computed once in numpy at the end.

Measured (``python tools/bench_guidance.py``: 13 cases, 7 repeats, thread CPU time, load ≈ 1.5 on 2 cores):
median of the cases 1.23 ms (reference 7.69 ms), the longest case 1.94 ms median and 3.13 ms at worst
(reference 15.1 and 16.9 ms); a HOLD 0.24 ms. The plans differ from the reference's by at most 0.013 m over
the whole plan in 43 of 46 go-tos; in the 3 others the arrival is decided one knot (0.2 s) apart, the point
being passed within a few mm of ``HIT_M``, and they differ by up to 0.10 m after it
(tests/test_guidance_fastplan.py). With the reference's sub-steps everywhere (``_N_FAR = _N_NEAR = 5``) the
fast planner *is* the reference (3.6e-15 m), which checks the inlined arithmetic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import chain

import numpy as np

from auv.config import GuidanceLimits
from autopilot.guidance.station import loiter_through
from autopilot.guidance.trajectory import Blend, KnotPath

__all__ = ["Plan", "plan_goto", "plan_settle", "plan_goto_reference", "plan_settle_reference", "min_loiter_radius",
           "KNOT_S", "HIT_M", "PASS_M"]

KNOT_S = 0.2
"""Knot spacing (s)."""
_SUB = 5
"""Integration sub-steps per knot."""
HIT_M = 0.02
"""The reference has reached the point when within this (m)..."""
PASS_M = 0.5
"""... or at its closest horizontal approach when that is within this (m) and the depth within ``_Z_TOL``."""
_Z_TOL = 0.05
_SETTLE_TOL = 1e-3
"""Speed (m/s), accelerations (m/s²), curvature (1/m) and depth rate within which the settle is done."""
_TAIL_BLEND_S = 2.0
"""The blend from the settled virtual vehicle onto the exact loiter circle (s)."""
_K_V, _K_A = 0.5, 2.0
"""Speed loop (1/s) and acceleration loop (1/s): critically damped (``k_a = 4 k_v``)."""
_K_KAPPA = 2.0
"""Curvature loop (1/s)."""
_K_Z = 0.5
"""Depth loop near the point (1/s; the square-root law farther away)."""
_LOOKAHEAD_M = 3.0
"""The pursuit's distance is at most this (m): a target far off the heading is turned to early, then flown
straight to (pure pursuit over the whole distance would fly a wide arc, a half circle for a target abeam)."""
_SHARE_TN = 0.6
"""Share of the horizontal acceleration and jerk limits for the tangential and for the normal part each."""


@dataclass(frozen=True)
class _Lim:
    v_h: float
    a_t: float
    a_n: float
    j_t: float
    j_n: float
    v_z: float
    a_z: float
    j_z: float
    kappa_turn: float
    kappa_loiter: float
    v_l: float
    r_l: float

    @classmethod
    def of(cls, g: GuidanceLimits, loiter_radius_m: float | None = None) -> "_Lim":
        h = math.sqrt(3.0) / 2.0
        r_l = g.loiter_radius_m if not loiter_radius_m else max(float(loiter_radius_m), min_loiter_radius(g))
        return cls(v_h=h * g.max_speed_mps, a_t=_SHARE_TN * h * g.max_accel_mps2, a_n=_SHARE_TN * h * g.max_accel_mps2,
                   j_t=_SHARE_TN * h * g.max_jerk_mps3, j_n=_SHARE_TN * h * g.max_jerk_mps3,
                   v_z=0.5 * g.max_speed_mps, a_z=0.5 * g.max_accel_mps2, j_z=0.5 * g.max_jerk_mps3,
                   kappa_turn=1.0 / g.turn_radius_m, kappa_loiter=1.0 / r_l,
                   v_l=min(g.loiter_speed_mps, h * g.max_speed_mps), r_l=r_l)


@dataclass(frozen=True)
class Plan:
    """A planned reference and when it does what.

    Attributes
    ----------
    ref : the reference ``t -> (η_d, η̇_d, η̈_d)``, defined for every ``t`` (before its start: ``before``).
    t0_s : the re-plan time.
    target_ned_m : the point (None for a settle).
    t_arrive_s : when the reference reaches the point (None if it did not within the plan's horizon).
    t_loiter_s : from when ``ref`` is exactly the loiter circle ``loiter``.
    loiter : the hold it ends on (an :class:`auv.path.Helix`).
    """

    ref: object
    t0_s: float
    target_ned_m: tuple[float, float, float] | None
    t_arrive_s: float | None
    t_loiter_s: float
    loiter: object

    def __call__(self, t: float):
        return self.ref(t)


def min_loiter_radius(g: GuidanceLimits) -> float:
    """The smallest loiter radius (m) flown at ``loiter_speed_mps`` within the normal acceleration share (a
    smaller one asked by a mission item is flown at this radius)."""
    return g.loiter_speed_mps ** 2 / (_SHARE_TN * math.sqrt(3.0) / 2.0 * g.max_accel_mps2)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class _Virtual:
    """The virtual vehicle's state and its exact-enough integration (third-order Taylor per sub-step)."""

    def __init__(self, p, v, a, heading_rad: float):
        p, v, a = (np.asarray(x, float) for x in (p, v, a))
        self.x, self.y, self.z = (float(c) for c in p)
        self.w, self.az = float(v[2]), float(a[2])
        sp = math.hypot(v[0], v[1])
        ah = (float(a[0]), float(a[1]))
        if sp > 1e-6:
            self.psi = math.atan2(v[1], v[0])
        elif math.hypot(*ah) > 1e-9:
            self.psi = math.atan2(ah[1], ah[0])  # at rest, starting to move: along the acceleration
        else:
            self.psi = float(heading_rad)
        c, s = math.cos(self.psi), math.sin(self.psi)
        self.v = sp
        self.at = ah[0] * c + ah[1] * s
        an = -ah[0] * s + ah[1] * c
        self.kappa = an / (sp * sp) if sp > 1e-3 else 0.0
        if sp <= 1e-3 and abs(an) > 1e-9:  # at rest the normal acceleration cannot be a curvature: keep it exact
            self.at = math.hypot(*ah)
            self.psi = math.atan2(ah[1], ah[0])

    def pva(self):
        c, s = math.cos(self.psi), math.sin(self.psi)
        v, an = self.v, self.v * self.v * self.kappa
        return ((self.x, self.y, self.z), (v * c, v * s, self.w),
                (self.at * c - an * s, self.at * s + an * c, self.az))

    def step(self, dt: float, jt: float, sigma: float, jz: float) -> None:
        v, at, k, psi = self.v, self.at, self.kappa, self.psi
        c, s = math.cos(psi), math.sin(psi)
        r = v * k  # ψ̇
        an = v * v * k
        # jerk vector: d/dt (a_t t̂ + v²κ n̂) = (j_t − v²κ ψ̇) t̂ + (a_t ψ̇ + 2 v a_t κ + v² σ) n̂
        jtt = jt - an * r
        jnn = at * r + 2.0 * v * at * k + v * v * sigma
        d2, d3 = dt * dt / 2.0, dt * dt * dt / 6.0
        self.x += v * c * dt + (at * c - an * s) * d2 + (jtt * c - jnn * s) * d3
        self.y += v * s * dt + (at * s + an * c) * d2 + (jtt * s + jnn * c) * d3
        self.z += self.w * dt + self.az * d2 + jz * d3
        self.w += self.az * dt + jz * dt * dt / 2.0
        self.az += jz * dt
        # ψ(t) = ψ + ∫ v κ: v and κ are linear-quadratic over the step
        dv = at * dt + jt * d2
        dk = sigma * dt
        self.psi = psi + dt * (v * k + 0.5 * (dv * k + v * dk)) + (dv * dk) * dt / 3.0
        self.v = max(0.0, v + dv)
        self.at = at + jt * dt
        self.kappa = k + dk

    def controls(self, lim: _Lim, v_des: float, kappa_des: float, kappa_cap: float, w_des: float,
                 a_n: float | None = None):
        v = self.v
        # speed: the curvature's limit on it, then acceleration and jerk limited
        if abs(self.kappa) > 1e-9:
            v_des = min(v_des, math.sqrt((lim.a_n if a_n is None else a_n) / abs(self.kappa)))
        a_des = _clip(_K_V * (v_des - v), -lim.a_t, lim.a_t)
        jt = _clip(_K_A * (a_des - self.at), -lim.j_t, lim.j_t)
        # curvature: within κ_cap, its rate within what the normal jerk allows at this speed
        kd = _clip(kappa_des, -kappa_cap, kappa_cap)
        v2 = max(v * v, 1e-4)
        cross = 2.0 * v * self.at * self.kappa + self.at * v * self.kappa
        sig_hi = (lim.j_n - cross) / v2
        sig_lo = (-lim.j_n - cross) / v2
        sig_cap = 2.0 * kappa_cap
        sigma = _clip(_K_KAPPA * (kd - self.kappa), max(sig_lo, -sig_cap), min(sig_hi, sig_cap))
        a_z_des = _clip(_K_V * 2.0 * (w_des - self.w), -lim.a_z, lim.a_z)
        jz = _clip(_K_A * 2.0 * (a_z_des - self.az), -lim.j_z, lim.j_z)
        return jt, sigma, jz


def _kappa_max(lim: _Lim, v: float) -> float:
    return min(lim.kappa_turn, lim.a_n / max(v * v, 1e-9))


def _w_toward(lim: _Lim, ez: float) -> float:
    """The square-root law: the depth rate that stops on the point with half the depth acceleration."""
    a = 0.5 * lim.a_z
    lin = 2.0 * a / (_K_Z * _K_Z)  # where k e = sqrt(2 a e)
    mag = _K_Z * abs(ez) if abs(ez) < lin else math.sqrt(2.0 * a * abs(ez))
    return math.copysign(min(mag, lim.v_z), ez)


class _Knots:
    def __init__(self):
        self.P: list = []
        self.V: list = []
        self.A: list = []

    def add(self, vv: _Virtual):
        p, v, a = vv.pva()
        self.P.append(p)
        self.V.append(v)
        self.A.append(a)


def _settle_reference(vv: _Virtual, knots: _Knots, lim: _Lim, t: float, z_hold: float | None, max_s: float = 120.0):
    """Fly ``vv`` onto the loiter (speed and curvature), the depth to ``z_hold`` (or to a stop); knots each
    ``KNOT_S``. Returns the end time, once settled and ``_TAIL_BLEND_S`` more."""
    dt = KNOT_S / _SUB
    settled_at = None
    t_end = t + max_s
    a_n = max(lim.a_n, lim.v_l * lim.v_l * lim.kappa_loiter)  # the loiter's own curvature is allowed
    k_top = max(lim.kappa_turn, lim.kappa_loiter)
    while True:
        for _ in range(_SUB):
            w_des = 0.0 if z_hold is None else _w_toward(lim, z_hold - vv.z)
            cap = min(k_top, a_n / max(vv.v * vv.v, 1e-9))
            jt, sg, jz = vv.controls(lim, lim.v_l, lim.kappa_loiter, cap, w_des, a_n)
            vv.step(dt, jt, sg, jz)
        t += KNOT_S
        knots.add(vv)
        done = (abs(vv.v - lim.v_l) < _SETTLE_TOL and abs(vv.at) < _SETTLE_TOL
                and abs(vv.kappa - lim.kappa_loiter) < _SETTLE_TOL and abs(vv.w) < _SETTLE_TOL
                and abs(vv.az) < _SETTLE_TOL and (z_hold is None or abs(z_hold - vv.z) < _SETTLE_TOL))
        if done and settled_at is None:
            settled_at = t
        if (settled_at is not None and t >= settled_at + _TAIL_BLEND_S - 1e-9) or t >= t_end:
            return t


def _finish(t0: float, knots: _Knots, vv: _Virtual, lim: _Lim, t_end: float, before, target, t_arrive) -> Plan:
    loiter = loiter_through((vv.x, vv.y, vv.z), vv.psi, t_end, lim.r_l, lim.v_l)
    path = KnotPath(t0, KNOT_S, np.array(knots.P), np.array(knots.V), np.array(knots.A), before=before)
    ref = Blend(path, loiter, t_end - _TAIL_BLEND_S, _TAIL_BLEND_S)
    return Plan(ref=ref, t0_s=t0, target_ned_m=target, t_arrive_s=t_arrive, t_loiter_s=t_end, loiter=loiter)


def plan_settle_reference(t0_s: float, state, heading_rad: float, limits: GuidanceLimits, before=None,
                          loiter_radius_m: float | None = None) -> Plan:
    """:func:`plan_settle` as first written (sub-steps of 40 ms, the readable :class:`_Virtual`): the reference the
    fast one is compared with (tests/test_guidance_fastplan.py)."""
    lim = _Lim.of(limits, loiter_radius_m)
    vv = _Virtual(*state, heading_rad)
    knots = _Knots()
    knots.add(vv)
    t_end = _settle_reference(vv, knots, lim, t0_s, None)
    return _finish(t0_s, knots, vv, lim, t_end, before, None, None)


def _goto_setup(limits, target_ned_m, speed_mps, arrive: str, loiter_radius_m):
    """The checked arguments both go-to planners start from: ``(limits, target, cruise speed, floor speed)``."""
    if arrive not in ("loiter", "pass"):
        raise ValueError(f"arrive must be 'loiter' or 'pass' (got {arrive!r})")
    lim = _Lim.of(limits, loiter_radius_m)
    tx, ty, tz = (float(c) for c in target_ned_m)
    if not all(map(math.isfinite, (tx, ty, tz))):
        raise ValueError(f"target must be finite (got {target_ned_m!r})")
    cruise = min(float(limits.speed_mps if speed_mps is None else speed_mps), lim.v_h)
    if not cruise > 0.0:
        raise ValueError(f"speed must be > 0 (got {speed_mps!r})")
    return lim, (tx, ty, tz), cruise, min(lim.v_l, cruise)


def plan_goto_reference(t0_s: float, state, heading_rad: float, target_ned_m, limits: GuidanceLimits,
                        speed_mps: float | None = None, arrive: str = "loiter", before=None,
                        max_s: float | None = None, loiter_radius_m: float | None = None) -> Plan:
    """:func:`plan_goto` as first written (sub-steps of 40 ms, the readable :class:`_Virtual`): the reference the
    fast one is compared with (tests/test_guidance_fastplan.py); the same arguments (see :func:`plan_goto`)."""
    lim, (tx, ty, tz), cruise, v_floor = _goto_setup(limits, target_ned_m, speed_mps, arrive, loiter_radius_m)
    a_brake = 0.5 * lim.a_t
    vv = _Virtual(*state, heading_rad)
    knots = _Knots()
    knots.add(vv)
    d0 = math.dist((vv.x, vv.y, vv.z), (tx, ty, tz))
    horizon = max_s if max_s is not None else 60.0 + 4.0 * d0 / v_floor
    dt = KNOT_S / _SUB
    t = t0_s
    t_arrive = None
    dh_prev = math.inf
    while t < t0_s + horizon:
        for _ in range(_SUB):
            ex, ey, ez = tx - vv.x, ty - vv.y, tz - vv.z
            dh = math.hypot(ex, ey)
            alpha = _wrap(math.atan2(ey, ex) - vv.psi) if dh > 1e-9 else 0.0
            kmax = _kappa_max(lim, vv.v)
            L = min(max(dh, 2.0 * vv.v / _K_KAPPA + 0.2), _LOOKAHEAD_M)
            k_pp = 2.0 * math.sin(alpha) / L
            side = 1.0 if alpha >= 0 else -1.0
            if abs(alpha) > 0.5 * math.pi:  # behind: the tightest turn towards it
                k_pp = side * kmax
            if abs(k_pp) >= kmax:
                r = 1.0 / kmax
                cx = vv.x - side * r * math.sin(vv.psi)
                cy = vv.y + side * r * math.cos(vv.psi)
                inside = math.hypot(tx - cx, ty - cy) < 1.05 * r
                k_pp = 0.0 if inside else side * kmax
            v_des = v_floor + (cruise - v_floor) * max(0.0, math.cos(alpha))
            if arrive == "loiter":
                v_des = min(v_des, math.sqrt(v_floor * v_floor + 2.0 * a_brake * max(dh - HIT_M, 0.0)))
            if abs(ez) > _Z_TOL:  # reach the depth before the point
                t_z = abs(ez) / lim.v_z + lim.v_z / lim.a_z
                v_des = min(v_des, max(v_floor, dh / t_z))
            jt, sg, jz = vv.controls(lim, v_des, k_pp, kmax, _w_toward(lim, ez))
            vv.step(dt, jt, sg, jz)
        t += KNOT_S
        knots.add(vv)
        ex, ey, ez = tx - vv.x, ty - vv.y, tz - vv.z
        dh = math.hypot(ex, ey)
        if math.hypot(dh, ez) < HIT_M or (dh > dh_prev and dh_prev < PASS_M and abs(ez) < _Z_TOL):
            t_arrive = t
            break
        dh_prev = dh
    t_end = _settle_reference(vv, knots, lim, t, tz)
    return _finish(t0_s, knots, vv, lim, t_end, before, (tx, ty, tz), t_arrive)


# ---------------------------------------------------------------------------------------------- the fast planner
#
# The same virtual vehicle, laws and limits as above, integrated for a real-time loop (module docstring, "Cost").
# Everything is inlined on plain floats: the readable version spends most of its time in method calls, tuple
# packing and min/max/_clip calls, not in arithmetic.

_REF_DT = KNOT_S / _SUB
"""The reference's sub-step (s): its controls are held over it, so applied on average ``_REF_DT / 2`` late."""
_N_FAR = 1
"""Sub-steps per knot away from the target and while settling (one 0.2 s step, extrapolated controls)..."""
_N_NEAR = 5
"""... within ``_NEAR_M`` of the target, where its bearing swings fast and decides the arrival: the reference's
own 40 ms zero-order hold."""
_NEAR_M = 1.0
_XF = 0.5 - 0.5 * _REF_DT / KNOT_S
"""How far ahead (a fraction of the 0.2 s step) the controls are extrapolated from this knot's and the last's:
held over the step, controls evaluated at ``t + f·h`` act on average ``(1/2 − f)·h`` late, and the
reference's act ``_REF_DT / 2`` late, hence ``f = 0.4``. Measured over 46 go-tos (tests/test_guidance_fastplan.py):
median difference with the reference 0.0020 m for 0.4, 0.0025 m for 0.35, 0.0081 m for 0.25, 0.021 m with
no extrapolation (0)."""


def _fly(lim: _Lim, st: tuple, t: float, t_stop: float, target, cruise: float, v_floor: float, loiter: bool,
         rows: list):
    """Integrate from ``st = (x, y, z, ψ, v, a_t, κ, w, a_z)`` at ``t``: towards ``target`` until it is reached
    (or ``t_stop``), then settle onto the loiter as :func:`_settle_reference` does (``target`` None: settle
    only, holding the depth rate at 0). Appends the state at every knot to ``rows``. Returns
    ``(state, t_arrive or None, t_end)``."""
    x, y, z, psi, v, at, k, w, az = st
    sqrt, hypot, sin, cos, copysign = math.sqrt, math.hypot, math.sin, math.cos, math.copysign
    a_t, j_t, j_n, v_z, a_z, j_z = lim.a_t, lim.j_t, lim.j_n, lim.v_z, lim.a_z, lim.j_z
    k_turn, v_l, k_l = lim.kappa_turn, lim.v_l, lim.kappa_loiter
    a_n_goto = lim.a_n
    a_n_settle = max(lim.a_n, v_l * v_l * k_l)  # the loiter's own curvature is allowed
    k_top = max(k_turn, k_l)
    a_w2 = 2.0 * 0.5 * a_z  # _w_toward
    lin = a_w2 / (_K_Z * _K_Z)
    t_zc = v_z / a_z
    a_brake2 = 2.0 * (0.5 * a_t)
    vf2 = v_floor * v_floor
    dcr = cruise - v_floor
    goto = target is not None and t < t_stop
    if target is not None:
        tx, ty, tz = target
        z_hold = tz
    else:
        tx = ty = tz = 0.0
        z_hold = None
    t_arrive = None
    dh_prev = math.inf
    settled_at = None
    t_end = math.inf if goto else t + 120.0
    tol = _SETTLE_TOL
    k_v, k_a, k_v2, k_a2, k_z, k_k = _K_V, _K_A, 2.0 * _K_V, 2.0 * _K_A, _K_Z, _K_KAPPA
    l_gain, look, hit, z_tol = 2.0 / _K_KAPPA, _LOOKAHEAD_M, HIT_M, _Z_TOL
    near_m, n_near, n_far = _NEAR_M, _N_NEAR, _N_FAR
    xf = _XF
    pjt = psg = pjz = 0.0
    prev_n = 0
    while True:
        n = n_near if goto and hypot(tx - x, ty - y) < near_m else n_far
        dt = KNOT_S / n
        d2, d3 = dt * dt / 2.0, dt * dt * dt / 6.0
        extrap = n == 1 and prev_n == 1
        prev_n = n
        for _ in range(n):
            c, s = cos(psi), sin(psi)
            v2 = v * v
            # the set points: the go-to's pursuit, speed and depth laws, or the settle's
            if goto:
                ex, ey, ez = tx - x, ty - y, tz - z
                dh = hypot(ex, ey)
                if dh > 1e-9:  # sin and cos of the bearing off the heading (α = ±π: -π, as _wrap)
                    sa, ca = (ey * c - ex * s) / dh, (ex * c + ey * s) / dh
                else:
                    sa, ca = 0.0, 1.0
                kcap = a_n_goto / (v2 if v2 > 1e-9 else 1e-9)
                if k_turn < kcap:
                    kcap = k_turn
                L = l_gain * v + 0.2
                if dh > L:
                    L = dh
                if L > look:
                    L = look
                side = 1.0 if sa > 0.0 or (sa == 0.0 and ca >= 0.0) else -1.0
                kd = side * kcap if ca < 0.0 else 2.0 * sa / L  # behind: the tightest turn towards it
                if kd >= kcap or kd <= -kcap:
                    r = 1.0 / kcap
                    kd = 0.0 if hypot(tx - (x - side * r * s), ty - (y + side * r * c)) < 1.05 * r else side * kcap
                v_des = v_floor + dcr * (ca if ca > 0.0 else 0.0)
                if loiter:
                    e = dh - hit
                    vb = sqrt(vf2 + a_brake2 * (e if e > 0.0 else 0.0))
                    if vb < v_des:
                        v_des = vb
                aez = ez if ez >= 0.0 else -ez
                if aez > z_tol:
                    vq = dh / (aez / v_z + t_zc)
                    if vq < v_floor:
                        vq = v_floor
                    if vq < v_des:
                        v_des = vq
                a_n = a_n_goto
            else:
                kcap = a_n_settle / (v2 if v2 > 1e-9 else 1e-9)
                if k_top < kcap:
                    kcap = k_top
                kd, v_des, a_n = k_l, v_l, a_n_settle
                if z_hold is None:
                    ez = aez = 0.0
                else:
                    ez = z_hold - z
                    aez = ez if ez >= 0.0 else -ez
            mag = k_z * aez if aez < lin else sqrt(a_w2 * aez)
            w_des = copysign(v_z if mag > v_z else mag, ez)
            # the controls (_Virtual.controls): jerk, curvature rate, vertical jerk
            ak = k if k >= 0.0 else -k
            if ak > 1e-9:
                vc = sqrt(a_n / ak)
                if vc < v_des:
                    v_des = vc
            a_des = k_v * (v_des - v)
            a_des = a_t if a_des > a_t else -a_t if a_des < -a_t else a_des
            jt = k_a * (a_des - at)
            jt = j_t if jt > j_t else -j_t if jt < -j_t else jt
            kd = kcap if kd > kcap else -kcap if kd < -kcap else kd
            if v2 < 1e-4:
                v2 = 1e-4
            cross = 3.0 * v * at * k
            hi = (j_n - cross) / v2
            lo = (-j_n - cross) / v2
            k2 = 2.0 * kcap
            if hi > k2:
                hi = k2
            if lo < -k2:
                lo = -k2
            sg = k_k * (kd - k)
            sg = lo if sg < lo else hi if sg > hi else sg
            azd = k_v2 * (w_des - w)
            azd = a_z if azd > a_z else -a_z if azd < -a_z else azd
            jz = k_a2 * (azd - az)
            jz = j_z if jz > j_z else -j_z if jz < -j_z else jz
            if extrap:  # the controls a fraction xf of the step ahead (module docstring), within the limits
                pjt, jt = jt, jt + xf * (jt - pjt)
                psg, sg = sg, sg + xf * (sg - psg)
                pjz, jz = jz, jz + xf * (jz - pjz)
                jt = j_t if jt > j_t else -j_t if jt < -j_t else jt
                sg = lo if sg < lo else hi if sg > hi else sg
                jz = j_z if jz > j_z else -j_z if jz < -j_z else jz
            else:
                pjt, psg, pjz = jt, sg, jz
            # the step (_Virtual.step): third-order Taylor with the controls held
            r = v * k
            an = v2 * k if v2 > 1e-4 else v * v * k
            jtt = jt - an * r
            jnn = at * r + 2.0 * v * at * k + v * v * sg
            dv = at * dt + jt * d2
            dk = sg * dt
            x += v * c * dt + (at * c - an * s) * d2 + (jtt * c - jnn * s) * d3
            y += v * s * dt + (at * s + an * c) * d2 + (jtt * s + jnn * c) * d3
            z += w * dt + az * d2 + jz * d3
            w += az * dt + jz * d2
            az += jz * dt
            psi += dt * (v * k + 0.5 * (dv * k + v * dk)) + (dv * dk) * dt / 3.0
            v += dv
            if v < 0.0:
                v = 0.0
            at += jt * dt
            k += dk
        t += KNOT_S
        rows.append((x, y, z, psi, v, at, k, w, az))
        if goto:
            ex, ey, ez = tx - x, ty - y, tz - z
            dh = hypot(ex, ey)
            if hypot(dh, ez) < hit or (dh > dh_prev and dh_prev < PASS_M and abs(ez) < z_tol):
                t_arrive = t
                goto = False
            else:
                dh_prev = dh
                goto = t < t_stop
            if not goto:
                t_end = t + 120.0
            continue
        if settled_at is None and (abs(v - v_l) < tol and abs(at) < tol and abs(k - k_l) < tol and abs(w) < tol
                                   and abs(az) < tol and (z_hold is None or abs(z_hold - z) < tol)):
            settled_at = t
        if (settled_at is not None and t >= settled_at + _TAIL_BLEND_S - 1e-9) or t >= t_end:
            return (x, y, z, psi, v, at, k, w, az), t_arrive, t


def _plan_of(t0: float, rows: list, st: tuple, lim: _Lim, t_end: float, before, target, t_arrive) -> Plan:
    """The knots (the rows' states → position, velocity, acceleration, at once in numpy), the loiter, the Plan."""
    R = np.fromiter(chain.from_iterable(rows), float, 9 * len(rows)).reshape(-1, 9)  # half np.array(rows)'s time
    psi, v, at, k = R[:, 3], R[:, 4], R[:, 5], R[:, 6]
    c, s = np.cos(psi), np.sin(psi)
    an = v * v * k
    V = np.column_stack((v * c, v * s, R[:, 7]))
    A = np.column_stack((at * c - an * s, at * s + an * c, R[:, 8]))
    loiter = loiter_through(st[0:3], st[3], t_end, lim.r_l, lim.v_l)
    path = KnotPath(t0, KNOT_S, R[:, 0:3], V, A, before=before)
    ref = Blend(path, loiter, t_end - _TAIL_BLEND_S, _TAIL_BLEND_S)
    return Plan(ref=ref, t0_s=t0, target_ned_m=target, t_arrive_s=t_arrive, t_loiter_s=t_end, loiter=loiter)


def _start(state, heading_rad: float) -> tuple:
    vv = _Virtual(*state, heading_rad)
    return (vv.x, vv.y, vv.z, vv.psi, vv.v, vv.at, vv.kappa, vv.w, vv.az)


def plan_settle(t0_s: float, state, heading_rad: float, limits: GuidanceLimits, before=None,
                loiter_radius_m: float | None = None) -> Plan:
    """HOLD from a moving reference: slow to the loiter speed and curve onto the loiter circle from ``state``
    (``(η, η̇, η̈)`` of the reference at ``t0_s``), stopping the depth rate; the hold is where that ends."""
    lim = _Lim.of(limits, loiter_radius_m)
    st = _start(state, heading_rad)
    rows = [st]
    st, _, t_end = _fly(lim, st, t0_s, t0_s, None, lim.v_l, lim.v_l, True, rows)
    return _plan_of(t0_s, rows, st, lim, t_end, before, None, None)


def plan_goto(t0_s: float, state, heading_rad: float, target_ned_m, limits: GuidanceLimits,
              speed_mps: float | None = None, arrive: str = "loiter", before=None, max_s: float | None = None,
              loiter_radius_m: float | None = None) -> Plan:
    """Go to ``target_ned_m`` from the reference state ``state = (η, η̇, η̈)`` at ``t0_s``.

    ``arrive``: ``"loiter"`` (slow to the loiter speed, pass through the point, settle onto the loiter there) or
    ``"pass"`` (through the point at the cruise speed: a mission's waypoint the next leg starts from; the
    plan still ends on a loiter if nobody re-plans). ``speed_mps``: the cruise speed (default
    ``limits.speed_mps``; clamped to the horizontal share of ``max_speed_mps``). ``heading_rad``: the heading
    to assume if the reference is at rest. ``before``: the reference for ``t < t0_s``. ``loiter_radius_m``:
    the loiter it ends on (default the vehicle's; at least :func:`min_loiter_radius`).
    """
    lim, (tx, ty, tz), cruise, v_floor = _goto_setup(limits, target_ned_m, speed_mps, arrive, loiter_radius_m)
    st = _start(state, heading_rad)
    rows = [st]
    d0 = math.dist(st[0:3], (tx, ty, tz))
    horizon = max_s if max_s is not None else 60.0 + 4.0 * d0 / v_floor
    st, t_arrive, t_end = _fly(lim, st, t0_s, t0_s + horizon, (tx, ty, tz), cruise, v_floor, arrive == "loiter", rows)
    return _plan_of(t0_s, rows, st, lim, t_end, before, (tx, ty, tz), t_arrive)
