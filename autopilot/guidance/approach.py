"""Approach guidance for a start off the path: a C² blend from the engage point onto a reference.

References are callables ``t -> (η_d, η̇_d, η̈_d)`` in the NED world frame (m, s), each a (3,) array
(:class:`auv.path.Helix` is one).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _quintic_down(tau: float) -> tuple[float, float, float]:
    """``s(τ) = 1 − (10τ³ − 15τ⁴ + 6τ⁵)`` on [0, 1] and its first two derivatives in τ (1 → 0, C² ends)."""
    if tau <= 0.0:
        return 1.0, 0.0, 0.0
    if tau >= 1.0:
        return 0.0, 0.0, 0.0
    t2, t3 = tau * tau, tau * tau * tau
    s = 1.0 - (10.0 * t3 - 15.0 * t3 * tau + 6.0 * t3 * t2)
    ds = -(30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2)
    dds = -(60.0 * tau - 180.0 * t2 + 120.0 * t3)
    return s, ds, dds


QUINTIC_PEAK_RATE = 1.875
"""max |ds/dτ| of the quintic blend (at τ = ½)."""
QUINTIC_PEAK_ACCEL = 5.7735
"""max |d²s/dτ²| of the quintic blend (10/√3, at τ = ½ ∓ √3/6)."""


@dataclass(frozen=True)
class ApproachBlend:
    """Guidance for a start off the path: blend from a rest point onto a reference.

    ``η_r(t) = (1 − s) η_d(t) + s η0`` with ``s`` a quintic step from 1 to 0 over
    ``[t0, t0 + T]`` (C², zero rate and curvature at both ends), so the reference
    starts at the vehicle's position at rest and ends on ``η_d`` with its velocity.
    The blend adds at most ``1.875 ‖η_d − η0‖ / T`` of speed.

    With a start velocity ``v0`` (:meth:`engage_moving`, a re-engage after a FAILSAFE: the vehicle is
    moving) the start point moves on, ``η0 + v0 (t − t0)``, so the reference starts with the vehicle's
    position *and* velocity: ``η_r = (1 − s) η_d + s (η0 + v0 (t − t0))``.

    Attributes
    ----------
    base : callable ``t -> (η_d, η̇_d, η̈_d)``
    eta0_ned_m : (3,) tuple
        Start point (the vehicle's position when the autopilot engaged).
    t0_s, duration_s : float
    """

    base: object
    eta0_ned_m: tuple[float, float, float]
    t0_s: float
    duration_s: float
    v0_ned_mps: tuple[float, float, float] | None = None

    @classmethod
    def engage_moving(cls, base, t0_s: float, eta0_ned_m, v0_ned_mps, speed_mps: float, accel_mps2: float,
                      min_distance_m: float = 1e-3):
        """Blend from the vehicle's position ``eta0`` and velocity ``v0`` (NED) onto ``base``.

        Duration: the longest of what keeps the added speed below ``speed_mps`` (``1.875 d0 / T``, ``d0`` the
        distance at ``t0``) and the added acceleration of the order of ``accel_mps2`` (the velocity mismatch
        ``Δv`` closed by ``2 · 1.875 Δv / T``, the offset by ``5.77 d0 / T²``). Returns ``base`` when both
        the distance and ``Δv · 1 s`` are below ``min_distance_m``.
        """
        eta_d, deta_d, _ = base(t0_s)
        eta0 = np.asarray(eta0_ned_m, float)
        v0 = np.asarray(v0_ned_mps, float)
        d0 = float(np.linalg.norm(eta0 - eta_d))
        dv = float(np.linalg.norm(v0 - deta_d))
        if d0 < min_distance_m and dv < min_distance_m:
            return base
        T = max(QUINTIC_PEAK_RATE * d0 / speed_mps, 2.0 * QUINTIC_PEAK_RATE * dv / accel_mps2,
                math.sqrt(QUINTIC_PEAK_ACCEL * d0 / accel_mps2), 0.1)
        return cls(base, tuple(float(v) for v in eta0), t0_s, T, tuple(float(v) for v in v0))

    @classmethod
    def engage(cls, base, t0_s: float, eta0_ned_m, speed_mps: float, min_distance_m: float):
        """Blend from ``eta0`` if it is farther than ``min_distance_m`` from ``base(t0)``, else return ``base``."""
        eta_d, _, _ = base(t0_s)
        dist = float(np.linalg.norm(np.asarray(eta0_ned_m, float) - eta_d))
        if dist < min_distance_m:
            return base
        T = QUINTIC_PEAK_RATE * dist / speed_mps
        return cls(base, tuple(float(v) for v in eta0_ned_m), t0_s, T)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e, de, dde = self.base(t)
        T = self.duration_s
        s, ds, dds = _quintic_down((t - self.t0_s) / T)
        if s == 0.0 and ds == 0.0:
            return e, de, dde
        ds, dds = ds / T, dds / (T * T)
        if self.v0_ned_mps is not None:
            v0 = np.asarray(self.v0_ned_mps)
            start = np.asarray(self.eta0_ned_m) + v0 * max(0.0, t - self.t0_s)
            d = e - start
            return (e - s * d, (1.0 - s) * de + s * v0 - ds * d,
                    (1.0 - s) * dde - 2.0 * ds * (de - v0) - dds * d)
        d = e - np.asarray(self.eta0_ned_m)
        r = (1.0 - s) * e + s * np.asarray(self.eta0_ned_m)
        dr = (1.0 - s) * de - ds * d
        ddr = (1.0 - s) * dde - 2.0 * ds * de - dds * d
        return r, dr, ddr
