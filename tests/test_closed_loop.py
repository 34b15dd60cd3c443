"""Closed-loop runs of the paper scenario (ideal actuators): each asserts a physical bound."""
import dataclasses
import math

import numpy as np
import pytest

from auv.config import load_scenario
from autopilot.core.controllers import make_controller
from autopilot.core.types import RefSample, StateEstimate
from auv.frames import F_ZUP, rot_from_quat, rot_zyx
from autopilot.pipeline import model_of
from autopilot.metrics import rmse, ultimate_bound
from autopilot.sim.offline import simulate
from auv.config import load_vehicle
from hil_plant.physics.disturbances import Table2Disturbance, table2_paper_frame
from hil_plant.physics.dynamics import PlantParams, make_state, rk4_step


PAPER = load_scenario("paper-helix").with_paper_law()
"""paper-helix with the paper's gains as they are (no gain schedule): the paper's numerical study."""

HELIX_S = 110.0
"""Length of the paper-helix runs shared by the tests below (s).

The shortest run on which the README's Table 3 ordering holds: with the shipped gains MLNN is below SLNN-L and
SLNN-S on all six numbers at 110, 120, 200, 300 and 600 s, but not at 60 s (RMSE e1 0.0025 % above SLNN-L, UB e1
1.0 % above SLNN-S) nor at 80, 90 or 100 s. Measured with::

    for d in 60 80 90 100 110 120 200 300 600; do for c in mlnn slnn-l slnn-s; do
        python tools/sim.py --scenario paper-helix --controller $c --duration $d --json; done; done

Three 110 s runs take 6.2 s of CPU (the 60 s + 2 × 20 s runs they replace took 1.9 s).
"""


@pytest.fixture(scope="module")
def helix():
    """controller → the paper-helix run over HELIX_S (ideal actuators), shared by the tests of this module."""
    return {c: simulate(PAPER, c, duration_s=HELIX_S, record=False) for c in ("mlnn", "slnn-l", "slnn-s")}


def _six(summary: dict) -> list[float]:
    return summary["ub"] + summary["rmse"]


def test_a_run_is_the_start_of_a_longer_run(helix):
    """Nothing in the loop depends on the duration: a 5 s run is the first 500 periods of the shared run.

    This is what lets the 60 s test below read its numbers off the first half of the shared run.
    """
    short = simulate(PAPER, "mlnn", duration_s=5.0, record=False).arrays
    long = helix["mlnn"].arrays
    for key in ("e_norms", "pos_err", "wrench"):
        np.testing.assert_array_equal(short[key], long[key][:500])


def test_paper_helix_60s_bounded(helix):
    """The first 60 s of the run. Bounds: the measured value + 10 % (deterministic run; measured in comments)."""
    a = helix["mlnn"].arrays
    assert helix["mlnn"].diverged_at_s is None and helix["mlnn"].weights_within_bounds
    en, pe, T = a["e_norms"][:6000], a["pos_err"][:6000], np.abs(a["wrench"][:6000, :2])
    ub, rms = ultimate_bound(en), rmse(en)
    # e1 settles on the designed floor M ρ1 / λ1 = 54.55·0.048/32 ≈ 0.0818 m (docs/design.md §4): 0.08165 measured.
    assert abs(ub[0] - 0.0818) < 0.0818 * 0.01
    assert ub[1] < 0.000484 * 1.1 and ub[2] < 0.002936 * 1.1
    assert rms[0] < 0.07938 * 1.1 and rms[1] < 0.001902 * 1.1 and rms[2] < 0.003008 * 1.1
    assert ultimate_bound(pe) < 0.08165 * 1.1
    # The heave thrust carries the net weight (54.54·9.81 − 53.4 = 481.6 N): 481.8 N at most, measured.
    assert 481.6 <= T[:, 1].max() < 481.6 * 1.01


def test_mlnn_below_both_baselines_on_all_six_numbers(helix):
    """What the paper claims and the README's Table 3 shows: UB and RMSE of ‖e1‖, ‖e2‖, ‖e3‖ of the proposed
    controller are below SLNN-L's and SLNN-S's, in the same scenario over the same time.

    Measured at 110 s (UB e1, e2, e3; RMSE e1, e2, e3), MLNN's margin below SLNN-L: 0.0023 %, 5.2 %, 0.60 %,
    0.089 %, 3.6 %, 0.092 %; below SLNN-S: 1.8 %, 42 %, 84 %, 8.3 %, 52 %, 7.4 %. The margins against SLNN-L are
    as thin as the README says (at 600 s: 0.03–3 %).
    """
    s = {c: r.summary() for c, r in helix.items()}
    assert all(v["diverged_at_s"] is None for v in s.values())
    names = ["UB e1", "UB e2", "UB e3", "RMSE e1", "RMSE e2", "RMSE e3"]
    for base in ("slnn-l", "slnn-s"):
        worse = [n for n, m, b in zip(names, _six(s["mlnn"]), _six(s[base])) if not m < b]
        assert not worse, f"MLNN not below {base} on {worse}: {_six(s['mlnn'])} vs {_six(s[base])}"


