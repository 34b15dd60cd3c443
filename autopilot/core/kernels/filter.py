"""Compiled state filter: :meth:`autopilot.core.estimator.StateFilter.step` and
:meth:`autopilot.pipeline.ControlPipeline.expected_accel_ned` as numba kernels on flat float64 arrays.

The reference (:mod:`autopilot.core.estimator`, filterpy for the Kalman filters) is the readable definition and
the tests' oracle (``tests/test_fast_filter.py``); the kernels write the same equations directly:

* ``td``: the three tracking differentiators, the same float operations in the same order (bit for bit);
* ``kalman``: filterpy's 6-state filters are three independent 2-state blocks (block-diagonal ``F``, ``Q``,
  ``H``, ``R`` and ``P``: the products of the zero blocks are exact zeros), so each block is written as 2 × 2
  algebra: ``x = F x (+ B u)``, ``P = F P Fᵀ + Q``; ``y = z − H x``, ``S = H P Hᵀ + R``, ``K = P Hᵀ S⁻¹``,
  ``x += K y``, ``P = (I − K H) P (I − K H)ᵀ + K R Kᵀ`` (filterpy's Joseph form). They differ from filterpy's
  BLAS/LAPACK products and inverse by reassociation only (about 1e-15 relative, measured in the tests);
* ``none``, the position propagated between fixes, the model-propagated velocity and its learnt bias: the same
  operations as the reference.

Non-finite values: the TD and ``none`` paths compute what the reference computes (component-wise IEEE
arithmetic). In the Kalman path the reference's dense 6 × 6 products spread a non-finite state or innovation
entry to every state entry (``0 · NaN``, ``0 · inf``); the kernel makes every state entry NaN there (the
reference may have ±inf where this has NaN: the same entries are non-finite). The pipeline never passes a
non-finite measurement (it returns a neutral output first).

Layouts (the one place they are defined; indices are module constants, so other njit code can use them)
-------------------------------------------------------------------------------------------------------

Parameters ``fp`` (float64, :data:`FP_SIZE`), built by :func:`filter_params` from a constructed
:class:`~autopilot.core.estimator.StateFilter`:

=====================  =====================================================================================
``FP_KIND``            0 ``none``, 1 ``td``, 2 ``kalman`` (:data:`KIND_NONE`, :data:`KIND_TD`, :data:`KIND_KALMAN`)
``FP_MODEL``           1.0 for ``velocity_between_fixes = "model"``, 0.0 for ``hold``
``FP_DT``              control period (s)
``FP_BIAS_TAU``        :data:`autopilot.core.estimator.BIAS_TIME_S` (s)
``FP_TD + 18 s + 6 i`` TD signal ``s`` (0 η1, 1 v1, 2 v2), channel ``i``: ``p00, p01, p10, p11, g0, g1``
``FP_KT_Q`` (4)        translation: one axis's process noise ``Q`` (row-major 2 × 2), state [p, v]
``FP_KT_R`` (2)        translation: measurement variances of one control period ``r_p², r_v²``
``FP_KR_Q`` (4)        rates: one axis's ``Q``, state [ω, ω̇]
``FP_KR_R``            rates: measurement variance ``r²``
=====================  =====================================================================================

State ``fs`` (float64, :data:`FS_SIZE`), built by :func:`filter_state` from the reference's current state (a
fresh filter or one mid-run), read back by :func:`accel_bias_body`:

=====================  =====================================================================================
``FS_STARTED``         1.0 once a step ran (the reference's ``_eta1_in is not None``)
``FS_T_ETA1``          vehicle time of the previous step's position sample (NaN: None)
``FS_PERIODS``         control periods since the previous new position sample, this step's included
``FS_PROPAGATED``      1.0 when a propagation with ``accel_ned`` ran since the previous fix
``FS_ETA1_IN`` (3)     the previous step's position input (NED m)
``FS_VNED_IN`` (3)     the previous step's NED velocity input (m/s; ``td`` and ``none``)
``FS_BIAS`` (3)        learnt body-frame acceleration bias (m/s²)
``FS_TD + 7 s`` (7)    TD signal ``s``: initialised flag, ``xf`` (3), ``xm`` (3)
``FS_KT_INIT``         translation filter initialised
``FS_KT_X`` (6)        its state as filterpy's ``x``: ``[p_N, v_N, p_E, v_E, p_D, v_D]``
``FS_KT_P`` (12)       its covariance, per axis the row-major 2 × 2 block
``FS_KR_INIT``         rate filter initialised
``FS_KR_X`` (6)        ``[ω_x, ω̇_x, ω_y, ω̇_y, ω_z, ω̇_z]``
``FS_KR_P`` (12)       per axis the row-major 2 × 2 block
=====================  =====================================================================================

Expected acceleration parameters ``ap`` (float64, :data:`AP_SIZE`), built by :func:`accel_params`:
``AP_W`` net weight (N), ``AP_M`` (3) the model's mass per body axis (kg), ``AP_DLIN`` (3), ``AP_DQUAD`` (3)
the vehicle file's linear and quadratic damping of surge, sway, heave.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.core.estimator import BIAS_TIME_S, FilterConfig, StateFilter

KIND_NONE, KIND_TD, KIND_KALMAN = 0, 1, 2
KIND_CODES = {"none": KIND_NONE, "td": KIND_TD, "kalman": KIND_KALMAN}

FP_KIND = 0
FP_MODEL = 1
FP_DT = 2
FP_BIAS_TAU = 3
FP_TD = 4  # 3 signals × 3 channels × 6 coefficients
FP_KT_Q = FP_TD + 54
FP_KT_R = FP_KT_Q + 4
FP_KR_Q = FP_KT_R + 2
FP_KR_R = FP_KR_Q + 4
FP_SIZE = FP_KR_R + 1

FS_STARTED = 0
FS_T_ETA1 = 1
FS_PERIODS = 2
FS_PROPAGATED = 3
FS_ETA1_IN = 4
FS_VNED_IN = 7
FS_BIAS = 10
FS_TD = 13  # 3 signals × (flag, xf 3, xm 3)
FS_KT_INIT = FS_TD + 21
FS_KT_X = FS_KT_INIT + 1
FS_KT_P = FS_KT_X + 6
FS_KR_INIT = FS_KT_P + 12
FS_KR_X = FS_KR_INIT + 1
FS_KR_P = FS_KR_X + 6
FS_SIZE = FS_KR_P + 12

OUT_ETA1, OUT_V1, OUT_V2 = 0, 3, 6  # the estimate in filter_step's out (9,)

AP_W = 0
AP_M = 1
AP_DLIN = 4
AP_DQUAD = 7
AP_SIZE = 10

COVERED_FIELDS = frozenset(("kind", "k_eta1", "k_v1", "k_v2", "r_eta1", "r_v1", "r_v2", "q_eta1", "q_v1", "q_v2",
                            "velocity_between_fixes"))
"""The :class:`~autopilot.core.estimator.FilterConfig` fields the kernel implements (all of them today)."""


# ----------------------------------------------------------------------------------------- building the arrays

def unsupported(cfg: FilterConfig) -> str | None:
    """Why the kernel cannot run ``cfg`` (None when it can): a field or kind it does not know, or Kalman
    measurement deviations that are not positive and finite (the reference's filterpy inverse would raise on a
    singular ``S``; the kernel's 2 × 2 inverse would not)."""
    import dataclasses

    extra = sorted(f.name for f in dataclasses.fields(cfg) if f.name not in COVERED_FIELDS)
    if extra:
        return f"filter options {extra} are not in the compiled filter"
    if cfg.kind not in KIND_CODES:
        return f"filter kind {cfg.kind!r} is not in the compiled filter"
    if cfg.velocity_between_fixes not in ("hold", "model"):
        return f"velocity_between_fixes {cfg.velocity_between_fixes!r} is not in the compiled filter"
    if cfg.kind == "kalman":
        for name in ("r_eta1", "r_v1", "r_v2"):
            r = float(getattr(cfg, name))
            if not (math.isfinite(r) and r > 0.0):
                return f"Kalman {name} = {r!r}: the compiled filter needs a positive finite deviation"
        for name in ("q_v1", "q_v2"):
            if not math.isfinite(float(getattr(cfg, name))):
                return f"Kalman {name} must be finite"
    return None


def _block(M: np.ndarray, a: int) -> np.ndarray:
    """Axis ``a``'s 2 × 2 diagonal block of a 6 × 6 filterpy matrix, flattened row-major."""
    return np.array(M[2 * a:2 * a + 2, 2 * a:2 * a + 2], float).ravel()


def _check_block_diagonal(M: np.ndarray, what: str) -> None:
    off = np.array(M, float).copy()
    for a in range(3):
        off[2 * a:2 * a + 2, 2 * a:2 * a + 2] = 0.0
    if np.any(off != 0.0):
        raise NotImplementedError(f"{what} is not block-diagonal per axis: not the compiled filter's model")


def filter_params(sf: StateFilter) -> np.ndarray:
    """The parameter array ``fp`` (module docstring) of a constructed reference filter.

    Raises
    ------
    NotImplementedError
        When the kernel does not implement the filter's configuration (:func:`unsupported`).
    """
    why = unsupported(sf.cfg)
    if why is not None:
        raise NotImplementedError(why)
    fp = np.zeros(FP_SIZE)
    fp[FP_KIND] = KIND_CODES[sf.cfg.kind]
    fp[FP_MODEL] = 1.0 if sf.cfg.velocity_between_fixes == "model" else 0.0
    fp[FP_DT] = float(sf.dt)
    fp[FP_BIAS_TAU] = BIAS_TIME_S
    if sf.cfg.kind == "td":
        for s, td in enumerate(sf._f):
            for i, coef in enumerate(td._coef):
                fp[FP_TD + 18 * s + 6 * i:FP_TD + 18 * s + 6 * i + 6] = coef
    elif sf.cfg.kind == "kalman":
        kt, kr = sf._kt.kf, sf._kr.kf
        for M, what in ((kt.F, "F"), (kt.Q, "Q"), (kt.R, "R"), (kr.F, "F"), (kr.Q, "Q")):
            _check_block_diagonal(M, what)
        if float(kt.F[0, 1]) != float(sf.dt) or float(kr.F[0, 1]) != float(sf.dt):
            raise NotImplementedError("Kalman transition F is not the constant-velocity model of dt")
        fp[FP_KT_Q:FP_KT_Q + 4] = _block(kt.Q, 0)
        fp[FP_KT_R] = float(sf._kt.R_period[0, 0])
        fp[FP_KT_R + 1] = float(sf._kt.R_period[1, 1])
        fp[FP_KR_Q:FP_KR_Q + 4] = _block(kr.Q, 0)
        fp[FP_KR_R] = float(kr.R[0, 0])
        for a in range(3):  # the kernel uses one axis's blocks for all three
            same = (np.array_equal(_block(kt.Q, a), fp[FP_KT_Q:FP_KT_Q + 4])
                    and np.array_equal(_block(kr.Q, a), fp[FP_KR_Q:FP_KR_Q + 4])
                    and float(sf._kt.R_period[2 * a, 2 * a]) == fp[FP_KT_R]
                    and float(sf._kt.R_period[2 * a + 1, 2 * a + 1]) == fp[FP_KT_R + 1]
                    and float(kr.R[a, a]) == fp[FP_KR_R])
            if not same:
                raise NotImplementedError("Kalman noise differs between axes: not the compiled filter's model")
    return fp


def filter_state(sf: StateFilter) -> np.ndarray:
    """The state array ``fs`` (module docstring) of a reference filter, as it is now (fresh or mid-run)."""
    fs = np.zeros(FS_SIZE)
    started = sf._eta1_in is not None
    fs[FS_STARTED] = 1.0 if started else 0.0
    fs[FS_T_ETA1] = math.nan if sf._t_eta1 is None else float(sf._t_eta1)
    fs[FS_PERIODS] = float(sf._periods)
    fs[FS_PROPAGATED] = 1.0 if sf._propagated else 0.0
    if started:
        fs[FS_ETA1_IN:FS_ETA1_IN + 3] = sf._eta1_in
    if sf._v_ned_in is not None:
        fs[FS_VNED_IN:FS_VNED_IN + 3] = sf._v_ned_in
    elif started and sf.cfg.kind != "kalman":
        raise NotImplementedError("a started filter without its NED velocity input: not a reference state")
    fs[FS_BIAS:FS_BIAS + 3] = sf.accel_bias_body
    if sf.cfg.kind == "td":
        for s, td in enumerate(sf._f):
            o = FS_TD + 7 * s
            fs[o] = 1.0 if td.initialised else 0.0
            fs[o + 1:o + 4] = td.xf
            fs[o + 4:o + 7] = td.xm
    elif sf.cfg.kind == "kalman":
        for init, x, P, oi, ox, oP in ((sf._kt.initialised, sf._kt.kf.x, sf._kt.kf.P, FS_KT_INIT, FS_KT_X, FS_KT_P),
                                       (sf._kr.initialised, sf._kr.kf.x, sf._kr.kf.P, FS_KR_INIT, FS_KR_X, FS_KR_P)):
            _check_block_diagonal(P, "Kalman covariance P")
            fs[oi] = 1.0 if init else 0.0
            fs[ox:ox + 6] = np.asarray(x, float).ravel()
            for a in range(3):
                fs[oP + 4 * a:oP + 4 * a + 4] = _block(P, a)
    return fs


def accel_bias_body(fs: np.ndarray) -> np.ndarray:
    """The learnt body-frame acceleration bias (m/s², a copy) of a state array."""
    return np.array(fs[FS_BIAS:FS_BIAS + 3])


def accel_params(M, net_weight_N: float, linear_damping, quadratic_damping) -> np.ndarray:
    """The parameter array ``ap`` of :func:`expected_accel_ned`: the pipeline's nominal model.

    Parameters
    ----------
    M : (3,) array
        The law's model mass per body axis (kg), ``VehicleModel.M`` (the pipeline's ``_M``).
    net_weight_N : float
        Weight minus buoyancy (N), ``VehicleModel.net_weight_N``.
    linear_damping, quadratic_damping : sequences
        The vehicle file's damping; the first three (surge, sway, heave) are used, as the pipeline does.
    """
    ap = np.zeros(AP_SIZE)
    ap[AP_W] = float(net_weight_N)
    ap[AP_M:AP_M + 3] = np.asarray(M, float)[:3]
    ap[AP_DLIN:AP_DLIN + 3] = np.asarray(linear_damping, float)[:3]
    ap[AP_DQUAD:AP_DQUAD + 3] = np.asarray(quadratic_damping, float)[:3]
    return ap


# ----------------------------------------------------------------------------------------------- the kernels

@njit(cache=True)
def expected_accel_ned(ap, force_prev, R, v1, v2, out):
    """:meth:`autopilot.pipeline.ControlPipeline.expected_accel_ned` into ``out`` (3,), NED m/s².

    ``force_prev`` (2,): ``[T_x, T_z]`` (N, body) the last command delivers over its period (the pipeline's
    ``_force_prev``). ``F = [T_x, 0, T_z] + W R[2] − (d_lin + d_quad |v1|) v1``,
    ``v̇1 = (F − v2 × (M v1)) / M``, ``a = R (v̇1 + v2 × v1)``.
    """
    W = ap[AP_W]
    m0, m1, m2 = ap[AP_M], ap[AP_M + 1], ap[AP_M + 2]
    F0 = force_prev[0] + W * R[2, 0]
    F1 = 0.0 + W * R[2, 1]
    F2 = force_prev[1] + W * R[2, 2]
    F0 -= (ap[AP_DLIN] + ap[AP_DQUAD] * abs(v1[0])) * v1[0]
    F1 -= (ap[AP_DLIN + 1] + ap[AP_DQUAD + 1] * abs(v1[1])) * v1[1]
    F2 -= (ap[AP_DLIN + 2] + ap[AP_DQUAD + 2] * abs(v1[2])) * v1[2]
    p0, p1, p2 = m0 * v1[0], m1 * v1[1], m2 * v1[2]  # M v1
    d0 = (F0 - (v2[1] * p2 - v2[2] * p1)) / m0
    d1 = (F1 - (v2[2] * p0 - v2[0] * p2)) / m1
    d2 = (F2 - (v2[0] * p1 - v2[1] * p0)) / m2
    b0 = d0 + (v2[1] * v1[2] - v2[2] * v1[1])
    b1 = d1 + (v2[2] * v1[0] - v2[0] * v1[2])
    b2 = d2 + (v2[0] * v1[1] - v2[1] * v1[0])
    for i in range(3):
        out[i] = R[i, 0] * b0 + R[i, 1] * b1 + R[i, 2] * b2


@njit(cache=True)
def _td_step(fp, fs, s, x, out):
    """TD signal ``s`` with input ``x`` (3,): filtered value into ``out`` (3,; may be ``x`` itself)."""
    o = FS_TD + 7 * s
    if fs[o] == 0.0:  # the first step starts on the input
        fs[o] = 1.0
        for i in range(3):
            fs[o + 1 + i] = x[i]
            fs[o + 4 + i] = 0.0
            out[i] = x[i]
        return
    for i in range(3):
        c = FP_TD + 18 * s + 6 * i
        f = fs[o + 1 + i]
        m = fs[o + 4 + i]
        u = x[i]
        xf = fp[c] * f + fp[c + 1] * m + fp[c + 4] * u
        xm = fp[c + 2] * f + fp[c + 3] * m + fp[c + 5] * u
        fs[o + 1 + i] = xf
        fs[o + 4 + i] = xm
        out[i] = xf


@njit(cache=True)
def _spread_nonfinite(fs, ox):
    """A non-finite entry in the 6-state ``x`` at ``fs[ox:]`` makes every entry NaN (module docstring)."""
    for i in range(6):
        if not math.isfinite(fs[ox + i]):
            for j in range(6):
                fs[ox + j] = math.nan
            return


@njit(cache=True)
def _predict(fp, fs, oq, ox, oP):
    """``x = F x``, ``P = F P Fᵀ + Q`` per axis, ``F = [[1, dt], [0, 1]]``; ``Q`` at ``fp[oq:]``."""
    dt = fp[FP_DT]
    q00, q01, q10, q11 = fp[oq], fp[oq + 1], fp[oq + 2], fp[oq + 3]
    for a in range(3):
        i = ox + 2 * a
        fs[i] = fs[i] + dt * fs[i + 1]
        j = oP + 4 * a
        P00, P01, P10, P11 = fs[j], fs[j + 1], fs[j + 2], fs[j + 3]
        A00 = P00 + dt * P10  # F P
        A01 = P01 + dt * P11
        fs[j] = (A00 + A01 * dt) + q00  # (F P) Fᵀ + Q
        fs[j + 1] = A01 + q01
        fs[j + 2] = (P10 + P11 * dt) + q10
        fs[j + 3] = P11 + q11
    _spread_nonfinite(fs, ox)


@njit(cache=True)
def _update_translation(fs, p, v, r_p, r_v):
    """Update of the translation filter with the position ``p`` (3,) and the NED velocity ``v`` (3,) (filterpy's
    ``z = [p_N, v_N, p_E, v_E, p_D, v_D]``), ``H = I``, ``R = diag(r_p, r_v)`` per axis (variances)."""
    bad = False
    for a in range(3):
        i = FS_KT_X + 2 * a
        j = FS_KT_P + 4 * a
        P00, P01, P10, P11 = fs[j], fs[j + 1], fs[j + 2], fs[j + 3]
        y0 = p[a] - fs[i]
        y1 = v[a] - fs[i + 1]
        bad = bad or not (math.isfinite(y0) and math.isfinite(y1))
        S00, S01, S10, S11 = P00 + r_p, P01, P10, P11 + r_v
        det = S00 * S11 - S01 * S10
        I00, I01, I10, I11 = S11 / det, -S01 / det, -S10 / det, S00 / det  # S⁻¹
        K00 = P00 * I00 + P01 * I10  # K = P Hᵀ S⁻¹
        K01 = P00 * I01 + P01 * I11
        K10 = P10 * I00 + P11 * I10
        K11 = P10 * I01 + P11 * I11
        fs[i] = fs[i] + (K00 * y0 + K01 * y1)
        fs[i + 1] = fs[i + 1] + (K10 * y0 + K11 * y1)
        J00, J01, J10, J11 = 1.0 - K00, 0.0 - K01, 0.0 - K10, 1.0 - K11  # I − K H
        A00 = J00 * P00 + J01 * P10  # (I − K H) P
        A01 = J00 * P01 + J01 * P11
        A10 = J10 * P00 + J11 * P10
        A11 = J10 * P01 + J11 * P11
        B00, B01, B10, B11 = K00 * r_p, K01 * r_v, K10 * r_p, K11 * r_v  # K R
        fs[j] = (A00 * J00 + A01 * J01) + (B00 * K00 + B01 * K01)
        fs[j + 1] = (A00 * J10 + A01 * J11) + (B00 * K10 + B01 * K11)
        fs[j + 2] = (A10 * J00 + A11 * J01) + (B10 * K00 + B11 * K01)
        fs[j + 3] = (A10 * J10 + A11 * J11) + (B10 * K10 + B11 * K11)
    if bad:
        for k in range(6):
            fs[FS_KT_X + k] = math.nan


@njit(cache=True)
def _update_rates(fs, w, r):
    """Update of the rate filter with ``w`` (3,), ``H = [1, 0]`` per axis, variance ``r``."""
    bad = False
    for a in range(3):
        i = FS_KR_X + 2 * a
        j = FS_KR_P + 4 * a
        P00, P01, P10, P11 = fs[j], fs[j + 1], fs[j + 2], fs[j + 3]
        y = w[a] - fs[i]
        bad = bad or not math.isfinite(y)
        SI = 1.0 / (P00 + r)
        K0, K1 = P00 * SI, P10 * SI
        fs[i] = fs[i] + K0 * y
        fs[i + 1] = fs[i + 1] + K1 * y
        J00, J10 = 1.0 - K0, 0.0 - K1  # I − K H = [[J00, 0], [J10, 1]]
        A00, A01 = J00 * P00, J00 * P01
        A10, A11 = J10 * P00 + P10, J10 * P01 + P11
        B0, B1 = K0 * r, K1 * r
        fs[j] = A00 * J00 + B0 * K0
        fs[j + 1] = (A00 * J10 + A01) + B0 * K1
        fs[j + 2] = A10 * J00 + B1 * K0
        fs[j + 3] = (A10 * J10 + A11) + B1 * K1
    if bad:
        for k in range(6):
            fs[FS_KR_X + k] = math.nan


@njit(cache=True)
def _learn_bias(fp, fs, dv0, dv1, dv2, R, periods):
    """``bias += (T/(T + τ)) (Rᵀ dv) / T`` with ``T = periods · dt``."""
    T = periods * fp[FP_DT]
    g = T / (T + fp[FP_BIAS_TAU])
    for i in range(3):
        fs[FS_BIAS + i] = fs[FS_BIAS + i] + (g * (R[0, i] * dv0 + R[1, i] * dv1 + R[2, i] * dv2)) / T


@njit(cache=True)
def filter_step(fp, fs, eta1, R, v1, v2, t_eta1, has_accel, accel_ned, out):
    """One :meth:`StateFilter.step`: the estimate's ``η1, v1, v2`` into ``out`` (9,) at :data:`OUT_ETA1`,
    :data:`OUT_V1`, :data:`OUT_V2` (its ``R`` is the input's), ``fs`` advanced in place. Allocates nothing.

    Parameters
    ----------
    fp, fs : float64 arrays
        Parameters and state (module docstring).
    eta1, v1, v2 : (3,) float64
        Position sample (NED m), body velocity (m/s), body rates (rad/s).
    R : (3, 3) float64
        Attitude, body FRD → NED.
    t_eta1 : float
        Vehicle time of the position sample (the reference's ``eta1_time_s``); NaN for None (every step new).
    has_accel : bool
        An expected acceleration is given (the reference's ``accel_ned is not None``).
    accel_ned : (3,) float64
        That acceleration (m/s², NED); ignored unless ``has_accel`` and ``velocity_between_fixes = "model"``.
    out : (9,) float64
        The estimate ``[η1, v1, v2]``; also the kernel's scratch (it must not be one of the inputs).
    """
    if (eta1.shape[0] != 3 or v1.shape[0] != 3 or v2.shape[0] != 3 or accel_ned.shape[0] != 3
            or R.shape[0] != 3 or R.shape[1] != 3 or out.shape[0] != 9
            or fp.shape[0] != FP_SIZE or fs.shape[0] != FS_SIZE):
        raise ValueError("filter_step: eta1, v1, v2, accel_ned (3,), R (3, 3), out (9,), fp, fs of their sizes")
    kind = int(fp[FP_KIND])
    dt = fp[FP_DT]
    # periods the previous sample stood for; whether this one is new (StateFilter._new_position)
    periods = fs[FS_PERIODS]
    started = fs[FS_STARTED] != 0.0
    new = (not started) or t_eta1 != fs[FS_T_ETA1]
    fs[FS_T_ETA1] = t_eta1
    fs[FS_PERIODS] = 1.0 if new else periods + 1.0
    use_accel = has_accel and fp[FP_MODEL] != 0.0
    a0 = a1 = a2 = 0.0
    if use_accel:  # accel_ned + R · bias
        b0, b1, b2 = fs[FS_BIAS], fs[FS_BIAS + 1], fs[FS_BIAS + 2]
        a0 = accel_ned[0] + (R[0, 0] * b0 + R[0, 1] * b1 + R[0, 2] * b2)
        a1 = accel_ned[1] + (R[1, 0] * b0 + R[1, 1] * b1 + R[1, 2] * b2)
        a2 = accel_ned[2] + (R[2, 0] * b0 + R[2, 1] * b1 + R[2, 2] * b2)
    propagated = fs[FS_PROPAGATED] != 0.0
    if kind == KIND_KALMAN:
        if new:
            vm0 = R[0, 0] * v1[0] + R[0, 1] * v1[1] + R[0, 2] * v1[2]
            vm1 = R[1, 0] * v1[0] + R[1, 1] * v1[1] + R[1, 2] * v1[2]
            vm2 = R[2, 0] * v1[0] + R[2, 1] * v1[1] + R[2, 2] * v1[2]
            x = FS_KT_X
            if propagated and fs[FS_KT_INIT] != 0.0 and use_accel:
                _learn_bias(fp, fs, vm0 - (fs[x + 1] + dt * a0), vm1 - (fs[x + 3] + dt * a1),
                            vm2 - (fs[x + 5] + dt * a2), R, periods)
            fs[FS_PROPAGATED] = 0.0
            vm = out[OUT_V1:OUT_V1 + 3]  # scratch until the estimate is written
            vm[0], vm[1], vm[2] = vm0, vm1, vm2
            if fs[FS_KT_INIT] == 0.0:
                for i in range(3):
                    fs[x + 2 * i] = eta1[i]
                    fs[x + 2 * i + 1] = vm[i]
                fs[FS_KT_INIT] = 1.0
            else:
                _predict(fp, fs, FP_KT_Q, FS_KT_X, FS_KT_P)
                if periods == 1.0:
                    _update_translation(fs, eta1, vm, fp[FP_KT_R], fp[FP_KT_R + 1])
                else:
                    _update_translation(fs, eta1, vm, fp[FP_KT_R] / periods, fp[FP_KT_R + 1] / periods)
        else:
            if use_accel:
                fs[FS_PROPAGATED] = 1.0
            _predict(fp, fs, FP_KT_Q, FS_KT_X, FS_KT_P)
            if use_accel:
                h = 0.5 * dt * dt
                fs[FS_KT_X] += h * a0
                fs[FS_KT_X + 2] += h * a1
                fs[FS_KT_X + 4] += h * a2
                fs[FS_KT_X + 1] += dt * a0
                fs[FS_KT_X + 3] += dt * a1
                fs[FS_KT_X + 5] += dt * a2
        x = FS_KT_X
        for i in range(3):
            out[OUT_ETA1 + i] = fs[x + 2 * i]
            fs[FS_ETA1_IN + i] = fs[x + 2 * i]
        for i in range(3):  # v1 = Rᵀ v_ned
            out[OUT_V1 + i] = R[0, i] * fs[x + 1] + R[1, i] * fs[x + 3] + R[2, i] * fs[x + 5]
        if fs[FS_KR_INIT] == 0.0:
            for i in range(3):
                fs[FS_KR_X + 2 * i] = v2[i]
                fs[FS_KR_X + 2 * i + 1] = 0.0
            fs[FS_KR_INIT] = 1.0
        else:
            _predict(fp, fs, FP_KR_Q, FS_KR_X, FS_KR_P)
            _update_rates(fs, v2, fp[FP_KR_R])
        for i in range(3):
            out[OUT_V2 + i] = fs[FS_KR_X + 2 * i]
        fs[FS_STARTED] = 1.0
        return
    # td and none: the position input, measured or propagated over the period
    e = out[OUT_ETA1:OUT_ETA1 + 3]  # the position input, then the estimate
    vb = out[OUT_V1:OUT_V1 + 3]  # the body velocity the filter takes (measured, or propagated), then the estimate
    for i in range(3):
        vb[i] = v1[i]
    if new:
        vm0 = R[0, 0] * v1[0] + R[0, 1] * v1[1] + R[0, 2] * v1[2]
        vm1 = R[1, 0] * v1[0] + R[1, 1] * v1[1] + R[1, 2] * v1[2]
        vm2 = R[2, 0] * v1[0] + R[2, 1] * v1[1] + R[2, 2] * v1[2]
        o = FS_VNED_IN
        if propagated and started and use_accel:
            _learn_bias(fp, fs, vm0 - (fs[o] + dt * a0), vm1 - (fs[o + 1] + dt * a1),
                        vm2 - (fs[o + 2] + dt * a2), R, periods)
        fs[FS_PROPAGATED] = 0.0
        fs[o], fs[o + 1], fs[o + 2] = vm0, vm1, vm2
        for i in range(3):
            e[i] = eta1[i]
    elif use_accel:  # started: a step that is not new has a previous one
        fs[FS_PROPAGATED] = 1.0
        o = FS_VNED_IN
        p0, p1, p2 = fs[o], fs[o + 1], fs[o + 2]
        n0, n1, n2 = p0 + dt * a0, p1 + dt * a1, p2 + dt * a2
        fs[o], fs[o + 1], fs[o + 2] = n0, n1, n2
        for i in range(3):
            vb[i] = R[0, i] * n0 + R[1, i] * n1 + R[2, i] * n2
        h = 0.5 * dt
        e[0] = fs[FS_ETA1_IN] + h * (p0 + n0)
        e[1] = fs[FS_ETA1_IN + 1] + h * (p1 + n1)
        e[2] = fs[FS_ETA1_IN + 2] + h * (p2 + n2)
    else:
        for i in range(3):
            e[i] = fs[FS_ETA1_IN + i] + dt * (R[i, 0] * v1[0] + R[i, 1] * v1[1] + R[i, 2] * v1[2])
    for i in range(3):
        fs[FS_ETA1_IN + i] = e[i]
    fs[FS_STARTED] = 1.0
    v2_out = out[OUT_V2:OUT_V2 + 3]
    if kind == KIND_TD:
        _td_step(fp, fs, 0, e, e)
        _td_step(fp, fs, 1, vb, vb)
        _td_step(fp, fs, 2, v2, v2_out)
    else:
        for i in range(3):
            v2_out[i] = v2[i]
