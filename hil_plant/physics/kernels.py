"""The plant compiled (numba ``njit``): Table 2, the thruster bank, the sensors, a control period.

The readable reference stays the definition: :mod:`hil_plant.physics.disturbances`,
:mod:`hil_plant.physics.thrusters` (with the curves of :mod:`mixers.curves`), :mod:`hil_plant.physics.sensors`,
the RK4 of :mod:`auv.rigid_body`, and the period loop of :mod:`autopilot.sim.offline`. These kernels compute
the same numbers in the same floating-point order (``tests/test_fast_plant.py`` holds them to it), are
callable from other ``njit`` code (the offline simulator's fused loop) with plain float64 arrays, allocate
nothing and write into arrays the caller owns. :class:`hil_plant.physics.fast.FastPlant` wraps them for
Python callers.

Layouts (the one place they are written down; the builders at the end of this module fill them from the
reference objects):

``rb`` (27,)
    The rigid body: :mod:`auv.kernels` (``RB_*``), from a :class:`~hil_plant.physics.dynamics.PlantParams`
    by :func:`rigid_body_params_of`.
``dist`` (:data:`DIST_SIZE`,)
    ``[enabled (1.0 / 0.0), scale]``: Table 2 (:class:`~hil_plant.physics.disturbances.Table2Disturbance`)
    or none; :func:`dist_params`.
``trig`` (:data:`TRIG_SIZE`,)
    Table 2's cache ``[t, cos 0.05t, sin 0.05t, cos 0.03t, sin 0.03t]`` (``t = NaN``: empty), as the reference
    keeps it: an RK4 step asks twice at its mid time. State, not a parameter; :func:`trig_state`.
``bp`` (bank parameters; :func:`bank_params` from a :class:`~hil_plant.physics.thrusters.ThrusterBank`), ``n``
    thrusters, counts and offsets stored as floats:

    ==========================  ========  ====================================================================
    index                       width     value
    ==========================  ========  ====================================================================
    ``BK_N`` = 0                1         ``n``
    ``BK_NTAB`` = 1             1         floats in the table area (last block)
    ``bk_vec(n, V_UPPER)``      n         upper limit (N, ``max_forward_N``)
    ``bk_vec(n, V_LOWER)``      n         lower limit (N, ``−max_reverse_N``)
    ``bk_vec(n, V_TAU)``        n         lag time constant (s; <= 0: none)
    ``bk_vec(n, V_GAIN)``       n         the plant's gain on each thruster's force
    ``bk_vec(n, V_KIND)``       n         curve: ``CURVE_LINEAR`` (0) or ``CURVE_TABLE`` (1)
    ``bk_vec(n, V_FWD)``        n         the curve's ``max_forward_N`` (N)
    ``bk_vec(n, V_REV)``        n         the curve's ``max_reverse_N`` (N, a magnitude)
    ``bk_vec(n, V_TOFF)``       n         table curve: index in ``bp`` of its ``fit_pwm_us`` (``fit_thrust_N``
                                          follows it)
    ``bk_vec(n, V_TLEN)``       n         table curve: its points ``m``
    ``bk_vec(n, V_TLO)``        n         table curve: index of the dead band's low edge in the fit
    ``bk_vec(n, V_THI)``        n         table curve: index of the dead band's high edge
    ``bk_e(n)``                 6 n       effectiveness matrix ``E`` (6, n), row-major (body wrench per newton)
    ``bk_pinv(n)``              6 n       ``pinv(E · diag(gains))`` (n, 6), row-major (the trim)
    ``bk_tables(n)``            NTAB      per distinct table curve: ``fit_pwm_us`` (m) then ``fit_thrust_N`` (m)
    ==========================  ========  ====================================================================
``bs`` (bank state, ``5 n + 1``; :func:`bank_state`)
    ``[thrust_N (n), target_N (n), lag dt (1; NaN: none yet), lag end factors (n), lag mean factors (n),
    scratch (n)]``.
``noise`` (:data:`NOISE_SIZE`,)
    ``[position_m, velocity_mps, rate_radps, attitude_rad]`` (:class:`~hil_plant.physics.sensors.NoiseModel`);
    :func:`noise_params`.
``z`` (12,)
    One sample's standard normals: the reference draws ``rng.standard_normal(12)`` per sample (none when every
    level is zero); numpy's Generator gives the same numbers drawn in one block ``standard_normal((k, 12))``
    as in ``k`` calls (checked in the tests), so a caller pre-draws a block and hands :func:`measure` a row.
Measurement ``out`` (:data:`MEAS_SIZE`,)
    ``[η1 (3), R (9, row-major), v1 (3), v2 (3)]``.
``work`` (6, 13)
    Scratch of :func:`plant_rk4_step` (four RK4 rates, a stage state, the stage's disturbance in row 5).

Where the reference calls numpy on small arrays, the kernels reproduce its order: ``np.interp``'s formula
(:func:`interp`), ``np.clip`` (:func:`clip`), and the BLAS products ``E @ f`` and ``pinv @ w``
(:func:`blas_matvec`) and the attitude noise's 3 × 3 ``R @ R(δ)`` (:func:`blas_mat3`) as OpenBLAS's Haswell
kernels sum them: the kernels numpy's wheels pick on an AVX2 machine, and the ones ``tests/conftest.py`` and
``tools/make_golden.py`` pin on every x86-64 machine with AVX2 and FMA (:mod:`autopilot.logs.numerics`). Where
OpenBLAS runs other kernels (AVX-512 unpinned, another architecture) the reference itself changes in the last
bits and the kernels then differ from it there by rounding, not more.
"""
from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from auv.kernels import rates, rigid_body_params, rk4_combine, rk4_stage
from auv.rigid_body import body_constants, hydro_constants
from hil_plant.physics.disturbances import Table2Disturbance
from hil_plant.physics.dynamics import PlantParams
from hil_plant.physics.sensors import NoiseModel
from hil_plant.physics.thrusters import ThrusterBank
from mixers.curves import LinearCurve, TableCurve
from mixers.geometry import effectiveness_matrix

