"""Compiled control allocation: :meth:`mixers.allocation.Allocator.allocate` as a numba kernel on one flat
float64 array.

The reference (:mod:`mixers.allocation`) is the readable definition and the tests' oracle
(``tests/test_fast_allocation.py``); :func:`allocate` does the same steps: the unsaturated solution ``P w``,
and when it leaves the box, the same active-set bounded least squares from the same warm start, with the same
precomputed subset inverses, the same ratio test, KKT test and tolerances, then the final clip, ``achieved``,
``unallocated`` (0 on passive rows), ``saturated`` and ``feasible``. Its matrix-vector products sum in index
order where numpy's BLAS may reassociate (a few ulp), so the outputs agree to rounding (measured in the tests),
and the discrete decisions (which thruster hits a bound, which is freed) agree unless two candidates tie to
rounding.

Layout of the parameter array ``alp`` (float64), built by :func:`allocator_params` from a constructed
:class:`~mixers.allocation.Allocator` (the one place it is defined; header indices are module constants,
block offsets are stored in the header so that other njit code needs no arithmetic):

=====================  ======================================================================================
``AL_N``               n, thrusters
``AL_M``               m, rows solved for: 5, or 6 with the sway row held at 0 (``Allocator.holds_sway``)
``AL_ALL_ACTIVE``      1.0 when no row is passive
``AL_MAX_ITER``        active-set iterations of the saturated solve
``AL_GRAD_SCALE``      the KKT gradient tolerance's scale (``Allocator._gradient_scale``)
``AL_THRUST_SCALE``    ``Allocator._thrust_scale``
``AL_ACTIVE`` (5)      1.0 for a row with weight (not passive)
``AL_OFF_B``           offset of ``B`` (5 × n, row-major): the controlled rows, ``achieved = B f``
``AL_OFF_BS``          offset of ``B_s`` (m × n): the rows solved for
``AL_OFF_P``           offset of ``P`` (n × 5): the unsaturated inverse
``AL_OFF_G``           offset of ``Bᵀ W²`` (n × m): the KKT gradient
``AL_OFF_LOWER``       offset of the lower limits (n), then the upper limits (n), then the saturation
                       thresholds ``lower + tol`` (n) and ``upper − tol`` (n)
``AL_OFF_SUB``         offset of the subset inverses, 2ⁿ × n × m: subset ``Σ 2^i`` over the free thrusters ``i``
=====================  ======================================================================================
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from mixers.allocation import FEASIBLE_RTOL, Allocator

AL_N = 0
AL_M = 1
AL_ALL_ACTIVE = 2
AL_MAX_ITER = 3
AL_GRAD_SCALE = 4
AL_THRUST_SCALE = 5
AL_ACTIVE = 6
AL_OFF_B = 11
AL_OFF_BS = 12
AL_OFF_P = 13
AL_OFF_G = 14
AL_OFF_LOWER = 15
AL_OFF_SUB = 16
AL_HEADER = 17

MAX_THRUSTERS = 12
"""Above this many thrusters the reference computes each subset inverse per call (no table): not compiled."""


def unsupported(alloc: Allocator) -> str | None:
    """Why :func:`allocator_params` cannot represent ``alloc`` (None when it can)."""
    if alloc._subsets is None or alloc.B.shape[1] > MAX_THRUSTERS:
        return (f"{alloc.B.shape[1]} thrusters: the compiled allocator needs the precomputed subset inverses "
                f"(at most {MAX_THRUSTERS} thrusters)")
    return None


def allocator_params(alloc: Allocator) -> np.ndarray:
    """The parameter array ``alp`` (module docstring) of a constructed reference allocator.

    Raises
    ------
    NotImplementedError
        When the allocator has no precomputed subset inverses (:func:`unsupported`).
    """
    why = unsupported(alloc)
    if why is not None:
        raise NotImplementedError(why)
    n = alloc.B.shape[1]
    m = alloc._Bs.shape[0]
    blocks = [np.asarray(alloc.B, float), np.asarray(alloc._Bs, float), np.asarray(alloc.P, float),
              np.asarray(alloc._gradient, float), np.asarray(alloc.lower_N, float), np.asarray(alloc.upper_N, float),
              np.asarray(alloc._lower_sat, float), np.asarray(alloc._upper_sat, float),
              np.asarray(alloc._subsets, float)]
    assert blocks[-1].shape == (1 << n, n, m)
    head = np.zeros(AL_HEADER)
    head[AL_N], head[AL_M] = n, m
    head[AL_ALL_ACTIVE] = 1.0 if alloc._all_active else 0.0
    head[AL_MAX_ITER] = alloc.max_iterations
    head[AL_GRAD_SCALE] = alloc._gradient_scale
    head[AL_THRUST_SCALE] = alloc._thrust_scale
    head[AL_ACTIVE:AL_ACTIVE + 5] = np.asarray(alloc._active, float)
    offsets = np.cumsum([AL_HEADER] + [b.size for b in blocks])
    for idx, off in zip((AL_OFF_B, AL_OFF_BS, AL_OFF_P, AL_OFF_G, AL_OFF_LOWER), offsets[:5]):
        head[idx] = off
    head[AL_OFF_SUB] = offsets[8]
    out = np.concatenate([head] + [b.ravel() for b in blocks])
    assert out.size == offsets[-1]
    return out


def result_views(out: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``thrust_N, achieved, unallocated``: the views of :func:`allocate`'s ``out`` for ``n`` thrusters."""
    return out[:n], out[n:n + 5], out[n + 5:n + 10]


