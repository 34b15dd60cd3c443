"""The softer lag inverse (``[controller] lag_inverse`` κ) and the schedule's late-sample allowance
(``late_sample_s``): the reference against hand-derived values and a direct simulation (docs/design.md §8.7).

Oracles independent of the code under test:
* a first-order thruster ``f⁺ = f + α (u − f)`` driven by the soft inverse reaches a constant ``f_d`` as
  ``1 − (1 − κ)^n`` (hand-derived from ``f̂⁺ = f̂ + κ (f_d − f̂)``), and κ = α sends ``u = f_d``;
* the rate loop ``I ω̇ = f`` behind the 50 ms lag and the soft inverse, simulated period by period with 1000
  Euler sub-steps, grows or decays as the stability model's spectral radius says.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.core.actuator import LagCompensator
from autopilot.core.estimator import FilterConfig
from autopilot.core.schedule import ScheduleRequest, schedule
from autopilot.core.stability import LoopGains, LoopTiming, gain_margin, loop_radius
from tests.test_stability import _simulate_rate_loop as simulate_rate_loop

NONE = FilterConfig("none")
PAPER = LoopGains(M=(54.5476, 54.595, 54.78), I=(13.581, 20.397, 13.5904), lambda1=32.0, lambda2=3.0e4,
                  lambda3=2000.0, rho1=0.048, nu_k=100.0, speed_mps=0.3148)  # as tests/test_stability.py
DT, LAG, I_Z = 0.01, 0.05, 13.5904
ALPHA = 1.0 - math.exp(-DT / LAG)


def test_softer_inverse_closes_the_fraction_kappa_of_the_gap_each_period():
    kappa = 0.3
    comp = LagCompensator(np.array([LAG]), DT, np.array([-1e4]), np.array([1e4]), kappa=kappa)
    f_true = 0.0
    for n in range(1, 30):
        u, limited = comp.step(np.array([100.0]))
        if n == 1:
            assert u[0] == pytest.approx(100.0 * kappa / ALPHA)  # a step goes on the wire × κ/α (1.66), not 1/α
        f_true = f_true + ALPHA * (u[0] - f_true)
        assert f_true == pytest.approx(100.0 * (1.0 - (1.0 - kappa) ** n), rel=1e-12)
        assert comp.f_hat[0] == pytest.approx(f_true, rel=1e-12) and not limited[0]
    none = LagCompensator(np.array([LAG]), DT, np.array([-1e4]), np.array([1e4]), kappa=ALPHA)
    for f_d in (10.0, -30.0, 55.0):
        assert none.step(np.array([f_d]))[0][0] == pytest.approx(f_d, rel=1e-12)
    deadbeat = LagCompensator(np.array([LAG]), DT, np.array([-1e4]), np.array([1e4]))
    u, _ = deadbeat.step(np.array([100.0]))
    assert u[0] == 0.0 + (100.0 - 0.0) / ALPHA  # κ = 1: the deadbeat expression, the same float
    with pytest.raises(ValueError):
        LagCompensator(np.array([LAG]), DT, np.array([-1.0]), np.array([1.0]), kappa=0.0)


def _simulate_rate_loop(lam3, delay_periods, predictor_periods, kappa):
    """The direct simulation of tests/test_stability.py on the paper vehicle's yaw, with the soft inverse."""
    return simulate_rate_loop(lam3, I_Z, DT, delay_periods, LAG, predictor_periods, True, kappa=kappa)


@pytest.mark.parametrize("lam3, n, pred, kappa", [(2000.0, 0, 0, 0.3), (3000.0, 0, 0, 0.3), (1200.0, 1, 1, 0.3),
                                                  (2000.0, 1, 0, 0.5), (400.0, 5, 0, 0.3)])
def test_the_soft_inverse_radius_says_what_a_direct_simulation_does(lam3, n, pred, kappa):
    r = loop_radius("rate r", replace(PAPER, lambda3=lam3), LoopTiming(DT, n * DT, LAG, pred * DT, lag_inverse=kappa),
                    NONE)
    w = _simulate_rate_loop(lam3, n, pred, kappa)
    assert (w > 1e-3) == (r > 1.0)
    if abs(r - 1.0) > 0.02:  # 200 periods: growth r^200 within the transient (a factor of 30 either way)
        assert math.log10(w / 1e-3) == pytest.approx(200 * math.log10(r), abs=1.5)


def test_a_lag_inverse_of_alpha_is_no_inverse():
    """κ = α: the loop is the uncompensated lag's, plus the model's own decoupled mode 1 − α (no predictor)."""
    for lam3 in (500.0, 1500.0, 2500.0):
        g = replace(PAPER, lambda3=lam3)
        none = loop_radius("rate r", g, LoopTiming(DT, 0.002, LAG, lag_compensation=False), NONE)
        soft = loop_radius("rate r", g, LoopTiming(DT, 0.002, LAG, lag_inverse=ALPHA), NONE)
        assert soft == pytest.approx(max(none, 1.0 - ALPHA), rel=1e-9)


def test_the_late_sample_allowance_holds_the_margin_one_period_further():
    """ScheduleRequest.late_s: the factors keep a gain margin of 2 at d + spread + late too, where the plain
    schedule's do not (paper gains, 2.5 ± 1 ms, the predictor at 2.5 ms), and are not higher."""
    t = LoopTiming(DT, 0.0025, lag_s=LAG, predictor_s=0.0025)
    plain = schedule(ScheduleRequest(PAPER, t, NONE, spread_s=0.001))
    late = schedule(ScheduleRequest(PAPER, t, NONE, spread_s=0.001, late_s=0.01))
    assert late.met and late.k3 < plain.k3 and late.k2 <= plain.k2
    beyond = LoopTiming(DT, 0.0135, lag_s=LAG, predictor_s=0.0025)
    for res, holds in ((late, True), (plain, False)):
        g = res.gains(PAPER)
        worst = min(gain_margin(loop, g, beyond, NONE) for loop in ("rate r", "sway"))
        assert (worst >= 2.0 / 10 ** (1 / 256)) == holds, (res.k3, res.k2, worst)
    assert ScheduleRequest(PAPER, t, NONE, spread_s=0.001).delays() == (0.0015, 0.0025, 0.0035)  # late 0: as before
