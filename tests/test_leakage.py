"""Leakage in the NN update laws (autopilot/core/nn.py): σ- and e-modification.

Oracles independent of the code under test:
* the paper's update law (eqs. 32, 50, 51 with the projection of eqs. 33, 34) written out here as it was
  before the leakage existed, operation for operation: leakage 0 must give it bit for bit;
* for a single-layer network (V̂ fixed) and an error that does not depend on the weights, the update is a
  linear recursion ``Ŵ_{k+1} = (1 − σ dt) Ŵ_k + dt Γ_W g_k`` with ``g_k = z1_k e_kᵀ`` computed here from the
  sigmoid's formula: the plain law is the running sum (a drift that grows linearly with time when ``g`` has a
  mean), the leaky one a geometric series bounded by ``Γ_W max‖g‖ / σ``;
* the errors-in-variables drift of the two-layer network (the mechanism the module docstring names: the noise
  of v1 is both in NN1's input and in its error), where the plain law runs into its projection bound.
"""
import math

import numpy as np
import pytest

from autopilot.core.law import LawConfig
from autopilot.core.nn import MultilayerNN, NNConfig, project_frobenius, projected_rate

SMALL = dict(n_in=3, n_hidden=3, gamma_w=10.0, gamma_v=1.0, a1=20.0, a2=30.0, zeta=(1.0, 1.0, 1.0))


def _paper_update(nn: MultilayerNN, out, e: np.ndarray, dt: float) -> None:
    """The update law before the leakage (eqs. 32, 50, 51, projected), operation for operation."""
    cfg = nn.cfg
    z1 = out.sh.copy()
    z1[1:] -= out.dsh_diag * out.z
    if out.theta != 1.0:
        z1 *= out.theta
    Wdot = np.array(cfg.gamma_w) * z1[:, None] * e
    z2 = nn.W[1:, :] @ e  # both rates from the weights before the step
    if out.theta != 1.0:
        z2 = out.theta * z2
    z2 *= out.dsh_diag
    Vdot = np.array(cfg.gamma_v) * out.x[:, None] * z2
    step = projected_rate(nn.W, Wdot, cfg.w_max)
    step *= dt
    nn.W += step
    project_frobenius(nn.W, cfg.w_max)
    if cfg.gamma_v > 0.0:
        step = projected_rate(nn.V, Vdot, cfg.v_max)
        step *= dt
        nn.V += step
        project_frobenius(nn.V, cfg.v_max)


