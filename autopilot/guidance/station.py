"""References anchored where and when the loop engaged: the hold (a loiter), a point, a scenario path moved there.

On a real vehicle every reference is relative to the pose the loop found when it engaged, never to the
vehicle's boot time or the local origin (a helix evaluated at the time since boot climbs out of the water;
an origin set by the vehicle's EKF may be anywhere). All are references in the sense of
:mod:`autopilot.guidance.approach` (``t -> (η_d, η̇_d, η̈_d)``, NED, m, s).

* :func:`loiter_through`: the default "hold" on a real vehicle. A circle through the engage point, tangent to
  the vehicle's heading there (turning to starboard), at a slow speed: the vehicle stays within a diameter of
  where it was, flying the kind of reference the law is made for. Why not a point: an underactuated vehicle
  (no sway) cannot be brought to rest at a point by a smooth time-invariant feedback (Brockett's condition),
  and this law does not try; held at a point it keeps its position but **spins**: measured offline
  (bluerov-helix's vehicle, gains, disturbances and noise, 60 s) 0.086 m from the point while turning
  3100° (8.6 turns in 60 s). On a 1 m circle at 0.2 m/s (a turn every 31 s, 11°/s) it stays 0.068 m from
  the circle, within 2.01 m of the engage point, saturated 1.1 % of the periods
  (tests/test_real_vehicle_defaults.py); tools/sim.py on the circle as a scenario, 120 s: 0.067 m, 0.3 %
  (0.5 m at 0.1 m/s: 0.068 m, 3 %).
* :class:`Station`: hold a point (``η_d`` constant), ``--reference station``. The law tracks position only:
  heading is not regulated (it turns the vehicle towards the error to correct a sideways one). Measured
  offline, bluerov-helix's vehicle and gains held at a point with the scenario's disturbances and noise:
  0.086 m from the point (the law's floor ``M ρ1 / λ1`` is 0.066 m), spinning; from a 0.39 m offset at
  rest *without* the approach blend it saturated every thruster and ran away (3.4 m), with the blend it converged in 1 s (0.068 m). Hence the
  runner engages (and re-engages after a FAILSAFE) through the blend, from any distance.
* :class:`Shifted`: a scenario's path translated so that its point at ``t = 0`` is the engage position,
  with ``t`` counted from the engage (``ref_origin = "start"``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv.path import Helix

__all__ = ["Station", "Shifted", "loiter_through", "LOITER_RADIUS_M", "LOITER_SPEED_MPS"]

LOITER_RADIUS_M = 1.0
LOITER_SPEED_MPS = 0.2
"""The default loiter: a 1 m circle at 0.2 m/s (see the module docstring for what was measured)."""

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


def loiter_through(eta0_ned_m, yaw_rad: float, t0_s: float, radius_m: float = LOITER_RADIUS_M,
                   speed_mps: float = LOITER_SPEED_MPS) -> Helix:
    """A level circle of ``radius_m`` flown at ``speed_mps`` that passes through ``eta0`` at ``t0_s`` heading
    ``yaw_rad`` (NED), turning to starboard: its centre is ``radius_m`` to the vehicle's right."""
    if not (radius_m > 0.0 and speed_mps > 0.0):
        raise ValueError(f"loiter radius and speed must be > 0 (got {radius_m}, {speed_mps})")
    x, y, z = (float(v) for v in eta0_ned_m)
    centre = (x - radius_m * math.sin(yaw_rad), y + radius_m * math.cos(yaw_rad), z)
    w = speed_mps / radius_m
    return Helix(radius_m=radius_m, omega_radps=w, direction=1, climb_mps=0.0, centre_ned_m=centre,
                 phase_rad=yaw_rad - 0.5 * math.pi - w * t0_s)
