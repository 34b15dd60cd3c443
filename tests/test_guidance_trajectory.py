"""The guidance's trajectory pieces and the go-to planner: C², and within the vehicle file's limits (sampled)."""
import math

import numpy as np
import pytest

from auv.config import GuidanceLimits, load_vehicle
from autopilot.guidance.goto import HIT_M, plan_goto, plan_settle
from autopilot.guidance.trajectory import Blend, KnotPath

DT = 0.01


def sample(ref, t0, t1, dt=DT):
    ts = np.arange(t0, t1, dt)
    S = [ref(t) for t in ts]
    return ts, np.array([s[0] for s in S]), np.array([s[1] for s in S]), np.array([s[2] for s in S])


def fd_errors(ref, t0, t1, dt=DT):
    """Central differences of η_d and η̇_d against the returned η̇_d and η̈_d (an independent check of the
    derivatives), and the largest jerk (difference of η̈_d)."""
    _, P, V, A = sample(ref, t0, t1, dt)
    ev = np.abs((P[2:] - P[:-2]) / (2 * dt) - V[1:-1]).max()
    ea = np.abs((V[2:] - V[:-2]) / (2 * dt) - A[1:-1]).max()
    jerk = np.linalg.norm(np.diff(A, axis=0) / dt, axis=1).max()
    return ev, ea, jerk, P, V, A


def test_knot_path_reproduces_a_quintic_polynomial_exactly():
    # oracle: a degree-5 polynomial sampled at the knots (the quintic Hermite interpolant is exact on it)
    rng = np.random.default_rng(3)
    C = rng.normal(size=(6, 3))
    pos = lambda t: sum(C[i] * t ** i for i in range(6))
    vel = lambda t: sum(i * C[i] * t ** (i - 1) for i in range(1, 6))
    acc = lambda t: sum(i * (i - 1) * C[i] * t ** (i - 2) for i in range(2, 6))
    h = 0.2
    tk = 1.0 + h * np.arange(11)
    kp = KnotPath(1.0, h, [pos(t) for t in tk], [vel(t) for t in tk], [acc(t) for t in tk])
    for t in rng.uniform(1.0, 3.0, 50):
        p, v, a = kp(t)
        assert np.allclose(p, pos(t), atol=1e-9) and np.allclose(v, vel(t), atol=1e-8)
        assert np.allclose(a, acc(t), atol=1e-7)


