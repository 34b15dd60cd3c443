"""Compiled step of the NN backstepping law: what :meth:`autopilot.core.law.NNBacksteppingLaw.step` computes.

The reference (:mod:`autopilot.core.law`, :mod:`autopilot.core.nn`, :mod:`autopilot.core.td`) is the readable
definition; these kernels compute the same expressions in the same order, on flat float64 arrays, so that other
njit code (the offline simulator's fused loop) can call :func:`law_step` with plain arrays. The only differences
from the reference are the summation order of its BLAS products (``V̂ᵀx``, ``Rᵀη``, ``A Aᵀ``, ``vdot``) and libm
against numpy's ``tanh``/``exp``: float reassociation, ulps per step (tests/test_fast_law.py measures it).

Every option of the law is covered: command filter (magnitude and rate limits, ξ2/ξ3, the wrench-error input) or
the paper's form, adapt on/off, roll/pitch attitude feedback, passive rates, the activations ``sigmoid``/``tanh``/
``rbf``, the smooth switch and the robust terms, projection (on the rate and the final radial one), σ- and
e-modification leakage (towards V̂₀, set at the first leaking update), Γ_V = 0 (single-layer baselines), the gain
scale (λ2, λ3 in use). Python builds ``P`` and ``S`` from a constructed reference law (:func:`pack_params`,
:func:`pack_state`), so the seeded initial weights and every derived constant are the reference's own.

Layouts (the one place they are written; indices are the module constants below)
--------------------------------------------------------------------------------
``P`` (float64, :data:`P_SIZE`): parameters, read only by the kernels.

====================  ===  =================================================================================
``P_L1, P_L2, P_L3``  1    λ1 (``cfg.lambda1``), λ2 and λ3 in use (the gain scale applied: ``law._l2, _l3``)
``P_T2, P_W2``        1    ``t_ref_N²``, ``w_ref_radps²`` (the right inverse's weights)
``P_WN``              1    net weight ``m g − b`` (N)
``P_DT``              1    control period (s)
``P_CF``              1    1: command-filtered form; 0: the paper's form (wrench_error ignored, ξ fixed)
``P_KATT_ON``         1    1: attitude feedback on (``law._k_att`` not None; passive axes' gains already 0)
``P_KATT``            2    ``(k_φ, k_θ)``
``P_M, P_I``          3    diagonals of M, I
``P_RHO, P_MRHO``     3    ρ, M ρ
``P_VMAX, P_AMAX``    3    the command filter's magnitude and rate limits
``P_RATE_W``          3    weights of [p, q, r] in the right inverse (0 on a passive rate, else 1)
``P_PASSIVE``         3    1.0 on a passive rate (e3, τ and the ξ3 input are 0 there)
``P_TD``              18   ν differentiator, per channel i: ``P_TD + 6 i + (p00, p01, p10, p11, g0, g1)``
``P_K2, P_G2``        3    ξ2's one-period decay and input gain (follow λ2 in use)
``P_K3, P_G3``        3    ξ3's
``P_NN1, P_NN2``      15   one block per network, offsets ``NN_*`` within the block:
                           ``NN_NIN`` N1, ``NN_NH`` N2, ``NN_ACT`` (0 sigmoid, 1 tanh, 2 rbf), ``NN_GW`` Γ_W,
                           ``NN_GV`` Γ_V, ``NN_WMAX``, ``NN_VMAX``, ``NN_A1``, ``NN_A2``, ``NN_VARSIGMA`` ς,
                           ``NN_LEAK`` (0 none, 1 σ, 2 e), ``NN_LGAIN``, ``NN_ZETA`` (3)
====================  ===  =================================================================================

``S`` (float64, :func:`state_size`): the law's state, written in place by :func:`law_step`.

=====================  ==========  =============================================================================
``S_XF, S_XM``         3, 3        ν differentiator: filtered v2d and its derivative ν
``S_TD_INIT``          1           1 once the differentiator has been initialised (its first step)
``S_XI2, S_XI3``       3, 3        compensating signals ξ2, ξ3
``S_V0SET1, S_V0SET2`` 1, 1        1 once NN1's / NN2's V̂₀ (the leakage's anchor) is set
``S_NN``               ...         NN1 then NN2, each ``Ŵ`` ((N2+1)·3, row-major (N2+1, 3)), ``V̂``
                                   ((N1+1)·N2, row-major (N1+1, N2)), ``V̂₀`` (same); offsets :func:`nn_offsets`
=====================  ==========  =============================================================================

``out_wrench`` (5): ``[T_x, T_z, τ_x, τ_y, τ_z]``. ``out_diag`` (:data:`D_SIZE` = 36), the fields of
:class:`autopilot.core.law.LawDiagnostics` in order: ``D_E1, D_E2, D_E3, D_F1, D_F2`` (3 each: e1, e2, e3, f̂1,
f̂2), ``D_TH1, D_TH2`` (ϑ1, ϑ2), ``D_W1N, D_V1N, D_W2N, D_V2N`` (Frobenius norms after the step), ``D_V2D, D_NU,
D_V2DC, D_XI2, D_XI3`` (3 each: v2d, ν, the filtered v2d_c, ξ2, ξ3 after the step).

Kernels are ``@njit(cache=True, error_model="numpy")``: a division by zero gives inf/NaN as the reference's numpy
scalars do (a singular ``Θ D² Θᵀ``: a non-finite wrench the pipeline catches), not a ZeroDivisionError.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# ---------------------------------------------------------------------------------------------------- P layout
P_L1, P_L2, P_L3, P_T2, P_W2, P_WN, P_DT, P_CF, P_KATT_ON = 0, 1, 2, 3, 4, 5, 6, 7, 8
P_KATT = 9
P_M = 11
P_I = 14
P_RHO = 17
P_MRHO = 20
P_VMAX = 23
P_AMAX = 26
P_RATE_W = 29
P_PASSIVE = 32
P_TD = 35
P_K2 = 53
P_G2 = 56
P_K3 = 59
P_G3 = 62
P_NN1 = 65
NN_NIN, NN_NH, NN_ACT, NN_GW, NN_GV, NN_WMAX, NN_VMAX, NN_A1, NN_A2, NN_VARSIGMA, NN_LEAK, NN_LGAIN = range(12)
NN_ZETA = 12
NN_SIZE = 15
P_NN2 = P_NN1 + NN_SIZE
P_SIZE = P_NN2 + NN_SIZE

ACTIVATION_CODES = {"sigmoid": 0, "tanh": 1, "rbf": 2}
LEAK_CODES = {None: 0, "sigma": 1, "e": 2}

# ---------------------------------------------------------------------------------------------------- S layout
S_XF, S_XM, S_TD_INIT, S_XI2, S_XI3, S_V0SET1, S_V0SET2, S_NN = 0, 3, 6, 7, 10, 13, 14, 15

# ------------------------------------------------------------------------------------------------ diag layout
D_E1, D_E2, D_E3, D_F1, D_F2 = 0, 3, 6, 9, 12
D_TH1, D_TH2, D_W1N, D_V1N, D_W2N, D_V2N = 15, 16, 17, 18, 19, 20
D_V2D, D_NU, D_V2DC, D_XI2, D_XI3 = 21, 24, 27, 30, 33
D_SIZE = 36

_SHRINK = 1.0 - 4.0 * float(np.finfo(np.float64).eps)  # as autopilot.core.nn._SHRINK
_EDGE = 1.0 - 1e-12  # projected_rate's boundary band


# ------------------------------------------------------------------------------------------ layout (Python)
def nn_offsets(n_in1: int, n_h1: int, n_in2: int, n_h2: int) -> tuple[int, int, int, int, int, int, int]:
    """``(W1, V1, V01, W2, V2, V02, size)``: where each network's arrays start in ``S``, and ``S``'s size."""
    w1 = S_NN
    v1 = w1 + (n_h1 + 1) * 3
    v01 = v1 + (n_in1 + 1) * n_h1
    w2 = v01 + (n_in1 + 1) * n_h1
    v2 = w2 + (n_h2 + 1) * 3
    v02 = v2 + (n_in2 + 1) * n_h2
    return w1, v1, v01, w2, v2, v02, v02 + (n_in2 + 1) * n_h2


def state_size(P: np.ndarray) -> int:
    """The size of ``S`` for the networks ``P`` describes."""
    return nn_offsets(int(P[P_NN1 + NN_NIN]), int(P[P_NN1 + NN_NH]), int(P[P_NN2 + NN_NIN]), int(P[P_NN2 + NN_NH]))[6]


def _pack_nn(P: np.ndarray, o: int, nn) -> None:
    c = nn.cfg
    if c.n_out != 3:
        raise ValueError("the kernels take networks of 3 outputs (the law's)")
    P[o + NN_NIN] = c.n_in
    P[o + NN_NH] = c.n_hidden
    P[o + NN_ACT] = ACTIVATION_CODES[c.activation]
    P[o + NN_GW] = float(nn._gamma_w)
    P[o + NN_GV] = float(nn._gamma_v)
    P[o + NN_WMAX] = c.w_max
    P[o + NN_VMAX] = c.v_max
    P[o + NN_A1] = c.a1
    P[o + NN_A2] = c.a2
    P[o + NN_VARSIGMA] = c.varsigma
    P[o + NN_LEAK] = LEAK_CODES[nn._leak]
    P[o + NN_LGAIN] = c.leakage_gain
    P[o + NN_ZETA:o + NN_ZETA + 3] = nn._zeta


def pack_lambdas(P: np.ndarray, law) -> None:
    """Write λ2, λ3 in use and the ξ2, ξ3 decays that follow them (``law._set_lambdas``) into ``P``."""
    P[P_L2], P[P_L3] = law._l2, law._l3
    P[P_K2:P_K2 + 3] = law._k2f
    P[P_G2:P_G2 + 3] = law._g2f
    P[P_K3:P_K3 + 3] = law._k3f
    P[P_G3:P_G3 + 3] = law._g3f


def pack_params(law) -> np.ndarray:
    """``P`` of a reference :class:`~autopilot.core.law.NNBacksteppingLaw` (its configuration now: gains, gain
    scale, live changes made with ``set_gains``), from the constants the reference derived itself."""
    P = np.zeros(P_SIZE)
    c = law.cfg
    P[P_L1] = c.lambda1
    P[P_T2], P[P_W2] = law._t2, law._w2
    P[P_WN] = law.model.net_weight_N
    P[P_DT] = law.dt
    P[P_CF] = 1.0 if c.command_filter else 0.0
    if law._k_att is not None:
        P[P_KATT_ON] = 1.0
        P[P_KATT], P[P_KATT + 1] = law._k_att
    P[P_M:P_M + 3] = law._Mf
    P[P_I:P_I + 3] = law._If
    P[P_RHO:P_RHO + 3] = law._rhof
    P[P_MRHO:P_MRHO + 3] = law._Mrhof
    P[P_VMAX:P_VMAX + 3] = law._vmax_f
    P[P_AMAX:P_AMAX + 3] = law._amax_f
    P[P_RATE_W:P_RATE_W + 3] = 1.0 if law._rate_w is None else law._rate_w
    for i in law.passive_rates:
        P[P_PASSIVE + i] = 1.0
    coef = law.td_nu._coef
    if len(coef) != 3 or law.td_nu.dt != law.dt:
        raise ValueError("the ν differentiator has 3 channels at the law's period")
    for i, ch in enumerate(coef):
        P[P_TD + 6 * i:P_TD + 6 * i + 6] = ch
    pack_lambdas(P, law)
    _pack_nn(P, P_NN1, law.nn1)
    _pack_nn(P, P_NN2, law.nn2)
    return P


def pack_state(law, P: np.ndarray) -> np.ndarray:
    """``S`` of a reference law now (weights, V̂₀, the ν differentiator, ξ2, ξ3), for the ``P`` of its sizes."""
    c = law.cfg
    o = nn_offsets(c.nn1.n_in, c.nn1.n_hidden, c.nn2.n_in, c.nn2.n_hidden)
    S = np.zeros(o[6])
    td = law.td_nu
    S[S_XF:S_XF + 3] = td.xf
    S[S_XM:S_XM + 3] = td.xm
    S[S_TD_INIT] = 1.0 if td.initialised else 0.0
    S[S_XI2:S_XI2 + 3] = law.xi2
    S[S_XI3:S_XI3 + 3] = law.xi3
    for nn, w, v, v0, flag in ((law.nn1, o[0], o[1], o[2], S_V0SET1), (law.nn2, o[3], o[4], o[5], S_V0SET2)):
        S[w:v] = nn.W.ravel()
        S[v:v0] = nn.V.ravel()
        if nn.V0 is not None:
            S[v0:v0 + nn.V.size] = nn.V0.ravel()
            S[flag] = 1.0
    if state_size(P) != S.size:
        raise ValueError("P and the law have different network sizes")
    return S


# ------------------------------------------------------------------------------------------------- kernels
@njit(cache=True, error_model="numpy")
def _clip(v, lo, hi):
    """``autopilot.core.td._clip``: ``np.minimum(np.maximum(v, lo), hi)`` (NaN propagates)."""
    v = v if (v > lo or v != v) else lo
    return v if (v < hi or v != v) else hi


@njit(cache=True, error_model="numpy")
def _max(a, b):
    return a if (a > b or a != a) else b


@njit(cache=True, error_model="numpy")
def _min(a, b):
    return a if (a < b or a != a) else b


@njit(cache=True, error_model="numpy")
def _phi(t):
    return math.exp(-1.0 / t) if t > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def smooth_switch(r, a1, a2):
    """:func:`autopilot.core.nn.smooth_switch`."""
    if not r <= a2:
        return 0.0
    if r <= a1:
        return 1.0
    if r >= a2:
        return 0.0
    s = (r * r - a1 * a1) / (a2 * a2 - a1 * a1)
    p = _phi(1.0 - s)
    q = _phi(s)
    return p / (p + q)


@njit(cache=True, error_model="numpy")
def _vdot(S, a, n):
    """``tr(XᵀX)`` of the ``n`` entries of ``S`` from ``a``: four partial sums (entries ``i mod 4``), then
    ``(s0 + s1) + (s2 + s3)``. (numpy's ``vdot`` is BLAS ``ddot``, whose order is the CPU kernel's; a fixed order
    of our own is as close to it, and four independent chains run faster than one without reassociation.)"""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    i = a
    end = a + n
    while i + 3 < end:
        s0 += S[i] * S[i]
        s1 += S[i + 1] * S[i + 1]
        s2 += S[i + 2] * S[i + 2]
        s3 += S[i + 3] * S[i + 3]
        i += 4
    if i < end:
        s0 += S[i] * S[i]
    if i + 1 < end:
        s1 += S[i + 1] * S[i + 1]
    if i + 2 < end:
        s2 += S[i + 2] * S[i + 2]
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, error_model="numpy")
def _project(S, a, n, bound):
    """:func:`autopilot.core.nn._project_frobenius` on ``S[a:a+n]`` in place; returns ``tr(XᵀX)`` after."""
    n2 = _vdot(S, a, n)
    if n2 > bound:
        f = math.sqrt(bound / n2)
        for i in range(a, a + n):
            S[i] *= f
        n2 = _vdot(S, a, n)
        while n2 > bound:
            for i in range(a, a + n):
                S[i] *= _SHRINK
            n2 = _vdot(S, a, n)
    return n2


@njit(cache=True, error_model="numpy")
def nn_evaluate(P, o, S, wo, vo, x, e, f_hat, sh, ds, z):
    """:meth:`autopilot.core.nn.MultilayerNN.evaluate` of the network with parameters at ``P[o:]`` and weights at
    ``S[wo:]`` (Ŵ), ``S[vo:]`` (V̂), at input ``x`` (leading 1) for error ``e`` (3). Fills ``f_hat`` (3), ``sh``
    (σ̂, N2+1), ``ds`` (σ'(z), N2), ``z`` (V̂ᵀx, N2); returns ϑ."""
    n = int(P[o + NN_NIN]) + 1
    nh = int(P[o + NN_NH])
    act = int(P[o + NN_ACT])
    sh[0] = 1.0
    for j in range(nh):  # z = V̂ᵀx, each z_j summed over i in order (rows of V̂ outer: nh independent sums)
        z[j] = 0.0
    for i in range(n):
        xi = x[i]
        b = vo + i * nh
        for j in range(nh):
            z[j] += S[b + j] * xi
    for j in range(nh):
        acc = z[j]
        if act == 0:  # ½(1 + tanh(z/2))
            s = 0.5 + 0.5 * np.tanh(0.5 * acc)
            ds[j] = s * (1.0 - s)
        elif act == 1:
            s = np.tanh(acc)
            ds[j] = 1.0 - s * s
        else:
            s = np.exp(-acc * acc)
            ds[j] = -2.0 * acc * s
        sh[j + 1] = s
    xx = 0.0
    for i in range(n):
        xx += x[i] * x[i]
    theta = smooth_switch(math.sqrt(xx), P[o + NN_A1], P[o + NN_A2])
    vs = P[o + NN_VARSIGMA]
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    for i in range(nh + 1):  # f̂ = Ŵᵀσ̂
        b = wo + i * 3
        f0 += S[b] * sh[i]
        f1 += S[b + 1] * sh[i]
        f2 += S[b + 2] * sh[i]
    f_hat[0] = f0
    f_hat[1] = f1
    f_hat[2] = f2
    for k in range(3):
        acc = f_hat[k]
        if theta < 1.0:
            zk = P[o + NN_ZETA + k]
            acc = theta * acc + (1.0 - theta) * (zk * np.tanh(zk * e[k] / vs))
        f_hat[k] = acc
    return theta


@njit(cache=True, error_model="numpy")
def nn_update(P, o, S, wo, vo, v0o, v0flag, x, sh, ds, z, theta, e, dt, wk):
    """:meth:`autopilot.core.nn.MultilayerNN.update`: one Euler step of the projected laws with leakage, in place
    on ``S``; returns ``(tr(ŴᵀŴ), tr(V̂ᵀV̂))`` after it. ``x, sh, ds, z, theta`` are the evaluation's; ``wk`` is
    work space of ``2 N2 + 1`` entries."""
    n = int(P[o + NN_NIN]) + 1
    nh = int(P[o + NN_NH])
    nw = (nh + 1) * 3
    nv = n * nh
    gw = P[o + NN_GW]
    gv = P[o + NN_GV]
    wmax = P[o + NN_WMAX]
    vmax = P[o + NN_VMAX]
    e0, e1, e2 = e[0], e[1], e[2]
    # g = Γ_W z1, z1 = ϑ (σ̂ − [0, σ'(z) ⊙ z]):  Ŵ̇[i, k] = g_i e_k
    g = wk[0:nh + 1]
    for i in range(nh + 1):
        z1 = sh[i] if i == 0 else sh[i] - ds[i - 1] * z[i - 1]
        if theta != 1.0:
            z1 *= theta
        g[i] = gw * z1
    has_v = gv > 0.0
    z2 = wk[nh + 1:2 * nh + 1]
    if has_v:  # z2 = ϑ (Ŵ[1:] e) ⊙ σ'(z) (Ŵ before its update):  V̂̇[i, j] = (Γ_V x_i) z2_j
        for j in range(nh):
            b = wo + (j + 1) * 3
            acc = S[b] * e0 + S[b + 1] * e1 + S[b + 2] * e2
            if theta != 1.0:
                acc = theta * acc
            z2[j] = acc * ds[j]
    code = int(P[o + NN_LEAK])
    leak = 0.0
    if code != 0:
        lk = P[o + NN_LGAIN]
        if code == 2:
            lk = lk * math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        cap = 1.0 / dt
        leak = lk if not (cap < lk) else cap  # min(ℓ, 1/dt), as Python's min
    leaking = leak > 0.0
    if leaking and S[v0flag] == 0.0:
        for i in range(nv):
            S[v0o + i] = S[vo + i]
        S[v0flag] = 1.0
    # Ŵ: the projected rate (eqs. 33/34: on the boundary, less its outward radial part), − ℓ Ŵ, × dt, then the
    # radial projection onto the ball
    proj = False
    f = 0.0
    n2 = _vdot(S, wo, nw)
    if n2 >= wmax * _EDGE:
        radial = 0.0
        for i in range(nh + 1):
            b = wo + i * 3
            radial += S[b] * (g[i] * e0)
            radial += S[b + 1] * (g[i] * e1)
            radial += S[b + 2] * (g[i] * e2)
        if radial > 0.0:
            proj = True
            f = radial / n2
    for i in range(nh + 1):
        gi = g[i]
        for k in range(3):
            idx = wo + i * 3 + k
            st = gi * e[k]
            if proj:
                st = st - f * S[idx]
            if leaking:
                st = st - leak * S[idx]
            S[idx] += st * dt
    w2 = _project(S, wo, nw, wmax)
    if not has_v:
        return w2, _vdot(S, vo, nv)
    proj = False
    n2 = _vdot(S, vo, nv)
    if n2 >= vmax * _EDGE:
        radial = 0.0
        for i in range(n):
            gx = gv * x[i]
            b = vo + i * nh
            for j in range(nh):
                radial += S[b + j] * (gx * z2[j])
        if radial > 0.0:
            proj = True
            f = radial / n2
    for i in range(n):
        gx = gv * x[i]
        b = vo + i * nh
        c0 = v0o + i * nh
        if proj or leaking:
            for j in range(nh):
                st = gx * z2[j]
                if proj:
                    st = st - f * S[b + j]
                if leaking:
                    st = st - leak * (S[b + j] - S[c0 + j])
                S[b + j] += st * dt
        else:
            for j in range(nh):
                S[b + j] += (gx * z2[j]) * dt
    return w2, _project(S, vo, nv, vmax)


def work_size(P: np.ndarray) -> int:
    """Entries of :func:`law_step`'s work space (allocated once per step)."""
    n_in1, n_h1 = int(P[P_NN1 + NN_NIN]), int(P[P_NN1 + NN_NH])
    n_in2, n_h2 = int(P[P_NN2 + NN_NIN]), int(P[P_NN2 + NN_NH])
    return _work_size(n_in1, n_h1, n_in2, n_h2)


@njit(cache=True, error_model="numpy")
def _work_size(n_in1, n_h1, n_in2, n_h2):
    # 3-vectors c, acc, M e2, bracket, ē-adapt 1 and 2, u2, u3 (8 × 3); A, Aw (2 × 9); per network x, σ̂, σ', z;
    # the update's 2 N2 + 1
    return 24 + 18 + (n_in1 + 1) + (n_h1 + 1) + 2 * n_h1 + (n_in2 + 1) + (n_h2 + 1) + 2 * n_h2 \
        + 2 * max(n_h1, n_h2) + 1


@njit(cache=True, error_model="numpy")
def law_step(P, S, eta1, R, v1, v2, eta_d, deta_d, ddeta_d, wrench_error, use_wrench_error, adapt,
             out_wrench, out_diag):
    """One step of the law (:meth:`autopilot.core.law.NNBacksteppingLaw.step`), in place on ``S``.

    Parameters
    ----------
    P, S : float64 arrays
        Parameters and state (module docstring); ``S`` is updated.
    eta1, v1, v2, eta_d, deta_d, ddeta_d : (3,) float64
        The estimate (η1 NED, v1, v2 body) and the reference (η_d, η̇_d, η̈_d NED).
    R : (3, 3) float64
        Attitude, body → NED.
    wrench_error : (5,) float64
        The previous period's achieved − commanded wrench; read only when ``use_wrench_error`` (the reference's
        ``wrench_error is not None``) and in the command-filtered form.
    use_wrench_error, adapt : bool
    out_wrench : (5,) float64
        Written: ``[T_x, T_z, τ_x, τ_y, τ_z]``.
    out_diag : (36,) float64
        Written: the diagnostics (module docstring, ``D_*``).
    """
    n_in1 = int(P[P_NN1 + NN_NIN])
    n_h1 = int(P[P_NN1 + NN_NH])
    n_in2 = int(P[P_NN2 + NN_NIN])
    n_h2 = int(P[P_NN2 + NN_NH])
    w1o = S_NN
    v1o = w1o + (n_h1 + 1) * 3
    v01o = v1o + (n_in1 + 1) * n_h1
    w2o = v01o + (n_in1 + 1) * n_h1
    v2o = w2o + (n_h2 + 1) * 3
    v02o = v2o + (n_in2 + 1) * n_h2
    wk = np.empty(_work_size(n_in1, n_h1, n_in2, n_h2))
    c = wk[0:3]
    acc = wk[3:6]
    me2 = wk[6:9]
    br = wk[9:12]
    ea1 = wk[12:15]
    ea2 = wk[15:18]
    u2 = wk[18:21]
    u3 = wk[21:24]
    A = wk[24:33]  # row-major 3 × 3
    Aw = wk[33:42]
    k = 42
    x1 = wk[k:k + n_in1 + 1]
    k += n_in1 + 1
    sh1 = wk[k:k + n_h1 + 1]
    k += n_h1 + 1
    ds1 = wk[k:k + n_h1]
    k += n_h1
    z1 = wk[k:k + n_h1]
    k += n_h1
    x2 = wk[k:k + n_in2 + 1]
    k += n_in2 + 1
    sh2 = wk[k:k + n_h2 + 1]
    k += n_h2 + 1
    ds2 = wk[k:k + n_h2]
    k += n_h2
    z2 = wk[k:k + n_h2]
    k += n_h2
    wu = wk[k:]

    dt = P[P_DT]
    l1 = P[P_L1]
    l2 = P[P_L2]
    l3 = P[P_L3]
    D = out_diag
    # c = Rᵀ η̇_d,  e1 = Rᵀ (η1 − η_d),  acc = Rᵀ η̈_d
    d0 = eta1[0] - eta_d[0]
    d1 = eta1[1] - eta_d[1]
    d2 = eta1[2] - eta_d[2]
    e1 = D[D_E1:D_E1 + 3]
    for i in range(3):
        c[i] = R[0, i] * deta_d[0] + R[1, i] * deta_d[1] + R[2, i] * deta_d[2]
        e1[i] = R[0, i] * d0 + R[1, i] * d1 + R[2, i] * d2
        acc[i] = R[0, i] * ddeta_d[0] + R[1, i] * ddeta_d[1] + R[2, i] * ddeta_d[2]
    # e2 = v1 − c + λ1 e1 / M − ρ
    e2 = D[D_E2:D_E2 + 3]
    for i in range(3):
        m = P[P_M + i]
        e2[i] = v1[i] - c[i] + l1 * e1[i] / m - P[P_RHO + i]
        me2[i] = m * e2[i]
    # A = S(Mρ) + S(Mc) − M S(c), with a = Mρ + M c
    M0, M1, M2 = P[P_M], P[P_M + 1], P[P_M + 2]
    a0 = P[P_MRHO] + M0 * c[0]
    a1 = P[P_MRHO + 1] + M1 * c[1]
    a2 = P[P_MRHO + 2] + M2 * c[2]
    A[0] = 0.0
    A[1] = -a2 + M0 * c[2]
    A[2] = a1 - M0 * c[1]
    A[3] = a2 - M1 * c[2]
    A[4] = 0.0
    A[5] = -a0 + M1 * c[0]
    A[6] = -a1 + M2 * c[1]
    A[7] = a0 - M2 * c[0]
    A[8] = 0.0

    # NN1 at x1 = [1, v1], error M e2
    x1[0] = 1.0
    for i in range(n_in1):
        x1[i + 1] = v1[i]
    f1 = D[D_F1:D_F1 + 3]
    th1 = nn_evaluate(P, P_NN1, S, w1o, v1o, x1, me2, f1, sh1, ds1, z1)

    # bracket = W Rᵀ[:, 2] − M (Rᵀ η̈_d) + λ1 (v1 − c) + λ2 e2 / M + e1 / M + f̂_n1
    wn = P[P_WN]
    for i in range(3):
        m = P[P_M + i]
        br[i] = wn * R[2, i] - m * acc[i] + l1 * (v1[i] - c[i]) + l2 * e2[i] / m + e1[i] / m + f1[i]
    katt = P[P_KATT_ON] != 0.0
    d_p = 0.0
    d_q = 0.0
    if katt:  # δ = [−k_φ g_y, k_θ g_x, 0] in Θ's null space: bracket + A δ, then v2d + δ
        d_p = -P[P_KATT] * R[2, 1]
        d_q = P[P_KATT + 1] * R[2, 0]
        for i in range(3):
            br[i] = br[i] + A[3 * i] * d_p + A[3 * i + 1] * d_q
    # G = t² diag(1, 0, 1) + w² Aw Aᵀ,  Aw = A D_ω²/w² (passive rates' columns 0);  y = G⁻¹ bracket (adjugate)
    t2 = P[P_T2]
    w2 = P[P_W2]
    for i in range(3):
        for j in range(3):
            Aw[3 * i + j] = A[3 * i + j] * P[P_RATE_W + j]
    g00 = w2 * (Aw[0] * A[0] + Aw[1] * A[1] + Aw[2] * A[2]) + t2
    g01 = w2 * (Aw[0] * A[3] + Aw[1] * A[4] + Aw[2] * A[5])
    g02 = w2 * (Aw[0] * A[6] + Aw[1] * A[7] + Aw[2] * A[8])
    g11 = w2 * (Aw[3] * A[3] + Aw[4] * A[4] + Aw[5] * A[5])
    g12 = w2 * (Aw[3] * A[6] + Aw[4] * A[7] + Aw[5] * A[8])
    g22 = w2 * (Aw[6] * A[6] + Aw[7] * A[7] + Aw[8] * A[8]) + t2
    c00 = g11 * g22 - g12 * g12
    c01 = g02 * g12 - g01 * g22
    c02 = g01 * g12 - g02 * g11
    c11 = g00 * g22 - g02 * g02
    c12 = g01 * g02 - g00 * g12
    c22 = g00 * g11 - g01 * g01
    det = g00 * c00 + g01 * c01 + g02 * c02
    b0, b1, b2 = br[0], br[1], br[2]
    y0 = (c00 * b0 + c01 * b1 + c02 * b2) / det
    y1 = (c01 * b0 + c11 * b1 + c12 * b2) / det
    y2 = (c02 * b0 + c12 * b1 + c22 * b2) / det
    out_wrench[0] = -t2 * y0
    out_wrench[1] = -t2 * y2
    v2d = D[D_V2D:D_V2D + 3]
    for j in range(3):
        v2d[j] = -w2 * (Aw[j] * y0 + Aw[3 + j] * y1 + Aw[6 + j] * y2)
    if katt:
        v2d[0] += d_p
        v2d[1] += d_q

    # ν differentiator (command filter or plain), e3, and the compensating signals
    v2dc = D[D_V2DC:D_V2DC + 3]
    nu = D[D_NU:D_NU + 3]
    e3 = D[D_E3:D_E3 + 3]
    cf = P[P_CF] != 0.0
    if S[S_TD_INIT] == 0.0:  # the first step starts the filter on its (clipped) input
        for i in range(3):
            u = v2d[i]
            if cf:
                lim = P[P_VMAX + i]
                u = _clip(u, -lim, lim)
            S[S_XF + i] = u
            S[S_XM + i] = 0.0
        S[S_TD_INIT] = 1.0
    elif cf:
        any_over = False
        for i in range(3):
            o = P_TD + 6 * i
            f = S[S_XF + i]
            m = S[S_XM + i]
            lim = P[P_VMAX + i]
            r = P[P_AMAX + i]
            u = _clip(v2d[i], -lim, lim)
            fn = P[o] * f + P[o + 1] * m + P[o + 4] * u
            mn = P[o + 2] * f + P[o + 3] * m + P[o + 5] * u
            if abs(mn) > r:  # rate limit: clip the derivative, integrate it
                any_over = True
                mn = _clip(mn, -r, r)
                fn = f + dt * mn
            st = dt * r
            S[S_XF + i] = _clip(fn, _max(f - st, -lim), _min(f + st, lim))
            S[S_XM + i] = mn
        if any_over:
            for i in range(3):
                r = P[P_AMAX + i]
                S[S_XM + i] = _clip(S[S_XM + i], -r, r)
    else:
        for i in range(3):
            o = P_TD + 6 * i
            f = S[S_XF + i]
            m = S[S_XM + i]
            u = v2d[i]
            S[S_XF + i] = P[o] * f + P[o + 1] * m + P[o + 4] * u
            S[S_XM + i] = P[o + 2] * f + P[o + 3] * m + P[o + 5] * u
    for i in range(3):
        v2dc[i] = S[S_XF + i] if cf else v2d[i]
        nu[i] = S[S_XM + i]
        e3[i] = 0.0 if P[P_PASSIVE + i] != 0.0 else v2[i] - v2dc[i]
    if cf:
        dv0 = v2dc[0] - v2d[0]
        dv1 = v2dc[1] - v2d[1]
        dv2 = v2dc[2] - v2d[2]
        for i in range(3):
            u2[i] = A[3 * i] * dv0 + A[3 * i + 1] * dv1 + A[3 * i + 2] * dv2
            u3[i] = 0.0
        if use_wrench_error:
            u2[0] += wrench_error[0]
            u2[2] += wrench_error[1]
            for i in range(3):
                u3[i] = 0.0 if P[P_PASSIVE + i] != 0.0 else wrench_error[2 + i]
        for i in range(3):  # ξ2 = k2 ξ2 + g2 u2,  ξ3 = k3 ξ3 + g3 u3
            x2i = P[P_K2 + i] * S[S_XI2 + i] + P[P_G2 + i] * u2[i]
            x3i = P[P_K3 + i] * S[S_XI3 + i] + P[P_G3 + i] * u3[i]
            S[S_XI2 + i] = x2i
            S[S_XI3 + i] = x3i
            ea1[i] = P[P_M + i] * (e2[i] - x2i)
            ea2[i] = e3[i] - x3i
    else:
        for i in range(3):
            ea1[i] = me2[i]
            ea2[i] = e3[i]
    for i in range(3):
        D[D_XI2 + i] = S[S_XI2 + i]
        D[D_XI3 + i] = S[S_XI3 + i]

    # NN2 at x2 = [1, vec(Ŵ1), σ'(V̂1ᵀx1), v1, v2, c], error e3 (Ŵ1 before its update)
    x2[0] = 1.0
    k = 1
    for i in range((n_h1 + 1) * 3):
        x2[k] = S[w1o + i]
        k += 1
    for i in range(n_h1):
        x2[k] = ds1[i]
        k += 1
    for i in range(3):
        x2[k + i] = v1[i]
        x2[k + 3 + i] = v2[i]
        x2[k + 6 + i] = c[i]
    f2 = D[D_F2:D_F2 + 3]
    th2 = nn_evaluate(P, P_NN2, S, w2o, v2o, x2, e3, f2, sh2, ds2, z2)
    # τ = −λ3 e3 − Aᵀ M e2 − f̂_n2 + I ν  (0 about a passive axis)
    for i in range(3):
        if P[P_PASSIVE + i] != 0.0:
            out_wrench[2 + i] = 0.0
        else:
            ame = A[i] * me2[0] + A[3 + i] * me2[1] + A[6 + i] * me2[2]
            out_wrench[2 + i] = -l3 * e3[i] - ame - f2[i] + P[P_I + i] * nu[i]

    if adapt:
        ww1, vv1 = nn_update(P, P_NN1, S, w1o, v1o, v01o, S_V0SET1, x1, sh1, ds1, z1, th1, ea1, dt, wu)
        ww2, vv2 = nn_update(P, P_NN2, S, w2o, v2o, v02o, S_V0SET2, x2, sh2, ds2, z2, th2, ea2, dt, wu)
    else:
        ww1, vv1 = _vdot(S, w1o, (n_h1 + 1) * 3), _vdot(S, v1o, (n_in1 + 1) * n_h1)
        ww2, vv2 = _vdot(S, w2o, (n_h2 + 1) * 3), _vdot(S, v2o, (n_in2 + 1) * n_h2)
    D[D_TH1] = th1
    D[D_TH2] = th2
    D[D_W1N] = math.sqrt(ww1)
    D[D_V1N] = math.sqrt(vv1)
    D[D_W2N] = math.sqrt(ww2)
    D[D_V2N] = math.sqrt(vv2)
