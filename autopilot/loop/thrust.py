"""Thrust helpers of the loop: thrust (N) → wire units per curve group, and the thrust at a flying start."""
from __future__ import annotations

import numpy as np

from mixers.geometry import effectiveness_matrix
from mixers.curves import get_curve

__all__ = ["hover_trim_N", "initial_thrust_of"]


def _curve_groups(thrusters) -> list[tuple[object, np.ndarray]]:
    """Thrusters that share a curve and limits, as ``(curve, indices)`` (one array call per group)."""
    groups: dict[tuple, list[int]] = {}
    for i, t in enumerate(thrusters):
        groups.setdefault((t.curve, t.max_forward_N, t.max_reverse_N), []).append(i)
    return [(get_curve(name, max_forward_N=fwd, max_reverse_N=rev), np.array(idx))
            for (name, fwd, rev), idx in groups.items()]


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
