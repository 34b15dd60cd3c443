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
from autopilot.sim.offline import simulate
from auv.config import load_vehicle
from hil_plant.physics.disturbances import Table2Disturbance, table2_paper_frame
from hil_plant.physics.dynamics import PlantParams, make_state, rk4_step


def test_paper_helix_60s_bounded():
    s = simulate("paper-helix", "mlnn", duration_s=60.0, record=False).summary()
    assert s["diverged_at_s"] is None
    ub, rms = s["ub"], s["rmse"]
    # e1 settles on the designed floor M ρ1 / λ1 = 54.55·0.048/32 ≈ 0.082 m (docs/design.md §4).
    assert 0.07 < ub[0] < 0.09
    assert ub[1] < 0.005 and ub[2] < 0.02
    assert rms[0] < 0.09 and rms[1] < 0.01 and rms[2] < 0.01
    assert s["weights_within_bounds"]
    assert s["max_pos_err_last_half_m"] < 0.1
    # The heave thrust carries the net weight (≈ 481.6 N) and no more than twice that.
    assert 470 < s["max_abs_T_N"][1] < 1000


def test_paper_helix_noise_still_bounded():
    s = simulate("paper-helix-noise", "mlnn", duration_s=60.0, record=False).summary()
    assert s["diverged_at_s"] is None
    assert s["weights_within_bounds"]
    assert s["max_pos_err_last_half_m"] < 0.5
    assert s["ub"][0] < 0.5


@pytest.mark.parametrize("ctrl", ["slnn-s", "slnn-l"])
def test_baselines_run_bounded(ctrl):
    s = simulate("paper-helix", ctrl, duration_s=20.0, record=False).summary()
    assert s["diverged_at_s"] is None and s["max_pos_err_last_half_m"] < 0.2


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
