"""Measurement model: what the vehicle's sensors report of the true state.

White Gaussian noise on position (NED, m), body velocity (m/s), body rates
(rad/s) and attitude (small rotation about body axes, rad), from a seeded
``numpy.random.Generator`` so that every run is reproducible.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv.frames import rot_from_quat, rot_zyx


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
    """Sample the sensors at true state ``x`` (13,) (see :mod:`hil_plant.physics.dynamics`)."""
    s = x.tolist()  # plain floats: cheaper than numpy scalars and 3-element array arithmetic
    R = rot_from_quat(s[3:7])
    if noise.is_zero:
        return Measurement(eta1=x[0:3].copy(), R=R, v1=x[7:10].copy(), v2=x[10:13].copy())
    # Always draw all four, so the sequence does not depend on which levels are zero.
    n = rng.standard_normal(12)
    e = n.tolist()
    # x + σ·n per component, as ``x[0:3] + σ * n[0:3]`` computes it.
    sp, sv, sr = noise.position_m, noise.velocity_mps, noise.rate_radps
    eta1 = np.array([s[0] + sp * e[0], s[1] + sp * e[1], s[2] + sp * e[2]])
    v1 = np.array([s[7] + sv * e[3], s[8] + sv * e[4], s[9] + sv * e[5]])
    v2 = np.array([s[10] + sr * e[6], s[11] + sr * e[7], s[12] + sr * e[8]])
    if noise.attitude_rad:
        da = noise.attitude_rad * n[9:12]
        R = R @ rot_zyx(float(da[0]), float(da[1]), float(da[2]))
    return Measurement(eta1=eta1, R=R, v1=v1, v2=v2)
