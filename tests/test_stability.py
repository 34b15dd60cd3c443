"""The loop stability analysis (autopilot/core/stability.py) and the gain schedule (autopilot/core/schedule.py).

Oracles independent of the code under test:
* the sampled integrator with n periods of delay and no lag, ``z^n (z − 1) + g = 0`` (``g = λ3 dt / I``):
  stable for g < 2 (n = 0), 1 (n = 1), 0.618 (n = 2, the golden ratio's inverse), roots by numpy;
* the same loop behind the deadbeat-compensated 50 ms lag, whose thrust ramps over a period:
  ``z^{n+2} − z^{n+1} + g (z + 1)/2`` (the trapezoid; the exact ramp differs by about 1 %);
* a direct time-domain simulation of the loop (a Python loop with 1000 Euler sub-steps a period), growing
  or decaying as the spectral radius says;
* the continuous design: the surge loop's poles −λ1/M and −λ2/M² at a short period.
"""
import math

import numpy as np
import pytest

from autopilot.core.actuator import lag_mean_factor
from autopilot.core.schedule import ScheduleRequest, schedule
from autopilot.core.estimator import FilterConfig
from autopilot.core.stability import (
    LoopGains,
    LoopTiming,
    _build,
    analyse,
    delay_margin,
    gain_margin,
    loop_radius,
)

PAPER = LoopGains(M=(54.5476, 54.595, 54.78), I=(13.581, 20.397, 13.5904), lambda1=32.0, lambda2=3.0e4,
                  lambda3=2000.0, rho1=0.048, nu_k=100.0, speed_mps=0.3148)
NONE = FilterConfig("none")


def _unit(lam3: float) -> LoopGains:
    return LoopGains(M=(1.0, 1.0, 1.0), I=(1.0, 1.0, 1.0), lambda1=1.0, lambda2=1.0, lambda3=lam3, rho1=0.05,
                     nu_k=100.0, speed_mps=0.3)


def _boundary(stable, lo=1e-3, hi=10.0, iters=40) -> float:
    for _ in range(iters):
        m = math.sqrt(lo * hi)
        lo, hi = (m, hi) if stable(m) else (lo, m)
    return lo


@pytest.mark.parametrize("n, g_max", [(0, 2.0), (1, 1.0), (2, (math.sqrt(5) - 1) / 2)])
def test_rate_loop_without_lag_matches_the_sampled_integrator(n, g_max):
    dt = 0.01
    g = _boundary(lambda gv: loop_radius("rate r", _unit(gv / dt), LoopTiming(dt, n * dt), NONE) < 1.0)
    assert g == pytest.approx(g_max, rel=1e-6)
    for gv in (0.3, 0.9 * g_max):  # and the radius is the largest root of the polynomial
        c = np.zeros(n + 2)  # z^n (z − 1) + g
        c[0], c[1] = 1.0, -1.0
        c[-1] += gv
        assert loop_radius("rate r", _unit(gv / dt), LoopTiming(dt, n * dt), NONE) == pytest.approx(
            max(abs(np.roots(c))), rel=1e-9)


@pytest.mark.parametrize("n, g_closed", [(1, 0.828), (2, 0.536), (5, 0.263), (10, 0.143)])
def test_rate_loop_behind_the_compensated_lag_matches_the_trapezoid_within_2_percent(n, g_closed):
    dt = 0.01
    g = _boundary(lambda gv: loop_radius("rate r", _unit(gv / dt), LoopTiming(dt, n * dt, lag_s=0.05), NONE) < 1)
    assert g == pytest.approx(g_closed, rel=0.02)  # measured 0.837, 0.539, 0.264, 0.143