__all__ = [
    "BK_N", "BK_NTAB", "CURVE_LINEAR", "CURVE_TABLE", "DIST_SIZE", "MEAS_SIZE", "NOISE_SIZE", "TRIG_SIZE",
    "bank_params", "bank_set_normalised", "bank_set_thrust", "bank_state", "bank_step", "bank_stop",
    "bank_trim", "bank_wrench", "blas_mat3", "blas_matvec", "clip", "delay_line_push", "dist_params", "interp",
    "measure", "noise_params", "normalised_to_thrust", "plant_period", "plant_period_delayed", "plant_rk4_step",
    "rigid_body_params_of", "table2_forces", "thrust_to_normalised", "trig_state",
    "PERIOD_IDEAL", "PERIOD_NEW_COMMAND", "PERIOD_HOLD",
]

DIST_SIZE = 2
TRIG_SIZE = 5
NOISE_SIZE = 4
MEAS_SIZE = 18

BK_N, BK_NTAB, BK_HEAD = 0, 1, 2
V_UPPER, V_LOWER, V_TAU, V_GAIN, V_KIND, V_FWD, V_REV, V_TOFF, V_TLEN, V_TLO, V_THI = range(11)
N_VEC = 11
CURVE_LINEAR, CURVE_TABLE = 0, 1

PERIOD_IDEAL, PERIOD_NEW_COMMAND, PERIOD_HOLD = 0, 1, 2
""":func:`plant_period` modes: the law's wrench straight to the body (ideal actuators); a new thrust command
through the bank, then the substeps; the bank holding its command (a command delay filling up)."""


def bk_vec(n: int, v: int) -> int:
    """Offset in ``bp`` of per-thruster vector ``v`` (``V_*``): ``BK_HEAD + v n`` (the kernels write it out, so
    that numba does not compile one specialisation per constant ``v``)."""
    return BK_HEAD + v * n


@njit(cache=True)
def bk_e(n):
    return BK_HEAD + N_VEC * n


@njit(cache=True)
def bk_pinv(n):
    return BK_HEAD + (N_VEC + 6) * n


@njit(cache=True)
def bk_tables(n):
    return BK_HEAD + (N_VEC + 12) * n


# ------------------------------------------------------------------------------ numpy's orders

