"""The vehicle's rigid-body model (paper eqs. 1 and 4 in NED/FRD) and its RK4 step: the one definition.

Two users, each with its own parameters: the plant integrates the vehicle's truth
(:mod:`hil_plant.physics.dynamics`), the controller's delay predictor integrates the law's nominal
model (:mod:`autopilot.core.predictor`). The law's model is not the plant; the equations are the same.

State ``s`` (13 floats): ``[η1 (3, NED m), q (4, w-x-y-z body→NED), v1 (3, body m/s), v2 (3, body rad/s)]``.

Rigid body (always), with ``W = m g − b`` (N, > 0 sinks) and the body wrench ``F = [X, Y, Z]`` (N),
``τ = [K, M, N]`` (N·m)::

    η̇1 = R v1
    q̇  = ½ q ⊗ [0, v2]                  (the quaternion form of Ṙ = R S(v2))
    M v̇1 = −S(v2) M v1 + F + Rᵀ W u_z + d1
    I v̇2 = τ + d2

``d1, d2`` (N, N·m, body) come from a ``forces`` callable (disturbances, or what a nominal model holds
constant). The hydrodynamic terms (``hydro``, see :func:`hydro_constants`) add, with
``v_r = v1 − Rᵀ v_current``: linear and quadratic damping ``−(D_l + D_q |v_r|) v_r`` on all six degrees
of freedom, the gyroscopic term ``−S(v2) I v2``, and the restoring moment of buoyancy acting at the
centre of buoyancy ``r_b`` (``r_b × Rᵀ(−b u_z)``). The attitude is a unit quaternion, renormalised after
every step, so ``R`` stays orthonormal.

Written on plain floats: numpy's per-call overhead on 3-vectors costs more than the arithmetic (the
plant runs this four times per integration step). Pure functions; the caller owns the state.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from auv.frames import rot_entries_from_unit_quat

ForcesFn = Callable[[float, float, float, float, float, float, float], Sequence[float]]
"""``forces(u, v, w, p, q, r, t) -> (d1x, d1y, d1z, d2x, d2y, d2z)``: body forces (N) and moments (N·m)
at body velocity ``(u, v, w)`` (m/s), body rate ``(p, q, r)`` (rad/s) and time ``t`` (s)."""


def body_constants(M: Sequence[float], I: Sequence[float], net_weight_N: float) -> tuple[float, ...]:
    """The rigid body as :func:`rates` reads it: ``(m1, m2, m3, i1, i2, i3, W)``.

    Parameters
    ----------
    M, I : (3,) sequences
        Diagonal mass (kg) and inertia (kg·m²) matrices, added terms included.
    net_weight_N : float
        ``W = m g − b`` (N); positive sinks (NED z down).
    """
    m1, m2, m3 = (float(v) for v in M)
    i1, i2, i3 = (float(v) for v in I)
    return (m1, m2, m3, i1, i2, i3, float(net_weight_N))


def hydro_constants(current_ned_mps: Sequence[float], linear_damping: Sequence[float],
                    quadratic_damping: Sequence[float], buoyancy_N: float,
                    cob_m: Sequence[float]) -> tuple[float, ...]:
    """The hydrodynamic terms as :func:`rates` reads them (19 floats).

    Parameters
    ----------
    current_ned_mps : (3,) sequence
        Ocean current, NED (m/s).
    linear_damping, quadratic_damping : (6,) sequences
        Positive coefficients on ``[u, v, w, p, q, r]`` (N·s/m, N·s²/m², N·m·s/rad, N·m·s²/rad²).
    buoyancy_N : float
        ``b`` (N), acting up (−z NED) at the centre of buoyancy.
    cob_m : (3,) sequence
        Centre of buoyancy relative to the CG, body FRD (m).
    """
    return (*(float(v) for v in current_ned_mps), *(float(v) for v in linear_damping),
            *(float(v) for v in quadratic_damping), -float(buoyancy_N), *(float(v) for v in cob_m))


def rates(s: Sequence[float], X: float, Y: float, Z: float, mx: float, my: float, mz: float, t: float,
          body: tuple[float, ...], hydro: tuple[float, ...] | None, forces: ForcesFn | None) -> tuple[float, ...]:
    """``ṡ`` (13 floats) of state ``s`` under the body wrench ``[X, Y, Z, mx, my, mz]`` (N, N·m) at time ``t`` (s).

    Parameters
    ----------
    s : 13 floats
        The state (module docstring); the quaternion need not be unit (it is normalised here).
    body : tuple
        :func:`body_constants`.
    hydro : tuple or None
        :func:`hydro_constants`, or None for the rigid body alone (paper eqs. 1, 4).
    forces : callable or None
        ``d1, d2`` (:data:`ForcesFn`), or None for none.
    """
    _, _, _, qw, qx, qy, qz, u, v, w, pp, qq, rr = s
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot_entries_from_unit_quat(qw, qx, qy, qz)
    m1, m2, m3, i1, i2, i3, W = body

    # −S(v2) M v1 = −(v2 × M v1)
    mu, mv, mw = m1 * u, m2 * v, m3 * w
    fx = -(qq * mw - rr * mv) + X
    fy = -(rr * mu - pp * mw) + Y
    fz = -(pp * mv - qq * mu) + Z
    # Rᵀ W u_z = W * third row of R
    fx += W * r20
    fy += W * r21
    fz += W * r22

    if forces is not None:
        d1x, d1y, d1z, d2x, d2y, d2z = forces(u, v, w, pp, qq, rr, t)
        fx += d1x; fy += d1y; fz += d1z
        mx += d2x; my += d2y; mz += d2z

    if hydro is not None:
        cx, cy, cz, dl0, dl1, dl2, dl3, dl4, dl5, dq0, dq1, dq2, dq3, dq4, dq5, nb, xb, yb, zb = hydro
        # v_r = v1 − Rᵀ v_c
        ur = u - (r00 * cx + r10 * cy + r20 * cz)
        vr = v - (r01 * cx + r11 * cy + r21 * cz)
        wr = w - (r02 * cx + r12 * cy + r22 * cz)
        fx -= (dl0 + dq0 * abs(ur)) * ur
        fy -= (dl1 + dq1 * abs(vr)) * vr
        fz -= (dl2 + dq2 * abs(wr)) * wr
        mx -= (dl3 + dq3 * abs(pp)) * pp
        my -= (dl4 + dq4 * abs(qq)) * qq
        mz -= (dl5 + dq5 * abs(rr)) * rr
        # gyroscopic −v2 × I v2
        ip, iq, ir = i1 * pp, i2 * qq, i3 * rr
        mx -= qq * ir - rr * iq
        my -= rr * ip - pp * ir
        mz -= pp * iq - qq * ip
        # buoyancy (up, −z in NED) at the centre of buoyancy: r_b × (Rᵀ (−b u_z)), nb = −b
        bx, by, bz = nb * r20, nb * r21, nb * r22
        mx += yb * bz - zb * by
        my += zb * bx - xb * bz
        mz += xb * by - yb * bx

    return (
        r00 * u + r01 * v + r02 * w,
        r10 * u + r11 * v + r12 * w,
        r20 * u + r21 * v + r22 * w,
        0.5 * (-qx * pp - qy * qq - qz * rr),
        0.5 * (qw * pp + qy * rr - qz * qq),
        0.5 * (qw * qq - qx * rr + qz * pp),
        0.5 * (qw * rr + qx * qq - qy * pp),
        fx / m1,
        fy / m2,
        fz / m3,
        mx / i1,
        my / i2,
        mz / i3,
    )


def rk4_step(s: Sequence[float], X: float, Y: float, Z: float, mx: float, my: float, mz: float, t: float,
             dt: float, body: tuple[float, ...], hydro: tuple[float, ...] | None,
             forces: ForcesFn | None) -> list[float]:
    """One classical RK4 step of :func:`rates` over ``[t, t + dt]`` (s), the wrench held over the step.

    Parameters as :func:`rates`. Returns the new state (13 floats) with the quaternion renormalised and
    its representative chosen with ``w >= 0``.
    """
    h = 0.5 * dt
    k1 = rates(s, X, Y, Z, mx, my, mz, t, body, hydro, forces)
    k2 = rates([a + h * b for a, b in zip(s, k1)], X, Y, Z, mx, my, mz, t + h, body, hydro, forces)
    k3 = rates([a + h * b for a, b in zip(s, k2)], X, Y, Z, mx, my, mz, t + h, body, hydro, forces)
    k4 = rates([a + dt * b for a, b in zip(s, k3)], X, Y, Z, mx, my, mz, t + dt, body, hydro, forces)
    h6 = dt / 6.0
    xn = [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]
    qw, qx, qy, qz = xn[3:7]
    # |q|² by numpy's dot (BLAS) on purpose: it need not round like a Python sum of squares, and the
    # plant's trajectories (the golden replays) are pinned bit for bit to this normalisation.
    qa = np.array((qw, qx, qy, qz))
    n = math.sqrt(float(qa @ qa))
    if qw / n < 0.0:  # the w >= 0 representative: c / (−n) is −(c / n) to the bit
        n = -n
    xn[3:7] = (qw / n, qx / n, qy / n, qz / n)
    return xn
