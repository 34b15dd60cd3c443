"""The backstepping law: right inverse, derivation identities, finite outputs.

The law's hand-expanded pieces (``_A``, ``_solve_sym3``, the weighted right inverse) are checked against a second
formulation written with numpy matrices (np.cross, np.linalg.solve, np.linalg.pinv).
"""
import dataclasses
import math

import numpy as np
import pytest

from autopilot.core.controllers import default_law_config
from autopilot.core.law import NNBacksteppingLaw, VehicleModel, _solve_sym3
from autopilot.core.types import RefSample, StateEstimate
from auv.frames import rot_zyx

M = (54.5476, 54.595, 54.78)
I = (13.581, 20.397, 13.5904)
MODEL = VehicleModel(M=M, I=I, net_weight_N=54.54 * 9.81 - 53.4)


def _S(a) -> np.ndarray:
    """Cross-product matrix from numpy's cross product (``S(a) b = a × b``), not from auv.frames."""
    return np.column_stack([np.cross(a, e) for e in np.eye(3)])


def _A_numpy(Mv, rho, c) -> np.ndarray:
    """``A = S(M ρ) + S(M c) − M S(c)`` (the module docstring's definition), as matrices."""
    return _S(Mv * rho) + _S(Mv * c) - np.diag(Mv) @ _S(c)


def _law(**over) -> NNBacksteppingLaw:
    return NNBacksteppingLaw(MODEL, dataclasses.replace(default_law_config("mlnn"), **over), 0.01)


def test_hand_expanded_A_equals_the_matrix_formula():
    """The law's ``_A`` (written out entry by entry) against S(Mρ) + S(Mc) − M S(c) with numpy matrices."""
    rng = np.random.default_rng(8)
    Mv = np.array(M)
    for rho in ((0.048, 0.0, 0.0), (0.15, -0.02, 0.07)):
        law = _law(rho=rho)
        for _ in range(50):
            c = rng.normal(scale=2.0, size=3)
            np.testing.assert_allclose(law._A(c.tolist()), _A_numpy(Mv, np.array(rho), c), rtol=1e-13, atol=1e-12)


def test_A_term_is_the_coriolis_identity():
    """−S(v2) M (c + ρ) + M S(v2) c = A v2 (the step from eq. 21 to eq. 22), on the law's own ``_A``."""
    rng = np.random.default_rng(8)
    Mv = np.array(M)
    for _ in range(50):
        rho, c, v2 = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        A = _law(rho=tuple(rho))._A(c.tolist())
        lhs = -np.cross(v2, Mv * (c + rho)) + Mv * np.cross(v2, c)
        np.testing.assert_allclose(lhs, A @ v2, atol=1e-10)