@intrinsic
def _fma(typingctx, a, b, c):
    """``a b + c`` rounded once (LLVM ``llvm.fma.f64``): what OpenBLAS's AVX2 kernels compute."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True)
def _lanes4(A, base, nb, x, fused):
    """Four strided partial sums ``l_k = Σ_{j ≡ k (4), j < nb} A[base + j] x[j]`` in order, then
    ``(l0 + l2) + (l1 + l3)``; fused: each step one fma (the AVX2 kernel), else multiply then add."""
    l0 = l1 = l2 = l3 = 0.0
    for j in range(0, nb, 4):
        if fused:
            l0 = _fma(A[base + j], x[j], l0)
            l1 = _fma(A[base + j + 1], x[j + 1], l1)
            l2 = _fma(A[base + j + 2], x[j + 2], l2)
            l3 = _fma(A[base + j + 3], x[j + 3], l3)
        else:
            l0 = l0 + A[base + j] * x[j]
            l1 = l1 + A[base + j + 1] * x[j + 1]
            l2 = l2 + A[base + j + 2] * x[j + 2]
            l3 = l3 + A[base + j + 3] * x[j + 3]
    return (l0 + l2) + (l1 + l3)


@njit(cache=True)
def blas_matvec(A, off, rows, cols, x, out):
    """``out = A @ x`` for ``A`` (rows, cols) row-major at ``A[off:]``, summed as numpy's ``matmul`` does on
    OpenBLAS x86-64 (``cblas_dgemv`` row-major → ``dgemv_t``, Haswell / Zen / SkylakeX kernels; ``cols`` <
    2048): the first ``4 ⌊cols/4⌋`` terms by the 4-row AVX2 kernel (fused lanes), the 2-row and 1-row SSE
    kernels for the rows left over (pairs, or lanes, without fma), then the last ``cols mod 4`` terms added
    as that kernel's C tail (compiled with contraction) does. One row is numpy's dot (``ddot``: in index
    order, no fma, for ``cols`` < 32)."""
    if rows == 1:
        acc = 0.0
        for j in range(cols):
            acc += A[off + j] * x[j]
        out[0] = acc
        return
    m3 = cols & 3
    nb = cols - m3
    r = 0
    if nb > 0:
        n4 = rows - (rows & 3)
        while r < n4:
            out[r] = 0.0 + _lanes4(A, off + r * cols, nb, x, True)
            r += 1
        if rows & 2:
            for _ in range(2):
                base = off + r * cols
                e = 0.0
                o = 0.0
                for j in range(0, nb, 2):
                    e = e + A[base + j] * x[j]
                    o = o + A[base + j + 1] * x[j + 1]
                out[r] = 0.0 + (e + o)
                r += 1
        if rows & 1:
            out[r] = 0.0 + _lanes4(A, off + r * cols, nb, x, False)
            r += 1
    else:
        for i in range(rows):
            out[i] = 0.0
    if m3 == 0:
        return
    for i in range(rows):
        base = off + i * cols + nb
        if m3 == 3:
            out[i] = out[i] + _fma(A[base + 2], x[nb + 2], _fma(A[base], x[nb], A[base + 1] * x[nb + 1]))
        elif m3 == 2:
            out[i] = out[i] + _fma(A[base], x[nb], A[base + 1] * x[nb + 1])
        else:
            out[i] = _fma(A[base], x[nb], out[i])


@njit(cache=True)
def blas_mat3(A, B, out):
    """``out = A @ B`` for 3 × 3 arrays flat row-major (9,), as numpy's ``matmul`` on OpenBLAS computes it
    (``dgemm``): each entry ``fma(a2, b2, fma(a1, b1, a0 b0))``. ``out`` is not ``A`` or ``B``."""
    for i in range(3):
        for j in range(3):
            out[3 * i + j] = _fma(A[3 * i + 2], B[6 + j], _fma(A[3 * i + 1], B[3 + j], A[3 * i] * B[j]))


@njit(cache=True)
def clip(x, lo, hi):
    """``np.clip(x, lo, hi)`` of one float64: ``min(max(x, lo), hi)`` with NaN propagated (numpy's ``_NPY_CLIP``)."""
    if math.isnan(x):
        return x
    m = x if x > lo else lo
    return m if m < hi else hi


# ------------------------------------------------------------------------------ Table 2

@njit(cache=True)
def table2_forces(u, v, w, p, q, r, t, dist, trig, out):
    """Table 2 through the frame map into ``out`` (6,): :meth:`Table2Disturbance.forces` term for term."""
    v11, v12, v13 = u, -v, -w
    v21, v22, v23 = p, -q, -r
    if trig[0] == t:
        c1, s1, c2, s2 = trig[1], trig[2], trig[3], trig[4]
    else:
        c1, s1 = math.cos(0.05 * t), math.sin(0.05 * t)
        c2, s2 = math.cos(0.03 * t), math.sin(0.03 * t)
        trig[0], trig[1], trig[2], trig[3], trig[4] = t, c1, s1, c2, s2
    k = dist[1]
    out[0] = k * (10.0 * (v11 + v11 * v12 + 2.0 * v12 * v13) + 5.0 * (c1 + s2))
    out[1] = -k * (10.0 * (v11 * v12 + v12 + 2.0 * v13) + 10.0 * s1 * c2)
    out[2] = -k * (10.0 * (2.0 * v12 * v13 + v11 * v12 * v13) + 2.0 * c1 + 8.0 * s1)
    out[3] = k * (5.0 * (v11 * v23 + v11 * v21 + v21 * v22 + 2.0 * v13 * v23) + 5.0 * c2 + 2.5 * s1)
    out[4] = -k * (5.0 * (2.0 * v11 * v12 * v21 + v12 * v22 + v13 * v23) + 5.0 * s2 * c1 + 2.5 * s2)
    out[5] = -k * (5.0 * (2.0 * v11 * v22 + v12 * v21 + v13 * v23) + 7.5 * s2 + 2.5 * c1)


@njit(cache=True)
def _stage_rates(s, w, t, rb, dist, trig, d, out):
    has_d = dist[0] != 0.0
    if has_d:
        table2_forces(s[7], s[8], s[9], s[10], s[11], s[12], t, dist, trig, d)
    rates(s, w, d, has_d, rb, out)


@njit(cache=True)
def plant_rk4_step(x, w, t, dt, rb, dist, trig, work, out):
    """One RK4 step of the plant over ``[t, t + dt]`` (s) under the body wrench ``w`` (6,) held over it, the
    disturbance evaluated at each stage's velocity and time (:func:`hil_plant.physics.dynamics.rk4_step`);
    into ``out`` (may be ``x``). ``work`` (6, 13) scratch."""
    h = 0.5 * dt
    k1, k2, k3, k4, st, d = work[0], work[1], work[2], work[3], work[4], work[5]
    _stage_rates(x, w, t, rb, dist, trig, d, k1)
    rk4_stage(x, k1, h, st)
    _stage_rates(st, w, t + h, rb, dist, trig, d, k2)
    rk4_stage(x, k2, h, st)
    _stage_rates(st, w, t + h, rb, dist, trig, d, k3)
    rk4_stage(x, k3, dt, st)
    _stage_rates(st, w, t + dt, rb, dist, trig, d, k4)
    rk4_combine(x, k1, k2, k3, k4, dt, out)


# ------------------------------------------------------------------------------ thrust curves

@njit(cache=True)
def thrust_to_normalised(bp, i, f):
    """Thruster ``i``'s curve: thrust (N) → normalised command (``ThrustCurve.thrust_to_normalised``)."""
    n = int(bp[BK_N])
    fwd = bp[(BK_HEAD + V_FWD * n) + i]
    rev = bp[(BK_HEAD + V_REV * n) + i]
    c = f if math.isfinite(f) else 0.0
    if bp[(BK_HEAD + V_KIND * n) + i] == CURVE_LINEAR:
        c = -rev if c < -rev else (fwd if c > fwd else c)
        return c / fwd if c >= 0.0 else c / rev
    # TableCurve: clip, the branch of the inverse on the thrust's side (interp), PWM → u, clip
    c = clip(c, -rev, fwd)
    toff = int(bp[(BK_HEAD + V_TOFF * n) + i])
    m = int(bp[(BK_HEAD + V_TLEN * n) + i])
    lo = int(bp[(BK_HEAD + V_TLO * n) + i])
    hi = int(bp[(BK_HEAD + V_THI * n) + i])
    if c > 0.0:  # forward branch: fit[hi:]
        pwm = interp(c, bp, toff + m + hi, toff + hi, m - hi)
    elif c < 0.0:  # reverse branch: fit[:lo + 1]
        pwm = interp(c, bp, toff + m, toff, lo + 1)
    else:
        pwm = 1500.0
    u = (pwm - 1500.0) / 400.0
    return clip(u, -1.0, 1.0)


@njit(cache=True)
def interp(x, a, xoff, foff, m):
    """``np.interp(x, a[xoff:xoff+m], a[foff:foff+m])`` for one float (two slices of one array), numpy's
    formula and edge cases (``numpy/_core/src/multiarray/compiled_base.c``: ``arr_interp``)."""
    if math.isnan(x):
        return x
    xl = xoff + m - 1
    if x > a[xl]:
        return a[foff + m - 1]
    if x < a[xoff]:
        return a[foff]
    if m == 1:
        return a[foff]
    if x == a[xl]:
        return a[foff + m - 1]
    lo, hi = 0, m - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if x >= a[xoff + mid]:
            lo = mid
        else:
            hi = mid
    j = lo
    x0, x1 = a[xoff + j], a[xoff + j + 1]
    f0, f1 = a[foff + j], a[foff + j + 1]
    if x0 == x:
        return f0
    slope = (f1 - f0) / (x1 - x0)
    res = slope * (x - x0) + f0
    if math.isnan(res):
        res = slope * (x - x1) + f1
        if math.isnan(res) and f0 == f1:
            res = f0
    return res


@njit(cache=True)
def normalised_to_thrust(bp, i, u):
    """Thruster ``i``'s curve: normalised command → thrust (N) (``ThrustCurve.normalised_to_thrust``)."""
    n = int(bp[BK_N])
    c = u if math.isfinite(u) else 0.0
    c = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)
    if bp[(BK_HEAD + V_KIND * n) + i] == CURVE_LINEAR:
        return c * bp[(BK_HEAD + V_FWD * n) + i] if c >= 0.0 else c * bp[(BK_HEAD + V_REV * n) + i]
    toff = int(bp[(BK_HEAD + V_TOFF * n) + i])
    m = int(bp[(BK_HEAD + V_TLEN * n) + i])
    return interp(1500.0 + 400.0 * c, bp, toff, toff + m, m)


