"""Where the hidden layer's adaptation matters (README, "Campaigns, tuning and the baselines";
auv/config/scenarios/paper-helix-lowgain.toml): the paper's helix with λ2 at a tenth and Table 2 at twice its size.

The MLNN and SLNN-L laws differ only in V̂ (adapted, or fixed at its random start); SLNN-S also has a ten times
smaller Γ_W. Measured, 600 s, ideal actuators, max true position error over the last half, seeds 0, 1, 3:
mlnn 0.293 / 0.305 / 0.305 m; slnn-l diverged / 10.8 m / diverged; at Table 2 × 1, mlnn 0.087 / 0.088 / 0.084 m
against slnn-l 0.149 / 0.146 / 0.122 m (ratios 0.58-0.69). With the shipped λ2 the three agree within 3 % (Table 3).
"""
import dataclasses
import math

import pytest

from auv.config import load_scenario
from autopilot.sim.offline import simulate

SEEDS = (0, 1, 3)


def _err(sc, controller: str) -> float:
    s = simulate(sc, controller, record=False).summary()
    return math.inf if s["diverged_at_s"] is not None else s["max_pos_err_last_half_m"]


@pytest.mark.parametrize("seed", SEEDS)
def test_with_the_low_gain_the_hidden_layer_keeps_the_path_the_single_layer_loses(seed):
    sc = dataclasses.replace(load_scenario("paper-helix-lowgain"), seed=seed)
    assert _err(sc, "mlnn") < 0.5  # measured ≤ 0.305 m
    assert _err(sc, "slnn-l") > 5.0  # measured 10.8 m or diverged


@pytest.mark.parametrize("seed", SEEDS)
def test_at_the_papers_disturbance_the_hidden_layer_cuts_the_error_by_a_third(seed):
    sc = dataclasses.replace(load_scenario("paper-helix-lowgain"), seed=seed, disturbance_scale=1.0)
    ml, sl = _err(sc, "mlnn"), _err(sc, "slnn-l")
    assert ml < 0.8 * sl, (ml, sl)  # measured ratios 0.58-0.69
