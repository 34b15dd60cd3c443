"""The backstepping law: right inverse, derivation identities, finite outputs."""
import math

import numpy as np
import pytest

from autopilot.core.controllers import default_law_config
from autopilot.core.law import NNBacksteppingLaw, VehicleModel
from autopilot.core.types import RefSample, StateEstimate
from auv.frames import rot_zyx, skew

M = (54.5476, 54.595, 54.78)
I = (13.581, 20.397, 13.5904)
MODEL = VehicleModel(M=M, I=I, net_weight_N=54.54 * 9.81 - 53.4)


def _theta(Mv, rho, c):
    A = skew(Mv * rho) + skew(Mv * c) - Mv[:, None] * skew(c)
    Th = np.zeros((3, 5)); Th[0, 0] = 1; Th[2, 1] = 1; Th[:, 2:] = A
    return Th, A


def test_weighted_right_inverse_is_a_right_inverse():
    """Θ L = I for random states (the proof needs only that)."""
    rng = np.random.default_rng(7)
    Mv = np.array(M)
    D2 = np.array([1e3, 1e3, 0.1, 0.1, 0.1]) ** 2
    for _ in range(200):
        rho = np.array([rng.uniform(0.01, 0.5), 0, 0])
        c = rng.normal(scale=2.0, size=3)
        Th, _ = _theta(Mv, rho, c)
        L = (D2[:, None] * Th.T) @ np.linalg.inv(Th @ (D2[:, None] * Th.T))
        np.testing.assert_allclose(Th @ L, np.eye(3), atol=1e-9)


def test_A_term_is_the_coriolis_identity():
    """−S(v2) M (c + ρ) + M S(v2) c = A v2 (the step from eq. 21 to eq. 22)."""
    rng = np.random.default_rng(8)
    Mv = np.array(M)
    for _ in range(50):
        rho, c, v2 = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        _, A = _theta(Mv, rho, c)
        lhs = -skew(v2) @ (Mv * (c + rho)) + Mv * (skew(v2) @ c)
        np.testing.assert_allclose(lhs, A @ v2, atol=1e-10)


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