# ------------------------------------------------------------------------------ the thruster bank

@njit(cache=True)
def bank_set_normalised(bp, bs, u):
    """``ThrusterBank.set_normalised``: the target thrust of command ``u`` (n,) through each curve."""
    n = int(bp[BK_N])
    for i in range(n):
        bs[n + i] = normalised_to_thrust(bp, i, u[i])


@njit(cache=True)
def bank_set_thrust(bp, bs, f):
    """``ThrusterBank.set_thrust``: newtons → normalised → newtons (the dead band; no quantisation: the
    reference passes the float command, as HIL_ACTUATOR_CONTROLS does)."""
    n = int(bp[BK_N])
    for i in range(n):
        bs[n + i] = normalised_to_thrust(bp, i, thrust_to_normalised(bp, i, f[i]))


@njit(cache=True)
def bank_stop(bp, bs):
    n = int(bp[BK_N])
    for i in range(n):
        bs[n + i] = 0.0


@njit(cache=True)
def bank_trim(bp, bs, wrench6, out):
    """``ThrusterBank.trim``: ``clip(pinv(E diag(gains)) @ wrench6, lower, upper)`` into ``out`` (n,), set as
    the thrust now and the target."""
    n = int(bp[BK_N])
    blas_matvec(bp, bk_pinv(n), n, 6, wrench6, out)
    up, lw = (BK_HEAD + V_UPPER * n), (BK_HEAD + V_LOWER * n)
    for i in range(n):
        f = clip(out[i], bp[lw + i], bp[up + i])
        out[i] = f
        bs[i] = f
        bs[n + i] = f


