"""Scenario paths with analytic derivatives (pure functions of time).

All positions in the NED world frame (m), time in s. A reference returns
``(η_d, η̇_d, η̈_d)``, each a (3,) array.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Helix:
    """Helix ``η_d(t) = c + [r cos(ω t + φ0), s·r sin(ω t + φ0), z0 + v_z t]`` in NED.

    The paper's reference (§4.1, z-up) ``[30 cos(πt/300), 30 sin(πt/300), 0.02 t]``
    maps to NED as ``radius=30, omega=π/300, direction=-1, climb_mps=0.02``:
    ``[30 cos(πt/300), −30 sin(πt/300), −0.02 t]``.

    Attributes
    ----------
    radius_m : float
    omega_radps : float
        Angular rate of the reference point around the centre.
    direction : int
        +1: the y (east) component is ``+r sin``; −1: ``−r sin``.
    climb_mps : float
        Rate of ascent (positive = up, so z decreases in NED).
    centre_ned_m : tuple of float
    phase_rad : float
    """

    radius_m: float = 30.0
    omega_radps: float = math.pi / 300.0
    direction: int = -1
    climb_mps: float = 0.02
    centre_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    phase_rad: float = 0.0

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r, w, s = self.radius_m, self.omega_radps, float(self.direction)
        a = w * t + self.phase_rad
        ca, sa = math.cos(a), math.sin(a)
        cx, cy, cz = self.centre_ned_m
        eta = np.array([cx + r * ca, cy + s * r * sa, cz - self.climb_mps * t])
        deta = np.array([-r * w * sa, s * r * w * ca, -self.climb_mps])
        ddeta = np.array([-r * w * w * ca, -s * r * w * w * sa, 0.0])
        return eta, deta, ddeta

    def samples(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`__call__` at every time of ``t`` (n,) at once: ``(η_d, η̇_d, η̈_d)``, each (n, 3) (the same
        arithmetic element by element, so the same numbers; the offline fast path takes the whole run's)."""
        t = np.asarray(t, float)
        r, w, s = self.radius_m, self.omega_radps, float(self.direction)
        a = w * t + self.phase_rad
        ca, sa = np.cos(a), np.sin(a)
        cx, cy, cz = self.centre_ned_m
        n = t.shape[0]
        eta = np.column_stack([cx + r * ca, cy + s * r * sa, cz - self.climb_mps * t])
        deta = np.column_stack([-r * w * sa, s * r * w * ca, np.full(n, -self.climb_mps)])
        ddeta = np.column_stack([-r * w * w * ca, -s * r * w * w * sa, np.zeros(n)])
        return eta, deta, ddeta

    def speed_mps(self) -> float:
        """Constant speed along the helix."""
        return math.hypot(self.radius_m * self.omega_radps, self.climb_mps)


def reference_of(sc) -> Helix:
    """The path of a scenario (``auv.config.Scenario``; only its ``reference`` table is read)."""
    r = sc.reference
    return Helix(radius_m=r.radius_m, omega_radps=r.omega_radps, direction=r.direction,
                 climb_mps=r.climb_mps, centre_ned_m=r.centre_ned_m)
