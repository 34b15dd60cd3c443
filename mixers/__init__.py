"""Thruster geometry, control allocation and thrust curves.

Depends on numpy and the standard library only. Frames: body FRD, SI units.

* :mod:`mixers.geometry`: validated :class:`Thruster` records from the vehicle TOML
  ``[[thrusters]]`` tables, and the effectiveness matrix derived from geometry.
* :mod:`mixers.allocation`: :class:`Allocator`, controlled wrench [X, Z, K, M, N]
  → thrust per thruster within asymmetric limits, with depth/attitude priority.
* :mod:`mixers.curves`: thrust ↔ normalised / PWM µs / DroneCAN raw conversions.
"""

from mixers.allocation import (
    DEFAULT_PRIMARY,
    DEFAULT_PRIORITY_WEIGHT,
    AllocationResult,
    Allocator,
)
from mixers.curves import (
    CURVE_NAMES,
    CurveError,
    LinearCurve,
    TableCurve,
    ThrustCurve,
    get_curve,
)
from mixers.geometry import (
    CONTROLLED_DOF,
    CONTROLLED_LABELS,
    DOF_LABELS,
    Thruster,
    ThrusterConfigError,
    controlled_matrix,
    effectiveness_matrix,
    parse_thrusters,
    select_controlled,
)

__all__ = [
    "CONTROLLED_DOF",
    "CONTROLLED_LABELS",
    "CURVE_NAMES",
    "DEFAULT_PRIMARY",
    "DEFAULT_PRIORITY_WEIGHT",
    "DOF_LABELS",
    "AllocationResult",
    "Allocator",
    "CurveError",
    "LinearCurve",
    "TableCurve",
    "ThrustCurve",
    "Thruster",
    "ThrusterConfigError",
    "controlled_matrix",
    "effectiveness_matrix",
    "get_curve",
    "parse_thrusters",
    "select_controlled",
]