@njit(cache=True)
def bank_step(bp, bs, dt, out):
    """``ThrusterBank.step``: advance each lag by ``dt`` (s); the mean body wrench over it into ``out`` (6,)."""
    n = int(bp[BK_N])
    up, lw, ta, ga = (BK_HEAD + V_UPPER * n), (BK_HEAD + V_LOWER * n), (BK_HEAD + V_TAU * n), (BK_HEAD + V_GAIN * n)
    fa, fb, sc = 2 * n + 1, 3 * n + 1, 4 * n + 1
    if bs[2 * n] != dt:
        for i in range(n):
            tau = bp[ta + i]
            bs[fa + i] = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
            bs[fb + i] = 0.0 if tau <= 0.0 else tau * (1.0 - math.exp(-dt / tau)) / dt
        bs[2 * n] = dt
    for i in range(n):
        tg, lo, hi = bs[n + i], bp[lw + i], bp[up + i]
        c = tg if (tg >= lo or math.isnan(tg)) else lo  # np.maximum
        c = c if (c <= hi or math.isnan(c)) else hi  # np.minimum
        f = bs[i]
        mean = c + bs[fb + i] * (f - c)
        bs[i] = f + bs[fa + i] * (c - f)
        bs[sc + i] = bp[ga + i] * mean
    blas_matvec(bp, bk_e(n), 6, n, bs[sc:sc + n], out)