@njit(cache=True)
def _solve_box(alp, n, m, ws, f):
    """The reference's ``Allocator._solve_box``: active-set bounded least squares from ``f`` (in place), on the
    m rows ``ws``."""
    oBs = int(alp[AL_OFF_BS])
    oG = int(alp[AL_OFF_G])
    lo = int(alp[AL_OFF_LOWER])
    up = lo + n
    oS = int(alp[AL_OFF_SUB])
    work = np.empty(5 * n + m)  # one allocation for the iteration's vectors
    side = work[0:n]
    step = work[n:2 * n]
    bound = work[2 * n:3 * n]
    ratio = work[3 * n:4 * n]
    towards = work[4 * n:5 * n]  # 1.0 where the step goes towards the upper limit
    r = work[5 * n:5 * n + m]
    for i in range(n):
        side[i] = (1.0 if f[i] >= alp[up + i] else 0.0) - (1.0 if f[i] <= alp[lo + i] else 0.0)
        v = f[i]
        v = v if (v > alp[lo + i] or v != v) else alp[lo + i]  # np.clip
        f[i] = v if (v < alp[up + i] or v != v) else alp[up + i]
    wmax = 0.0
    for j in range(m):  # np.abs(w).max()
        a = abs(ws[j])
        if a > wmax or a != a:
            wmax = a
    gradient_tol = alp[AL_GRAD_SCALE] * (1.0 + wmax + alp[AL_THRUST_SCALE])
    for _ in range(int(alp[AL_MAX_ITER])):
        for j in range(m):  # r = w − B f
            s = 0.0
            for i in range(n):
                s += alp[oBs + j * n + i] * f[i]
            r[j] = ws[j] - s
        mask = 0
        for i in range(n):
            if side[i] == 0.0:
                mask += 1 << i
        base = oS + mask * n * m
        t = math.inf
        t_nan = False
        for i in range(n):  # step = S r (zero for fixed thrusters), the ratio test
            s = 0.0
            for j in range(m):
                s += alp[base + i * m + j] * r[j]
            step[i] = s
            towards[i] = 1.0 if s > 0.0 else 0.0
            bound[i] = alp[up + i] if s > 0.0 else alp[lo + i]
            ratio[i] = (bound[i] - f[i]) / s if (s > 0.0 or s < 0.0) else math.inf
            if ratio[i] != ratio[i]:
                t_nan = True
            elif ratio[i] < t:
                t = ratio[i]
        if t_nan:  # np.min: NaN propagates
            t = math.nan
        if t < 1.0:
            tt = t if t >= 0.0 else 0.0  # max(t, 0.0)
            thresh = t * (1.0 + 1e-12) + 1e-15
            for i in range(n):
                f[i] += tt * step[i]
                if ratio[i] <= thresh:
                    f[i] = bound[i]
                    side[i] = 1.0 if towards[i] != 0.0 else -1.0
            continue
        for i in range(n):
            f[i] += step[i]
        for j in range(m):  # B f − w
            s = 0.0
            for i in range(n):
                s += alp[oBs + j * n + i] * f[i]
            r[j] = s - ws[j]
        jmax = 0
        vmax = -math.inf
        for i in range(n):  # violation = side · (G (B f − w)); argmax (first; NaN first)
            s = 0.0
            for j in range(m):
                s += alp[oG + i * m + j] * r[j]
            v = side[i] * s
            if v != v:
                jmax, vmax = i, v
                break
            if v > vmax or i == 0:
                jmax, vmax = i, v
        if vmax <= gradient_tol:
            break
        side[jmax] = 0.0


