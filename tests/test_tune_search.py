"""The search (autopilot/tune/search.py) with an evaluator injected: the start first, never worse than it, inside
the margin by the stability analysis' own gain margin, pruned candidates not flown, diverging ones rejected, the
same seed giving the same result (without optuna: tests/test_tune_cli.py).

The evaluator here is a stand-in for a campaign (a closed-form function of the gains with a "diverging" region),
so these tests are about the search's bookkeeping; tests/test_tune_cli.py flies real campaigns.
"""
from __future__ import annotations

import math

import pytest

from auv.config import load_scenario, load_vehicle
from autopilot.core.schedule import MIN_GAIN_MARGIN
from autopilot.core.stability import gain_margin
from autopilot.tune.context import loop_context
from autopilot.tune.design import first_design
from autopilot.tune.search import search

pytest.importorskip("optuna")


@pytest.fixture(scope="module")
def bluerov():
    sc = load_scenario("bluerov-helix")
    ctx = loop_context(sc, load_vehicle("bluerov"))
    return ctx, first_design(ctx, sc.noise).gains


class FakeCampaign:
    """Rows as a campaign would give them: the error grows away from (λ1 70, λ3 12, ρ1 0.15) and is the floor-ish
    M_x ρ1/λ1 near it; λ1 above 75 "diverges" in the second of three cases."""

    def __init__(self):
        self.calls = []

    def __call__(self, g, number):
        self.calls.append((number, g))
        base = 16.5 * g.rho1 / g.lambda1 + 0.01 * abs(math.log(g.lambda3 / 12.0)) + 0.005 * abs(math.log(g.lambda2 / 1500))
        rows = []
        for i in range(3):
            div = g.lambda1 > 75.0 and i == 1
            rows.append({"key": f"{number}-{i}", "diverged": div, "diverged_at_s": 3.0 if div else None,
                         "max_pos_err_last_half_m": None if div else base * (1.0 + 0.1 * i),
                         "saturated_fraction": 0.01 * i, "energy_Ns": 100.0 + i, "duration_s": 10.0})
        return rows


def _margins_ok(ctx, g):
    lg = ctx.loop_gains(g)
    for loop in lg.closed_loops():
        for d in ctx.delays():
            t = ctx.timing.__class__(**{**ctx.timing.__dict__, "delay_s": d})
            if gain_margin(loop, lg, t, ctx.filter, ctx.command_filter, max_factor=10.0, iters=10) < MIN_GAIN_MARGIN:
                return False
    return True


def test_start_first_never_worse_and_inside_the_margin(bluerov):
    ctx, start = bluerov
    ev = FakeCampaign()
    res = search(ev, ctx, start, budget=10, seed=3, capacity_N=300.0)
    assert ev.calls[0] == (0, start) and res.start.gains == start and res.trials[0].number == 0
    assert len(ev.calls) == 10 == res.evaluated  # the budget counts the campaigns flown
    complete = [t for t in res.trials if t.state == "complete"]
    assert res.best is not None and res.best.value == min(t.value for t in complete)
    assert res.best.value <= res.start.value
    assert res.best.value < res.start.value  # this stand-in has better gains within the box (not guaranteed in general)
    for t in res.trials:
        if t.state != "pruned":
            assert _margins_ok(ctx, t.gains), t  # the analysis' own gain margin, by bisection on each loop's gain


def test_diverging_candidates_are_rejected_never_best(bluerov):
    ctx, start = bluerov
    ev = FakeCampaign()
    res = search(ev, ctx, start, budget=14, seed=5, capacity_N=300.0)
    rejected = [t for t in res.trials if t.state == "rejected"]
    assert rejected, "the box reaches λ1 > 75: some candidates must have diverged"
    for t in rejected:
        assert t.gains.lambda1 > 75.0 and math.isinf(t.value) and "diverged in 1 of 3" in t.reason
    assert res.best.gains.lambda1 <= 75.0


def test_pruned_candidates_are_not_flown_and_fail_the_margin(bluerov):
    # A box of 30 about the design takes λ2 (sway margin 37) and λ3 past what the loops allow: the gate prunes those
    # without a campaign, and the analysis' own gain margin agrees they are short of 2.
    ctx, start = bluerov
    ev = FakeCampaign()
    res = search(ev, ctx, start, budget=8, seed=1, box=30.0, capacity_N=300.0)
    pruned = [t for t in res.trials if t.state == "pruned"]
    assert pruned
    flown = {n for n, _ in ev.calls}
    for t in pruned:
        assert t.number not in flown and t.cost is None
        assert any(loop in t.reason for loop in ("rate", "surge", "heave", "sway"))
        assert not _margins_ok(ctx, t.gains)
    assert len(ev.calls) == 8


def test_same_seed_same_result(bluerov):
    ctx, start = bluerov

    def run(seed):
        res = search(FakeCampaign(), ctx, start, budget=8, seed=seed, box=30.0, capacity_N=300.0)
        return [(t.number, t.state, t.gains.as_dict(), None if t.cost is None else t.cost.value) for t in res.trials]

    a, b, c = run(11), run(11), run(12)
    assert a == b
    assert a != c


def test_at_box_edge_names_the_gains_on_an_end(bluerov):
    ctx, start = bluerov
    res = search(FakeCampaign(), ctx, start, budget=1, seed=0, capacity_N=300.0)
    assert res.at_box_edge() == []  # the start is the box's centre
    lo1, hi1 = res.box["lambda1"]
    res.best.gains = start.replace(lambda1=hi1, rho1=res.box["rho1"][0] * 1.01)
    assert res.at_box_edge() == ["lambda1 high", "rho1 low"]
