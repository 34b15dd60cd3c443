"""Approach guidance for a start off the path: a C² blend from the engage point onto a reference.

References are callables ``t -> (η_d, η̇_d, η̈_d)`` in the NED world frame (m, s), each a (3,) array
(:class:`auv.path.Helix` is one).
"""
from __future__ import annotations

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


@dataclass(frozen=True)
class ApproachBlend:
    """Guidance for a start off the path: blend from a rest point onto a reference.

    ``η_r(t) = (1 − s) η_d(t) + s η0`` with ``s`` a quintic step from 1 to 0 over
    ``[t0, t0 + T]`` (C², zero rate and curvature at both ends), so the reference
    starts at the vehicle's position at rest and ends on ``η_d`` with its velocity.
    The blend adds at most ``1.875 ‖η_d − η0‖ / T`` of speed.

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
        d = e - np.asarray(self.eta0_ned_m)
        r = (1.0 - s) * e + s * np.asarray(self.eta0_ned_m)
        dr = (1.0 - s) * de - ds * d
        ddr = (1.0 - s) * dde - 2.0 * ds * de - dds * d
        return r, dr, ddr