@njit(cache=True)
def bank_wrench(bp, bs, out):
    """``ThrusterBank.wrench``: the body wrench of the thrust now into ``out`` (6,)."""
    n = int(bp[BK_N])
    ga, sc = (BK_HEAD + V_GAIN * n), 4 * n + 1
    for i in range(n):
        bs[sc + i] = bp[ga + i] * bs[i]
    blas_matvec(bp, bk_e(n), 6, n, bs[sc:sc + n], out)


# ------------------------------------------------------------------------------ a control period

@njit(cache=True)
def plant_period(x, t, hdt, sub, mode, wrench5, cmd, rb, dist, trig, bp, bs, work, w6):
    """One control period from time ``t`` (s): ``sub`` RK4 substeps of ``hdt`` (s) at ``t + j hdt``, ``x``
    (13,) advanced in place, as :func:`autopilot.sim.offline.simulate`'s loop does.

    ``mode``: ``PERIOD_IDEAL``: the law's wrench ``wrench5 = [T_x, T_z, τ_x, τ_y, τ_z]`` to the body, no sway
    force (``bp``, ``bs``, ``cmd`` unused); ``PERIOD_NEW_COMMAND``: ``bank_set_thrust(cmd)`` (n,) then each
    substep under ``bank_step(hdt)``; ``PERIOD_HOLD``: the bank as it is (the delay line not yet full).
    ``w6`` (6,) scratch.
    """
    if mode == PERIOD_IDEAL:
        w6[0], w6[1], w6[2] = wrench5[0], 0.0, wrench5[1]
        w6[3], w6[4], w6[5] = wrench5[2], wrench5[3], wrench5[4]
        for j in range(sub):
            plant_rk4_step(x, w6, t + j * hdt, hdt, rb, dist, trig, work, x)
        return
    if mode == PERIOD_NEW_COMMAND:
        bank_set_thrust(bp, bs, cmd)
    for j in range(sub):
        bank_step(bp, bs, hdt, w6)
        plant_rk4_step(x, w6, t + j * hdt, hdt, rb, dist, trig, work, x)


@njit(cache=True)
def plant_period_delayed(x, t, hdt, sub, sent, ring, ring_state, cmd, rb, dist, trig, bp, bs, work, w6):
    """:func:`plant_period` through the bank with the command ``sent`` (n,) this period entering the
    command delay (:func:`delay_line_push`; ``cmd`` (n,) scratch receives what comes out), as the offline
    simulator's ``pending`` list does."""
    mode = PERIOD_NEW_COMMAND if delay_line_push(ring, ring_state, sent, cmd) else PERIOD_HOLD
    plant_period(x, t, hdt, sub, mode, w6, cmd, rb, dist, trig, bp, bs, work, w6)


@njit(cache=True)
def delay_line_push(ring, state, cmd, out):
    """The simulator's command delay (``pending``): push ``cmd`` (n,); True with the command sent
    ``lag`` periods ago in ``out`` once ``lag`` are queued. ``ring`` (lag, n); ``state`` ``[count, head]``.
    With ``lag = 0`` (``ring`` of 0 rows) ``out`` is ``cmd``."""
    lag = ring.shape[0]
    n = cmd.shape[0]
    if lag == 0:
        for i in range(n):
            out[i] = cmd[i]
        return True
    count, head = int(state[0]), int(state[1])
    if count < lag:
        slot = (head + count) % lag
        for i in range(n):
            ring[slot, i] = cmd[i]
        state[0] = count + 1
        return False
    for i in range(n):
        out[i] = ring[head, i]
        ring[head, i] = cmd[i]
    state[1] = (head + 1) % lag
    return True


