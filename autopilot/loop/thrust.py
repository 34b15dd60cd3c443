"""Thrust helpers of the loop: the thrust at a flying start, and the curve groups the loop converts with."""
from __future__ import annotations

import numpy as np

from mixers.curves import CurveGroup, curve_groups
from mixers.geometry import effectiveness_matrix

__all__ = ["hover_trim_N", "initial_thrust_of"]


def _curve_groups(thrusters) -> list[CurveGroup]:
    """:func:`mixers.curves.curve_groups`, under the name :mod:`autopilot.loop.runner` imports."""
    return curve_groups(thrusters)


def hover_trim_N(vehicle) -> np.ndarray:
    """Least-squares thrust (N, per thruster) holding the net weight at level attitude, within limits.

    The same computation as the plant's ``ThrusterBank.trim([0, 0, −(m g − b), 0, 0, 0])``
    (nominal thruster gains), from the autopilot's own vehicle model.
    """
    E = effectiveness_matrix(vehicle.thrusters)
    f = np.linalg.pinv(E) @ np.array([0.0, 0.0, -vehicle.net_weight_N, 0.0, 0.0, 0.0])
    lower = -np.array([t.max_reverse_N for t in vehicle.thrusters])
    upper = np.array([t.max_forward_N for t in vehicle.thrusters])
    return np.clip(f, lower, upper)


def initial_thrust_of(scenario, vehicle) -> np.ndarray | None:
    """The scenario's thrust at t = 0: :func:`hover_trim_N` for ``[initial] thrusters = "trim"``, else None."""
    return hover_trim_N(vehicle) if getattr(scenario.initial, "thrusters", "off") == "trim" else None