def test_solve_sym3_matches_numpy_solve():
    """The adjugate solve against np.linalg.solve, on random SPD matrices and on the law's own
    G = t² diag(1, 0, 1) + w² A Aᵀ (t = 1000 N, w = 0.1 rad/s: entries 1e6 apart). Reads the upper triangle only."""
    rng = np.random.default_rng(3)
    Mv, t2, w2 = np.array(M), 1000.0**2, 0.1**2
    for k in range(300):
        if k % 2:
            X = rng.normal(size=(3, 3))
            G = X @ X.T + 0.1 * np.eye(3)
        else:
            A = _A_numpy(Mv, np.array([rng.uniform(0.01, 0.5), 0.0, 0.0]), rng.normal(scale=2.0, size=3))
            G = t2 * np.diag([1.0, 0.0, 1.0]) + w2 * A @ A.T
        b = rng.normal(scale=100.0, size=3)
        upper = [[G[0, 0], G[0, 1], G[0, 2]], [None, G[1, 1], G[1, 2]], [None, None, G[2, 2]]]
        y, ref = _solve_sym3(upper, b.tolist()), np.linalg.solve(G, b)
        # measured: 5.8e-15 of max |y| at most (condition numbers up to 1.7e8)
        np.testing.assert_allclose(y, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_solve_sym3_of_a_singular_matrix_is_not_finite_and_does_not_raise():
    with np.errstate(divide="ignore", invalid="ignore"):
        y = _solve_sym3([[1.0, 2.0, 3.0], [None, 4.0, 6.0], [None, None, 9.0]], [1.0, 1.0, 1.0])  # rank 1
    assert not np.all(np.isfinite(y))


def test_thrust_and_rate_demand_are_the_weighted_minimum_norm_solution():
    """Eq. 29–31: ω_d = [T_x, T_z, v2d] solves Θ ω_d = −bracket with the least D⁻¹-weighted norm (after the
    attitude term, which is added in Θ's null space).

    The second formulation: ω_d = D pinv(Θ D) (−bracket) by numpy's SVD pseudo-inverse, with Θ = [u_x, u_z, A]
    built from matrices, against the law's hand-solved ``L = D²Θᵀ(ΘD²Θᵀ)⁻¹`` (one step from random states).
    """
    rng = np.random.default_rng(11)
    Mv = np.array(M)
    for _ in range(40):
        law = _law()
        cfg = law.cfg
        R = rot_zyx(*rng.uniform(-0.3, 0.3, 2), rng.uniform(-math.pi, math.pi))
        eta_d = rng.normal(scale=10.0, size=3)
        ref = RefSample(eta_d, rng.normal(scale=0.3, size=3), rng.normal(scale=0.01, size=3))
        est = StateEstimate(eta_d + rng.normal(scale=0.2, size=3), R, rng.normal(scale=0.3, size=3),
                            rng.normal(scale=0.1, size=3))
        wrench, d = law.step(est, ref)
        c = R.T @ ref.deta_d
        bracket = (MODEL.net_weight_N * R.T[:, 2] - Mv * (R.T @ ref.ddeta_d) + cfg.lambda1 * (est.v1 - c)
                   + cfg.lambda2 * d.e2 / Mv + d.e1 / Mv + d.f1_hat)
        Theta = np.column_stack([[1.0, 0, 0], [0, 0, 1.0], _A_numpy(Mv, np.array(cfg.rho), c)])
        D = np.diag([cfg.t_ref_N] * 2 + [cfg.w_ref_radps] * 3)
        # the roll/pitch attitude term δ (law docstring) rides in Θ's null space: ω_d − [0, 0, δ] is the
        # weighted minimum-norm solution of Θ x = −bracket − Θ [0, 0, δ]
        g = R.T @ np.array([0.0, 0.0, 1.0])  # gravity's direction in the body
        k_phi, k_theta = cfg.attitude_gain
        att = np.array([0.0, 0.0, -k_phi * g[1], k_theta * g[0], 0.0])
        omega = D @ np.linalg.pinv(Theta @ D) @ (-bracket - Theta @ att) + att
        np.testing.assert_allclose(np.concatenate([wrench[:2], d.v2d]), omega, rtol=1e-8,
                                   atol=1e-9 * np.abs(omega).max())
        np.testing.assert_allclose(Theta @ np.concatenate([wrench[:2], d.v2d]), -bracket, rtol=0,
                                   atol=1e-8 * np.abs(bracket).max())


def _one_step(law, eta1, yaw, v1, v2, t=10.0):
    R = rot_zyx(0.0, 0.0, yaw)
    eta_d = np.array([30 * math.cos(math.pi * t / 300), -30 * math.sin(math.pi * t / 300), -0.02 * t])
    deta = np.array([-0.314 * math.sin(math.pi * t / 300), -0.314 * math.cos(math.pi * t / 300), -0.02])
    return law.step(StateEstimate(np.asarray(eta1, float), R, np.asarray(v1, float), np.asarray(v2, float)),
                    RefSample(eta_d, deta, np.zeros(3)))


def test_law_outputs_finite_wrench_and_holds_depth_with_zero_error():
    law = NNBacksteppingLaw(MODEL, default_law_config("mlnn"), 0.01)
    t = 0.0
    eta_d = np.array([30.0, 0.0, 0.0])
    deta = np.array([0.0, -0.314159, -0.02])
    yaw = math.atan2(deta[1], deta[0])
    R = rot_zyx(0, 0, yaw)
    w, d = law.step(StateEstimate(eta_d.copy(), R, R.T @ deta + np.array([0.048, 0, 0]), np.zeros(3)),
                    RefSample(eta_d, deta, np.zeros(3)))
    assert np.all(np.isfinite(w))
    # e1 = 0 and e2 = 0: the heave thrust must carry the net weight (≈ 481.6 N, negative = up in FRD).
    assert w[1] == pytest.approx(-MODEL.net_weight_N, rel=0.02)
    np.testing.assert_allclose(d.e1, 0, atol=1e-12)
    np.testing.assert_allclose(d.e2, 0, atol=1e-12)
    del t


def test_sway_error_is_answered_with_yaw_rate_not_pitch_rate():
    """Underactuated: a lateral error must go to the yaw-rate demand (weighted inverse, docs/design.md §4)."""
    law = NNBacksteppingLaw(MODEL, default_law_config("mlnn"), 0.01)
    # Heading west (yaw −90°): body y (starboard) points north, so a +x (north) offset is a sway error.
    _, d = _one_step(law, [30.05, 0.0, 0.0], -math.pi / 2, [0.314, 0.0, 0.0], [0, 0, 0], t=0.0)
    assert abs(d.e1[1]) > 0.04 and abs(d.e1[0]) < 1e-9
    assert abs(d.v2d[2]) > 10 * abs(d.v2d[1])


def test_pipeline_turns_a_numerical_failure_into_a_neutral_fault(monkeypatch):
    """A failure inside the law gives neutral thrust and a fault flag, not an exception in the loop."""
    from auv.config import load_scenario, load_vehicle
    from autopilot.pipeline import ControlPipeline

    pipe = ControlPipeline(load_vehicle("paper"), load_scenario("paper-helix"), "mlnn", 0.01)

    def boom(*a, **k):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(pipe.law, "step", boom)
    out = pipe.step(0.0, np.array([30.0, 0, 0]), np.eye(3), np.zeros(3), np.zeros(3))
    assert out.fault == "law_exception"
    assert np.all(out.thrust_N == 0.0) and np.all(out.wrench == 0.0)
