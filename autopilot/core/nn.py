"""Multilayer neural-network approximator with smooth switching and projection.

Paper eqs. (24)–(34) for NN1 and (44)–(51) for NN2, in the form of docs/design.md §4:

* network ``f̂ = Ŵᵀ σ̂(V̂ᵀ x)``, ``x = [1, …]`` (N1+1), ``V̂`` (N1+1, N2),
  ``σ̂ = [1, σ(z)ᵀ]ᵀ`` (N2+1, bias first), ``Ŵ`` (N2+1, N3);
* switched estimate ``f̂_n = ϑ(‖x‖) f̂ + (1 − ϑ(‖x‖)) δ``,
  ``δ_i = ζ_i tanh(ζ_i e_i / ς)`` where ``e`` is the error the estimate is
  multiplied with in the Lyapunov derivative (``M e2`` for NN1, ``e3`` for NN2);
* updates ``Ŵ̇ = Proj(Γ_W z1 eᵀ) − ℓ Ŵ``, ``z1 = ϑ (σ̂ − σ̂' V̂ᵀ x)``;
  ``V̂̇ = Proj(Γ_V x z2) − ℓ (V̂ − V̂₀)``, ``z2 = ϑ eᵀ Ŵᵀ σ̂'``; ``Proj`` the boundary projection of
  eqs. (33), (34), ``ℓ ≥ 0`` the leakage (below), and a final radial projection so that
  ``tr(ŴᵀŴ) ≤ W_m`` and ``tr(V̂ᵀV̂) ≤ V_m`` hold exactly after every discrete step.

Leakage ``ℓ`` (1/s; not in the paper, whose laws are the pure gradients, ``ℓ = 0``). A pure gradient
law integrates whatever part of ``z1 eᵀ`` does not average to zero, and with noisy measurements it
never does: the noise of v1 is both in NN1's input and in its error ``M ē2 = M (v1 − c + …)``, so their
product has a mean and the weights ramp (measured on bluerov-helix, noise on, an hour: ‖V̂1‖ 1.7 → 6.8
and ‖Ŵ2‖ 0.1 → 8.5, steadily). The paper's projection only stops that at the edge of its ball. A
leakage term makes the weights' own dynamics dissipative, so they settle where the drift and the
leakage balance:

* ``leakage = "sigma"`` (the default): σ-modification, ``ℓ = σ``, constant (Ioannou & Kokotović,
  "Instability analysis and improvement of robustness of adaptive control", Automatica 20(5), 1984,
  whose law is written this way, ``θ̇ = −γ e ω − σ θ``): a weight nothing sustains is forgotten with
  the time constant ``1/σ``;
* ``leakage = "e"``: e-modification, ``ℓ = κ ‖e‖`` (Narendra & Annaswamy, "A new adaptive law for
  robust adaptation without persistent excitation", IEEE TAC 32(2), 1987; for this two-layer network
  Lewis, Yeşildirek & Liu, "Multilayer neural-net robot controller with guaranteed tracking
  performance", IEEE TNN 7(2), 1996, and Lewis, Jagannathan & Yeşildirek, "Neural Network Control of
  Robot Manipulators and Nonlinear Systems", 1999): it fades as the error does;
* ``leakage = "none"`` or a gain of 0: the paper's laws, bit for bit.

The leakage is written as a rate of its own, not multiplied by Γ (as Ioannou & Kokotović and
Narendra & Annaswamy write it; Lewis et al. put Γ in front, ``F κ‖r‖ Ŵ``, which is this with κ scaled
by Γ per layer): both layers then forget at the same rate, while with Γ in front V̂ (Γ_V = Γ_W/10 in
the shipped gains) would leak ten times slower than Ŵ, and V̂ is what ramps. Measured on bluerov-helix
for an hour with Γ in front, the e-modification that kept ‖V̂1‖ flat (κ = 0.01) also bled Ŵ1 (RMSE of
‖e2‖ +47 %); this form, σ = 10⁻³/s, holds both for about a quarter of that cost (+11 %; the
measurements are at :attr:`NNConfig.leakage_gain`).

The hidden layer leaks towards ``V̂₀``, the V̂ the first update finds (the seeded initial value, or
whatever was set before the network first adapted), not to zero: ``V̂ = 0`` makes every
hidden unit the same function ``σ(0)`` and the network a bias, and the leakage is to bound V̂, not to
erase the random features (the single-layer baselines, Γ_V = 0, fly on them alone). Ŵ leaks to zero,
its initial value. The projection acts on the gradient and the leakage is added after it: on the boundary of
a ball, ``Proj`` leaves the gradient tangent (or inward) and ``−ℓ Ŵ``, ``−ℓ (V̂ − V̂₀)`` point strictly
inwards (``Ŵ₀ = 0`` is the ball's centre, ``V̂₀`` lies inside its ball), so the weights leave the edge
instead of sliding along it, the bounds hold as before (the final radial projection takes the Euler step's
second-order excess), and the leakage is never cancelled by the projection, as it would be if ``Proj`` acted
on the sum. Per discrete step ``ℓ dt`` is capped at
1 (at most back to the anchor in one step: a larger e-modification ``κ‖e‖`` on a large error would
make the Euler step overshoot it).

All functions are pure; :class:`MultilayerNN` keeps its weights as explicit state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ACTIVATIONS = ("sigmoid", "tanh", "rbf")
LEAKAGES = ("none", "sigma", "e")

# Constants as 0-d arrays: a Python float operand is converted anew on every ufunc call,
# which costs as much as the arithmetic on these small arrays (same values, same results).
_HALF = np.array(0.5)
_ONE = np.array(1.0)
_SHRINK = 1.0 - 4.0 * np.finfo(float).eps  # a few ulps, in project_frobenius


def activation(name: str, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hidden activation ``σ(z)`` and its element-wise derivative ``σ'(z)``.

    ``sigmoid``: 1/(1+e^{−z}); ``tanh``; ``rbf``: e^{−z²} (centre 0, width 1 in
    the pre-activation, which V̂ scales and shifts).
    """
    if name == "sigmoid":
        # 1/(1+e^{−z}) written as ½(1 + tanh(z/2)): one ufunc, no overflow for large |z|.
        s = _HALF + _HALF * np.tanh(_HALF * z)
        return s, s * (_ONE - s)
    if name == "tanh":
        t = np.tanh(z)
        return t, 1.0 - t * t
    if name == "rbf":
        g = np.exp(-z * z)
        return g, -2.0 * z * g
    raise ValueError(f"unknown activation {name!r}; known: {', '.join(ACTIVATIONS)}")


