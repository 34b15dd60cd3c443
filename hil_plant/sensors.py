"""Measurement model: what the vehicle's sensors report of the true state.

White Gaussian noise on position (NED, m), body velocity (m/s), body rates
(rad/s) and attitude (small rotation about body axes, rad), from a seeded
``numpy.random.Generator`` so that every run is reproducible.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.frames import rot_from_quat, rot_zyx


@dataclass(frozen=True)
class NoiseModel:
    """Standard deviations of the white measurement noise (0 = exact).

    Attributes
    ----------
    position_m : float
        On each NED component of η1.
    velocity_mps : float
        On each body component of v1.
    rate_radps : float
        On each body component of v2.
    attitude_rad : float
        Small-angle noise on roll, pitch, yaw (applied as ``R · R(δ)``).
    """

    position_m: float = 0.0
    velocity_mps: float = 0.0
    rate_radps: float = 0.0
    attitude_rad: float = 0.0

    @property
    def is_zero(self) -> bool:
        return not (self.position_m or self.velocity_mps or self.rate_radps or self.attitude_rad)


@dataclass
class Measurement:
    """One sensor sample (SI; η1 NED, R body→NED, v1 and v2 body FRD)."""

    eta1: np.ndarray
    R: np.ndarray
    v1: np.ndarray
    v2: np.ndarray


def measure(x: np.ndarray, noise: NoiseModel, rng: np.random.Generator) -> Measurement:
    """Sample the sensors at true state ``x`` (13,) (see :mod:`hil_plant.dynamics`)."""
    eta1 = x[0:3].copy()
    R = rot_from_quat(x[3:7])
    v1 = x[7:10].copy()
    v2 = x[10:13].copy()
    if not noise.is_zero:
        # Always draw all four, so the sequence does not depend on which levels are zero.
        n = rng.standard_normal(12)
        eta1 += noise.position_m * n[0:3]
        v1 += noise.velocity_mps * n[3:6]
        v2 += noise.rate_radps * n[6:9]
        if noise.attitude_rad:
            da = noise.attitude_rad * n[9:12]
            R = R @ rot_zyx(float(da[0]), float(da[1]), float(da[2]))
    return Measurement(eta1=eta1, R=R, v1=v1, v2=v2)