@njit(cache=True)
def allocate(alp, w, out, saturated):
    """:meth:`Allocator.allocate` of the wrench ``w`` (5,) into ``out`` and ``saturated``; returns
    ``(feasible, finite_input)``.

    Parameters
    ----------
    alp : float64 array
        Parameters (module docstring).
    w : (5,) float64
        Requested [X N, Z N, K N·m, M N·m, N N·m], body FRD.
    out : (n + 10,) float64, out
        ``[thrust_N (n), achieved (5), unallocated (5)]``: thrust per thruster (N) within the limits, ``B f``,
        ``w − B f`` (0 on passive rows); :func:`result_views` splits it.
    saturated : (n,) bool, out
        Thruster at a limit (within ``SATURATION_RTOL``).
    """
    n = int(alp[AL_N])
    m = int(alp[AL_M])
    if w.shape[0] != 5 or out.shape[0] != n + 10 or saturated.shape[0] != n:
        raise ValueError("allocate: w (5,), out (n + 10,), saturated (n,)")
    thrust = out[0:n]
    achieved = out[n:n + 5]
    unallocated = out[n + 5:n + 10]
    for j in range(5):
        if not math.isfinite(w[j]):  # Allocator._fault
            for i in range(n):
                thrust[i] = 0.0
                saturated[i] = False
            for k in range(5):
                achieved[k] = 0.0
                unallocated[k] = w[k] if math.isfinite(w[k]) else 0.0
            return False, False
    oP = int(alp[AL_OFF_P])
    lo = int(alp[AL_OFF_LOWER])
    up = lo + n
    outside = False
    for i in range(n):  # f = P w
        s = 0.0
        for j in range(5):
            s += alp[oP + i * 5 + j] * w[j]
        thrust[i] = s
        if s < alp[lo + i] or s > alp[up + i]:
            outside = True
    if outside:
        ws = np.zeros(m)
        for j in range(5):
            ws[j] = w[j]
        _solve_box(alp, n, m, ws, thrust)
        for i in range(n):  # final guard (np.clip)
            v = thrust[i]
            v = v if (v > alp[lo + i] or v != v) else alp[lo + i]
            thrust[i] = v if (v < alp[up + i] or v != v) else alp[up + i]
    oB = int(alp[AL_OFF_B])
    all_active = alp[AL_ALL_ACTIVE] != 0.0
    wmax = 0.0
    for j in range(5):
        s = 0.0
        for i in range(n):
            s += alp[oB + j * n + i] * thrust[i]
        achieved[j] = s
        active = all_active or alp[AL_ACTIVE + j] != 0.0
        unallocated[j] = w[j] - s if active else 0.0
        if active and abs(w[j]) > wmax:
            wmax = abs(w[j])
    for i in range(n):
        saturated[i] = thrust[i] >= alp[up + n + n + i] or thrust[i] <= alp[up + n + i]
    tol = FEASIBLE_RTOL * (1.0 + wmax)
    feasible = True
    for j in range(5):
        if not (abs(unallocated[j]) <= tol):
            feasible = False
    return feasible, True
