"""The rigid-body model of :mod:`auv.rigid_body` compiled (numba ``njit``): its rates and its RK4 step.

The same equations, in the same floating-point order, as the readable reference :mod:`auv.rigid_body`
(which stays the definition; ``tests/test_fast_plant.py`` holds the two to each other). Every function
here is callable from other ``njit`` code with plain float64 arrays, allocates nothing, and writes its
result into an ``out`` array the caller owns.

State ``s`` (13,): ``[η1 (3, NED m), q (4, w-x-y-z body→NED), v1 (3, body m/s), v2 (3, body rad/s)]``.
Wrench ``w`` (6,): ``[X, Y, Z, K, M, N]`` (N, N·m, body FRD). Body forces ``d`` (6,): ``[d1 (N), d2 (N·m)]``,
body frame, already evaluated at the state they act on (the reference's ``forces`` callable; the plant
evaluates its disturbance per RK4 stage, :mod:`hil_plant.physics.kernels`; the delay predictor holds them).

Parameters ``rb`` (:data:`RB_SIZE` floats, built by :func:`rigid_body_params` from the reference's
:func:`auv.rigid_body.body_constants` and :func:`auv.rigid_body.hydro_constants` tuples), the one layout:

====================  ======  =============================================================
index                 width   value
====================  ======  =============================================================
``RB_M`` = 0           3      diagonal mass ``m1, m2, m3`` (kg, added mass included)
``RB_I`` = 3           3      diagonal inertia ``i1, i2, i3`` (kg·m², added inertia included)
``RB_W`` = 6           1      net weight ``W = m g − b`` (N, > 0 sinks)
``RB_HYDRO`` = 7       1      1.0: the hydrodynamic terms below apply (profile ``realistic``); 0.0: rigid body alone
``RB_CURRENT`` = 8     3      ocean current, NED (m/s)
``RB_DL`` = 11         6      linear damping on ``u, v, w, p, q, r``
``RB_DQ`` = 17         6      quadratic damping on ``u, v, w, p, q, r``
``RB_NB`` = 23         1      ``−b`` (N): buoyancy, up
``RB_COB`` = 24        3      centre of buoyancy from the CG, body FRD (m)
====================  ======  =============================================================

Bit for bit: numba compiles without ``fastmath`` (no reassociation, no fused multiply-add), ``math.sqrt``
is correctly rounded, and the reference's one numpy reduction, ``|q|²`` by ``numpy.dot`` of four floats,
sums in index order, as written out here (checked against numpy in the tests).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numba import njit

__all__ = ["RB_COB", "RB_CURRENT", "RB_DL", "RB_DQ", "RB_HYDRO", "RB_I", "RB_M", "RB_NB", "RB_SIZE", "RB_W",
           "rates", "rigid_body_params", "rk4_combine", "rk4_stage", "rk4_step"]

RB_M, RB_I, RB_W, RB_HYDRO, RB_CURRENT, RB_DL, RB_DQ, RB_NB, RB_COB = 0, 3, 6, 7, 8, 11, 17, 23, 24
RB_SIZE = 27


def rigid_body_params(body: Sequence[float], hydro: Sequence[float] | None) -> np.ndarray:
    """``rb`` (module docstring) from :func:`auv.rigid_body.body_constants` (7 floats) and
    :func:`auv.rigid_body.hydro_constants` (19 floats, or None for the rigid body alone)."""
    if len(body) != 7 or (hydro is not None and len(hydro) != 19):
        raise ValueError(f"body needs 7 floats and hydro 19 or None (got {len(body)}, "
                         f"{None if hydro is None else len(hydro)})")
    rb = np.zeros(RB_SIZE)
    rb[0:7] = body
    if hydro is not None:
        rb[RB_HYDRO] = 1.0
        rb[RB_CURRENT:RB_SIZE] = hydro
    return rb


@njit(cache=True)
def rates(s, w, d, has_d, rb, out):
    """``ṡ`` (13,) of state ``s`` under wrench ``w`` and body forces ``d`` (added when ``has_d``) into ``out``.

    :func:`auv.rigid_body.rates` term for term; the quaternion need not be unit (normalised here).
    """
    qw, qx, qy, qz = s[3], s[4], s[5], s[6]
    u, v, ww = s[7], s[8], s[9]
    pp, qq, rr = s[10], s[11], s[12]
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    # auv.frames.rot_entries_from_unit_quat
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qz * qw)
    r02 = 2.0 * (qx * qz + qy * qw)
    r10 = 2.0 * (qx * qy + qz * qw)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qx * qw)
    r20 = 2.0 * (qx * qz - qy * qw)
    r21 = 2.0 * (qy * qz + qx * qw)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    m1, m2, m3 = rb[0], rb[1], rb[2]
    i1, i2, i3 = rb[3], rb[4], rb[5]
    W = rb[6]
    mx, my, mz = w[3], w[4], w[5]

    # −S(v2) M v1 = −(v2 × M v1)
    mu, mv, mw = m1 * u, m2 * v, m3 * ww
    fx = -(qq * mw - rr * mv) + w[0]
    fy = -(rr * mu - pp * mw) + w[1]
    fz = -(pp * mv - qq * mu) + w[2]
    # Rᵀ W u_z = W * third row of R
    fx += W * r20
    fy += W * r21
    fz += W * r22

    if has_d:
        fx += d[0]
        fy += d[1]
        fz += d[2]
        mx += d[3]
        my += d[4]
        mz += d[5]

    if rb[7] != 0.0:
        cx, cy, cz = rb[8], rb[9], rb[10]
        # v_r = v1 − Rᵀ v_c
        ur = u - (r00 * cx + r10 * cy + r20 * cz)
        vr = v - (r01 * cx + r11 * cy + r21 * cz)
        wr = ww - (r02 * cx + r12 * cy + r22 * cz)
        fx -= (rb[11] + rb[17] * abs(ur)) * ur
        fy -= (rb[12] + rb[18] * abs(vr)) * vr
        fz -= (rb[13] + rb[19] * abs(wr)) * wr
        mx -= (rb[14] + rb[20] * abs(pp)) * pp
        my -= (rb[15] + rb[21] * abs(qq)) * qq
        mz -= (rb[16] + rb[22] * abs(rr)) * rr
        # gyroscopic −v2 × I v2
        ip, iq, ir = i1 * pp, i2 * qq, i3 * rr
        mx -= qq * ir - rr * iq
        my -= rr * ip - pp * ir
        mz -= pp * iq - qq * ip
        # buoyancy (up, −z in NED) at the centre of buoyancy: r_b × (Rᵀ (−b u_z)), nb = −b
        nb, xb, yb, zb = rb[23], rb[24], rb[25], rb[26]
        bx, by, bz = nb * r20, nb * r21, nb * r22
        mx += yb * bz - zb * by
        my += zb * bx - xb * bz
        mz += xb * by - yb * bx

    out[0] = r00 * u + r01 * v + r02 * ww
    out[1] = r10 * u + r11 * v + r12 * ww
    out[2] = r20 * u + r21 * v + r22 * ww
    out[3] = 0.5 * (-qx * pp - qy * qq - qz * rr)
    out[4] = 0.5 * (qw * pp + qy * rr - qz * qq)
    out[5] = 0.5 * (qw * qq - qx * rr + qz * pp)
    out[6] = 0.5 * (qw * rr + qx * qq - qy * pp)
    out[7] = fx / m1
    out[8] = fy / m2
    out[9] = fz / m3
    out[10] = mx / i1
    out[11] = my / i2
    out[12] = mz / i3


@njit(cache=True)
def rk4_stage(s, k, h, out):
    """``out = s + h k`` (13,): the state an RK4 stage evaluates the rates at."""
    for i in range(13):
        out[i] = s[i] + h * k[i]


@njit(cache=True)
def rk4_combine(s, k1, k2, k3, k4, dt, out):
    """The RK4 update ``s + dt/6 (k1 + 2 k2 + 2 k3 + k4)`` into ``out`` (may be ``s``), then the quaternion
    renormalised with its ``w >= 0`` representative (:func:`auv.rigid_body.rk4_step`)."""
    h6 = dt / 6.0
    for i in range(13):
        out[i] = s[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    qw, qx, qy, qz = out[3], out[4], out[5], out[6]
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)  # numpy.dot's order on four floats
    if qw / n < 0.0:  # the w >= 0 representative: c / (−n) is −(c / n) to the bit
        n = -n
    out[3] = qw / n
    out[4] = qx / n
    out[5] = qy / n
    out[6] = qz / n


@njit(cache=True)
def rk4_step(s, w, d, has_d, dt, rb, work, out):
    """One classical RK4 step over ``dt`` (s), wrench ``w`` and body forces ``d`` held over it (the delay
    predictor's case: :func:`auv.rigid_body.rk4_step` with a constant ``forces``), into ``out`` (may be ``s``).

    ``work`` (5, 13) scratch. A disturbance that depends on the stage's velocity and time is the plant's:
    :func:`hil_plant.physics.kernels.plant_rk4_step` (the same stages, :func:`rk4_stage` and
    :func:`rk4_combine`).
    """
    h = 0.5 * dt
    k1, k2, k3, k4, st = work[0], work[1], work[2], work[3], work[4]
    rates(s, w, d, has_d, rb, k1)
    rk4_stage(s, k1, h, st)
    rates(st, w, d, has_d, rb, k2)
    rk4_stage(s, k2, h, st)
    rates(st, w, d, has_d, rb, k3)
    rk4_stage(s, k3, dt, st)
    rates(st, w, d, has_d, rb, k4)
    rk4_combine(s, k1, k2, k3, k4, dt, out)