def _simulate_rate_loop(lam3, I, dt, delay_periods, lag_s, predictor_periods, impulse, periods=200, kappa=1.0):
    """A direct simulation, independent of the one-period map: |ω| after ``periods`` from ω = 1e-3. The law
    ``f_d = −λ3 ω̂`` on the state predicted over the commands in flight (each its mean thrust behind the lag if
    ``impulse``), the lag inverse closing the fraction ``kappa`` of the gap a period (1: deadbeat), the commands
    ``delay_periods`` late. Also the oracle of tests/test_realtime_paper_lag.py."""
    alpha = 1.0 - math.exp(-dt / lag_s)
    sub = 1000
    h = dt / sub
    w, f, fhat = 1e-3, 0.0, 0.0
    in_flight = [0.0] * delay_periods
    queue = [(0.0, 0.0)] * predictor_periods  # (f0, f_d) of the commands the predictor integrates
    m = lag_mean_factor(lag_s, dt, dt)
    for _ in range(periods):
        w_pred = w + sum((f0 + (fd - f0) * m if impulse else fd) for f0, fd in queue) * dt / I
        fd = -lam3 * w_pred
        if kappa != 1.0:  # the soft inverse: the wrench it aims for this period
            fd = fhat + kappa * (fd - fhat)
        u = fhat + (fd - fhat) / alpha
        queue = (queue + [(fhat, fd)])[1:] if predictor_periods else []
        fhat = fd
        in_flight.append(u)
        applied = in_flight.pop(0)
        for _ in range(sub):
            f += h * (applied - f) / lag_s
            w += h * f / I
    return abs(w)


@pytest.mark.parametrize("lam3, n, pred, impulse", [(2000.0, 1, 1, False), (2000.0, 1, 1, True),
                                                    (2000.0, 0, 0, False), (600.0, 5, 0, False)])
def test_the_radius_says_what_a_direct_simulation_does(lam3, n, pred, impulse):
    dt, I, lag = 0.01, 13.5904, 0.05
    r = loop_radius("rate r", replace_lam3(lam3), LoopTiming(dt, n * dt, lag, pred * dt, predict_impulse=impulse),
                    NONE)
    w = _simulate_rate_loop(lam3, I, dt, n, lag, pred, impulse)
    # 200 periods: growth r^200 (within the transient, a factor of 10 either way)
    assert (w > 1e-3) == (r > 1.0)
    if abs(r - 1.0) > 0.02:
        assert math.log10(w / 1e-3) == pytest.approx(200 * math.log10(r), abs=1.5)


def replace_lam3(lam3):
    from dataclasses import replace
    return replace(PAPER, lambda3=lam3)


def test_the_paper_gains_lose_the_rate_loop_at_the_realtime_delay_without_prediction():
    """Measured on this machine: 2.4 ms from frame to command through the HIL plant; the plant diverged."""
    t = LoopTiming(0.01, 0.0, lag_s=0.05)
    assert loop_radius("rate r", PAPER, t, NONE) < 1.0  # lockstep: stable (radius 0.843)
    assert gain_margin("rate r", PAPER, t, NONE) == pytest.approx(1.41, abs=0.01)
    assert delay_margin("rate r", PAPER, t, NONE) == pytest.approx(0.0023, abs=2e-4)
    assert loop_radius("rate r", PAPER, LoopTiming(0.01, 0.0025, lag_s=0.05), NONE) > 1.0


def test_the_impulse_predictor_makes_any_known_delay_like_none():
    r0 = loop_radius("rate r", PAPER, LoopTiming(0.01, 0.0, lag_s=0.05), NONE)
    for d in (0.0025, 0.005, 0.01, 0.0137, 0.05):
        t = LoopTiming(0.01, d, lag_s=0.05, predictor_s=d)
        assert loop_radius("rate r", PAPER, t, NONE) == pytest.approx(r0, rel=1e-6)
        assert loop_radius("sway", PAPER, t, NONE) < 1.0
    # holding each command's end value (the form before) loses the loop at 10 ms
    assert loop_radius("rate r", PAPER, LoopTiming(0.01, 0.01, 0.05, 0.01, predict_impulse=False), NONE) > 1.3


def test_lag_mean_factor_is_the_mean_of_the_exponential():
    tau, dt = 0.05, 0.01
    for h in (dt, 0.004):
        s = np.linspace(dt - h, dt, 200001)
        u = 0.0 + (1.0 - 0.0) / (1.0 - math.exp(-dt / tau))  # f0 = 0 → f_d = 1
        f = u + (0.0 - u) * np.exp(-s / tau)
        assert lag_mean_factor(tau, dt, h) == pytest.approx(np.trapezoid(f, s) / h, rel=1e-8)
    assert lag_mean_factor(0.0, dt, dt) == 1.0