def sigma_hat(name: str, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``σ̂ = [1, σ(z)]`` (N2+1,) and ``σ̂' = ∂σ̂/∂z`` (N2+1, N2) with a zero first row."""
    s, ds = activation(name, z)
    n2 = z.shape[0]
    sh = np.empty(n2 + 1)
    sh[0] = 1.0
    sh[1:] = s
    dsh = np.zeros((n2 + 1, n2))
    dsh[1:, :] = np.diag(ds)
    return sh, dsh


def _phi(t: float) -> float:
    return math.exp(-1.0 / t) if t > 0.0 else 0.0


def smooth_switch(r: float, a1: float, a2: float) -> float:
    """C∞ switch ϑ(r): 1 for r ≤ a1, 0 for r ≥ a2, monotone between (Tu, ref. [59]).

    ``s = (r² − a1²)/(a2² − a1²)``, ``ϑ = φ(1−s)/(φ(1−s)+φ(s))``, ``φ(t) = e^{−1/t}``.
    """
    if not r <= a2:  # also NaN: outside the NN's set, the robust term takes over
        return 0.0
    if r <= a1:
        return 1.0
    if r >= a2:
        return 0.0
    s = (r * r - a1 * a1) / (a2 * a2 - a1 * a1)
    p, q = _phi(1.0 - s), _phi(s)
    return p / (p + q)


def robust_term(zeta: np.ndarray, e: np.ndarray, varsigma: float) -> np.ndarray:
    """δ_i = ζ_i tanh(ζ_i e_i / ς), the bounded robust estimate used outside the NN's set."""
    return zeta * np.tanh(zeta * e / varsigma)


def project_frobenius(W: np.ndarray, W_m: float) -> np.ndarray:
    """Radial projection onto the ball ``tr(WᵀW) ≤ W_m`` (the nearest point; in place)."""
    _project_frobenius(W, W_m)
    return W


def _project_frobenius(W: np.ndarray, W_m: float) -> float:
    """:func:`project_frobenius`, returning ``tr(WᵀW)`` of the result."""
    n2 = float(np.vdot(W, W))
    if n2 > W_m:
        W *= math.sqrt(W_m / n2)
        n2 = float(np.vdot(W, W))
        # Guard against rounding leaving the result a few ulps outside the ball.
        while n2 > W_m:
            W *= _SHRINK
            n2 = float(np.vdot(W, W))
    return n2


def projected_rate(W: np.ndarray, Wdot: np.ndarray, W_m: float) -> np.ndarray:
    """Eqs. (33)/(34): on the boundary, remove the outward radial part of the rate."""
    n2 = float(np.vdot(W, W))
    if n2 >= W_m * (1.0 - 1e-12):
        radial = float(np.vdot(W, Wdot))
        if radial > 0.0:
            return Wdot - (radial / n2) * W
    return Wdot


@dataclass(frozen=True, kw_only=True)
class NNConfig:
    """Sizes, gains and bounds of one network (units follow the error it multiplies).

    The fields that differ between the law's two networks (sizes, Γ_W, Γ_V, switching radii, ζ)
    have no default here: their shipped values are the defaults of
    :attr:`autopilot.core.law.LawConfig.nn1` / ``nn2``. The defaults below are the values both
    shipped networks use, so a class default is always a shipped value.

    Attributes
    ----------
    n_in : int
        N1, inputs without the leading 1.
    n_hidden : int
        N2.
    n_out : int
        N3.
    activation : str
        ``sigmoid``, ``tanh`` or ``rbf``.
    gamma_w, gamma_v : float
        Adaptation gains Γ_W, Γ_V (Γ_V = 0 freezes V̂: a single-layer NN).
    w_max, v_max : float
        Projection bounds W_m, V_m on ``tr(ŴᵀŴ)``, ``tr(V̂ᵀV̂)``.
    a1, a2 : float
        Switching radii on ``‖x‖`` (a2 > a1 > 0).
    zeta : tuple of float
        Robust-term amplitudes ζ_i (bounds on the components of f).
    varsigma : float
        ς, smoothness of the robust term.
    v_init_scale : float
        Standard deviation of the seeded random initial V̂ (Ŵ starts at zero).
    leakage : str
        ``sigma`` (σ-modification, ``ℓ = σ``), ``e`` (e-modification, ``ℓ = κ‖e‖``) or ``none``
        (see the module docstring).
    leakage_gain : float
        σ (1/s: the weights' forgetting rate) or κ (1/s per unit of the error ``e``: per kg·m/s for
        NN1, whose ``e`` is ``M ē2``; per rad/s for NN2, whose ``e`` is ``ē3``); 0 is the paper's law exactly.
    """

    n_in: int
    n_hidden: int
    n_out: int = 3
    activation: str = "sigmoid"
    gamma_w: float
    gamma_v: float
    w_max: float = 1e5
    v_max: float = 1e3
    a1: float
    a2: float
    zeta: tuple[float, ...]
    varsigma: float = 0.1
    v_init_scale: float = 0.5
    # σ = 10⁻³/s (forget in 1/σ ≈ 17 min), both networks. Measured on bluerov-helix (thrusters, noise on,
    # attitude feedback on) over an hour, norms ‖Ŵ1‖, ‖V̂1‖, ‖Ŵ2‖, ‖V̂2‖ at 15/30/45/60 min and the tracking:
    #   σ = 0:      3.5/4.2/5.2/7.1, 1.9/3.0/4.6/6.8, 6.3/7.6/8.1/8.5, 8.0→8.5 (‖V̂1‖ ramps 1.6/1000 s);
    #               RMSE ‖e2‖ 0.0136 m/s, p99 position error over the last half 0.0693 m, max 0.097 m
    #   σ = 3·10⁻⁴: ‖V̂1‖ 1.8/2.5/3.2/4.0 (still ramping); RMSE ‖e2‖ 0.0143, p99 0.0696 m, max 0.104 m
    #   σ = 10⁻³:   2.9/2.5/2.0/2.9, 1.7/2.0/2.1/2.2, 4.8/5.2/5.0/5.7, 7.9 flat;
    #               RMSE ‖e2‖ 0.0151, p99 0.0700 m, max 0.112 m
    #   σ = 3·10⁻³: ‖V̂1‖ 1.7 flat; RMSE ‖e2‖ 0.0162, p99 0.0708 m, max 0.123 m
    # (RMSE of the position error 0.066 m in all: the floor M ρ1/λ1.) 10⁻³ is the smallest that flattens
    # ‖V̂1‖ within the hour; it costs 11 % of ‖e2‖'s RMSE and next to nothing in the noise-free runs (no
    # number of Table 3 moves by more than 0.0005 for it; paper-mismatch keeps ‖Ŵ1‖ ≈ 88, its 20 % of extra
    # weight, learnt).
    # e-modification, κ‖e‖ (per network, as e's units differ), with Γ in front as Lewis et al. write it:
    # κ1 = 0.01, κ2 = 0.1 flattened everything but cost 47 % of ‖e2‖'s RMSE (it bleeds Ŵ1 ten times faster
    # than V̂1); κ2 = 0.1 on NN2 alone cost nothing but left ‖V̂1‖ ramping to 7.2.
    leakage: str = "sigma"
    leakage_gain: float = 1.0e-3

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation {self.activation!r} not in {ACTIVATIONS}")
        if self.leakage not in LEAKAGES:
            raise ValueError(f"leakage {self.leakage!r} not in {LEAKAGES}")
        if not (self.leakage_gain >= 0.0 and math.isfinite(self.leakage_gain)):
            raise ValueError(f"leakage_gain must be finite and ≥ 0 (got {self.leakage_gain!r})")
        if not (self.a2 > self.a1 > 0.0):
            raise ValueError(f"switching radii need a2 > a1 > 0 (got a1={self.a1}, a2={self.a2})")
        if len(self.zeta) != self.n_out:
            raise ValueError(f"zeta needs {self.n_out} entries (got {len(self.zeta)})")


@dataclass
class NNOutput:
    """What one evaluation gives: the switched estimate and what the update needs."""

    f_hat: np.ndarray  # (N3,) ϑ f̂ + (1−ϑ) δ
    f_nn: np.ndarray  # (N3,) Ŵᵀσ̂ (the network alone)
    theta: float  # ϑ(‖x‖)
    x: np.ndarray  # (N1+1,)
    sh: np.ndarray  # σ̂ (N2+1,)
    dsh_diag: np.ndarray  # σ'(z) (N2,)
    z: np.ndarray  # V̂ᵀx (N2,)


class MultilayerNN:
    """One network with explicit weight state ``W`` (N2+1, N3) and ``V`` (N1+1, N2)."""

    def __init__(self, cfg: NNConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.W = np.zeros((cfg.n_hidden + 1, cfg.n_out))
        self.V = rng.normal(0.0, cfg.v_init_scale, size=(cfg.n_in + 1, cfg.n_hidden))
        project_frobenius(self.V, cfg.v_max)
        self.V0: np.ndarray | None = None  #: V̂ at the first update, which the leakage pulls V̂ back to
        self._zeta = np.asarray(cfg.zeta, dtype=float)
        self._gamma_w = np.array(cfg.gamma_w)  # 0-d, see _HALF
        self._gamma_v = np.array(cfg.gamma_v)
        # ℓ = σ (constant) or κ‖e‖; no leakage at all (the paper's laws, bit for bit) when the gain is 0
        self._leak = cfg.leakage if cfg.leakage != "none" and cfg.leakage_gain > 0.0 else None

    def evaluate(self, x: np.ndarray, e: np.ndarray) -> NNOutput:
        """Switched estimate at input ``x`` (with leading 1) for error ``e`` (N3,)."""
        cfg = self.cfg
        z = self.V.T @ x
        s, ds = activation(cfg.activation, z)
        sh = np.empty(cfg.n_hidden + 1)
        sh[0] = 1.0
        sh[1:] = s
        f_nn = self.W.T @ sh
        theta = smooth_switch(math.sqrt(float(x @ x)), cfg.a1, cfg.a2)
        if theta < 1.0:
            f_hat = theta * f_nn + (1.0 - theta) * robust_term(self._zeta, e, cfg.varsigma)
        else:
            f_hat = f_nn
        return NNOutput(f_hat, f_nn, theta, x, sh, ds, z)

    def leakage(self, e: np.ndarray) -> float:
        """The leakage rate ``ℓ`` (1/s) for error ``e``: σ, κ‖e‖, or 0 (see the module docstring)."""
        if self._leak is None:
            return 0.0
        if self._leak == "sigma":
            return self.cfg.leakage_gain
        return self.cfg.leakage_gain * math.sqrt(float(e @ e))

    def rates(self, out: NNOutput, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unprojected ``(Ŵ̇, V̂̇)`` of eqs. (32)/(50)-(51) for error ``e``, leakage included."""
        Wdot, Vdot = self._gradients(out, e)
        leak = self.leakage(e)
        if leak > 0.0:
            Wdot -= leak * self.W
            if Vdot is not None and self.V0 is not None:
                Vdot -= leak * (self.V - self.V0)
        return Wdot, (np.zeros_like(self.V) if Vdot is None else Vdot)

    def _gradients(self, out: NNOutput, e: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The gradient parts ``(Γ_W z1 eᵀ, Γ_V x z2)``, with ``None`` for V̂ when Γ_V = 0 (V̂ fixed)."""
        th = out.theta
        # σ̂' V̂ᵀ x = [0, σ'(z) ⊙ z]
        z1 = out.sh.copy()
        z1[1:] -= out.dsh_diag * out.z
        if th != 1.0:  # (ϑ = 1 is the common case; × 1 is exact, so skipping it changes nothing)
            z1 *= th
        Wdot = self._gamma_w * z1[:, None] * e
        if self.cfg.gamma_v > 0.0:
            # z2 = ϑ eᵀ Ŵᵀ σ̂'  → (N2,): (Ŵ[1:] e) ⊙ σ'(z)
            z2 = self.W[1:, :] @ e
            if th != 1.0:
                z2 = th * z2
            z2 *= out.dsh_diag
            return Wdot, self._gamma_v * out.x[:, None] * z2
        return Wdot, None

    def update(self, out: NNOutput, e: np.ndarray, dt: float) -> tuple[float, float]:
        """One Euler step of the projected update laws with leakage; bounds hold exactly afterwards.

        The projection (eqs. 33, 34) acts on the gradient; the leakage is added after it (module docstring).
        Returns ``(tr(ŴᵀŴ), tr(V̂ᵀV̂))`` after the step (the squares of :meth:`norms`).
        """
        cfg = self.cfg
        Wdot, Vdot = self._gradients(out, e)
        leak = 0.0 if self._leak is None else min(self.leakage(e), 1.0 / dt)  # ℓ dt ≤ 1
        if leak > 0.0 and self.V0 is None:
            self.V0 = self.V.copy()
        step = projected_rate(self.W, Wdot, cfg.w_max)
        if leak > 0.0:  # − ℓ Ŵ
            step = step - leak * self.W
        step *= dt  # a temporary: dt × rate
        self.W += step
        w2 = _project_frobenius(self.W, cfg.w_max)
        if Vdot is None:
            return w2, float(np.vdot(self.V, self.V))
        step = projected_rate(self.V, Vdot, cfg.v_max)
        if leak > 0.0:  # − ℓ (V̂ − V̂₀)
            step = step - leak * (self.V - self.V0)
        step *= dt
        self.V += step
        return w2, _project_frobenius(self.V, cfg.v_max)

    def norms(self) -> tuple[float, float]:
        """``(‖Ŵ‖_F, ‖V̂‖_F)``."""
        return math.sqrt(float(np.vdot(self.W, self.W))), math.sqrt(float(np.vdot(self.V, self.V)))