def test_blend_starts_on_a_ends_on_b_and_is_c2():
    a = lambda t: (np.array([t, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    b = lambda t: (np.array([0.0, math.sin(t), 1.0]), np.array([0.0, math.cos(t), 0.0]), np.array([0.0, -math.sin(t), 0.0]))
    bl = Blend(a, b, 2.0, 3.0)
    for t in (1.0, 2.0):
        assert all(np.allclose(x, y) for x, y in zip(bl(t), a(t)))
    for t in (5.0, 6.0):
        assert all(np.allclose(x, y) for x, y in zip(bl(t), b(t)))
    ev, ea, _, _, _, _ = fd_errors(bl, 1.0, 6.0)
    # measured 1.8e-4 and 0.0275. Position: the central difference's truncation dt²/6 · |η⃛|, |η⃛| ≲ 60 |d| / T³
    # ≈ 12 m/s³ for |d| ≤ 5.2 m between a and b over T = 3 s: 2e-4, bound ×2.5. Velocity: the blend is C², its jerk
    # steps by 60 |d| / T³ at both ends, so the difference errs there by up to dt · 60 |d| / T³ / 4 = 0.029; +20 %
    assert ev < 5e-4 and ea < 1.2 * DT * 60.0 * 5.2 / 27.0 / 4.0


LIM = load_vehicle("bluerov").guidance
CASES = {  # (start (η, η̇, η̈), target): ahead, abeam, behind, behind and close, deeper, from rest
    "ahead": (([0, 0, 5], [0.2, 0, 0], [0, 0, 0]), (20, 0, 5)),
    "abeam": (([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), (0, 20, 5)),
    "behind": (([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), (-20, 0, 5)),
    "behind-close": (([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), (-2, 0.5, 5)),
    "deeper": (([0, 0, 5], [0.3, 0, 0], [0, 0.02, 0]), (10, 3, 12)),
    "rest": (([0, 0, 5], [0, 0, 0], [0, 0, 0]), (5, 5, 5)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_goto_is_c2_within_the_limits_and_passes_through_the_target(case):
    state, target = CASES[case]
    plan = plan_goto(0.0, state, 0.0, target, LIM)
    assert plan.t_arrive_s is not None
    ev, ea, jerk, P, V, A = fd_errors(plan, 0.0, plan.t_loiter_s + 5.0)
    # measured (bluerov limits 0.5 m/s, 0.1 m/s², 0.1 m/s³): speed ≤ 0.386, accel ≤ 0.055, jerk ≤ 0.076 over these
    # cases; the bound is the limit itself (the planner's shares leave the margin)
    assert np.linalg.norm(V, axis=1).max() <= LIM.max_speed_mps
    assert np.linalg.norm(A, axis=1).max() <= LIM.max_accel_mps2
    assert jerk <= LIM.max_jerk_mps3
    # measured ≤ 1.0e-6 and ≤ 2.2e-4: the jerk steps at a knot (the path is C², not C³), so the central
    # difference of η̇_d errs there by up to dt · |Δjerk| / 4 ≤ dt · 2 j_max / 4 = 5e-4
    assert ev < 1e-5 and ea < DT * 2.0 * LIM.max_jerk_mps3 / 4.0
    p, v, _ = plan(plan.t_arrive_s)
    # the reference passes through the target: measured ≤ 0.018 m over these cases; bound HIT_M (0.02 m) + 0.02
    assert np.linalg.norm(p - np.array(target)) <= 0.02 + HIT_M
    # it starts where and as the reference was (C² at the re-plan)
    p0, v0, a0 = plan(0.0)
    assert np.allclose(p0, state[0]) and np.allclose(v0, state[1], atol=1e-12) and np.allclose(a0, state[2], atol=1e-9)


def test_a_goto_leaves_tangent_to_the_velocity_and_never_steps_sideways():
    # abeam target: the velocity stays along a heading that turns at most v/turn_radius
    plan = plan_goto(0.0, ([0, 0, 5], [0.3, 0, 0], [0, 0, 0]), 0.0, (0, 20, 5), LIM)
    ts, P, V, A = sample(plan, 0.0, plan.t_arrive_s)
    psi = np.unwrap(np.arctan2(V[:, 1], V[:, 0]))
    rate = np.abs(np.diff(psi) / DT)
    sp = np.linalg.norm(V[:-1, :2], axis=1)
    # the turn is no tighter than the turn radius (rate ≤ v / R, 1 % for the finite difference)
    assert (rate <= 1.01 * sp / LIM.turn_radius_m + 1e-9).all()
    assert abs(psi[0]) < 1e-6  # leaves along its velocity (north)


def test_the_settle_ends_on_the_loiter_at_the_loiter_speed():
    plan = plan_settle(0.0, ([0, 0, 5], [0.4, 0, 0.1], [0, 0.05, 0]), 0.0, LIM)
    ev, ea, jerk, P, V, A = fd_errors(plan, 0.0, plan.t_loiter_s + 10.0)
    assert np.linalg.norm(A, axis=1).max() <= LIM.max_accel_mps2 and jerk <= LIM.max_jerk_mps3
    p, v, a = plan(plan.t_loiter_s + 7.0)
    assert abs(np.linalg.norm(v) - LIM.loiter_speed_mps) < 1e-9  # on the circle: exactly the loiter speed
    assert abs(np.linalg.norm(a) - LIM.loiter_speed_mps ** 2 / LIM.loiter_radius_m) < 1e-9


def test_random_targets_from_random_states_stay_within_the_limits():
    rng = np.random.default_rng(7)
    lim = GuidanceLimits(speed_mps=0.4, max_speed_mps=0.6, max_accel_mps2=0.15, max_jerk_mps3=0.2)
    for _ in range(6):
        sp = rng.uniform(0.0, 0.4)
        psi = rng.uniform(-math.pi, math.pi)
        state = ([0, 0, 5], [sp * math.cos(psi), sp * math.sin(psi), rng.uniform(-0.1, 0.1)], [0, 0, 0])
        target = tuple(rng.uniform(-15, 15, 3) + np.array([0, 0, 5]))
        plan = plan_goto(0.0, state, psi, target, lim)
        assert plan.t_arrive_s is not None
        _, _, jerk, P, V, A = fd_errors(plan, 0.0, plan.t_loiter_s + 3.0, dt=0.02)
        assert np.linalg.norm(V, axis=1).max() <= lim.max_speed_mps
        assert np.linalg.norm(A, axis=1).max() <= lim.max_accel_mps2
        assert jerk <= lim.max_jerk_mps3
