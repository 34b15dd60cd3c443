"""The robust cost (autopilot/tune/cost.py) against a hand computation, and its rejection of divergence."""
from __future__ import annotations

import math

import pytest

from autopilot.tune.cost import CostWeights, robust_cost


def _q(values, q):
    """The q-quantile with linear interpolation between order statistics, written out (numpy's default method)."""
    v = sorted(values)
    p = q * (len(v) - 1)
    i = int(math.floor(p))
    return v[i] if i + 1 >= len(v) else v[i] + (p - i) * (v[i + 1] - v[i])


def _rows(errs, sats, energies, dur=20.0):
    return [{"key": f"k{i}", "diverged": False, "diverged_at_s": None, "max_pos_err_last_half_m": e,
             "saturated_fraction": s, "energy_Ns": en, "duration_s": dur}
            for i, (e, s, en) in enumerate(zip(errs, sats, energies))]


def test_cost_is_the_quantiles_and_weights_by_hand():
    errs = [0.071, 0.064, 0.113, 0.058, 0.090, 0.066, 0.077]
    sats = [0.010, 0.000, 0.120, 0.020, 0.050, 0.000, 0.030]
    energies = [400.0, 380.0, 610.0, 350.0, 500.0, 390.0, 420.0]
    cap, dur = 308.4, 20.0
    w = CostWeights(quantile=0.9, saturation_m=0.05, energy_m=0.01)
    c = robust_cost(_rows(errs, sats, energies, dur), w, capacity_N=cap)
    e90, s90 = _q(errs, 0.9), _q(sats, 0.9)
    use = sum(en / (dur * cap) for en in energies) / len(energies)
    assert c.rejected is None and c.n == 7 and c.diverged == 0
    assert c.error_q_m == pytest.approx(e90, rel=1e-12)
    assert c.saturation_q == pytest.approx(s90, rel=1e-12)
    assert c.energy_use == pytest.approx(use, rel=1e-12)
    assert c.value == pytest.approx(e90 + 0.05 * s90 + 0.01 * use, rel=1e-12)
    # the 90th percentile is driven by the bad cases: the worst one raised, the cost rises; the best one lowered, it
    # does not move
    worse = list(errs)
    worse[2] = 0.3
    assert robust_cost(_rows(worse, sats, energies, dur), w, cap).value > c.value
    better = list(errs)
    better[3] = 0.01
    assert robust_cost(_rows(better, sats, energies, dur), w, cap).value == pytest.approx(c.value, rel=1e-12)


def test_ideal_actuators_and_no_capacity_leave_those_terms_out():
    rows = _rows([0.05, 0.07], [None, None], [10.0, 12.0])
    c = robust_cost(rows, CostWeights(), capacity_N=None)
    assert c.saturation_q is None and c.energy_use is None
    assert c.value == pytest.approx(_q([0.05, 0.07], 0.9), rel=1e-12)


def test_a_diverged_case_rejects_the_candidate():
    rows = _rows([0.05, 0.07, 0.06], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    rows[1].update(diverged=True, diverged_at_s=12.5, max_pos_err_last_half_m=None)
    c = robust_cost(rows, CostWeights(), capacity_N=100.0)
    assert math.isinf(c.value) and c.diverged == 1
    assert "diverged in 1 of 3" in c.rejected and "k1 at 12.5 s" in c.rejected


@pytest.mark.parametrize("bad", [None, math.nan, math.inf])
def test_a_missing_or_non_finite_error_rejects(bad):
    rows = _rows([0.05, 0.07], [0.0, 0.0], [1.0, 1.0])
    rows[0]["max_pos_err_last_half_m"] = bad
    assert math.isinf(robust_cost(rows).value)


def test_no_rows_rejects():
    assert robust_cost([]).rejected == "no cases"
