"""Neural networks: switching function, activations, projection (eqs. 26, 33, 34)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.core.nn import (
    ACTIVATIONS,
    MultilayerNN,
    NNConfig,
    activation,
    project_frobenius,
    sigma_hat,
    smooth_switch,
)


def test_switch_is_one_below_a1_zero_above_a2_monotone_and_continuous():
    a1, a2 = 20.0, 30.0
    assert smooth_switch(0.0, a1, a2) == 1.0 and smooth_switch(a1, a1, a2) == 1.0
    assert smooth_switch(a2, a1, a2) == 0.0 and smooth_switch(1e6, a1, a2) == 0.0
    r = np.linspace(a1, a2, 20001)
    v = np.array([smooth_switch(x, a1, a2) for x in r])
    assert np.all(np.diff(v) <= 1e-15)  # monotone non-increasing
    assert np.max(np.abs(np.diff(v))) < 1e-3  # no jumps on a fine grid
    assert v[0] == pytest.approx(1.0, abs=1e-12) and v[-1] == pytest.approx(0.0, abs=1e-12)
    assert smooth_switch(np.sqrt((a1**2 + a2**2) / 2), a1, a2) == pytest.approx(0.5)


@pytest.mark.parametrize("name", ACTIVATIONS)
def test_sigma_hat_derivative_matches_finite_differences(name):
    rng = np.random.default_rng(3)
    z = rng.normal(size=5)
    sh, dsh = sigma_hat(name, z)
    assert sh[0] == 1.0 and np.all(dsh[0] == 0.0)
    h = 1e-6
    for j in range(5):
        dz = np.zeros(5); dz[j] = h
        fd = (sigma_hat(name, z + dz)[0] - sigma_hat(name, z - dz)[0]) / (2 * h)
        np.testing.assert_allclose(dsh[:, j], fd, atol=1e-8)


def test_unknown_activation():
    with pytest.raises(ValueError, match="unknown activation"):
        activation("relu", np.zeros(2))


@settings(max_examples=200, deadline=None)
@given(
    scale=st.floats(1e-3, 1e6),
    e_scale=st.floats(1e-6, 1e8),
    dt=st.floats(1e-4, 1.0),
    seed=st.integers(0, 2**31 - 1),
    w_max=st.floats(1e-3, 1e4),
    leak=st.sampled_from([("none", 0.0), ("sigma", 1e-3), ("sigma", 1e3), ("e", 1e-2), ("e", 1e6)]),
)
def test_projection_never_leaves_the_ball(scale, e_scale, dt, seed, w_max, leak):
    """Adversarial inputs and errors, huge steps, any leakage: tr(ŴᵀŴ) ≤ W_m and tr(V̂ᵀV̂) ≤ V_m after every step."""
    rng = np.random.default_rng(seed)
    cfg = NNConfig(n_in=3, n_hidden=3, gamma_w=1e3, gamma_v=1e2, w_max=w_max, v_max=w_max / 2,
                   a1=1e9, a2=2e9, zeta=(1.0, 1.0, 1.0), leakage=leak[0], leakage_gain=leak[1])
    nn = MultilayerNN(cfg, rng)
    for _ in range(20):
        x = np.concatenate(([1.0], scale * rng.normal(size=3)))
        e = e_scale * rng.normal(size=3)
        out = nn.evaluate(x, e)
        nn.update(out, e, dt)
        assert float(np.vdot(nn.W, nn.W)) <= cfg.w_max
        assert float(np.vdot(nn.V, nn.V)) <= cfg.v_max
        assert np.isfinite(nn.W).all() and np.isfinite(nn.V).all()


def test_project_frobenius_is_identity_inside_and_radial_outside():
    W = np.array([[3.0, 4.0]])
    project_frobenius(W, 100.0)
    np.testing.assert_array_equal(W, [[3.0, 4.0]])
    project_frobenius(W, 1.0)
    np.testing.assert_allclose(W, [[0.6, 0.8]])
    assert float(np.vdot(W, W)) <= 1.0


def test_update_reduces_the_estimation_error_on_a_constant_target():
    """With ϑ = 1 and e = target − f̂, the gradient update drives f̂ toward a constant target."""
    rng = np.random.default_rng(0)
    cfg = NNConfig(n_in=3, n_hidden=3, gamma_w=5.0, gamma_v=0.5, a1=100, a2=200, zeta=(1, 1, 1))
    nn = MultilayerNN(cfg, rng)
    target = np.array([2.0, -1.0, 0.5])
    x = np.array([1.0, 0.1, -0.2, 0.3])
    err0 = np.linalg.norm(target - nn.evaluate(x, np.zeros(3)).f_hat)
    for _ in range(2000):
        out = nn.evaluate(x, np.zeros(3))
        nn.update(out, target - out.f_hat, 0.01)
    assert np.linalg.norm(target - nn.evaluate(x, np.zeros(3)).f_hat) < 0.01 * err0


def test_switch_of_a_non_finite_radius_hands_over_to_the_robust_term():
    assert smooth_switch(float("nan"), 20.0, 30.0) == 0.0
    assert smooth_switch(float("inf"), 20.0, 30.0) == 0.0
