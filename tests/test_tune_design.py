"""The first design (autopilot/tune/design.py) against the stability analysis (autopilot/core/stability.py).

The design rule uses closed forms (the sampled rate loop's polynomial, bandwidth ratios, a noise budget); the
oracle is the project's analysis of the loops as the pipeline runs them (filters, predictor, lag compensation,
attitude feedback, damping, the sway loop through the yaw rate), which the rule does not call. The stated margin:
every closed loop keeps a gain margin of at least 2 (``MIN_GAIN_MARGIN``) at the design's delay, with the rule's
own gains (no back-off). Measured: 5.08-5.20 in the rate loop of the smallest inertia on every vehicle below (the
rule aims at 5; 7.74-7.79 in the paper vehicle's pitch, whose inertia is 1.5 times larger), 14-94 in the
translation and sway loops.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from autopilot.core.estimator import FilterConfig, StateFilter
from autopilot.core.schedule import MIN_GAIN_MARGIN
from autopilot.core.stability import LoopGains, LoopTiming, analyse, loop_radius
from autopilot.tune.context import loop_context
from autopilot.tune.design import critical_gain, first_design, inside_margin, velocity_noise_std
from autopilot.tune.margins import check_margins

CASES = [  # scenario, vehicle, delay (s)
    ("bluerov-helix", "bluerov", 0.0),
    ("bluerov-helix", "bluerov", 0.05),  # the predictor at the delay: the same loops as none
    ("paper-helix", "paper", 0.0),
    ("paper-helix-noise", "paper", 0.02),
    ("bluerov2-helix", "bluerov2", 0.0),  # pitch passive: its rate loop not closed
]


@pytest.mark.parametrize("n", [0, 1, 2])
@pytest.mark.parametrize("lag_s", [0.1, 0.0])
def test_critical_gain_brackets_the_analysis_rate_loop(n, lag_s):
    # The closed form (z^{n+2} − z^{n+1} + g(z+1)/2 behind the compensated lag, z^{n+1} − z^n + g without one)
    # against the analysis' rate loop, unfiltered, undamped, no attitude feedback, n whole periods of delay and no
    # predictor: stable 2 % below g*, unstable 2 % above (the trapezoid form is stated within 2 % in stability.py;
    # measured radii 0.96-0.995 below, 1.0015-1.04 above).
    I, dt = 0.28, 0.01
    g_star = critical_gain(n, lagged=lag_s > 0.0)
    base = LoopGains(M=(16.5, 23.7, 25.6), I=(I, I, I), lambda1=50.0, lambda2=1300.0, lambda3=1.0, rho1=0.2,
                     nu_k=100.0, speed_mps=0.2)
    t = LoopTiming(dt=dt, delay_s=n * dt, lag_s=lag_s)
    lam = g_star * I / dt
    assert loop_radius("rate r", dataclasses.replace(base, lambda3=0.98 * lam), t) < 1.0
    assert loop_radius("rate r", dataclasses.replace(base, lambda3=1.02 * lam), t) > 1.0


def test_critical_gain_known_values():
    # n = 0: z² − z + g(z+1)/2 reaches |z| = 1 at g = 2 (roots ±i); n = 1: 0.83 (stability.py's docstring).
    assert critical_gain(0) == pytest.approx(2.0, abs=1e-9)
    assert critical_gain(1) == pytest.approx(0.83, abs=0.005)
    assert critical_gain(0, lagged=False) == pytest.approx(2.0, abs=1e-9)  # z − 1 + g: |1 − g| < 1


@pytest.mark.parametrize("scenario,vehicle,delay", CASES)
def test_first_design_keeps_the_margin_in_every_loop(scenario, vehicle, delay):
    sc, veh = load_scenario(scenario), load_vehicle(vehicle)
    ctx = loop_context(sc, veh, delay_s=delay)
    d = first_design(ctx, sc.noise)
    assert d.backed_off is None, d.notes  # the rule's gains, not the schedule's correction
    reports = analyse(ctx.loop_gains(d.gains), ctx.timing, ctx.filter, ctx.command_filter)
    closed = set(ctx.base.closed_loops())
    assert {r.loop for r in reports} == closed
    for r in reports:
        assert r.radius < 1.0, r
        assert r.gain_margin >= MIN_GAIN_MARGIN, r
    # the rate loops are where the rule aims (a design margin of 5): the loop of the smallest inertia within 5 %
    # of it (the closed form leaves out the filters, the attitude feedback and the damping), none far inside
    rate = [r.gain_margin for r in reports if r.loop.startswith("rate")]
    assert max(rate) < 5.0 * 1.6 and 5.0 * 0.95 < min(rate) < 5.0 * 1.05
    # bandwidths separated as the rule says: the rate loop 5× the velocity loop it serves, at least
    w3 = d.gains.lambda3 / min(ctx.base.I[i] for i, lp in enumerate(("rate p", "rate q", "rate r")) if lp in closed)
    w2 = d.gains.lambda2 / ctx.base.M[1] ** 2
    assert w3 / w2 >= 5.0 * 0.99
    assert d.margin_ok
    assert check_margins(ctx, d.gains).ok


@pytest.mark.parametrize("kind", ["kalman", "td", "none"])
def test_velocity_noise_std_matches_the_filter(kind):
    # The steady-state noise of the velocity estimate, computed (Riccati + Lyapunov), against the project's own
    # StateFilter fed seeded white noise at rest (bluerov-helix's noise and filter settings). Measured over 18000
    # steps: within 5 % (Kalman 0.90/0.93/0.90 mm/s against 0.888 mm/s); the bound 12 % covers the sample's
    # correlation over the shorter run here.
    sc, dt = load_scenario("bluerov-helix"), 0.01
    cfg = FilterConfig(**{**sc.filter, "velocity_between_fixes": "hold", "kind": kind})
    f = StateFilter(cfg, dt)
    rng = np.random.default_rng(7)
    n, skip = 7000, 1000
    out = np.empty((n - skip, 3))
    for k in range(n):
        e = f.step(rng.normal(0.0, sc.noise.position_m, 3), np.eye(3), rng.normal(0.0, sc.noise.velocity_mps, 3),
                   np.zeros(3))
        if k >= skip:
            out[k - skip] = e.v1
    measured = float(np.sqrt(np.mean(out ** 2)))
    assert measured == pytest.approx(velocity_noise_std(cfg, sc.noise, dt), rel=0.12)


def test_start_short_of_the_margin_is_brought_inside():
    # The paper vehicle's shipped gains (λ3 = 2000) keep a rate-loop gain margin of only 1.41 (design.md §8.1):
    # brought inside by the schedule's factors, every loop then keeps 2 (the analysis' own gain_margin).
    sc, veh = load_scenario("paper-helix"), load_vehicle("paper")
    ctx = loop_context(sc, veh)
    assert not check_margins(ctx, ctx.configured).ok
    g, backed, why, ok = inside_margin(ctx, ctx.configured)
    assert backed is not None and backed[1] < 1.0 and "rate" in why and ok
    for r in analyse(ctx.loop_gains(g), ctx.timing, ctx.filter, ctx.command_filter):
        assert r.gain_margin >= MIN_GAIN_MARGIN, r