def _inputs(seed: int, n: int, scale: float = 1.0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        # some inputs beyond a1 = 20 so the switch ϑ < 1 is exercised too
        x = np.concatenate(([1.0], scale * rng.normal(0.0, 8.0, 3)))
        yield x, rng.normal(0.0, 2.0, 3)


@pytest.mark.parametrize("cfg", [dict(leakage="none"), dict(leakage="sigma", leakage_gain=0.0),
                                 dict(leakage="e", leakage_gain=0.0)])
def test_leakage_zero_is_the_paper_law_bit_for_bit(cfg):
    nn = MultilayerNN(NNConfig(**SMALL, **cfg), np.random.default_rng(5))
    ref = MultilayerNN(NNConfig(**SMALL, leakage="none"), np.random.default_rng(5))
    thetas = []
    for x, e in _inputs(11, 3000):
        out, out_ref = nn.evaluate(x, e), ref.evaluate(x, e)
        thetas.append(out.theta)
        nn.update(out, e, 0.01)
        _paper_update(ref, out_ref, e, 0.01)
        assert np.array_equal(nn.W, ref.W) and np.array_equal(nn.V, ref.V)
    assert min(thetas) < 1.0 and max(thetas) == 1.0  # both branches of the switch were taken
    assert np.vdot(nn.W, nn.W) > 1.0  # and the weights did move


def _sigmoid_z1(V: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``z1 = σ̂ − σ̂' V̂ᵀ x`` from the sigmoid's formula (ϑ = 1)."""
    z = V.T @ x
    s = 1.0 / (1.0 + np.exp(-z))
    return np.concatenate(([1.0], s - s * (1.0 - s) * z))


def test_single_layer_plain_law_drifts_linearly_and_sigma_leakage_bounds_it_as_a_geometric_series():
    """V̂ fixed, an error with a mean the network cannot cancel (it does not depend on the weights)."""
    dt, gamma, sigma, n = 0.01, 10.0, 0.2, 6000
    base = dict(SMALL, gamma_w=gamma, gamma_v=0.0, a1=1e6, a2=2e6)
    plain = MultilayerNN(NNConfig(**base, leakage="none"), np.random.default_rng(2))
    leaky = MultilayerNN(NNConfig(**base, leakage="sigma", leakage_gain=sigma), np.random.default_rng(2))
    V = plain.V.copy()
    W_sum, W_geo = np.zeros_like(plain.W), np.zeros_like(plain.W)
    g_max, norms = 0.0, {"plain": [], "leaky": []}
    rng = np.random.default_rng(3)
    for k in range(n):
        x = np.concatenate(([1.0], 0.3 + rng.normal(0.0, 0.5, 3)))
        e = np.array([0.2, -0.1, 0.05]) + rng.normal(0.0, 0.5, 3)  # a bias the network cannot remove, and noise
        g = _sigmoid_z1(V, x)[:, None] * e
        g_max = max(g_max, float(np.linalg.norm(g)))
        W_sum += dt * gamma * g
        W_geo = (1.0 - sigma * dt) * W_geo + dt * gamma * g
        for nn in (plain, leaky):
            nn.update(nn.evaluate(x, e), e, dt)
        norms["plain"].append(np.linalg.norm(plain.W))
        norms["leaky"].append(np.linalg.norm(leaky.W))
    np.testing.assert_allclose(plain.W, W_sum, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(leaky.W, W_geo, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(leaky.V, V)  # Γ_V = 0: V̂ is not touched, leakage or not
    half = n // 2
    # plain: grows in proportion to time (‖Ŵ‖ 88.6 at 30 s, 179.7 at 60 s)
    assert norms["plain"][-1] == pytest.approx(2.0 * norms["plain"][half - 1], rel=0.1)
    # leaky: within the geometric series' bound Γ max‖g‖ / σ (141), and flat after a few 1/σ = 5 s: the mean
    # norm over the last quarter is that of the third (leaky 15.5, 14.6; plain 113, 158)
    assert max(norms["leaky"]) <= gamma * g_max / sigma  # measured 16.7
    quarter = {k: [float(np.mean(v[i * n // 4:(i + 1) * n // 4])) for i in range(4)] for k, v in norms.items()}
    assert quarter["plain"][3] > 1.25 * quarter["plain"][2]
    assert quarter["leaky"][3] == pytest.approx(quarter["leaky"][2], rel=0.1)
    assert norms["leaky"][-1] < 0.2 * norms["plain"][-1]  # measured 0.08


def _errors_in_variables(cfg: NNConfig, steps: int, noise: float = 0.05, seed: int = 1):
    """NN1 on a noisy velocity: the input is ``[1, v + n]``, the error ``M n`` (M = 20 kg): what the noise of a
    measured v1 does to ``x1`` and ``M ē2`` at once. Returns the weight norms every 1000 steps."""
    nn = MultilayerNN(cfg, np.random.default_rng(0))
    rng = np.random.default_rng(seed)
    v = np.array([0.3, 0.0, 0.0])
    out = []
    for k in range(steps):
        n = rng.normal(0.0, noise, 3)
        x = np.concatenate(([1.0], v + n))
        e = 20.0 * n
        nn.update(nn.evaluate(x, e), e, 0.01)
        if (k + 1) % 1000 == 0:
            out.append(nn.norms())
    return np.array(out), nn


def test_two_layer_plain_law_creeps_to_its_projection_bound_under_noise_and_leakage_holds_it():
    steps = 20000  # 200 s at 100 Hz
    plain, nn = _errors_in_variables(NNConfig(**SMALL, leakage="none"), steps)
    v_bound = math.sqrt(nn.cfg.v_max)
    # plain: ‖V̂‖ 1.6 (10 s), 13.9 (100 s), the bound 31.6 from 160 s; ‖Ŵ‖ 8.4, 26.4, 106 (10, 100, 200 s)
    assert plain[-1, 1] == pytest.approx(v_bound, rel=1e-9)
    assert plain[-1, 0] > 80.0 and plain[-1, 0] > 3.0 * plain[9, 0]
    for kind, gain in (("sigma", 0.03), ("e", 0.03)):
        leaky, _ = _errors_in_variables(NNConfig(**SMALL, leakage=kind, leakage_gain=gain), steps)
        # measured: ‖V̂‖ ≤ 2.7 (σ) and ≤ 1.9 (e), ‖Ŵ‖ ≤ 13.8 (σ) and ≤ 11.1 (e) throughout
        assert leaky[:, 1].max() < 0.15 * v_bound, kind
        assert leaky[:, 0].max() < 25.0, kind


def test_leakage_pulls_the_hidden_layer_back_to_where_it_started_not_to_zero():
    """e = 0: no gradient, only the leakage: Ŵ decays to 0 and V̂ − V̂₀ decays, each by (1 − σ dt) a step."""
    sigma, dt = 0.5, 0.01
    nn = MultilayerNN(NNConfig(**SMALL, leakage="sigma", leakage_gain=sigma), np.random.default_rng(4))
    x, zero = np.array([1.0, 0.2, -0.1, 0.3]), np.zeros(3)
    nn.update(nn.evaluate(x, zero), zero, dt)  # the first update fixes V̂₀
    V0 = nn.V0.copy()
    np.testing.assert_array_equal(V0, nn.V)
    rng = np.random.default_rng(6)
    W1, dV = rng.normal(size=nn.W.shape), rng.normal(size=nn.V.shape)
    nn.W, nn.V = W1.copy(), V0 + dV
    for _ in range(100):
        nn.update(nn.evaluate(x, zero), zero, dt)
    f = (1.0 - sigma * dt) ** 100
    np.testing.assert_allclose(nn.W, f * W1, rtol=1e-12)
    np.testing.assert_allclose(nn.V - V0, f * dV, rtol=1e-10)


def test_a_huge_e_modification_stops_at_the_anchor_instead_of_overshooting_it():
    """κ‖e‖ dt ≫ 1 would flip the weights' sign in an Euler step; ℓ dt is capped at 1: back to the anchor."""
    cfg = NNConfig(**dict(SMALL, gamma_w=0.0, gamma_v=0.0), leakage="e", leakage_gain=1e6)
    nn = MultilayerNN(cfg, np.random.default_rng(7))
    nn.W[:] = 3.0
    x, e = np.array([1.0, 0.1, 0.2, 0.3]), np.array([1.0, 2.0, 3.0])
    assert nn.leakage(e) == pytest.approx(1e6 * math.sqrt(14.0))
    nn.update(nn.evaluate(x, e), e, 0.01)
    np.testing.assert_array_equal(nn.W, np.zeros_like(nn.W))


def test_leakage_on_the_boundary_points_inwards_so_the_projection_keeps_all_of_it():
    """At tr(ŴᵀŴ) = W_m with an outward gradient: the projection removes the outward radial gradient only,
    the leakage is added after it and shrinks the norm (by σ dt of it, to first order)."""
    sigma, dt = 0.2, 0.01
    cfg = NNConfig(**dict(SMALL, w_max=4.0, gamma_v=0.0), leakage="sigma", leakage_gain=sigma)
    nn = MultilayerNN(cfg, np.random.default_rng(8))
    nn.W[:] = 1.0
    project_frobenius(nn.W, cfg.w_max)  # on the sphere of radius 2
    x = np.array([1.0, 0.1, 0.2, 0.3])
    out = nn.evaluate(x, np.zeros(3))
    e = 0.1 * (nn.W.T @ out.sh) / np.linalg.norm(nn.W.T @ out.sh)  # the gradient z1 eᵀ points outwards
    Wdot, _ = nn.rates(out, e)
    radial_gradient = float(np.vdot(nn.W, Wdot + sigma * nn.W))
    # outward, and by more than the leakage pulls in (2.47 against σ W_m = 0.8): a projection of the sum
    # would have cancelled the leakage and left the weights on the boundary
    assert radial_gradient > 2.0 * sigma * cfg.w_max
    nn.update(out, e, dt)
    r = math.sqrt(float(np.vdot(nn.W, nn.W)))
    assert r < 2.0 * (1.0 - 0.5 * sigma * dt)  # strictly inside: the leakage was kept
    assert r == pytest.approx(2.0 * (1.0 - sigma * dt), rel=1e-5)  # measured 1.996005 (tangent step: 2nd order)


def test_the_shipped_networks_leak_with_sigma_modification_at_the_stated_rate():
    cfg = LawConfig()
    for nn in (cfg.nn1, cfg.nn2):
        assert nn.leakage == "sigma" and nn.leakage_gain == 1.0e-3  # 1/σ = 1000 s (NNConfig.leakage_gain)


def test_bad_leakage_settings_are_refused():
    with pytest.raises(ValueError, match="leakage"):
        NNConfig(**SMALL, leakage="alpha")
    for bad in (-1e-3, math.inf, math.nan):
        with pytest.raises(ValueError, match="leakage_gain"):
            NNConfig(**SMALL, leakage_gain=bad)