# ------------------------------------------------------------------------------ sensors

@njit(cache=True)
def measure(x, noise, z, out):
    """The sensors at true state ``x`` (13,) into ``out`` (:data:`MEAS_SIZE`): :func:`sensors.measure` with
    ``z`` (12,) its standard normals (not read when every level is zero: then the reference draws none).

    Returns 0, or 1 for a quaternion of zero (or non-finite) norm, where the reference raises ``ValueError``.
    """
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if not n > 0.0:
        return 1
    qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    out[3] = 1.0 - 2.0 * (qy * qy + qz * qz)
    out[4] = 2.0 * (qx * qy - qz * qw)
    out[5] = 2.0 * (qx * qz + qy * qw)
    out[6] = 2.0 * (qx * qy + qz * qw)
    out[7] = 1.0 - 2.0 * (qx * qx + qz * qz)
    out[8] = 2.0 * (qy * qz - qx * qw)
    out[9] = 2.0 * (qx * qz - qy * qw)
    out[10] = 2.0 * (qy * qz + qx * qw)
    out[11] = 1.0 - 2.0 * (qx * qx + qy * qy)
    sp, sv, sr, sa = noise[0], noise[1], noise[2], noise[3]
    if not (sp != 0.0 or sv != 0.0 or sr != 0.0 or sa != 0.0):
        for i in range(3):
            out[i] = x[i]
            out[12 + i] = x[7 + i]
            out[15 + i] = x[10 + i]
        return 0
    for i in range(3):
        out[i] = x[i] + sp * z[i]
        out[12 + i] = x[7 + i] + sv * z[3 + i]
        out[15 + i] = x[10 + i] + sr * z[6 + i]
    if sa != 0.0:
        # R · rot_zyx(δ), δ = σ_a z[9:12] (auv.frames.rot_zyx term for term), multiplied as blas_mat3 does
        roll, pitch, yaw = sa * z[9], sa * z[10], sa * z[11]
        cphi, sphi = math.cos(roll), math.sin(roll)
        cth, sth = math.cos(pitch), math.sin(pitch)
        cpsi, spsi = math.cos(yaw), math.sin(yaw)
        d00, d01, d02 = cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth
        d10, d11, d12 = spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi
        d20, d21, d22 = -sth, cth * sphi, cth * cphi
        for i in range(3):
            a0, a1, a2 = out[3 + 3 * i], out[4 + 3 * i], out[5 + 3 * i]
            out[3 + 3 * i] = _fma(a2, d20, _fma(a1, d10, a0 * d00))
            out[4 + 3 * i] = _fma(a2, d21, _fma(a1, d11, a0 * d01))
            out[5 + 3 * i] = _fma(a2, d22, _fma(a1, d12, a0 * d02))
    return 0


# ------------------------------------------------------------------------------ builders (Python)

def rigid_body_params_of(p: PlantParams) -> np.ndarray:
    """``rb`` of the plant's parameters (the reference's :func:`body_constants`, :func:`hydro_constants`)."""
    body = body_constants(p.M, p.I, p.net_weight_N)
    hydro = (hydro_constants(p.current_ned_mps, p.linear_damping, p.quadratic_damping, p.buoyancy_N, p.cob_m)
             if p.profile == "realistic" else None)
    return rigid_body_params(body, hydro)


def dist_params(dist: Table2Disturbance | None) -> np.ndarray:
    """``dist`` of a Table 2 disturbance, or of none."""
    if dist is None:
        return np.zeros(DIST_SIZE)
    if type(dist) is not Table2Disturbance:
        raise NotImplementedError(f"no compiled form of disturbance {type(dist).__name__}")
    return np.array([1.0, float(dist.scale)])


def trig_state() -> np.ndarray:
    """An empty Table 2 cache."""
    s = np.zeros(TRIG_SIZE)
    s[0] = math.nan
    return s


