"""AUV rigid-body dynamics (paper eqs. 1 and 4 in NED/FRD), fixed-step RK4.

State ``x`` (13,): ``[η1 (3, NED m), q (4, w-x-y-z body→NED), v1 (3, body m/s), v2 (3, body rad/s)]``.

Profile ``paper`` (eqs. 1, 4, with ``W = m g − b``)::

    η̇1 = R v1
    q̇  = ½ q ⊗ [0, v2]                  (the quaternion form of Ṙ = R S(v2))
    M v̇1 = −S(v2) M v1 + F + Rᵀ W u_z + d1
    I v̇2 = τ + d2

Profile ``realistic`` adds, with ``v_r = v1 − Rᵀ v_current``: linear and quadratic
damping ``−(D_l + D_q |v_r|) v_r`` on all six degrees of freedom, the gyroscopic
term ``−S(v2) I v2``, and the restoring moment of buoyancy acting at the centre
of buoyancy ``r_b`` (``r_b × Rᵀ(−b u_z)``). The attitude is a unit quaternion,
renormalised after every step, so ``R`` stays orthonormal.

Pure functions of (state, input, time, parameters); the caller owns the state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from autopilot.frames import rot_from_quat

DisturbanceFn = Callable[[np.ndarray, np.ndarray, float], tuple[np.ndarray, np.ndarray]]
"""``d(v1, v2, t) -> (d1 (3,) N, d2 (3,) N·m)``, body frame."""


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the emulated vehicle (its truth; SI, body FRD).

    Attributes
    ----------
    M, I : (3,) tuples
        Diagonal mass (kg) and inertia (kg·m²) matrices, incl. added terms.
    weight_N, buoyancy_N : float
        ``m g`` and ``b`` (N).
    profile : str
        ``paper`` or ``realistic``.
    linear_damping, quadratic_damping : (6,) tuples
        Positive coefficients (realistic profile only).
    cob_m : (3,) tuple
        Centre of buoyancy relative to the CG, body FRD (m).
    current_ned_mps : (3,) tuple
        Ocean current in NED (m/s, realistic profile only).
    """

    M: tuple[float, float, float]
    I: tuple[float, float, float]
    weight_N: float
    buoyancy_N: float
    profile: str = "paper"
    linear_damping: tuple[float, ...] = (0.0,) * 6
    quadratic_damping: tuple[float, ...] = (0.0,) * 6
    cob_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    current_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.profile not in ("paper", "realistic"):
            raise ValueError(f"plant profile {self.profile!r} not in ('paper', 'realistic')")

    @property
    def net_weight_N(self) -> float:
        return self.weight_N - self.buoyancy_N


def make_state(eta1, R_or_q, v1, v2) -> np.ndarray:
    """Pack a state vector; attitude as a quaternion [w, x, y, z] or a rotation matrix."""
    from autopilot.frames import quat_from_rot

    att = np.asarray(R_or_q, dtype=float)
    q = quat_from_rot(att) if att.shape == (3, 3) else att / np.linalg.norm(att)
    return np.concatenate((np.asarray(eta1, float), q, np.asarray(v1, float), np.asarray(v2, float)))


def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(η1, R, v1, v2)`` from a state vector."""
    return x[0:3], rot_from_quat(x[3:7]), x[7:10], x[10:13]


def derivative(
    x: np.ndarray, wrench6: np.ndarray, t: float, p: PlantParams, dist: DisturbanceFn | None
) -> np.ndarray:
    """``ẋ`` for state ``x`` under body wrench ``[X, Y, Z, K, M, N]`` (N, N·m) at time ``t``."""
    # Plain floats: one conversion, then scalar arithmetic (much cheaper than numpy scalars).
    _, _, _, qw, qx, qy, qz, u, v, w, pp, qq, rr = x.tolist()
    X, Y, Z, mx, my, mz = wrench6.tolist() if isinstance(wrench6, np.ndarray) else wrench6
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    # R (body→NED) entries from the unit quaternion.
    r00 = 1 - 2 * (qy * qy + qz * qz); r01 = 2 * (qx * qy - qz * qw); r02 = 2 * (qx * qz + qy * qw)
    r10 = 2 * (qx * qy + qz * qw); r11 = 1 - 2 * (qx * qx + qz * qz); r12 = 2 * (qy * qz - qx * qw)
    r20 = 2 * (qx * qz - qy * qw); r21 = 2 * (qy * qz + qx * qw); r22 = 1 - 2 * (qx * qx + qy * qy)
    m1, m2, m3 = p.M
    i1, i2, i3 = p.I

    # −S(v2) M v1 = −(v2 × M v1)
    mu, mv, mw = m1 * u, m2 * v, m3 * w
    fx = -(qq * mw - rr * mv) + X
    fy = -(rr * mu - pp * mw) + Y
    fz = -(pp * mv - qq * mu) + Z
    # Rᵀ W u_z = W * third row of R
    W = p.net_weight_N
    fx += W * r20
    fy += W * r21
    fz += W * r22

    if dist is not None:
        d1, d2 = dist((u, v, w), (pp, qq, rr), t)
        fx += d1[0]; fy += d1[1]; fz += d1[2]
        mx += d2[0]; my += d2[1]; mz += d2[2]

    if p.profile == "realistic":
        cx, cy, cz = p.current_ned_mps
        # v_r = v1 − Rᵀ v_c
        ur = u - (r00 * cx + r10 * cy + r20 * cz)
        vr = v - (r01 * cx + r11 * cy + r21 * cz)
        wr = w - (r02 * cx + r12 * cy + r22 * cz)
        dl, dq = p.linear_damping, p.quadratic_damping
        fx -= (dl[0] + dq[0] * abs(ur)) * ur
        fy -= (dl[1] + dq[1] * abs(vr)) * vr
        fz -= (dl[2] + dq[2] * abs(wr)) * wr
        mx -= (dl[3] + dq[3] * abs(pp)) * pp
        my -= (dl[4] + dq[4] * abs(qq)) * qq
        mz -= (dl[5] + dq[5] * abs(rr)) * rr
        # gyroscopic −v2 × I v2
        ip, iq, ir = i1 * pp, i2 * qq, i3 * rr
        mx -= qq * ir - rr * iq
        my -= rr * ip - pp * ir
        mz -= pp * iq - qq * ip
        # buoyancy (up, −z in NED) at the centre of buoyancy: r_b × (Rᵀ (−b u_z))
        b = p.buoyancy_N
        bx, by, bz = -b * r20, -b * r21, -b * r22
        xb, yb, zb = p.cob_m
        mx += yb * bz - zb * by
        my += zb * bx - xb * bz
        mz += xb * by - yb * bx

    return np.array(
        [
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
        ]
    )


def rk4_step(
    x: np.ndarray, wrench6: np.ndarray, t: float, dt: float, p: PlantParams, dist: DisturbanceFn | None
) -> np.ndarray:
    """One classical RK4 step (wrench held over the step); the quaternion is renormalised."""
    k1 = derivative(x, wrench6, t, p, dist)
    k2 = derivative(x + 0.5 * dt * k1, wrench6, t + 0.5 * dt, p, dist)
    k3 = derivative(x + 0.5 * dt * k2, wrench6, t + 0.5 * dt, p, dist)
    k4 = derivative(x + dt * k3, wrench6, t + dt, p, dist)
    xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    q = xn[3:7]
    q /= math.sqrt(float(q @ q))
    if q[0] < 0.0:
        q *= -1.0
    return xn