def test_paper_helix_noise_still_bounded():
    """Seeded noise, 60 s. Measured: max position error over the last half 0.05995 m, UB ‖e1‖ 0.05901 m (the
    noise gains' floor M ρ1 / λ1 = 54.55·0.15/136 = 0.060 m); bounds = measured + 10 %."""
    s = simulate(load_scenario("paper-helix-noise").with_paper_law(), "mlnn",
                 duration_s=60.0, record=False).summary()
    assert s["diverged_at_s"] is None
    assert s["weights_within_bounds"]
    assert s["max_pos_err_last_half_m"] < 0.05995 * 1.1
    assert s["ub"][0] < 0.05901 * 1.1
    assert s["ub"][1] < 0.02038 * 1.1 and s["ub"][2] < 0.02028 * 1.1


@pytest.mark.parametrize("ctrl", ["slnn-s", "slnn-l"])
def test_baselines_run_bounded(helix, ctrl):
    """Measured over the last 55 s of 110 s: 0.08166 m (SLNN-L), 0.08312 m (SLNN-S); bound = measured + 10 %."""
    r = helix[ctrl]
    measured = {"slnn-l": 0.08166, "slnn-s": 0.08312}[ctrl]
    assert r.diverged_at_s is None and r.weights_within_bounds
    assert r.summary()["max_pos_err_last_half_m"] < measured * 1.1


def _run(zup: bool, T=15.0, dt=0.01):
    """The same closed loop written in NED or in the paper's z-up frames."""
    veh = load_vehicle("paper")
    mg, b = veh.weight_N, veh.buoyancy_N
    sc = load_scenario("paper-helix")
    model = model_of(veh)
    if zup:
        model = dataclasses.replace(model, net_weight_N=-model.net_weight_N)
        p = PlantParams(M=veh.M, I=veh.I, weight_N=b, buoyancy_N=mg)
        dist = lambda v1, v2, t: table2_paper_frame(v1, v2, t)  # noqa: E731
        Fm = F_ZUP
    else:
        p = PlantParams(M=veh.M, I=veh.I, weight_N=mg, buoyancy_N=b)
        dist = Table2Disturbance()
        Fm = np.eye(3)
    law = make_controller("mlnn", model, dt, sc.controller, seed=sc.seed)
    if zup:
        # The networks are equivariant only if they start equivalent: map the seeded V̂ through F.
        # x1 = [1, v1] → diag(1, F) x1; x2 = [1, vec(Ŵ1) (columns ⊙ F), σ', v1, v2, c] → sign flips.
        f = np.diag(Fm)
        law.nn1.V = np.concatenate(([1.0], f))[:, None] * law.nn1.V
        n1 = law.nn1.W.shape[0]
        d2 = np.concatenate(([1.0], np.tile(f, n1), np.ones(law.nn1.cfg.n_hidden), f, f, f))
        law.nn2.V = d2[:, None] * law.nn2.V
    w = math.pi / 300

    def ref(t):  # the paper's reference, z-up, mapped by F (identity for z-up)
        e = np.array([30 * math.cos(w * t), 30 * math.sin(w * t), 0.02 * t])
        de = np.array([-30 * w * math.sin(w * t), 30 * w * math.cos(w * t), 0.02])
        dde = np.array([-30 * w * w * math.cos(w * t), -30 * w * w * math.sin(w * t), 0.0])
        G = np.eye(3) if zup else F_ZUP
        return G @ e, G @ de, G @ dde

    e0, de0, _ = ref(0.0)
    R_ned = rot_zyx(0, 0, math.atan2(-de0[1] if zup else de0[1], de0[0]))
    R = Fm @ R_ned @ Fm
    x = make_state(e0, R, R.T @ de0, [0, 0, 0])
    norms = []
    for k in range(int(T / dt)):
        t = k * dt
        Rk = rot_from_quat(x[3:7])
        wr, d = law.step(StateEstimate(x[0:3].copy(), Rk, x[7:10].copy(), x[10:13].copy()), RefSample(*ref(t)))
        norms.append([np.linalg.norm(d.e1), np.linalg.norm(d.e2), np.linalg.norm(d.e3)])
        x = rk4_step(x, np.array([wr[0], 0, wr[1], wr[2], wr[3], wr[4]]), t, dt, p, dist)
    return np.array(norms)


def test_zup_and_ned_runs_give_the_same_error_norms():
    """F = diag(1, −1, −1) is a proper rotation: the paper's z-up loop and ours are the same loop."""
    a, b = _run(zup=False), _run(zup=True)
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-9)
