"""Data types at the controller core's boundary (SI units, NED/FRD frames)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class StateEstimate:
    """Vehicle state as the law sees it.

    Attributes
    ----------
    eta1 : (3,) array
        Position of the centre of gravity in NED (m).
    R : (3, 3) array
        Attitude, body FRD → NED.
    v1 : (3,) array
        Linear velocity in the body frame (m/s).
    v2 : (3,) array
        Angular velocity in the body frame (rad/s).
    """

    eta1: np.ndarray
    R: np.ndarray
    v1: np.ndarray
    v2: np.ndarray

    def is_finite(self) -> bool:
        return bool(
            np.isfinite(self.eta1).all()
            and np.isfinite(self.R).all()
            and np.isfinite(self.v1).all()
            and np.isfinite(self.v2).all()
        )


@dataclass
class RefSample:
    """Reference at one instant: position, velocity, acceleration in NED (m, m/s, m/s²)."""

    eta_d: np.ndarray
    deta_d: np.ndarray
    ddeta_d: np.ndarray


WRENCH_LABELS = ("T_x", "T_z", "tau_x", "tau_y", "tau_z")
"""Order of the 5-vector wrench: surge force (N), heave force (N), roll, pitch, yaw moments (N·m), body FRD."""
