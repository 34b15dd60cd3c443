"""References anchored where and when the loop engaged: station keeping, and a scenario path moved there.

On a real vehicle every reference is relative to the pose the loop found when it engaged, never to the
vehicle's boot time or the local origin (a helix evaluated at the time since boot climbs out of the water;
an origin set by the vehicle's EKF may be anywhere). Both classes are references in the sense of
:mod:`autopilot.guidance.approach` (``t -> (η_d, η̇_d, η̈_d)``, NED, m, s).

* :class:`Station`: hold a point (``η_d`` constant). The law tracks position only: heading is not
  regulated (the underactuated law turns the vehicle towards the error to correct a sideways one). Measured
  offline, bluerov-helix's vehicle and gains held at a point with the scenario's disturbances and noise:
  UB ‖e1‖ 0.067 m (0.086 m true error from a start at rest with another heading: tests/test_real_vehicle_defaults.py), the law's floor ``M ρ1 / λ1`` being 0.066 m; from a 0.39 m offset at rest *without* the approach blend
  it saturated every thruster and ran away (3.4 m), with the blend it converged in 1 s (0.068 m). Hence the
  runner engages (and re-engages after a FAILSAFE) through the blend, from any distance.
* :class:`Shifted`: a scenario's path translated so that its point at ``t = 0`` is the engage position,
  with ``t`` counted from the engage (``ref_origin = "start"``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Station", "Shifted"]

_ZERO = np.zeros(3)


@dataclass(frozen=True)
class Station:
    """``η_d(t) = point``, ``η̇_d = η̈_d = 0``."""

    point_ned_m: tuple[float, float, float]

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.point_ned_m, float), _ZERO.copy(), _ZERO.copy()

    def speed_mps(self) -> float:
        return 0.0


@dataclass(frozen=True)
class Shifted:
    """``base`` translated by ``offset_ned_m``: ``η_d(t) = base(t) + offset``."""

    base: object
    offset_ned_m: tuple[float, float, float]

    @classmethod
    def starting_at(cls, base, eta0_ned_m) -> "Shifted":
        """``base`` moved so that its point at ``t = 0`` is ``eta0``."""
        p0, _, _ = base(0.0)
        return cls(base, tuple(float(v) for v in np.asarray(eta0_ned_m, float) - p0))

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e, de, dde = self.base(t)
        return e + np.asarray(self.offset_ned_m), de, dde

    def speed_mps(self) -> float:
        return float(self.base.speed_mps()) if hasattr(self.base, "speed_mps") else 0.0
