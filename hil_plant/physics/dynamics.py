"""The emulated vehicle's dynamics: its physical parameters (its truth) and the integration step.

State ``x`` (13,): ``[η1 (3, NED m), q (4, w-x-y-z body→NED), v1 (3, body m/s), v2 (3, body rad/s)]``.

The equations are :mod:`auv.rigid_body` (paper eqs. 1 and 4 in NED/FRD, fixed-step RK4), shared with
the controller's delay predictor, which runs them with the law's nominal parameters. Here they run with
the plant's: profile ``paper`` is the rigid body alone (``W = m g − b``); profile ``realistic`` adds the
hydrodynamic terms (damping relative to the current, the gyroscopic term, the restoring moment of
buoyancy at the centre of buoyancy). Disturbances enter as the body forces ``d1, d2``.

Pure functions of (state, input, time, parameters); the caller owns the state.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from auv.frames import rot_from_quat
from auv.rigid_body import body_constants, hydro_constants, rates
from auv.rigid_body import rk4_step as _rigid_body_rk4_step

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
        # What the model reads on every evaluation, packed once (not dataclass fields: no effect on
        # eq/repr/hash).
        object.__setattr__(self, "_body", body_constants(self.M, self.I, self.net_weight_N))
        object.__setattr__(self, "_hydro", hydro_constants(
            self.current_ned_mps, self.linear_damping, self.quadratic_damping, self.buoyancy_N, self.cob_m)
            if self.profile == "realistic" else None)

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
    return np.array(rates(x.tolist(), X, Y, Z, mx, my, mz, t, p._body, p._hydro, _forces_of(dist)))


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


def rk4_step(
    x: np.ndarray, wrench6: np.ndarray, t: float, dt: float, p: PlantParams, dist: DisturbanceFn | None
) -> np.ndarray:
    """One classical RK4 step (wrench held over the step); the quaternion is renormalised."""
    X, Y, Z, mx, my, mz = wrench6.tolist() if isinstance(wrench6, np.ndarray) else wrench6
    return np.array(_rigid_body_rk4_step(x.tolist(), X, Y, Z, mx, my, mz, t, dt, p._body, p._hydro,
                                         _forces_of(dist)))
