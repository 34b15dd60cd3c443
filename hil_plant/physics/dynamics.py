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

from auv.frames import rot_from_quat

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
        # What the derivative reads on every evaluation, unpacked once (not dataclass fields:
        # no effect on eq/repr/hash).
        m1, m2, m3 = self.M
        i1, i2, i3 = self.I
        object.__setattr__(self, "_consts",
                           (m1, m2, m3, i1, i2, i3, self.net_weight_N, self.profile == "realistic"))
        object.__setattr__(self, "_realistic",
                           (*self.current_ned_mps, *self.linear_damping, *self.quadratic_damping,
                            -self.buoyancy_N, *self.cob_m))

    @property
    def net_weight_N(self) -> float:
        return self.weight_N - self.buoyancy_N


def make_state(eta1, R_or_q, v1, v2) -> np.ndarray:
    """Pack a state vector; attitude as a quaternion [w, x, y, z] or a rotation matrix."""
    from auv.frames import quat_from_rot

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
    X, Y, Z, mx, my, mz = wrench6.tolist() if isinstance(wrench6, np.ndarray) else wrench6
    return np.array(_rates(x.tolist(), X, Y, Z, mx, my, mz, t, p, _forces_of(dist)))


def _forces_of(dist: DisturbanceFn | None):
    """``dist`` as ``f(u, v, w, p, q, r, t) -> (d1x, d1y, d1z, d2x, d2y, d2z)`` on plain floats.

    :class:`hil_plant.physics.disturbances.Table2Disturbance` has this form itself (``forces``); any
    other callable ``d(v1, v2, t) -> (d1, d2)`` is wrapped.
    """
    if dist is None:
        return None
    forces = getattr(dist, "forces", None)
    if forces is not None:
        return forces

    def wrapped(u, v, w, pp, qq, rr, t):
        d1, d2 = dist((u, v, w), (pp, qq, rr), t)
        return d1[0], d1[1], d1[2], d2[0], d2[1], d2[2]

    return wrapped


def _rates(s, X, Y, Z, mx, my, mz, t, p: PlantParams, forces) -> tuple[float, ...]:
    """``ẋ`` as 13 floats for the state ``s`` given as 13 floats (the core of :func:`derivative`).

    Written on plain floats: numpy's per-call overhead on 3-vectors costs more than the
    arithmetic. Every expression keeps its operations and their order, so the result is
    bit-identical to the vector form of the model.
    """
    _, _, _, qw, qx, qy, qz, u, v, w, pp, qq, rr = s
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    # R (body→NED) entries from the unit quaternion (float literals: int·float mixes are slower,
    # and 1, 2 convert to 1.0, 2.0 exactly).
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz); r01 = 2.0 * (qx * qy - qz * qw); r02 = 2.0 * (qx * qz + qy * qw)
    r10 = 2.0 * (qx * qy + qz * qw); r11 = 1.0 - 2.0 * (qx * qx + qz * qz); r12 = 2.0 * (qy * qz - qx * qw)
    r20 = 2.0 * (qx * qz - qy * qw); r21 = 2.0 * (qy * qz + qx * qw); r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    m1, m2, m3, i1, i2, i3, W, realistic = p._consts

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

    if realistic:
        cx, cy, cz, dl0, dl1, dl2, dl3, dl4, dl5, dq0, dq1, dq2, dq3, dq4, dq5, nb, xb, yb, zb = p._realistic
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


def rk4_step(
    x: np.ndarray, wrench6: np.ndarray, t: float, dt: float, p: PlantParams, dist: DisturbanceFn | None
) -> np.ndarray:
    """One classical RK4 step (wrench held over the step); the quaternion is renormalised."""
    # The stages run on lists of floats (see _rates); each element is computed exactly as the
    # array form ``x + 0.5 * dt * k1`` … ``x + (dt / 6) * (k1 + 2 k2 + 2 k3 + k4)`` computes it.
    X, Y, Z, mx, my, mz = wrench6.tolist() if isinstance(wrench6, np.ndarray) else wrench6
    forces = _forces_of(dist)
    s = x.tolist()
    h = 0.5 * dt
    k1 = _rates(s, X, Y, Z, mx, my, mz, t, p, forces)
    k2 = _rates([a + h * b for a, b in zip(s, k1)], X, Y, Z, mx, my, mz, t + h, p, forces)
    k3 = _rates([a + h * b for a, b in zip(s, k2)], X, Y, Z, mx, my, mz, t + h, p, forces)
    k4 = _rates([a + dt * b for a, b in zip(s, k3)], X, Y, Z, mx, my, mz, t + dt, p, forces)
    h6 = dt / 6.0
    xn = np.array([a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)])
    q = xn[3:7]
    # numpy's dot (BLAS) on purpose: it need not round like a Python sum of squares, and the
    # trajectory is pinned bit for bit to this normalisation.
    q /= math.sqrt(float(q @ q))
    if q[0] < 0.0:
        q *= -1.0
    return xn
