"""Multilayer-NN adaptive backstepping law for the underactuated AUV (paper §3, docs/design.md §4).

Frames: η in NED, v1/v2 in body FRD. Units: SI. Per step, with ``c = Rᵀ η̇_d``:

    e1  = Rᵀ (η1 − η_d)                                          (8)
    e2  = v1 − c + λ1 M⁻¹ e1 − ρ                                  (9, 11, 15, 19)
    A   = S(M ρ) + S(M c) − M S(c)
    Θ   = [u_x, u_z, A]                 (3×5)                     (23)
    ω_d = −L [Rᵀ W u_z − M Rᵀ η̈_d + λ1 (v1 − c) + λ2 M⁻¹ e2 + M⁻¹ e1 + f̂_n1]   (29)
    T   = ω_d[0:2],  v2d = ω_d[2:5]                               (30, 31)
    e3  = v2 − v2d                                                (35)
    τ   = −λ3 e3 − Aᵀ M e2 − f̂_n2 + I ν                           (49)

with ``W = m g − b`` the net weight (N, positive down in NED), the weighted right
inverse ``L = D² Θᵀ (Θ D² Θᵀ)⁻¹`` (``D = diag(T_ref, T_ref, ω_ref, ω_ref, ω_ref)``:
rates are expensive, so sway demand goes to yaw rate, not to a steady pitch
rate), and ``ν ≈ v̇2d`` the derivative state of a tracking differentiator on
``v2d``. Derivation check: with these choices
``M ė2 = −S(v2) M e2 − λ2 M⁻¹ e2 − M⁻¹ e1 + (f1 − f̂_n1) + A e3`` and
``I ė3 = −λ3 e3 − Aᵀ M e2 + (f2 − f̂_n2)``, the cross terms cancel in the
Lyapunov function ``½ e1ᵀe1 + ½ e2ᵀ M² e2 + ½ e3ᵀ I e3``.

Command filtering (``command_filter = True``; Farrell, Polycarpou, Sharma, Dong,
"Command filtered backstepping", IEEE TAC 54(6), 2009): the virtual control
``v2d`` passes through the ν differentiator with magnitude and rate limits
(``v2d_max``, ``v2d_rate_max``); ``e3 = v2 − v2d_c`` uses the filtered command and
ν its derivative. The parts of the error dynamics that the filter and the
actuators did not deliver drive compensating signals

    M ξ̇2 = −λ2 M⁻¹ ξ2 + A (v2d_c − v2d) + N (T_achieved − T)
    I ξ̇3 = −λ3 ξ3 + (τ_achieved − τ)

and the NNs adapt on the compensated errors ``ē2 = e2 − ξ2``, ``ē3 = e3 − ξ3``, so
they do not learn (wind up on) what saturation took away. ``T_achieved``,
``τ_achieved`` come from the mixer one period late (``wrench_error``).

Roll/pitch attitude feedback (``attitude_gain = (k_φ, k_θ)``; not in the paper): eqs. (29)–(31) leave roll
and pitch to themselves. The weighted inverse makes p_d, q_d ≈ 0 (rates are expensive in D), so a steady
moment the model lacks (a weak thruster, an offset centre of mass) leaves a steady rate error ``e3 ≈ f2 / λ3``
that the vehicle integrates into a tilt until NN2 has learnt the moment, and the paper's vehicle (no restoring
moment) has nothing else that levels it: measured with thrusters, the paper's law flies paper-helix at up to
15° of tilt, and paper-mismatch (a heave thruster 30 % weak) pitches to 24° and diverges at 51 s. The law adds
the reduced-attitude feedback ``δ = [−k_φ g_y, k_θ g_x, 0]`` (rad/s) to the rate demand, where ``g = Rᵀ u_z``
is the direction of gravity in the body (``[−sin θ, cos θ sin φ, cos θ cos φ]``, so ``δ ≈ [−k_φ φ, −k_θ θ, 0]``;
with ``ω = δ``, ``d/dt g_z = k_φ g_y² + k_θ g_x² ≥ 0``: the tilt falls whatever the heading, and no Euler angles
are involved). It is added in the null space of Θ, so the design's e2 dynamics are unchanged::

    ω_d = −L (bracket + A δ) + [0, 0, δ]        ⇒  Θ ω_d = −bracket     (Θ L = I)

i.e. the surge/heave thrusts take the part of the rate demand that would move e2 (at the path speed a pitch
rate turns the body-frame velocity: ``A δ`` is a heave force of ``(M_x (ρ1 + u) − M_z u) q``). ``v2d`` with δ
goes through the command filter as before, so ``e3 = v2 − v2d_c`` and τ (eq. 49) track it with ν its
derivative. Closed loop along one axis near level (``φ̇ = p``, ``I ṗ = τ + d``, eq. 49 with ν ≈ −k p):
``(s + k)(I s + λ3) φ = d``: the tilt decays at ``k`` (1/s), the rate loop is unchanged, and a step moment
``d`` leaves ``φ = d / (λ3 k)`` until NN2 has learnt ``d``. The rate-loop model of
:mod:`autopilot.core.stability` carries the attitude state when ``attitude_gain > 0``.

Passive roll or pitch (``VehicleModel.passive_dofs``; not in the paper): a vehicle without a moment about an
axis (the BlueROV2's VECTORED frame has no pitch authority) leaves that rotation to its restoring moment. Left
as above the law would ask for a rate and a moment there that nothing delivers: e3 about that axis never falls,
NN2 learns an ever larger moment (weights to their bound) and the attitude feedback winds up on a tilt it cannot
move. For each passive rate (p for roll, q for pitch) the law

* gives that rate zero weight in the right inverse, ``D² = diag(t², t², w_p², w_q², w²)`` with the passive
  entry 0: ``L = D² Θᵀ (Θ D² Θᵀ)⁻¹`` still solves ``Θ ω_d = −bracket`` (Θ L = I) with that rate's demand exactly
  0, the other rates and the thrusts taking its share (the pitch rate only moves the surge and heave rows of A,
  which the thrusts cover; the roll rate also moves the sway row, which is then left to the yaw rate alone:
  ``Θ D² Θᵀ`` is singular where ``A[1, 2] = M_y c_x − M_x (ρ1 + c_x)`` vanishes, at ``c_x = M_x ρ1/(M_y − M_x)``,
  0.46 m/s on bluerov2);
* drops that axis's attitude feedback (``k = 0`` there);
* demands no moment there (τ's entry 0) and counts no error there: e3's entry is 0 (the rate is the plant's own
  motion, not a tracking error), so NN2 neither learns from it (its update and robust term see a zero error)
  nor is its estimate used, and the compensating signal ξ3 there stays 0.

The rate still enters e2's dynamics through ``A e3`` as the motion the plant makes (a bounded disturbance on a
passively stable vehicle, which NN1 may learn). The stability analysis (:mod:`autopilot.core.stability`) has no
loop to close there. With ``passive_dofs = ()`` the law is the one above, bit for bit.

The same class gives the single-layer baselines (SLNN-S, SLNN-L) with
``gamma_v = 0`` (fixed random V̂, only Ŵ adapted).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.core.nn import MultilayerNN, NNConfig, NNOutput
from autopilot.core.td import TrackingDifferentiator
from autopilot.core.types import RefSample, StateEstimate


PASSIVE_RATES = ("roll", "pitch")
"""``VehicleModel.passive_dofs`` names, in the order of the rates they name (p, q)."""


@dataclass(frozen=True)
class VehicleModel:
    """What the law knows of the vehicle (may differ from the plant's truth).

    Attributes
    ----------
    M : (3,) tuple
        Diagonal of the mass matrix incl. added mass (kg).
    I : (3,) tuple
        Diagonal of the inertia matrix incl. added inertia (kg·m²).
    net_weight_N : float
        ``m g − b`` (N), positive when the vehicle is heavy (sinks in NED).
    passive_dofs : tuple of str
        ``"roll"`` and/or ``"pitch"``: rotations the vehicle leaves to its restoring moment (the vehicle file's
        ``passive_dofs``; module docstring, "Passive roll or pitch"). Empty: every rotation is controlled.
    """

    M: tuple[float, float, float]
    I: tuple[float, float, float]
    net_weight_N: float
    passive_dofs: tuple[str, ...] = ()


@dataclass(frozen=True)
class LawConfig:
    """Gains of the backstepping law (docs/design.md §4); the defaults are the shipped MLNN gains.

    This class is the one home of the default gains: ``LawConfig()`` is what the ``mlnn``
    controller flies (:func:`autopilot.core.controllers.default_law_config`), the baselines
    change only their estimation gains, and a scenario's ``[controller.*]`` tables override
    fields of it. The gains are tuned for the paper vehicle (README, "Gains").

    Attributes
    ----------
    lambda1, lambda2, lambda3 : float
        Control gains λ1 (kg/s), λ2 (kg²/s… as printed), λ3 (N·m·s/rad).
    rho : (3,) tuple
        ρ (m/s); ρ1 > 0 keeps ΘΘᵀ invertible. Sets the error floor ``e1 ≈ M ρ / λ1``.
    t_ref_N, w_ref_radps : float
        Weights of the right inverse L.
    nu_k : float
        Bandwidth (rad/s) of the tracking differentiator that gives ν ≈ v̇2d.
    command_filter : bool
        Command-filtered form (see the module docstring); False is the paper's form.
    v2d_max, v2d_rate_max : (3,) tuples
        Magnitude (rad/s) and rate (rad/s²) limits of the filtered ``v2d`` (body p, q, r).
    attitude_gain : (2,) tuple
        ``(k_φ, k_θ)`` (1/s): roll and pitch attitude feedback into the rate demand (module docstring);
        ``(0, 0)`` is the paper's law exactly.
    nn1, nn2 : NNConfig
        The two networks; the values they share (``w_max``, ``v_max``, ``varsigma`` …) are
        :class:`autopilot.core.nn.NNConfig`'s defaults.
    seed : int
        Seed of the random initial V̂.
    """

    lambda1: float = 32.0
    lambda2: float = 3.0e4
    lambda3: float = 2000.0
    rho: tuple[float, float, float] = (0.048, 0.0, 0.0)
    t_ref_N: float = 1000.0
    w_ref_radps: float = 0.1
    nu_k: float = 100.0
    # Command filter on v2d: roll/pitch rates within ±1 rad/s and ±3 rad/s², yaw rate within ±10 rad/s
    # and ±10 rad/s² (the paper vehicle's 150 N·m of yaw moment gives 11 rad/s²). They never engage on
    # paper-helix; on the far starts they stop the yaw bursts that diverged (README).
    command_filter: bool = True
    v2d_max: tuple[float, float, float] = (1.0, 1.0, 10.0)
    v2d_rate_max: tuple[float, float, float] = (3.0, 3.0, 10.0)
    # Attitude feedback k_φ = k_θ = 1/s: the tilt decays with a 1 s time constant, far below the rate loop
    # (λ3/I ≈ 100–150 rad/s on the paper vehicle, 36 rad/s on bluerov); the rate loops' gain margin moves
    # from 1.405 to 1.404 (paper, 50 ms lag) and the bluerov delay margin from 34.5 to 33.2 ms, while k itself
    # could grow about 80-fold (autopilot.core.stability; tests/test_attitude_hold.py). Measured with
    # thrusters: paper-mismatch no longer diverges (tilt ≤ 0.32° over 600 s), a 50 N·m step moment tilts
    # paper-helix 1.7° instead of 11.6° (tests/test_attitude_hold.py). k = 2/s halves the steady tilt
    # d/(λ3 k), but under that step it ran the thrusters saturated 99 % of the time (a yaw limit cycle).
    attitude_gain: tuple[float, float] = (1.0, 1.0)
    # Estimation gains Γ_W1 = 10, Γ_V1 = 1, Γ_W2 = 5, Γ_V2 = 0.5. Larger Γ_W (100–300) gave slightly
    # smaller ideal-actuator errors but adapted violently on the initial e2 = −ρ (f̂1 spikes of ±60 N in
    # the first second), which through lagged, limited thrusters diverged within seconds (README).
    nn1: NNConfig = field(
        default_factory=lambda: NNConfig(
            n_in=3, n_hidden=3, gamma_w=10.0, gamma_v=1.0, a1=20.0, a2=30.0, zeta=(100.0, 100.0, 100.0),
        )
    )
    nn2: NNConfig = field(
        default_factory=lambda: NNConfig(
            n_in=24, n_hidden=10, gamma_w=5.0, gamma_v=0.5, a1=200.0, a2=300.0, zeta=(50.0, 50.0, 50.0),
        )
    )
    seed: int = 0


@dataclass
class LawDiagnostics:
    """Per-step record of the law (body frame, SI)."""

    e1: np.ndarray
    e2: np.ndarray
    e3: np.ndarray
    f1_hat: np.ndarray
    f2_hat: np.ndarray
    theta1: float
    theta2: float
    w1_norm: float
    v1_norm: float
    w2_norm: float
    v2_norm: float
    v2d: np.ndarray
    nu: np.ndarray
    v2d_c: np.ndarray | None = None
    xi2: np.ndarray | None = None
    xi3: np.ndarray | None = None

_ONE = np.ones(1)


def _floats(a) -> list:
    """The entries of a 1-D array (or sequence) as a list of Python floats."""
    return a.tolist() if type(a) is np.ndarray and a.dtype == np.float64 else np.asarray(a, dtype=float).tolist()


def _solve_sym3(G, b) -> list:
    """Solve ``G y = b`` for a symmetric positive definite 3×3 ``G`` (adjugate formula).

    ``G`` is indexed ``G[i][j]`` (nested lists or an array; only the upper triangle
    is read), ``b`` has 3 entries. The determinant is a numpy scalar, so a singular
    ``G`` gives inf/nan entries (caught downstream as a non-finite wrench) instead
    of a ``ZeroDivisionError``.
    """
    g00, g01, g02 = G[0][0], G[0][1], G[0][2]
    g11, g12, g22 = G[1][1], G[1][2], G[2][2]
    c00 = g11 * g22 - g12 * g12
    c01 = g02 * g12 - g01 * g22
    c02 = g01 * g12 - g02 * g11
    c11 = g00 * g22 - g02 * g02
    c12 = g01 * g02 - g00 * g12
    c22 = g00 * g11 - g01 * g01
    det = np.float64(g00 * c00 + g01 * c01 + g02 * c02)
    b0, b1, b2 = b
    return [
        (c00 * b0 + c01 * b1 + c02 * b2) / det,
        (c01 * b0 + c11 * b1 + c12 * b2) / det,
        (c02 * b0 + c12 * b1 + c22 * b2) / det,
    ]


def _retune_nn(nn: MultilayerNN, cfg: NNConfig) -> None:
    """Fly ``nn`` with the gains and bounds of ``cfg`` (same sizes; :meth:`NNBacksteppingLaw.set_gains`): the
    adaptation gains, the leakage gain and the projection bounds, as :class:`MultilayerNN` derives them at
    construction. The weights are kept (a bound below them is the caller's to refuse: the next update would
    project them, a step in the estimate)."""
    nn.cfg = cfg
    nn._gamma_w = np.array(cfg.gamma_w)
    nn._gamma_v = np.array(cfg.gamma_v)
    nn._leak = cfg.leakage if cfg.leakage != "none" and cfg.leakage_gain > 0.0 else None


class NNBacksteppingLaw:
    """The control law with explicit state (NN weights, ν differentiator).

    Parameters
    ----------
    model : VehicleModel
    cfg : LawConfig
    dt : float
        Control period (s), fixed.
    """

    name = "mlnn"

    def __init__(self, model: VehicleModel, cfg: LawConfig, dt: float):
        self.model = model
        self.cfg = cfg
        self.dt = dt
        rng = np.random.default_rng(cfg.seed)
        if cfg.nn1.n_in != 3 or cfg.nn1.n_out != 3:
            raise ValueError("NN1 takes x1 = [1, v1] (n_in = 3) and gives f1 (n_out = 3)")
        n_x2 = (cfg.nn1.n_hidden + 1) * 3 + cfg.nn1.n_hidden + 9
        if cfg.nn2.n_in != n_x2 or cfg.nn2.n_out != 3:
            raise ValueError(f"NN2 takes x2 of {n_x2} entries (n_in = {n_x2}) for NN1 with {cfg.nn1.n_hidden} hidden")
        self.nn1 = MultilayerNN(cfg.nn1, rng)
        self.nn2 = MultilayerNN(cfg.nn2, rng)
        self.td_nu = TrackingDifferentiator.create(cfg.nu_k, 3, dt)
        self._M = np.asarray(model.M, dtype=float)
        self._I = np.asarray(model.I, dtype=float)
        self._rho = np.asarray(cfg.rho, dtype=float)
        self._t2 = cfg.t_ref_N**2
        self._w2 = cfg.w_ref_radps**2
        self._Mrho = self._M * self._rho
        self._vmax = np.asarray(cfg.v2d_max, float)
        self._amax = np.asarray(cfg.v2d_rate_max, float)
        self._vmax_f, self._amax_f = tuple(self._vmax.tolist()), tuple(self._amax.tolist())
        k_att = tuple(float(k) for k in cfg.attitude_gain)
        if len(k_att) != 2 or not all(k >= 0.0 and math.isfinite(k) for k in k_att):
            raise ValueError(f"attitude_gain needs two finite gains ≥ 0 (got {cfg.attitude_gain!r})")
        passive = tuple(model.passive_dofs)
        unknown = [d for d in passive if d not in PASSIVE_RATES]
        if unknown:
            raise ValueError(f"passive_dofs {unknown} unknown (known: {', '.join(PASSIVE_RATES)})")
        #: indices into [p, q, r] of the passive rates (module docstring, "Passive roll or pitch")
        self.passive_rates = tuple(i for i, d in enumerate(PASSIVE_RATES) if d in passive)
        # weights of [p, q, r] in the right inverse (None: all 1, the expressions below as without passive DOFs)
        self._rate_w = None if not self.passive_rates else np.array(
            [0.0 if i in self.passive_rates else 1.0 for i in range(3)])
        k_att = tuple(0.0 if i in self.passive_rates else k for i, k in enumerate(k_att))
        self._k_att = k_att if any(k_att) else None  # None: the paper's law, bit for bit
        self.xi2 = np.zeros(3)
        self.xi3 = np.zeros(3)
        self.gain_scale = (1.0, 1.0)  #: (k2, k3): λ2 and λ3 in use are cfg.lambda2·k2, cfg.lambda3·k3
        self._set_lambdas(cfg.lambda2, cfg.lambda3)
        # The per-step arithmetic on 3-vectors runs on Python floats: the same IEEE
        # operations in the same order as the array expressions quoted in step()
        # (bit-identical results), without numpy's per-call cost, which dominates at
        # this size. Matrix products stay numpy (BLAS rounds differently from a sum).
        self._Mf = tuple(self._M.tolist())
        self._If = tuple(self._I.tolist())
        self._rhof = tuple(self._rho.tolist())
        self._Mrhof = tuple(self._Mrho.tolist())

    def _set_lambdas(self, lambda2: float, lambda3: float) -> None:
        """λ2, λ3 in use, and the exact one-period decay of the compensating filters ξ2, ξ3 they set."""
        self._l2, self._l3 = lambda2, lambda3
        dt = self.dt
        self._k2 = np.exp(-dt * lambda2 / self._M**2)
        self._g2 = (1.0 - self._k2) / (lambda2 / self._M)  # input (N) → ξ2 (m/s) gain over dt
        self._k3 = np.exp(-dt * lambda3 / self._I)
        self._g3 = (1.0 - self._k3) / lambda3
        self._k2f, self._g2f = tuple(self._k2.tolist()), tuple(self._g2.tolist())
        self._k3f, self._g3f = tuple(self._k3.tolist()), tuple(self._g3.tolist())

    def set_gain_scale(self, k2: float, k3: float) -> None:
        """Fly with ``λ2·k2`` and ``λ3·k3`` (the gain schedule, autopilot/core/schedule.py).

        The NN weights, their projection bounds and the compensating signals' states carry over: only the
        gains and the decay of ξ2, ξ3 (which follow λ2, λ3) change. ``(1, 1)`` is the configured gains exactly.
        """
        if not (0.0 < k2 <= 1.0 and 0.0 < k3 <= 1.0):
            raise ValueError(f"gain factors must be in (0, 1] (got k2={k2!r}, k3={k3!r})")
        if (k2, k3) == self.gain_scale:
            return
        self.gain_scale = (float(k2), float(k3))
        c = self.cfg
        self._set_lambdas(c.lambda2 if k2 == 1.0 else c.lambda2 * k2, c.lambda3 if k3 == 1.0 else c.lambda3 * k3)

    LIVE_FIELDS = ("lambda1", "lambda2", "lambda3", "rho", "nu_k", "v2d_max", "v2d_rate_max", "attitude_gain")
    """:class:`LawConfig` fields :meth:`set_gains` may change (and of ``nn1``/``nn2``: :data:`LIVE_NN_FIELDS`)."""
    LIVE_NN_FIELDS = ("gamma_w", "gamma_v", "leakage_gain", "w_max", "v_max")

    def set_gains(self, cfg: LawConfig) -> None:
        """Fly with ``cfg`` from the next step on: a live parameter change (:mod:`autopilot.params`).

        ``cfg`` may differ from the configuration in use only in :data:`LIVE_FIELDS` and, of the networks,
        :data:`LIVE_NN_FIELDS` (anything else, the sizes, the command-filter form, the seed, changes what the
        law is: a ``ValueError``). The states carry over: the NN weights, ξ2, ξ3, and the ν differentiator's
        state (its bandwidth changes, its output and derivative do not jump). The gain schedule's factors stay
        (λ2, λ3 in use are ``cfg.lambda2·k2``, ``cfg.lambda3·k3``). A step in λ1, λ2, λ3, ρ or the limits is a
        step in the command: the caller ramps them (autopilot/params/store.py). Not called: nothing changes.
        """
        old = self.cfg
        live = set(self.LIVE_FIELDS) | {"nn1", "nn2"}
        for f in dataclasses.fields(LawConfig):
            if f.name not in live and getattr(cfg, f.name) != getattr(old, f.name):
                raise ValueError(f"{f.name} cannot change while the law runs")
        for key in ("nn1", "nn2"):
            a, b = getattr(old, key), getattr(cfg, key)
            for f in dataclasses.fields(NNConfig):
                if f.name not in self.LIVE_NN_FIELDS and getattr(a, f.name) != getattr(b, f.name):
                    raise ValueError(f"{key}.{f.name} cannot change while the law runs")
        k_att = tuple(float(k) for k in cfg.attitude_gain)
        if len(k_att) != 2 or not all(k >= 0.0 and math.isfinite(k) for k in k_att):
            raise ValueError(f"attitude_gain needs two finite gains ≥ 0 (got {cfg.attitude_gain!r})")
        if not cfg.rho[0] > 0.0:
            raise ValueError(f"rho[0] must be > 0 (ΘΘᵀ invertible; got {cfg.rho[0]!r})")
        self.cfg = cfg
        if cfg.rho != old.rho:
            self._rho = np.asarray(cfg.rho, dtype=float)
            self._Mrho = self._M * self._rho
            self._rhof = tuple(self._rho.tolist())
            self._Mrhof = tuple(self._Mrho.tolist())
        if cfg.v2d_max != old.v2d_max or cfg.v2d_rate_max != old.v2d_rate_max:
            self._vmax = np.asarray(cfg.v2d_max, float)
            self._amax = np.asarray(cfg.v2d_rate_max, float)
            self._vmax_f, self._amax_f = tuple(self._vmax.tolist()), tuple(self._amax.tolist())
        if cfg.attitude_gain != old.attitude_gain:
            k_att = tuple(0.0 if i in self.passive_rates else k for i, k in enumerate(k_att))
            self._k_att = k_att if any(k_att) else None
        if cfg.nu_k != old.nu_k:  # same state (xf, xm), new bandwidth
            self.td_nu.k = np.broadcast_to(np.asarray(cfg.nu_k, dtype=float), self.td_nu.k.shape).copy()
            self.td_nu._build()
        if (cfg.lambda2, cfg.lambda3) != (old.lambda2, old.lambda3):
            k2, k3 = self.gain_scale
            self._set_lambdas(cfg.lambda2 if k2 == 1.0 else cfg.lambda2 * k2,
                              cfg.lambda3 if k3 == 1.0 else cfg.lambda3 * k3)
        for key in ("nn1", "nn2"):
            b = getattr(cfg, key)
            if b != getattr(old, key):
                _retune_nn(getattr(self, key), b)

    def _A(self, c) -> np.ndarray:
        """``A = S(Mρ) + S(Mc) − M S(c)`` (3×3), written out with ``a = M(ρ + c)``."""
        M0, M1, M2 = self._Mf
        a0, a1, a2 = [mr + m * ci for mr, m, ci in zip(self._Mrhof, self._Mf, c)]  # Mρ + M c
        c0, c1, c2 = c
        return np.array(
            [
                0.0, -a2 + M0 * c2, a1 - M0 * c1,
                a2 - M1 * c2, 0.0, -a0 + M1 * c0,
                -a1 + M2 * c1, a0 - M2 * c0, 0.0,
            ]
        ).reshape(3, 3)

    def step(
        self, est: StateEstimate, ref: RefSample, adapt: bool = True, wrench_error: np.ndarray | None = None
    ) -> tuple[np.ndarray, LawDiagnostics]:
        """One control step.

        Parameters
        ----------
        est : StateEstimate
            Filtered state.
        ref : RefSample
            Reference at this step.
        adapt : bool
            False freezes the NN updates (the "freeze" anti-windup).
        wrench_error : (5,) array, optional
            Previous period's achieved − commanded wrench (command-filtered form only).

        Returns
        -------
        wrench : (5,) array
            ``[T_x, T_z, τ_x, τ_y, τ_z]`` (N, N, N·m, N·m, N·m), body FRD.
        diag : LawDiagnostics
        """
        # Names ending in _v are arrays (for matrix products and the NNs); the others
        # are lists of floats, combined component-wise as the quoted array expression.
        cfg, dt = self.cfg, self.dt
        M, I, rho = self._Mf, self._If, self._rhof
        l1, l2, l3 = cfg.lambda1, self._l2, self._l3
        R = est.R
        Rt = R.T
        c_v = Rt @ ref.deta_d
        e1_v = Rt @ (est.eta1 - ref.eta_d)
        c, e1 = c_v.tolist(), e1_v.tolist()
        v1 = _floats(est.v1)
        # e2 = v1 − c + λ1 e1 / M − ρ
        e2 = [v - ci + l1 * ei / m - r for v, ci, ei, m, r in zip(v1, c, e1, M, rho)]
        Me2_v = np.array([m * e for m, e in zip(M, e2)])
        A = self._A(c)

        out1 = self.nn1.evaluate(np.array([1.0, *v1]), Me2_v)  # x1 = [1, v1]

        # bracket = W Rᵀ[:, 2] − M (Rᵀ η̈_d) + λ1 (v1 − c) + λ2 e2 / M + e1 / M + f̂_n1
        acc = (Rt @ ref.ddeta_d).tolist()
        wn = self.model.net_weight_N
        g_b = R[2].tolist()  # Rᵀ u_z: gravity's direction in the body
        bracket = [
            wn * r - m * a + l1 * (v - ci) + l2 * e / m + ee / m + f
            for r, m, a, v, ci, e, ee, f in zip(g_b, M, acc, v1, c, e2, e1, out1.f_hat.tolist())
        ]
        if self._k_att is not None:
            # attitude feedback δ = [−k_φ g_y, k_θ g_x, 0] in the null space of Θ: bracket + A δ, then + δ
            d_p, d_q = -self._k_att[0] * g_b[1], self._k_att[1] * g_b[0]
            Al = A.tolist()
            bracket = [b + row[0] * d_p + row[1] * d_q for b, row in zip(bracket, Al)]
        # ω_d = −L bracket with L = D²Θᵀ(ΘD²Θᵀ)⁻¹, Θ = [u_x, u_z, A], D² = diag(t², t², w², w², w²):
        # G = ΘD²Θᵀ = t² diag(1, 0, 1) + w² A Aᵀ (symmetric, invertible when ρ1 > 0).
        t2, w2 = self._t2, self._w2
        Aw = A if self._rate_w is None else A * self._rate_w  # A D_ω² / w² (passive rates' columns 0)
        AAt = (Aw @ A.T).tolist()
        G = [
            [w2 * AAt[0][0] + t2, w2 * AAt[0][1], w2 * AAt[0][2]],
            [None, w2 * AAt[1][1], w2 * AAt[1][2]],
            [None, None, w2 * AAt[2][2] + t2],
        ]
        y = _solve_sym3(G, bracket)
        T = [-t2 * y[0], -t2 * y[2]]
        v2d_v = -w2 * (Aw.T @ np.array(y))
        if self._k_att is not None:
            v2d_v[0] += d_p
            v2d_v[1] += d_q
        if cfg.command_filter:
            v2d_c_v, nu_v = self.td_nu.step_limited_floats(v2d_v.tolist(), self._vmax_f, self._amax_f)
            e3_v = est.v2 - v2d_c_v
            for i in self.passive_rates:  # not a tracking error: the plant's own motion
                e3_v[i] = 0.0
            e3 = e3_v.tolist()
            u2 = (A @ (v2d_c_v - v2d_v)).tolist()
            u3 = (0.0, 0.0, 0.0)
            if wrench_error is not None:
                we = _floats(wrench_error)
                u2[0] += we[0]
                u2[2] += we[1]
                u3 = we[2:]
                for i in self.passive_rates:  # no moment was asked there: nothing to compensate
                    u3[i] = 0.0
            # ξ2 = k2 ξ2 + g2 u2,  ξ3 = k3 ξ3 + g3 u3
            xi2 = [k * x + g * u for k, x, g, u in zip(self._k2f, self.xi2.tolist(), self._g2f, u2)]
            xi3 = [k * x + g * u for k, x, g, u in zip(self._k3f, self.xi3.tolist(), self._g3f, u3)]
            self.xi2, self.xi3 = np.array(xi2), np.array(xi3)
            e_adapt1 = np.array([m * (e - x) for m, e, x in zip(M, e2, xi2)])  # M (e2 − ξ2)
            e_adapt2 = np.array([e - x for e, x in zip(e3, xi3)])  # e3 − ξ3
        else:
            v2d_c_v = v2d_v
            _, nu_v = self.td_nu.step(v2d_v)
            e3_v = est.v2 - v2d_v
            for i in self.passive_rates:
                e3_v[i] = 0.0
            e3 = e3_v.tolist()
            e_adapt1, e_adapt2 = Me2_v, e3_v

        x2 = self._x2(out1, est, c_v)
        out2 = self.nn2.evaluate(x2, e3_v)
        # τ = −λ3 e3 − Aᵀ M e2 − f̂_n2 + I ν
        tau = [
            -l3 * e - a - f + i * n
            for e, a, f, i, n in zip(e3, (A.T @ Me2_v).tolist(), out2.f_hat.tolist(), I, nu_v.tolist())
        ]
        for i in self.passive_rates:  # no moment about a passive axis
            tau[i] = 0.0

        if adapt:  # the updates give the squared norms of the new weights
            w1n, v1n = map(math.sqrt, self.nn1.update(out1, e_adapt1, dt))
            w2n, v2n = map(math.sqrt, self.nn2.update(out2, e_adapt2, dt))
        else:
            w1n, v1n = self.nn1.norms()
            w2n, v2n = self.nn2.norms()
        wrench = np.array(T + tau)
        diag = LawDiagnostics(  # positional (cheaper), in field order
            e1_v, np.array(e2), e3_v, out1.f_hat, out2.f_hat,  # e1, e2, e3, f1_hat, f2_hat
            out1.theta, out2.theta, w1n, v1n, w2n, v2n,  # theta1, theta2, w1_norm, v1_norm, w2_norm, v2_norm
            v2d_v, nu_v, v2d_c_v, self.xi2.copy(), self.xi3.copy(),  # v2d, nu, v2d_c, xi2, xi3
        )
        return wrench, diag

    def _x2(self, out1: NNOutput, est: StateEstimate, c: np.ndarray) -> np.ndarray:
        """NN2 input ``[1, vec(Ŵ1), σ'(V̂1ᵀx1), v1, v2, Rᵀη̇_d]`` (25 with defaults)."""
        return np.concatenate((_ONE, self.nn1.W.ravel(), out1.dsh_diag, est.v1, est.v2, c))

    def reset_signals(self) -> None:
        """The law's signals back to their state at construction (a re-engage after a FAILSAFE): the command
        filter ν and the compensating filters ξ2, ξ3. The NN weights are kept."""
        self.td_nu = TrackingDifferentiator.create(self.cfg.nu_k, 3, self.dt)
        self.xi2 = np.zeros(3)
        self.xi3 = np.zeros(3)

    def weights_within_bounds(self) -> bool:
        """True when every ``tr(ŴᵀŴ) ≤ W_m`` and ``tr(V̂ᵀV̂) ≤ V_m`` holds."""
        ok = True
        for nn in (self.nn1, self.nn2):
            ok &= float(np.vdot(nn.W, nn.W)) <= nn.cfg.w_max
            ok &= float(np.vdot(nn.V, nn.V)) <= nn.cfg.v_max
        return bool(ok)
