"""``FastNNLaw``: the NN backstepping law on the compiled kernels, a drop-in for ``NNBacksteppingLaw``.

The step is :func:`autopilot.core.kernels.law.law_step` on flat arrays (``P`` parameters, ``S`` state; layouts in
that module's docstring); this class is the reference law's interface around it: ``step(est, ref, adapt,
wrench_error) -> (wrench, diag)``, ``cfg``, ``model``, ``dt``, ``name``, ``passive_rates``, ``gain_scale``,
``set_gain_scale``, ``set_gains``, ``reset_signals``, ``weights_within_bounds``, ``nn1``/``nn2`` (``W``, ``V``,
``V0``, ``cfg``, ``norms()``: views of the weights in ``S``), ``xi2``, ``xi3``.

Configuration is the reference's own code: the fast law keeps a private copy of the reference law it was built
from (``_conf``) for its configuration only (never stepped; its weights and signals are not read after
construction). ``set_gains`` and ``set_gain_scale`` run the reference's methods on it (the same validation, the
same derived constants) and copy the constants into ``P``; the state in ``S`` carries over as the reference's does.

Importing this module imports numba (the live loop imports it only with ``engine = "fast"``); the kernels are
compiled on first use and cached on disk (``cache=True``).
"""
from __future__ import annotations

import copy
import math

import numpy as np

from autopilot.core.kernels import law as K
from autopilot.core.law import LawConfig, LawDiagnostics, NNBacksteppingLaw, VehicleModel
from autopilot.core.types import RefSample, StateEstimate

_law_step = K.law_step


def _field(name: str, lo: int, n: int):
    if n == 1:
        return property(lambda self: float(self._d[lo]), doc=f"``{name}`` (a float)")
    return property(lambda self: self._d[lo:lo + n], doc=f"``{name}`` ({n},), a view of the step's diagnostics")


class FastLawDiagnostics(LawDiagnostics):
    """:class:`~autopilot.core.law.LawDiagnostics` of one fast step: the same fields, read from the kernel's
    diagnostics array (``D_*`` of :mod:`autopilot.core.kernels.law`; a new array each step, never reused), so
    making one costs a single attribute. The vectors are views of that array; the scalars Python floats."""

    __slots__ = ("_d",)

    def __init__(self, d: np.ndarray):  # noqa: D107 (the dataclass fields are properties here)
        self._d = d

    e1 = _field("e1", K.D_E1, 3)
    e2 = _field("e2", K.D_E2, 3)
    e3 = _field("e3", K.D_E3, 3)
    f1_hat = _field("f1_hat", K.D_F1, 3)
    f2_hat = _field("f2_hat", K.D_F2, 3)
    theta1 = _field("theta1", K.D_TH1, 1)
    theta2 = _field("theta2", K.D_TH2, 1)
    w1_norm = _field("w1_norm", K.D_W1N, 1)
    v1_norm = _field("v1_norm", K.D_V1N, 1)
    w2_norm = _field("w2_norm", K.D_W2N, 1)
    v2_norm = _field("v2_norm", K.D_V2N, 1)
    v2d = _field("v2d", K.D_V2D, 3)
    nu = _field("nu", K.D_NU, 3)
    v2d_c = _field("v2d_c", K.D_V2DC, 3)
    xi2 = _field("xi2", K.D_XI2, 3)
    xi3 = _field("xi3", K.D_XI3, 3)


class FastNN:
    """One network's weights as the reference's :class:`~autopilot.core.nn.MultilayerNN` shows them: ``W``
    (N2+1, 3) and ``V`` (N1+1, N2) are views of the fast law's state made on each access (so a copied or
    unpickled law's views are its own), assigning copies into it; ``V0`` a copy (None until the leakage first set
    it); ``cfg`` the configuration in use."""

    def __init__(self, law: "FastNNLaw", key: str, w: int, v: int, v0: int, flag: int):
        self._law, self._key, self._flag = law, key, flag
        c = getattr(law.cfg, key)
        self._w, self._v, self._v0 = w, v, v0
        self._wshape = (c.n_hidden + 1, c.n_out)
        self._vshape = (c.n_in + 1, c.n_hidden)

    @property
    def cfg(self):
        return getattr(self._law.cfg, self._key)

    @property
    def W(self) -> np.ndarray:
        return self._law._S[self._w:self._v].reshape(self._wshape)

    @W.setter
    def W(self, value) -> None:
        self.W[...] = np.broadcast_to(np.asarray(value, float), self._wshape)

    @property
    def V(self) -> np.ndarray:
        return self._law._S[self._v:self._v0].reshape(self._vshape)

    @V.setter
    def V(self, value) -> None:
        self.V[...] = np.broadcast_to(np.asarray(value, float), self._vshape)

    @property
    def V0(self) -> np.ndarray | None:
        if self._law._S[self._flag] == 0.0:
            return None
        n = self._vshape[0] * self._vshape[1]
        return self._law._S[self._v0:self._v0 + n].reshape(self._vshape).copy()

    def norms(self) -> tuple[float, float]:
        """``(‖Ŵ‖_F, ‖V̂‖_F)``."""
        W, V = self.W, self.V
        return math.sqrt(float(np.vdot(W, W))), math.sqrt(float(np.vdot(V, V)))