def test_the_surge_loop_has_the_designed_poles():
    dt = 1e-4
    L = _build("surge", PAPER, LoopTiming(dt), NONE, True)
    z = np.linalg.eigvals(L.one_period())
    s = np.sort(np.log(z[np.abs(z) > 1e-12].astype(complex)).real / dt)  # the FIFO's zero is not a pole
    M = PAPER.M[0]
    assert s[-1] == pytest.approx(-PAPER.lambda1 / M, rel=0.02)  # −0.587 rad/s
    assert s[-2] == pytest.approx(-PAPER.lambda2 / M**2, rel=0.02)  # −10.08 rad/s


def test_a_kalman_filter_on_the_rates_costs_margin_a_passthrough_does_not():
    t = LoopTiming(0.01, 0.005, lag_s=0.1)
    g = LoopGains(M=(16.5, 23.7, 25.57), I=(0.28, 0.28, 0.28), lambda1=50.0, lambda2=1300.0, lambda3=10.0,
                  rho1=0.2, nu_k=100.0, speed_mps=0.2)
    stiff = FilterConfig("kalman", r_v2=0.002, q_v2=1e8)  # bluerov-helix: passes the rates
    soft = FilterConfig("kalman", r_v2=0.002, q_v2=1.0)
    td = FilterConfig("td", k_v2=10.0)
    base = gain_margin("rate r", g, t, NONE)
    assert gain_margin("rate r", g, t, stiff) == pytest.approx(base, rel=0.02)
    assert gain_margin("rate r", g, t, soft) < 0.8 * base
    assert gain_margin("rate r", g, t, td) < 0.8 * base


def test_analyse_reports_every_loop():
    reps = analyse(PAPER, LoopTiming(0.01, 0.0, lag_s=0.05), NONE)
    assert [r.loop for r in reps] == ["rate p", "rate q", "rate r", "surge", "heave", "sway"]
    assert all(r.stable for r in reps)
    assert all(r.gain_margin > 1.0 and r.delay_margin_s > 0.0 for r in reps)


# ----------------------------------------------------------------- schedule


def test_the_schedule_keeps_a_gain_margin_of_2_and_lowers_the_gains_as_the_delay_grows():
    flt = NONE
    ks = []
    for d in (0.0, 0.02, 0.05, 0.1):
        res = schedule(ScheduleRequest(PAPER, LoopTiming(0.01, d, lag_s=0.05), flt, spread_s=0.001))
        assert res.met, res.reason
        # the schedule checks stability at exactly 2x; the reported margin is a geometric bisection over
        # [1, 10] in 8 steps, the lower end of a bracket 10^(1/256) wide (measured: 1.9989 where 2x holds)
        assert all(m >= 2.0 / 10 ** (1 / 256) for m in res.worst_gain_margin.values())
        ks.append((res.k3, res.k2))
    assert all(a[0] >= b[0] and a[1] >= b[1] for a, b in zip(ks, ks[1:]))  # never raised with more delay
    assert ks[-1][0] < 0.3  # 0.23 at 100 ms
    # the paper's λ3 has a gain margin of 1.41 even at d = 0: 1.41 / 2 of it keeps 2
    exact = schedule(ScheduleRequest(PAPER, LoopTiming(0.01, 0.0, lag_s=0.05), flt))
    assert exact.k3 == pytest.approx(1.41 / 2.0, abs=0.01)
    # and back: the same request gives the same factors (the schedule has no memory)
    again = schedule(ScheduleRequest(PAPER, LoopTiming(0.01, 0.0, lag_s=0.05), flt, spread_s=0.001))
    assert (again.k3, again.k2) == ks[0]


def test_the_schedule_leaves_gains_alone_that_already_have_the_margin():
    g = LoopGains(M=(16.5, 23.7, 25.57), I=(0.28, 0.28, 0.28), lambda1=50.0, lambda2=1300.0, lambda3=10.0,
                  rho1=0.2, nu_k=100.0, speed_mps=0.2)
    flt = FilterConfig("kalman", r_eta1=0.02, r_v1=0.005, r_v2=0.002, q_v1=1e-3, q_v2=1e8)
    res = schedule(ScheduleRequest(g, LoopTiming(0.01, 0.02, lag_s=0.1, predictor_s=0.02), flt, spread_s=0.002))
    assert res.met and res.k3 == 1.0 and res.k2 == 1.0
