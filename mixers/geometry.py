"""Thruster geometry: validated thruster records and the effectiveness matrix.

Frames and units (docs/design.md §2): body frame FRD (x forward, y starboard, z down),
origin at the centre of gravity; SI units (m, N, N·m). A thruster's ``axis`` is the
body-frame direction of the force it produces for a *positive* thrust command.

The effectiveness matrix maps thruster forces to the body wrench
τ = [X, Y, Z, K, M, N] (Fossen's notation: forces along x, y, z and moments about
x, y, z). It is derived from geometry only::

    column j = [ a_j ; r_j × a_j ]          (force per newton, moment per newton)

so nothing in it is typed by hand (docs/design.md §7 habit 5).

A thruster's ``curve`` is a built-in name (:data:`mixers.curves.CURVE_NAMES`) or the name of one of the
vehicle file's ``[curves.NAME]`` tables, passed to :func:`parse_thrusters` as :class:`mixers.curves.CurvePoints`
(docs/thrust-curves.md); the record then carries the points (``curve_points``). With a table curve (a T200 or
the file's) the limits ``max_forward_N`` and ``max_reverse_N`` may be left out: they default to what the curve
produces at 1900 and 1100 µs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mixers.curves import CURVE_NAMES, CurveError, CurvePoints, TableCurve, get_curve

__all__ = [
    "AXIS_UNIT_TOLERANCE",
    "CONTROLLED_DOF",
    "CONTROLLED_LABELS",
    "DOF_LABELS",
    "PASSIVE_ROW",
    "Thruster",
    "ThrusterConfigError",
    "controlled_matrix",
    "effectiveness_matrix",
    "parse_thrusters",
    "select_controlled",
    "unactuated_rows",
]

#: Row labels of the 6-DOF wrench [X, Y, Z, K, M, N] (N, N, N, N·m, N·m, N·m), body FRD.
DOF_LABELS: tuple[str, ...] = ("X", "Y", "Z", "K", "M", "N")

#: Rows of the wrench the vehicle controls: X (surge), Z (heave), K, M, N.
#: Sway (Y) is not actuated on the 2 + 4 layout of the paper's Fig. 1.
CONTROLLED_DOF: tuple[int, ...] = (0, 2, 3, 4, 5)

#: Labels of the controlled wrench, in the order of :data:`CONTROLLED_DOF`.
CONTROLLED_LABELS: tuple[str, ...] = tuple(DOF_LABELS[i] for i in CONTROLLED_DOF)

#: A vehicle file's ``passive_dofs`` name → the controlled wrench row it leaves to the restoring moment.
PASSIVE_ROW: dict[str, str] = {"roll": "K", "pitch": "M"}

#: Singular values below this fraction of the largest count as zero in :func:`unactuated_rows`.
RANK_RTOL: float = 1e-9

#: An axis whose Euclidean norm is within this of 1 is normalised; anything else is
#: rejected as a typo (an axis of [1, 0, 1] is not a unit vector and is not guessed at).
AXIS_UNIT_TOLERANCE: float = 1e-6

#: Fields of a ``[[thrusters]]`` table that may be left out when the curve is a table (they default from it).
_OPTIONAL_WITH_TABLE: tuple[str, ...] = ("max_forward_N", "max_reverse_N")

_FIELDS: tuple[str, ...] = (
    "name",
    "position_m",
    "axis",
    "max_forward_N",
    "max_reverse_N",
    "channel",
    "esc_index",
    "curve",
    "time_constant_s",
)


class ThrusterConfigError(ValueError):
    """A ``[[thrusters]]`` table is invalid.

    Parameters
    ----------
    source : str
        Where the tables came from (a file name), named first in the message.
    field : str
        The offending field, e.g. ``"thrusters[2].axis"``.
    value : Any
        The bad value as read.
    problem : str
        What is wrong and what would be accepted (range or fix).
    """

    def __init__(self, source: str, field: str, value: Any, problem: str) -> None:
        self.source = source
        self.field = field
        self.value = value
        self.problem = problem
        super().__init__(f"{source}: {field} = {value!r}: {problem}")


@dataclass(frozen=True, eq=False)
class Thruster:
    """One thruster, validated (build it with :func:`parse_thrusters`).

    Attributes
    ----------
    name : str
        Unique, non-empty identifier (e.g. ``"surge_port"``).
    position_m : numpy.ndarray, shape (3,)
        Position of the thrust's point of application, m, body FRD, from the CG.
    axis : numpy.ndarray, shape (3,)
        Unit vector, body FRD: direction of the force for a positive thrust.
    max_forward_N : float
        Largest positive thrust, N (> 0).
    max_reverse_N : float
        Magnitude of the largest negative thrust, N (> 0); the thrust range is
        ``[-max_reverse_N, max_forward_N]``.
    channel : int
        1-based servo/RC output channel (>= 1).
    esc_index : int
        0-based DroneCAN ESC index (>= 0).
    curve : str
        Thrust-curve name: one of :data:`mixers.curves.CURVE_NAMES`, or a vehicle file's ``[curves.NAME]``.
    time_constant_s : float
        First-order thrust lag time constant, s (>= 0; 0 = instantaneous).
    curve_points : mixers.curves.CurvePoints or None
        The points of a vehicle file's curve (``curve`` is then its name); None for a built-in curve.
    """

    name: str
    position_m: np.ndarray
    axis: np.ndarray
    max_forward_N: float
    max_reverse_N: float
    channel: int
    esc_index: int
    curve: str
    time_constant_s: float
    curve_points: CurvePoints | None = None

    def __post_init__(self) -> None:
        # Own read-only float copies, so a record cannot drift after validation.
        for field in ("position_m", "axis"):
            vector = np.array(getattr(self, field), dtype=float)
            if vector.shape != (3,):
                raise ValueError(f"Thruster {self.name!r}: {field} must have shape (3,), got {vector.shape}")
            vector.flags.writeable = False
            object.__setattr__(self, field, vector)

    def _key(self) -> tuple:
        return (self.name, tuple(self.position_m.tolist()), tuple(self.axis.tolist()), self.max_forward_N,
                self.max_reverse_N, self.channel, self.esc_index, self.curve, self.time_constant_s, self.curve_points)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Thruster):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())


def _fail(source: str, field: str, value: Any, problem: str) -> ThrusterConfigError:
    return ThrusterConfigError(source, field, value, problem)


def _vector3(source: str, field: str, value: Any) -> np.ndarray:
    ok = (
        isinstance(value, Sequence)
        and not isinstance(value, str)
        and len(value) == 3
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    )
    if not ok or not all(math.isfinite(float(v)) for v in value):
        raise _fail(source, field, value, "expected a list of 3 finite numbers, e.g. [0.0, -0.3, 0.0]")
    vec = np.array([float(v) for v in value], dtype=float)
    vec.flags.writeable = False
    return vec


def _positive(source: str, field: str, value: Any, *, allow_zero: bool = False) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise _fail(source, field, value, "expected a finite number")
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        hint = " (give the magnitude of the reverse limit)" if field.endswith("max_reverse_N") else ""
        raise _fail(source, field, value, f"must be {bound}{hint}")
    return float(value)


def _integer(source: str, field: str, value: Any, minimum: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise _fail(source, field, value, f"expected an integer >= {minimum}")
    if value < minimum:
        raise _fail(source, field, value, f"must be >= {minimum}")
    return value


def _parse_one(table: Any, index: int, source: str, curves: Mapping[str, CurvePoints]) -> Thruster:
    where = f"thrusters[{index}]"
    if not isinstance(table, Mapping):
        raise _fail(source, where, table, "expected a table with fields " + ", ".join(_FIELDS))
    unknown = sorted(set(table) - set(_FIELDS))
    if unknown:
        raise _fail(source, f"{where}.{unknown[0]}", table[unknown[0]],
                    "unknown field; allowed fields are " + ", ".join(_FIELDS))
    if "curve" not in table:
        raise _fail(source, f"{where}.curve", None, "missing required field")
    curve_name = table["curve"]
    known = (*CURVE_NAMES, *sorted(curves))
    if not isinstance(curve_name, str) or curve_name not in known:
        own = f"; this file's [curves] tables: {', '.join(sorted(curves))}" if curves else \
            "; or define it in a [curves.NAME] table of this file (docs/thrust-curves.md)"
        raise _fail(source, f"{where}.curve", curve_name,
                    "unknown curve; built-in curves are " + ", ".join(CURVE_NAMES) + own)
    points = curves.get(curve_name)
    table_curve = curve_name != "linear"  # a T200 table or the file's: the limits default from it
    missing = [k for k in _FIELDS if k not in table and not (table_curve and k in _OPTIONAL_WITH_TABLE)]
    if missing:
        why = " (the linear curve has no limits of its own)" if missing[0] in _OPTIONAL_WITH_TABLE else ""
        raise _fail(source, f"{where}.{missing[0]}", None, "missing required field" + why)

    name = table["name"]
    if not isinstance(name, str) or not name.strip():
        raise _fail(source, f"{where}.name", name, "expected a non-empty string")

    position = _vector3(source, f"{where}.position_m", table["position_m"])
    raw_axis = _vector3(source, f"{where}.axis", table["axis"])
    norm = float(np.linalg.norm(raw_axis))
    if abs(norm - 1.0) > AXIS_UNIT_TOLERANCE:
        raise _fail(source, f"{where}.axis", table["axis"],
                    f"must be a unit vector (norm {norm:.9g}, allowed 1 ± {AXIS_UNIT_TOLERANCE:g}); "
                    "divide it by its norm")
    axis = raw_axis / norm
    axis.flags.writeable = False

    max_forward = _positive(source, f"{where}.max_forward_N", table["max_forward_N"]) if "max_forward_N" in table \
        else None
    max_reverse = _positive(source, f"{where}.max_reverse_N", table["max_reverse_N"]) if "max_reverse_N" in table \
        else None
    channel = _integer(source, f"{where}.channel", table["channel"], 1)
    esc_index = _integer(source, f"{where}.esc_index", table["esc_index"], 0)
    time_constant = _positive(source, f"{where}.time_constant_s", table["time_constant_s"], allow_zero=True)

    try:
        # A measured curve must be able to produce the configured limits; left out, they are its own.
        if points is not None:
            curve = TableCurve.from_points(curve_name, points, max_forward_N=max_forward, max_reverse_N=max_reverse)
        else:
            curve = get_curve(curve_name, max_forward_N=max_forward, max_reverse_N=max_reverse)
    except CurveError as exc:
        raise _fail(source, f"{where}.max_forward_N/max_reverse_N",
                    [max_forward, max_reverse], str(exc)) from None

    # A limit given is kept as written (the curve clamps at its capability); one left out is the curve's.
    return Thruster(name=name, position_m=position, axis=axis,
                    max_forward_N=float(curve.max_forward_N) if max_forward is None else max_forward,
                    max_reverse_N=float(curve.max_reverse_N) if max_reverse is None else max_reverse, channel=channel, esc_index=esc_index,
                    curve=curve_name, time_constant_s=time_constant, curve_points=points)


def parse_thrusters(tables: Any, source: str,
                    curves: Mapping[str, CurvePoints] | None = None) -> tuple[Thruster, ...]:
    """Validate the ``[[thrusters]]`` tables of a vehicle file.

    Parameters
    ----------
    tables : list of dict
        ``data["thrusters"]`` as read by :mod:`tomllib`: one mapping per thruster with
        the fields of :class:`Thruster` but ``curve_points`` (lists for the 3-vectors;
        the limits may be left out with a table curve).
    source : str
        Name of the file (or other origin) the tables came from, for error messages.
    curves : mapping of str to CurvePoints, optional
        The file's own curves (``[curves.NAME]``), by name; a thruster may name one.

    Returns
    -------
    tuple of Thruster
        In file order; ``axis`` normalised to unit length.

    Raises
    ------
    ThrusterConfigError
        On the first invalid field, naming ``source``, the field
        (``thrusters[i].field``), the value and what is allowed. Duplicate names,
        channels and ESC indices are rejected.
    """
    if not isinstance(tables, Sequence) or isinstance(tables, (str, bytes)) or not tables:
        raise _fail(source, "thrusters", tables, "expected a non-empty array of [[thrusters]] tables")
    own = dict(curves or {})
    thrusters = tuple(_parse_one(t, i, source, own) for i, t in enumerate(tables))
    for attribute in ("name", "channel", "esc_index"):
        seen: dict[Any, int] = {}
        for i, thruster in enumerate(thrusters):
            value = getattr(thruster, attribute)
            if value in seen:
                raise _fail(source, f"thrusters[{i}].{attribute}", value,
                            f"duplicate of thrusters[{seen[value]}].{attribute}; each thruster needs its own")
            seen[value] = i
    return thrusters


def effectiveness_matrix(thrusters: Sequence[Thruster]) -> np.ndarray:
    """Body wrench per newton of thrust, derived from geometry.

    Parameters
    ----------
    thrusters : sequence of Thruster, length n

    Returns
    -------
    numpy.ndarray, shape (6, n)
        Rows [X, Y, Z, K, M, N] (N per N, N·m per N), body FRD; column j is
        ``[a_j, r_j × a_j]`` with ``a_j`` the unit axis and ``r_j`` the position, so
        ``tau = E @ thrust_N``.
    """
    n = len(thrusters)
    matrix = np.zeros((6, n))
    for j, thruster in enumerate(thrusters):
        matrix[0:3, j] = thruster.axis
        matrix[3:6, j] = np.cross(thruster.position_m, thruster.axis)
    return matrix + 0.0  # + 0.0 turns the cross product's -0.0 entries into 0.0


def select_controlled(matrix: np.ndarray) -> np.ndarray:
    """Keep the controlled rows [X, Z, K, M, N] of a 6-row wrench array.

    Parameters
    ----------
    matrix : numpy.ndarray, shape (6,) or (6, n)

    Returns
    -------
    numpy.ndarray, shape (5,) or (5, n)
        A copy, rows in the order of :data:`CONTROLLED_DOF`.
    """
    matrix = np.asarray(matrix, dtype=float)
    if matrix.shape[:1] != (6,):
        raise ValueError(f"expected 6 rows [X, Y, Z, K, M, N], got shape {matrix.shape}")
    return matrix[list(CONTROLLED_DOF)].copy()


def controlled_matrix(thrusters: Sequence[Thruster]) -> np.ndarray:
    """Controlled-DOF effectiveness matrix B, shape (5, n): rows [X, Z, K, M, N]."""
    return select_controlled(effectiveness_matrix(thrusters))


def unactuated_rows(thrusters: Sequence[Thruster], passive_dofs: Sequence[str] = ()) -> tuple[str, ...]:
    """Controlled rows the thrusters cannot produce independently of the others.

    Parameters
    ----------
    thrusters : sequence of Thruster
    passive_dofs : names of :data:`PASSIVE_ROW` (``"roll"``, ``"pitch"``) whose rows are left out

    Returns
    -------
    tuple of str
        Labels from :data:`CONTROLLED_LABELS` (in that order), passive rows excluded, of every row that lies in
        the span of the other remaining rows (a zero row, or rows only produced together): empty when the
        remaining rows of :func:`controlled_matrix` have full row rank (singular values below
        :data:`RANK_RTOL` of the largest count as zero).
    """
    skip = {PASSIVE_ROW[d] for d in passive_dofs}
    keep = [i for i, label in enumerate(CONTROLLED_LABELS) if label not in skip]
    B = controlled_matrix(thrusters)[keep]

    def rank(m: np.ndarray) -> int:
        if m.size == 0:
            return 0
        s = np.linalg.svd(m, compute_uv=False)
        return int((s > RANK_RTOL * max(float(s.max()), 1e-300)).sum()) if s.size else 0

    full = rank(B)
    if full == len(keep):
        return ()
    return tuple(CONTROLLED_LABELS[i] for j, i in enumerate(keep) if rank(np.delete(B, j, axis=0)) == full)
