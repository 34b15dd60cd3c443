"""Multilayer neural-network approximator with smooth switching and projection.

Paper eqs. (24)–(34) for NN1 and (44)–(51) for NN2, in the form of docs/design.md §4:

* network ``f̂ = Ŵᵀ σ̂(V̂ᵀ x)``, ``x = [1, …]`` (N1+1), ``V̂`` (N1+1, N2),
  ``σ̂ = [1, σ(z)ᵀ]ᵀ`` (N2+1, bias first), ``Ŵ`` (N2+1, N3);
* switched estimate ``f̂_n = ϑ(‖x‖) f̂ + (1 − ϑ(‖x‖)) δ``,
  ``δ_i = ζ_i tanh(ζ_i e_i / ς)`` where ``e`` is the error the estimate is
  multiplied with in the Lyapunov derivative (``M e2`` for NN1, ``e3`` for NN2);
* updates ``Ŵ̇ = Γ_W z1 eᵀ``, ``z1 = ϑ (σ̂ − σ̂' V̂ᵀ x)``;
  ``V̂̇ = Γ_V x z2``, ``z2 = ϑ eᵀ Ŵᵀ σ̂'``; with the boundary projection of
  eqs. (33), (34) and a final radial projection so that
  ``tr(ŴᵀŴ) ≤ W_m`` and ``tr(V̂ᵀV̂) ≤ V_m`` hold exactly after every discrete step.

All functions are pure; :class:`MultilayerNN` keeps its weights as explicit state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ACTIVATIONS = ("sigmoid", "tanh", "rbf")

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

    def __post_init__(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation {self.activation!r} not in {ACTIVATIONS}")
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
        self._zeta = np.asarray(cfg.zeta, dtype=float)
        self._gamma_w = np.array(cfg.gamma_w)  # 0-d, see _HALF
        self._gamma_v = np.array(cfg.gamma_v)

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

    def rates(self, out: NNOutput, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unprojected ``(Ŵ̇, V̂̇)`` of eqs. (32)/(50)-(51) for error ``e``."""
        Wdot, Vdot = self._rates(out, e)
        return Wdot, (np.zeros_like(self.V) if Vdot is None else Vdot)

    def _rates(self, out: NNOutput, e: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`rates` with ``V̂̇ = None`` when Γ_V = 0 (V̂ fixed)."""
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
        """One Euler step of the projected update laws; bounds hold exactly afterwards.

        Returns ``(tr(ŴᵀŴ), tr(V̂ᵀV̂))`` after the step (the squares of :meth:`norms`).
        """
        cfg = self.cfg
        Wdot, Vdot = self._rates(out, e)
        step = projected_rate(self.W, Wdot, cfg.w_max)
        step *= dt  # a temporary: dt × rate
        self.W += step
        w2 = _project_frobenius(self.W, cfg.w_max)
        if Vdot is None:
            return w2, float(np.vdot(self.V, self.V))
        step = projected_rate(self.V, Vdot, cfg.v_max)
        step *= dt
        self.V += step
        return w2, _project_frobenius(self.V, cfg.v_max)

    def norms(self) -> tuple[float, float]:
        """``(‖Ŵ‖_F, ‖V̂‖_F)``."""
        return math.sqrt(float(np.vdot(self.W, self.W))), math.sqrt(float(np.vdot(self.V, self.V)))
