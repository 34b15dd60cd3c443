"""Thrust helpers of the loop: the thrust at a flying start."""
from __future__ import annotations

import numpy as np

from mixers.allocation import hover_wrench, trim_thrust_N

__all__ = ["hover_trim_N", "initial_thrust_of"]


def hover_trim_N(vehicle) -> np.ndarray:
    """Thrust (N, per thruster) holding the net weight at level attitude, from the autopilot's vehicle model.

    :func:`mixers.allocation.trim_thrust_N` of :func:`mixers.allocation.hover_wrench` with nominal
    thruster gains: what the plant's ``ThrusterBank.trim`` starts from for the same vehicle.
    """
    return trim_thrust_N(vehicle.thrusters, hover_wrench(vehicle.net_weight_N))


def initial_thrust_of(scenario, vehicle) -> np.ndarray | None:
    """The scenario's thrust at t = 0: :func:`hover_trim_N` for ``[initial] thrusters = "trim"``, else None."""
    return hover_trim_N(vehicle) if getattr(scenario.initial, "thrusters", "off") == "trim" else None