class FastNNLaw:
    """The NN backstepping law on compiled kernels (module docstring). Same constructor as
    :class:`~autopilot.core.law.NNBacksteppingLaw`; :meth:`from_reference` starts from an existing one."""

    name = "mlnn"
    LIVE_FIELDS = NNBacksteppingLaw.LIVE_FIELDS
    LIVE_NN_FIELDS = NNBacksteppingLaw.LIVE_NN_FIELDS

    def __init__(self, model: VehicleModel, cfg: LawConfig, dt: float):
        self._init_from(NNBacksteppingLaw(model, cfg, dt))

    @classmethod
    def from_reference(cls, law: NNBacksteppingLaw) -> "FastNNLaw":
        """A fast law in the state of ``law`` now (weights, V̂₀, ν, ξ2, ξ3, gain scale, configuration, name); the
        two share no state afterwards."""
        self = cls.__new__(cls)
        self._init_from(law)
        return self

    def _init_from(self, law: NNBacksteppingLaw) -> None:
        self._conf = copy.deepcopy(law)  # configuration only (module docstring)
        self.name = law.name
        self._P = K.pack_params(self._conf)
        self._S = K.pack_state(law, self._P)
        c = law.cfg
        o = K.nn_offsets(c.nn1.n_in, c.nn1.n_hidden, c.nn2.n_in, c.nn2.n_hidden)
        self.nn1 = FastNN(self, "nn1", o[0], o[1], o[2], K.S_V0SET1)
        self.nn2 = FastNN(self, "nn2", o[3], o[4], o[5], K.S_V0SET2)
        self._zero5 = np.zeros(5)

    # ------------------------------------------------------------------ what the reference law shows
    @property
    def cfg(self) -> LawConfig:
        return self._conf.cfg

    @property
    def model(self) -> VehicleModel:
        return self._conf.model

    @property
    def dt(self) -> float:
        return self._conf.dt

    @property
    def passive_rates(self) -> tuple[int, ...]:
        return self._conf.passive_rates

    @property
    def gain_scale(self) -> tuple[float, float]:
        """``(k2, k3)``: λ2 and λ3 in use are cfg.lambda2·k2, cfg.lambda3·k3."""
        return self._conf.gain_scale

    @property
    def xi2(self) -> np.ndarray:
        return self._S[K.S_XI2:K.S_XI2 + 3].copy()

    @property
    def xi3(self) -> np.ndarray:
        return self._S[K.S_XI3:K.S_XI3 + 3].copy()

    @property
    def params(self) -> np.ndarray:
        """``P`` (read only for callers: change it through :meth:`set_gains`, :meth:`set_gain_scale`)."""
        return self._P

    @property
    def state(self) -> np.ndarray:
        """``S``, updated in place by every step (a fused loop may step it with :func:`law_step` directly)."""
        return self._S

    # ------------------------------------------------------------------ the step
    def step(self, est: StateEstimate, ref: RefSample, adapt: bool = True,
             wrench_error: np.ndarray | None = None) -> tuple[np.ndarray, FastLawDiagnostics]:
        """:meth:`autopilot.core.law.NNBacksteppingLaw.step` (the fields of ``est``, ``ref`` and ``wrench_error``
        as float64 arrays)."""
        w = np.empty(5)
        d = np.empty(K.D_SIZE)
        if wrench_error is None:
            _law_step(self._P, self._S, est.eta1, est.R, est.v1, est.v2, ref.eta_d, ref.deta_d, ref.ddeta_d,
                      self._zero5, False, bool(adapt), w, d)
        else:
            _law_step(self._P, self._S, est.eta1, est.R, est.v1, est.v2, ref.eta_d, ref.deta_d, ref.ddeta_d,
                      wrench_error, True, bool(adapt), w, d)
        return w, FastLawDiagnostics(d)

    # ------------------------------------------------------------------ configuration (the reference's code)
    def set_gain_scale(self, k2: float, k3: float) -> None:
        """:meth:`autopilot.core.law.NNBacksteppingLaw.set_gain_scale`."""
        before = self._conf.gain_scale
        self._conf.set_gain_scale(k2, k3)
        if self._conf.gain_scale != before:
            K.pack_lambdas(self._P, self._conf)

    def set_gains(self, cfg: LawConfig) -> None:
        """:meth:`autopilot.core.law.NNBacksteppingLaw.set_gains` (the state in ``S`` carries over)."""
        self._conf.set_gains(cfg)
        self._P[:] = K.pack_params(self._conf)

    def reset_signals(self) -> None:
        """:meth:`autopilot.core.law.NNBacksteppingLaw.reset_signals`: ν (uninitialised), ξ2, ξ3 back to zero; the
        weights kept."""
        S = self._S
        S[K.S_XF:K.S_XF + 3] = 0.0
        S[K.S_XM:K.S_XM + 3] = 0.0
        S[K.S_TD_INIT] = 0.0
        S[K.S_XI2:K.S_XI2 + 3] = 0.0
        S[K.S_XI3:K.S_XI3 + 3] = 0.0

    weights_within_bounds = NNBacksteppingLaw.weights_within_bounds  # reads nn1, nn2 (W, V, cfg) only
