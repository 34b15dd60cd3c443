"""Tracking differentiator (53)–(55): exact discretisation and stability."""
import numpy as np
import pytest

from autopilot.core.td import TrackingDifferentiator, td_matrices


def _rk4_reference(k, dt, s0, x, n_sub=2000):
    """Fine RK4 integration of ẋf = xm, ẋm = −k²(xf − x) − 2k xm over one step, x held."""
    h = dt / n_sub
    s = np.array(s0, float)
    f = lambda s: np.array([s[1], -k * k * (s[0] - x) - 2 * k * s[1]])  # noqa: E731
    for _ in range(n_sub):
        k1 = f(s); k2 = f(s + h / 2 * k1); k3 = f(s + h / 2 * k2); k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


@pytest.mark.parametrize("k,dt", [(5.0, 0.01), (40.0, 0.01), (100.0, 0.001), (3.0, 0.2)])
def test_exact_discretisation_matches_fine_integration(k, dt):
    phi, gamma = td_matrices(k, dt)
    rng = np.random.default_rng(1)
    for _ in range(10):
        s0, x = rng.normal(size=2), rng.normal()
        np.testing.assert_allclose(phi @ s0 + gamma * x, _rk4_reference(k, dt, s0, x), rtol=1e-9, atol=1e-11)


def test_stable_for_large_k_dt():
    # k·dt = 50: forward Euler would explode (|1 − k dt| ≫ 1); the exact map decays.
    k, dt = 5000.0, 0.01
    phi, _ = td_matrices(k, dt)
    assert max(abs(np.linalg.eigvals(phi))) < 1.0
    td = TrackingDifferentiator.create(k, 1, dt)
    td.reset(np.array([10.0]))
    for _ in range(100):
        xf, xm = td.step(np.array([0.0]))
    assert abs(xf[0]) < 1e-6 and abs(xm[0]) < 1e-3


def test_unit_dc_gain_and_derivative_of_a_ramp():
    """A ramp x = a t: the state settles on the exact discrete steady state, xm ≈ a, xf lags ≈ 2a/k.

    Steady state of s⁺ = Φ s + Γ x for x_n = a n dt: the state before input n is s_n = [a n dt, 0] + s̄ with
    (I − Φ) s̄ = −[a dt, 0] (uses Φ[1,0]ᵀ + Γ = [1,0]ᵀ, the unit DC gain).
    """
    k, dt, a = 20.0, 0.01, 0.7
    phi, gamma = td_matrices(k, dt)
    np.testing.assert_allclose(phi @ [1.0, 0.0] + gamma, [1.0, 0.0], atol=1e-15)  # unit DC gain
    sbar = -np.linalg.solve(np.eye(2) - phi, [a * dt, 0.0])
    td = TrackingDifferentiator.create(k, 1, dt)
    n = 2000
    for i in range(n):
        xf, xm = td.step(np.array([a * i * dt]))
    np.testing.assert_allclose([xf[0] - a * n * dt, xm[0]], sbar, rtol=1e-9, atol=1e-12)
    # And that steady state is the continuous one to O(k dt): derivative a, lag 2a/k.
    assert xm[0] == pytest.approx(a, rel=0.01)
    assert -sbar[0] == pytest.approx(2 * a / k, rel=0.15)


def test_bad_parameters_rejected():
    with pytest.raises(ValueError):
        td_matrices(0.0, 0.01)
    with pytest.raises(ValueError):
        td_matrices(1.0, -0.01)
