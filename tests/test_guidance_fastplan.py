"""The fast go-to planner against the reference it replaces (autopilot/guidance/goto.py, "Cost"): the same
reference to within 2 cm, the same when given the reference's sub-steps, several times cheaper, and a
LOITER_TIME leg planned once per call. The oracle is ``plan_goto_reference`` / ``plan_settle_reference``,
the first, readable implementation (its own :class:`_Virtual` class, untouched)."""
import math
import time

import numpy as np
import pytest

import autopilot.guidance.executor as executor
import autopilot.guidance.goto as goto
from auv.config import GuidanceLimits, load_vehicle
from autopilot.guidance.executor import MissionExecutor
from autopilot.guidance.goto import KNOT_S, plan_goto, plan_goto_reference, plan_settle, plan_settle_reference
from autopilot.guidance.legs import LoiterTime

LIM = load_vehicle("bluerov").guidance
FAST = GuidanceLimits(speed_mps=0.4, max_speed_mps=0.6, max_accel_mps2=0.15, max_jerk_mps3=0.2)
CASES = {  # those of tests/test_guidance_trajectory.py
    "ahead": (([0, 0, 5], [0.2, 0, 0], [0, 0, 0]), (20, 0, 5)),
    "abeam": (([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), (0, 20, 5)),
    "behind": (([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), (-20, 0, 5)),
    "behind-close": (([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), (-2, 0.5, 5)),
    "deeper": (([0, 0, 5], [0.3, 0, 0], [0, 0.02, 0]), (10, 3, 12)),
    "rest": (([0, 0, 5], [0, 0, 0], [0, 0, 0]), (5, 5, 5)),
}
SETTLE = ([0, 0, 5], [0.4, 0, 0.1], [0, 0.05, 0])


def all_cases(n_random=40, seed=7):
    """(name, state, heading, target, limits): the six above, then ``n_random`` seeded random go-tos (the first
    six are those of test_guidance_trajectory.py's random test)."""
    out = [(k, s, 0.0, tg, LIM) for k, (s, tg) in sorted(CASES.items())]
    rng = np.random.default_rng(seed)
    for i in range(n_random):
        sp = rng.uniform(0.0, 0.4)
        psi = rng.uniform(-math.pi, math.pi)
        state = ([0, 0, 5], [sp * math.cos(psi), sp * math.sin(psi), rng.uniform(-0.1, 0.1)], [0, 0, 0])
        target = tuple(rng.uniform(-15, 15, 3) + np.array([0, 0, 5]))
        out.append((f"rand{i}", state, psi, target, FAST))
    return out


def max_diff(a, b, t0, t1, dt=0.1):
    """The largest distance between the two references' positions over [t0, t1) (m)."""
    ts = np.arange(t0, t1, dt)
    return max((float(np.linalg.norm(a(t)[0] - b(t)[0])) for t in ts), default=0.0)


def test_the_fast_plan_is_the_reference_within_2_cm():
    """Over the six cases and 40 seeded random go-tos. Measured (sampled every 0.05 s): where both decide the
    arrival at the same knot (43 of 46), at most 0.0132 m over the whole plan, loiter included (median of
    the approach 0.0020 m); bound 0.02 m (+50 %). Where they decide it one knot apart (3 of 46: the plans
    pass within a few mm of HIT_M of the point, so which knot counts as the arrival is a coin toss for any
    change of integrator), at most 0.0136 m before the first arrival (bound 0.02 m) and 0.0975 m after it
    (the settle starts 0.2 s apart; bound 0.15 m, +50 %), and the fast plan's arrival knot 0.036 m from the
    point at most (bound: one knot's travel at the cruise speed, 0.08 m)."""
    flips = 0
    for name, state, psi, target, lim in all_cases():
        ref = plan_goto_reference(0.0, state, psi, target, lim)
        new = plan_goto(0.0, state, psi, target, lim)
        assert new.t_arrive_s is not None and ref.t_arrive_s is not None, name
        t_end = max(ref.t_loiter_s, new.t_loiter_s) + 10.0
        if abs(new.t_arrive_s - ref.t_arrive_s) < 1e-6:
            # the settle is done when within _SETTLE_TOL: that too may be decided a knot apart
            assert abs(new.t_loiter_s - ref.t_loiter_s) <= KNOT_S + 1e-6, name
            assert max_diff(new, ref, 0.0, t_end) <= 0.02, name
        else:
            flips += 1
            assert abs(abs(new.t_arrive_s - ref.t_arrive_s) - KNOT_S) < 1e-6, name  # one knot apart, no more
            t_a = min(new.t_arrive_s, ref.t_arrive_s)
            assert max_diff(new, ref, 0.0, t_a) <= 0.02, name
            assert max_diff(new, ref, t_a, t_end) <= 0.15, name
            p, _, _ = new(new.t_arrive_s)
            assert np.linalg.norm(p - np.asarray(target)) <= lim.speed_mps * KNOT_S, name
    assert flips <= 6  # measured 3 of 46 (≈ the along-track difference at arrival, 2 mm, over a knot's 6-8 cm)


def test_the_fast_settle_is_the_reference_within_2_mm():
    ref = plan_settle_reference(0.0, SETTLE, 0.0, LIM)
    new = plan_settle(0.0, SETTLE, 0.0, LIM)
    # measured 8.7e-4 m (sampled every 0.05 s, the loiter included); bound 2e-3 m (×2.3)
    assert abs(new.t_loiter_s - ref.t_loiter_s) < 1e-6
    assert max_diff(new, ref, 0.0, ref.t_loiter_s + 30.0, dt=0.05) <= 2e-3


def test_with_the_references_sub_steps_the_fast_planner_is_the_reference(monkeypatch):
    """The inlined arithmetic is the reference's: with its 40 ms zero-order hold everywhere (5 sub-steps per
    knot, no extrapolation) the two agree to rounding (measured 3.6e-15 m); bound 1e-9 m."""
    monkeypatch.setattr(goto, "_N_FAR", 5)
    monkeypatch.setattr(goto, "_N_NEAR", 5)
    for name, state, psi, target, lim in all_cases(n_random=3):
        ref = plan_goto_reference(0.0, state, psi, target, lim)
        new = plan_goto(0.0, state, psi, target, lim)
        assert new.t_arrive_s == ref.t_arrive_s and new.t_loiter_s == ref.t_loiter_s, name
        for a, b in zip(new.ref.a.knots, ref.ref.a.knots):
            assert np.abs(a - b).max() <= 1e-9, name
    ref = plan_settle_reference(0.0, SETTLE, 0.0, LIM)
    new = plan_settle(0.0, SETTLE, 0.0, LIM)
    assert all(np.abs(a - b).max() <= 1e-9 for a, b in zip(new.ref.a.knots, ref.ref.a.knots))


def _cpu(fn, repeats=3):
    out = []
    for _ in range(repeats):
        t0 = time.thread_time()
        fn()
        out.append(time.thread_time() - t0)
    return min(out)


def test_the_fast_plan_costs_a_fraction_of_the_reference():
    """The ratio of CPU times in one process (the machine is shared: an absolute bound would measure the
    load; tools/bench_guidance.py gives the milliseconds). Measured: 6.0–7.6× per case, median 6.7×; bounds
    3× for the median and 2× for every case (half, and less than a third, of the measured)."""
    ratios = []
    for name, (state, target) in sorted(CASES.items()):
        t_ref = _cpu(lambda: plan_goto_reference(0.0, state, 0.0, target, LIM))
        t_new = _cpu(lambda: plan_goto(0.0, state, 0.0, target, LIM))
        ratios.append(t_ref / t_new)
    assert min(ratios) >= 2.0 and float(np.median(ratios)) >= 3.0, ratios


def _at_once(leg, state, heading, lim):
    """The LoiterTime planning as first written (tests' copy): the entry shifted twice, three plans at once."""
    r = max(leg.radius_m if leg.radius_m > 0.0 else lim.loiter_radius_m, goto.min_loiter_radius(lim))
    c = np.asarray(leg.pos_ned_m, float)
    d = c[:2] - np.asarray(state[0], float)[:2]
    psi = math.atan2(d[1], d[0]) if float(np.hypot(*d)) > 1e-6 else heading
    entry = np.array([c[0] + r * math.sin(psi), c[1] - r * math.cos(psi), c[2]])
    for _ in range(2):
        plan = plan_goto(0.0, state, heading, tuple(entry), lim, None, "loiter", loiter_radius_m=r)
        off = c - np.asarray(plan.loiter.centre_ned_m)
        off[2] = 0.0
        entry = entry + off
    return plan_goto(0.0, state, heading, tuple(entry), lim, None, "loiter", loiter_radius_m=r)


def test_a_loiter_time_leg_plans_once_per_call_and_ends_as_centred_as_planning_it_at_once(monkeypatch):
    calls = []
    real = executor.plan_goto
    monkeypatch.setattr(executor, "plan_goto", lambda *a, **k: calls.append(a[0]) or real(*a, **k))
    rng = np.random.default_rng(5)
    err_new, err_old = [], []
    far = np.array([1e3, 0.0, 0.0])  # the vehicle far off: no "reached" in these updates
    for _ in range(12):
        sp, h = rng.uniform(0.0, 0.3), rng.uniform(-math.pi, math.pi)
        state = tuple(np.asarray(x, float) for x in ([0, 0, 5], [sp * math.cos(h), sp * math.sin(h), 0], [0, 0, 0]))
        centre = tuple(np.r_[rng.uniform(-15, 15, 2), 5.0 + rng.uniform(-2, 2)])
        leg = LoiterTime(1, centre, time_s=10.0, radius_m=float(rng.choice([0.0, 2.0, 3.0])))
        ex = MissionExecutor([leg], LIM)
        calls.clear()
        ex.start(0.0, lambda t: state, h)
        per_call = [len(calls)]
        for k in (1, 2, 3):
            n0 = len(calls)
            ex.update(0.01 * k, far, ex.plan, h)
            per_call.append(len(calls) - n0)
        assert per_call == [1, 1, 1, 0]  # the start, two corrections, then nothing
        err_new.append(float(np.linalg.norm(np.asarray(ex.plan.loiter.centre_ned_m)[:2] - centre[:2])))
        calls.clear()
        err_old.append(float(np.linalg.norm(np.asarray(_at_once(leg, state, h, LIM).loiter.centre_ned_m)[:2]
                                            - centre[:2])))
    # measured (these 12 legs): centre error median 0.0164 m (at once 0.0186 m), max 0.082 m (at once 0.058 m);
    # bounds: the median within 1 cm of the at-once one's, every leg within 0.1 m (the modes test's ±0.1 m)
    assert np.median(err_new) <= np.median(err_old) + 0.01
    assert max(err_new) <= 0.1