def noise_params(noise: NoiseModel) -> np.ndarray:
    return np.array([noise.position_m, noise.velocity_mps, noise.rate_radps, noise.attitude_rad], dtype=float)


def _curve_kind(curve) -> int:
    """The compiled kind of a curve, refusing any class whose conversions are not exactly the two here."""
    for base, kind in ((LinearCurve, CURVE_LINEAR), (TableCurve, CURVE_TABLE)):
        if isinstance(curve, base):
            cls = type(curve)
            for meth in ("thrust_to_normalised", "normalised_to_thrust", "thrust_to_pwm_us", "pwm_us_to_thrust"):
                if getattr(cls, meth) is not getattr(base, meth):
                    raise NotImplementedError(f"curve {curve.name!r} ({cls.__name__}) overrides {meth}: "
                                              f"no compiled form")
            if base is LinearCurve and (cls._normalised_of is not LinearCurve._normalised_of
                                        or cls._thrust_of is not LinearCurve._thrust_of):
                raise NotImplementedError(f"curve {curve.name!r} ({cls.__name__}): no compiled form")
            return kind
    raise NotImplementedError(f"curve {getattr(curve, 'name', curve)!r} ({type(curve).__name__}): "
                              f"only LinearCurve and TableCurve have a compiled form")


def bank_params(bank: ThrusterBank) -> np.ndarray:
    """``bp`` (module docstring) of a constructed bank: its limits, lags, gains, curves (the groups it
    converts with), effectiveness matrix and the trim's pseudo-inverse (computed as
    :func:`mixers.allocation.trim_thrust_N` computes it)."""
    n = len(bank.thrusters)
    kinds, fwd, rev = np.zeros(n), np.zeros(n), np.zeros(n)
    toff, tlen, tlo, thi = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    tables: list[np.ndarray] = []
    at = int(bk_tables(n))
    for curve, index in bank._groups:  # the curves the bank converts with (one per group)
        kind = _curve_kind(curve)
        ix = np.asarray(index, dtype=int)
        kinds[ix], fwd[ix], rev[ix] = kind, curve.max_forward_N, curve.max_reverse_N
        if kind == CURVE_TABLE:
            pwm, thrust = np.asarray(curve.fit_pwm_us, float), np.asarray(curve.fit_thrust_N, float)
            lo = int(np.flatnonzero(pwm == curve.deadband_us[0])[0])
            hi = int(np.flatnonzero(pwm == curve.deadband_us[1])[0])
            toff[ix], tlen[ix], tlo[ix], thi[ix] = at, pwm.size, lo, hi
            tables += [pwm, thrust]
            at += 2 * pwm.size
    tab = np.concatenate(tables) if tables else np.zeros(0)
    gains = np.asarray(bank.gains, dtype=float)
    pinv = np.linalg.pinv(effectiveness_matrix(bank.thrusters) * gains)
    vecs = (bank.upper, bank.lower, bank.tau, gains, kinds, fwd, rev, toff, tlen, tlo, thi)
    bp = np.concatenate([np.array([float(n), float(tab.size)]), *(np.asarray(v, float) for v in vecs),
                         np.ascontiguousarray(bank.E, dtype=float).ravel(), pinv.ravel(), tab])
    assert bp.size == bk_tables(n) + tab.size
    return bp


def bank_state(bank: ThrusterBank) -> np.ndarray:
    """``bs`` of a bank as it is now (its thrust and target; the lag factors computed on the first step)."""
    n = len(bank.thrusters)
    bs = np.zeros(5 * n + 1)
    bs[0:n] = bank.thrust_N
    bs[n:2 * n] = bank.target_N
    bs[2 * n] = math.nan
    return bs



def _refresh_cache() -> None:
    """The plant's period inlines the rigid body of :mod:`auv.kernels`: flush this module's caches when that
    file changed (:mod:`auv.kernel_cache`)."""
    from pathlib import Path

    import auv.kernels
    from auv.kernel_cache import refresh
    from numba.core.registry import CPUDispatcher

    here = [v for v in globals().values() if isinstance(v, CPUDispatcher) and v.py_func.__module__ == __name__]
    refresh(here, [Path(__file__), Path(auv.kernels.__file__)])


_refresh_cache()
