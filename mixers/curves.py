"""Thrust curves: newtons ↔ wire units (normalised, PWM µs, DroneCAN raw).

Wire conventions (shared by every curve, and by the routes, the CAN output and the
plant's ESC ends: each is a function here, written once):

* normalised command ``u`` in [-1, 1], 0 = stop;
* PWM ``pwm_us = 1500 + 400 u`` (1100–1900 µs, 1500 µs = stop):
  :func:`normalised_to_pwm_us`, :func:`pwm_us_to_normalised`, and
  :func:`rounded_pwm_us` for the integer microseconds a PWM wire carries;
* DroneCAN ``esc.RawCommand`` value ``raw = rint(8191 u)`` in [-8191, 8191]
  (reversible ESC, 0 = stop): :func:`normalised_to_dronecan_raw`,
  :func:`dronecan_raw_to_normalised`. ``numpy.rint`` rounds halves to even.

Per thruster: :func:`curve_of` builds a thruster's curve from its record, and
:func:`curve_groups` groups the thrusters that share a curve and limits, so that a
vehicle's command is converted with one call per group.

Curves:

``"linear"``
    ``u = F / max_forward_N`` for F >= 0 and ``u = F / max_reverse_N`` for F < 0
    (asymmetric limits from the thruster). No dead band.
``"t200_12v"``, ``"t200_16v"``
    Blue Robotics T200 bollard-pull tables (``mixers/data/``, see its README).
    ``u = (pwm_us - 1500) / 400`` with the PWM read off a monotone fit of the table.

Monotone fit of a table (why and how): the 12 V table has two single-step dips of
about 0.13 N (at 1104 and 1896 µs), inside the sensor's resolution, and an inverse
of a non-monotone curve is ambiguous. The fit is the least-squares non-decreasing
fit of thrust vs PWM (isotonic regression, pool-adjacent-violators): each dip is
pooled with its neighbour to their mean (12 V: 1100/1104 µs → −28.54 N,
1892/1896 µs → 36.28 N; the 16 V table is monotone and unchanged), so the fit is
within half a dip (0.07 N) of every measurement. A pooled run is then given a
slope of :data:`POOLED_SLOPE_N` per step away from neutral so that the fit is
strictly monotone outside the dead band; ``thrust_to_pwm_us`` and
``pwm_us_to_thrust`` interpolate the same points linearly and are exact inverses
there. The ends of the fit stay at 1100 and 1900 µs, so ±max thrust ↔ 1100/1900 µs.

Dead band (explicit): the run of zero-thrust table points around 1500 µs (1464–1536
µs at 12 V, 1472–1528 µs at 16 V). PWM inside it gives 0 N. A thrust of exactly 0 N
maps to 1500 µs. A small non-zero thrust maps just outside the dead-band edge
(linear interpolation between the edge, 0 N, and the first measured non-zero point),
so it tends to the edge (e.g. 1528 µs at 16 V) as F → 0+ and is actually produced
rather than lost in the dead band.

Clamping: thrust is clamped to ``[-max_reverse_N, max_forward_N]``, PWM to the
table's range, ``u`` to [-1, 1], raw to [-8191, 8191]. Non-finite inputs map to stop
(0 N, 1500 µs, u = 0, raw = 0), so NaN never reaches a wire.

All conversions accept a scalar (returning a Python ``float``/``int``) or an array
(returning an array of the same shape).

The shipped tables are found through :func:`table_path` (the plant's ESC emulation
reads their rpm and current columns from there too).

Curves a vehicle file names (``[curves.NAME]``, docs/thrust-curves.md) are tables too, so
every consumer (the mixer's wire conversion, the plant's thrusters, a compiled plant that
reads :attr:`TableCurve.fit_pwm_us` / :attr:`TableCurve.fit_thrust_N`) treats them as it
treats the T200: a :class:`CurvePoints` record (PWM and thrust points, hashable, no file
behind it) travels in the thruster's record and :func:`curve_of` builds the
:class:`TableCurve` from it.

* a measured table: :func:`csv_points` reads a CSV of ``pwm_us``, ``thrust_n`` with the
  reader :meth:`TableCurve.from_csv` uses (:func:`read_thrust_csv`); the monotone fit and
  the dead band are the ones above, and :func:`check_table_points` refuses what they
  should not paper over (fewer than :data:`MIN_TABLE_ROWS` rows, PWM outside 1100–1900 µs,
  a dip the fit moves by more than :data:`MONOTONE_TOLERANCE` of the largest thrust);
* a parametric curve ``T = k u |u|`` outside a dead band (:func:`quadratic_thrust_N`, ``u``
  the normalised command, ``k`` = ``k_forward_N`` for u > 0 and ``k_reverse_N`` for u < 0,
  0 for ``|pwm_us − 1500| <= deadband_us``): :func:`quadratic_points` tabulates it every
  :data:`TABULATION_STEP_US` µs from 1100 to 1900 µs plus both dead-band edges, each
  edge twice, :data:`EDGE_STEP_US` apart (0 N, then the formula's ``k u_db²``: the formula
  jumps there as the T200 does), so linear interpolation is within
  ``k h² / 640000`` N of the formula everywhere but within :data:`EDGE_STEP_US` of an edge
  (``T'' = 2k / 400²`` per µs², a cell of ``h`` µs: ``h² T'' / 8``; 8e-5 N for k = 51.4 N at
  h = 1 µs), :func:`quadratic_tabulation_error_N`.
"""

from __future__ import annotations

import csv
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "CURVE_NAMES",
    "DRONECAN_RAW_MAX",
    "EDGE_STEP_US",
    "MIN_TABLE_ROWS",
    "MONOTONE_TOLERANCE",
    "TABULATION_STEP_US",
    "LIMIT_SLACK_N",
    "POOLED_SLOPE_N",
    "PWM_HALF_RANGE_US",
    "PWM_MAX_US",
    "PWM_MIN_US",
    "PWM_NEUTRAL_US",
    "TABLE_CURVE_NAMES",
    "CurveError",
    "CurveGroup",
    "CurvePoints",
    "LinearCurve",
    "TableCurve",
    "ThrustCurve",
    "check_table_points",
    "csv_points",
    "curve_groups",
    "curve_of",
    "dronecan_raw_to_normalised",
    "get_curve",
    "normalised_to_dronecan_raw",
    "normalised_to_pwm_us",
    "pwm_us_to_normalised",
    "quadratic_points",
    "quadratic_tabulation_error_N",
    "quadratic_thrust_N",
    "read_thrust_csv",
    "rounded_pwm_us",
    "table_path",
]

PWM_NEUTRAL_US: float = 1500.0  #: stop, µs
PWM_HALF_RANGE_US: float = 400.0  #: |u| = 1 ↔ 1500 ± 400 µs
PWM_MIN_US: float = PWM_NEUTRAL_US - PWM_HALF_RANGE_US  #: full reverse, µs
PWM_MAX_US: float = PWM_NEUTRAL_US + PWM_HALF_RANGE_US  #: full forward, µs
DRONECAN_RAW_MAX: int = 8191  #: esc.RawCommand full scale (int14, reversible)

#: Slack on a thruster limit above a measured curve's capability, N: about the
#: force sensor's resolution (0.045 N), so that a limit copied rounded from the
#: table (51.44 N for 51.436 N) is accepted. The curve then clamps at its capability.
LIMIT_SLACK_N: float = 0.05

#: Slope given to a pooled (flat) run of the monotone fit, N per table step, so that
#: the inverse is single-valued; far below the sensor's 0.045 N resolution.
POOLED_SLOPE_N: float = 1e-6

_DATA_DIR = Path(__file__).resolve().parent / "data"
_TABLE_FILES: dict[str, str] = {"t200_12v": "t200_12V.csv", "t200_16v": "t200_16V.csv"}

#: The measured curves (a table in ``mixers/data/`` each, see :func:`table_path`).
TABLE_CURVE_NAMES: tuple[str, ...] = tuple(_TABLE_FILES)
#: Every name :func:`get_curve` knows.
CURVE_NAMES: tuple[str, ...] = ("linear", *TABLE_CURVE_NAMES)

#: PWM step of a tabulated parametric curve, µs (the wire's resolution).
TABULATION_STEP_US: float = 1.0
#: Width of the step a tabulated curve makes at a dead-band edge where its formula jumps, µs.
EDGE_STEP_US: float = 1e-3
#: Fewest rows of a vehicle file's table: the 1500 µs row and two on each side of it.
MIN_TABLE_ROWS: int = 5
#: Largest move of a measured point by the monotone fit, as a fraction of the table's largest
#: |thrust|, that a vehicle file's table may need (the T200 12 V table needs 0.2 %: 0.07 N of 36 N).
MONOTONE_TOLERANCE: float = 0.01


@dataclass(frozen=True)
class CurvePoints:
    """A curve a vehicle file names, as the points of a :class:`TableCurve` (hashable, no file behind it).

    Attributes
    ----------
    pwm_us, thrust_N : tuple of float, length m
        Strictly increasing PWM, µs, and the thrust there, N (as measured, or the formula's).
    source : str
        Where it came from, for messages (e.g. ``"vehicle.toml: curves.my (my.csv)"``).
    tabulation_error_N : float
        For a parametric curve, the bound of ``|table − formula|`` between the points (0 for a measured one).
    """

    pwm_us: tuple[float, ...]
    thrust_N: tuple[float, ...]
    source: str = ""
    tabulation_error_N: float = 0.0


class CurveError(ValueError):
    """Unknown curve name, bad limits for a curve, or a malformed thrust table."""


def _finite_or(values: np.ndarray, fill: float) -> np.ndarray:
    return np.where(np.isfinite(values), values, fill)


def _shape_like(result: np.ndarray, scalar: bool, kind: type = float) -> Any:
    return kind(result) if scalar else result


# ------------------------------------------------------------------------------ wire conventions

def normalised_to_pwm_us(u: ArrayLike) -> Any:
    """Normalised command → PWM pulse width, µs (float, not rounded): ``1500 + 400 u``.

    Not clamped: ``u`` outside [-1, 1] gives a width outside 1100–1900 µs
    (:func:`rounded_pwm_us` clamps what goes on a wire). Non-finite → 1500 µs (stop).
    """
    value = np.asarray(u, dtype=float)
    return _shape_like(PWM_NEUTRAL_US + PWM_HALF_RANGE_US * _finite_or(value, 0.0), value.ndim == 0)


def pwm_us_to_normalised(pwm_us: ArrayLike) -> Any:
    """PWM pulse width (µs) → normalised command ``(pwm_us − 1500) / 400``.

    Not clamped: a firmware output beyond 1100–1900 µs gives ``|u| > 1`` (every curve
    clamps ``u`` to [-1, 1] when it turns it into thrust). Non-finite → 0 (stop).
    """
    value = np.asarray(pwm_us, dtype=float)
    return _shape_like((_finite_or(value, PWM_NEUTRAL_US) - PWM_NEUTRAL_US) / PWM_HALF_RANGE_US,
                       value.ndim == 0)


def rounded_pwm_us(pwm_us: ArrayLike) -> Any:
    """PWM pulse width (µs) → the integer µs a PWM wire carries: rounded (halves to even),
    clamped to [1100, 1900]; non-finite → 1500 (stop)."""
    value = np.asarray(pwm_us, dtype=float)
    pwm = np.clip(np.rint(_finite_or(value, PWM_NEUTRAL_US)), PWM_MIN_US, PWM_MAX_US).astype(int)
    return _shape_like(pwm, value.ndim == 0, int)


def normalised_to_dronecan_raw(u: ArrayLike) -> Any:
    """Normalised command → DroneCAN ``esc.RawCommand`` value ``rint(8191 u)``, int in
    [-8191, 8191] (clamped; int32 for an array); non-finite → 0 (stop)."""
    value = np.asarray(u, dtype=float)
    raw = np.clip(np.rint(DRONECAN_RAW_MAX * _finite_or(value, 0.0)), -DRONECAN_RAW_MAX, DRONECAN_RAW_MAX)
    return _shape_like(raw.astype(np.int32), value.ndim == 0, int)


def dronecan_raw_to_normalised(raw: ArrayLike) -> Any:
    """DroneCAN ``esc.RawCommand`` value → normalised command ``raw / 8191``, clamped to
    [-1, 1] (the DSDL admits −8192); non-finite → 0."""
    value = np.asarray(raw, dtype=float)
    return _shape_like(np.clip(_finite_or(value, 0.0) / DRONECAN_RAW_MAX, -1.0, 1.0), value.ndim == 0)


class ThrustCurve(ABC):
    """Thrust ↔ wire-unit conversion of one thruster type.

    Subclasses define :meth:`thrust_to_normalised` and :meth:`normalised_to_thrust`;
    PWM and DroneCAN conversions follow from the wire conventions of this module.

    Attributes
    ----------
    name : str
        Registry name.
    max_forward_N, max_reverse_N : float
        The thrust range the curve commands, ``[-max_reverse_N, max_forward_N]`` N
        (``max_reverse_N`` is a magnitude); thrust requests are clamped to it.
    """

    name: str
    max_forward_N: float
    max_reverse_N: float

    def _clamp_thrust(self, thrust_N: ArrayLike) -> tuple[np.ndarray, bool]:
        thrust = np.asarray(thrust_N, dtype=float)
        clamped = np.clip(_finite_or(thrust, 0.0), -self.max_reverse_N, self.max_forward_N)
        return clamped, thrust.ndim == 0

    @abstractmethod
    def thrust_to_normalised(self, thrust_N: ArrayLike) -> Any:
        """Thrust (N, shape any) → normalised command u in [-1, 1] (same shape)."""

    @abstractmethod
    def normalised_to_thrust(self, u: ArrayLike) -> Any:
        """Normalised command u (clamped to [-1, 1]) → thrust, N (same shape)."""

    def thrust_to_pwm_us(self, thrust_N: ArrayLike) -> Any:
        """Thrust (N) → PWM pulse width, µs in [1100, 1900] (float; rounding is the adapter's)."""
        return normalised_to_pwm_us(self.thrust_to_normalised(thrust_N))

    def pwm_us_to_thrust(self, pwm_us: ArrayLike) -> Any:
        """PWM pulse width (µs, clamped to [1100, 1900]) → thrust, N."""
        return self.normalised_to_thrust(pwm_us_to_normalised(pwm_us))

    def thrust_to_dronecan_raw(self, thrust_N: ArrayLike) -> Any:
        """Thrust (N) → DroneCAN ``esc.RawCommand`` value, int in [-8191, 8191], 0 = stop."""
        return normalised_to_dronecan_raw(self.thrust_to_normalised(thrust_N))

    def dronecan_raw_to_thrust(self, raw: ArrayLike) -> Any:
        """DroneCAN raw value (clamped to [-8191, 8191]) → thrust, N."""
        return self.normalised_to_thrust(dronecan_raw_to_normalised(raw))


def _elementwise(convert: Callable[[float], float], values: ArrayLike) -> Any:
    """``convert`` applied to each element of ``values`` (a float for a scalar, else an array of its shape)."""
    if type(values) is float:  # the common scalar, without numpy
        return convert(values)
    value = np.asarray(values, dtype=float)
    if value.ndim == 0:
        return convert(float(value))
    return np.array([convert(v) for v in value.ravel().tolist()], dtype=float).reshape(value.shape)


class LinearCurve(ThrustCurve):
    """Normalised command proportional to thrust, with asymmetric limits.

    The conversions run on Python floats, element by element: the loop and the plant
    convert a handful of thrusters every period, where numpy's per-call overhead costs
    several times the arithmetic.

    Parameters
    ----------
    max_forward_N, max_reverse_N : float
        Thrust at u = +1 and magnitude of thrust at u = -1, N (> 0).
    """

    def __init__(self, max_forward_N: float, max_reverse_N: float) -> None:
        _check_limits("linear", max_forward_N, max_reverse_N)
        self.name = "linear"
        self.max_forward_N = float(max_forward_N)
        self.max_reverse_N = float(max_reverse_N)

    def _normalised_of(self, thrust_N: float) -> float:
        """One thrust (N): non-finite → 0, clamped to the limits, divided by the limit on its side."""
        fwd, rev = self.max_forward_N, self.max_reverse_N
        c = thrust_N if math.isfinite(thrust_N) else 0.0
        c = -rev if c < -rev else (fwd if c > fwd else c)
        return c / fwd if c >= 0.0 else c / rev

    def _thrust_of(self, u: float) -> float:
        """One normalised command: non-finite → 0, clamped to [-1, 1], times the limit on its side (N)."""
        c = u if math.isfinite(u) else 0.0
        c = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)
        return c * self.max_forward_N if c >= 0.0 else c * self.max_reverse_N

    def thrust_to_normalised(self, thrust_N: ArrayLike) -> Any:
        return _elementwise(self._normalised_of, thrust_N)

    def normalised_to_thrust(self, u: ArrayLike) -> Any:
        return _elementwise(self._thrust_of, u)


class TableCurve(ThrustCurve):
    """Measured thrust-vs-PWM curve with a monotone fit and an explicit dead band.

    Parameters
    ----------
    name : str
        Registry name.
    pwm_us : array_like, shape (m,)
        Strictly increasing PWM values of the table, µs; must contain 1500.
    thrust_N : array_like, shape (m,)
        Measured thrust at each PWM, N: 0 in the dead band around 1500 µs,
        positive above it, negative below it.
    max_forward_N, max_reverse_N : float, optional
        Thrust range to command, N; default (and upper bound, within
        :data:`LIMIT_SLACK_N`) the table's extremes.

    Attributes
    ----------
    measured_pwm_us, measured_thrust_N : numpy.ndarray, shape (m,)
        The table as given (read-only).
    fit_pwm_us, fit_thrust_N : numpy.ndarray, shape (m,)
        The monotone fit at the table's PWM values (read-only), see the module docstring.
    deadband_us : tuple of float
        ``(low, high)`` edges of the dead band, µs.
    capability_forward_N, capability_reverse_N : float
        Thrust of the fit at the table's ends (magnitudes), N.
    """

    def __init__(self, name: str, pwm_us: ArrayLike, thrust_N: ArrayLike, *,
                 max_forward_N: float | None = None, max_reverse_N: float | None = None) -> None:
        pwm = np.array(pwm_us, dtype=float)
        thrust = np.array(thrust_N, dtype=float)
        fit_pwm, fit_thrust, lo, hi = _monotone_fit(name, pwm, thrust)
        self.name = name
        self.capability_forward_N = float(fit_thrust[-1])
        self.capability_reverse_N = float(-fit_thrust[0])
        self.max_forward_N = _limit(name, "max_forward_N", max_forward_N, self.capability_forward_N)
        self.max_reverse_N = _limit(name, "max_reverse_N", max_reverse_N, self.capability_reverse_N)
        self.deadband_us = (float(fit_pwm[lo]), float(fit_pwm[hi]))
        for array in (pwm, thrust, fit_pwm, fit_thrust):
            array.flags.writeable = False
        self.measured_pwm_us, self.measured_thrust_N = pwm, thrust
        self.fit_pwm_us, self.fit_thrust_N = fit_pwm, fit_thrust
        # Branches of the inverse: both strictly increasing in thrust.
        self._fwd_thrust, self._fwd_pwm = fit_thrust[hi:], fit_pwm[hi:]
        self._rev_thrust, self._rev_pwm = fit_thrust[: lo + 1], fit_pwm[: lo + 1]

    def thrust_to_pwm_us(self, thrust_N: ArrayLike) -> Any:
        thrust, scalar = self._clamp_thrust(thrust_N)
        forward = np.interp(thrust, self._fwd_thrust, self._fwd_pwm)
        reverse = np.interp(thrust, self._rev_thrust, self._rev_pwm)
        pwm = np.where(thrust > 0.0, forward, np.where(thrust < 0.0, reverse, PWM_NEUTRAL_US))
        return _shape_like(pwm, scalar)

    def pwm_us_to_thrust(self, pwm_us: ArrayLike) -> Any:
        value = np.asarray(pwm_us, dtype=float)
        pwm = _finite_or(value, PWM_NEUTRAL_US)
        # np.interp clamps to the end values outside the table's range.
        return _shape_like(np.interp(pwm, self.fit_pwm_us, self.fit_thrust_N), value.ndim == 0)

    def thrust_to_normalised(self, thrust_N: ArrayLike) -> Any:
        u = np.asarray(pwm_us_to_normalised(self.thrust_to_pwm_us(thrust_N)), dtype=float)
        return _shape_like(np.clip(u, -1.0, 1.0), u.ndim == 0)

    def normalised_to_thrust(self, u: ArrayLike) -> Any:
        clipped = np.clip(_finite_or(np.asarray(u, dtype=float), 0.0), -1.0, 1.0)
        return self.pwm_us_to_thrust(normalised_to_pwm_us(clipped))

    @classmethod
    def from_csv(cls, name: str, path: Path, **limits: float | None) -> TableCurve:
        """Load a table with columns ``pwm_us`` and ``thrust_n`` (see ``mixers/data/README.md``)."""
        pwm, thrust = read_thrust_csv(path)
        return cls(name, pwm, thrust, **limits)

    @classmethod
    def from_points(cls, name: str, points: CurvePoints, **limits: float | None) -> TableCurve:
        """The table of a vehicle file's curve (:class:`CurvePoints`)."""
        return cls(name, points.pwm_us, points.thrust_N, **limits)


def read_thrust_csv(path: Path | str) -> tuple[list[float], list[float]]:
    """The ``pwm_us`` and ``thrust_n`` columns of a thrust table (other columns ignored), in file order.

    Raises
    ------
    CurveError
        The file cannot be read, a column is missing or a value is not a number (naming the file and the row).
    """
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
    except OSError as exc:
        raise CurveError(f"{path}: cannot read the thrust table: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise CurveError(f"{path}: not a CSV text file ({exc})") from None
    pwm: list[float] = []
    thrust: list[float] = []
    for line, row in enumerate(rows, start=2):  # line 1 is the header
        try:
            pwm.append(float(row["pwm_us"]))
            thrust.append(float(row["thrust_n"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise CurveError(f"{path}: line {line}: expected numeric columns pwm_us and thrust_n ({exc!r}); "
                             "the header must name them, e.g. pwm_us,thrust_n") from None
    return pwm, thrust


def check_table_points(pwm_us: ArrayLike, thrust_N: ArrayLike, where: str) -> None:
    """Refuse a vehicle file's table that the monotone fit would silently change the meaning of.

    ``where`` names the table in messages. A table must have at least :data:`MIN_TABLE_ROWS` rows, PWM within
    1100–1900 µs, strictly increasing, a row at 1500 µs with zero thrust, negative thrust below the dead band
    and positive above it (:class:`TableCurve`'s own checks), and be monotone but for dips the fit moves no
    point of by more than :data:`MONOTONE_TOLERANCE` of its largest |thrust|.

    Raises
    ------
    CurveError
        Naming ``where``, the offending row's PWM and what to change.
    """
    pwm = np.asarray(pwm_us, dtype=float)
    thrust = np.asarray(thrust_N, dtype=float)
    if pwm.size < MIN_TABLE_ROWS:
        raise CurveError(f"{where}: {pwm.size} rows, too short: a table needs at least {MIN_TABLE_ROWS} "
                         "(a row at 1500 µs with 0 N and two on each side of it)")
    if not (np.all(np.isfinite(pwm)) and np.all(np.isfinite(thrust))):
        raise CurveError(f"{where}: every value must be a finite number")
    outside = pwm[(pwm < PWM_MIN_US) | (pwm > PWM_MAX_US)]
    if outside.size:
        raise CurveError(f"{where}: PWM {outside[0]:g} µs is outside {PWM_MIN_US:g}–{PWM_MAX_US:g} µs, which is "
                         "all a PWM output carries: drop the rows outside it")
    order = np.flatnonzero(np.diff(pwm) <= 0)
    if order.size:
        i = int(order[0])
        raise CurveError(f"{where}: PWM must increase from row to row ({pwm[i]:g} µs is followed by "
                         f"{pwm[i + 1]:g} µs): sort the table by pwm_us and merge repeated rows")
    try:
        curve = TableCurve(where, pwm, thrust)
    except CurveError as exc:
        raise CurveError(f"{exc}: the table must read 0 N at 1500 µs (the dead band), thrust < 0 below it and "
                         "> 0 above it, forward thrust for PWM above 1500 µs") from None
    moved = np.abs(curve.fit_thrust_N - thrust)
    allowed = MONOTONE_TOLERANCE * float(np.max(np.abs(thrust)))
    bad = moved > allowed
    if bad.any():
        falls = np.flatnonzero((np.diff(thrust) < 0) & (bad[:-1] | bad[1:]))
        j = int(falls[0]) if falls.size else int(np.argmax(moved))
        k = min(j + 1, pwm.size - 1)
        raise CurveError(f"{where}: not monotone: thrust falls from {thrust[j]:g} N at {pwm[j]:g} µs to "
                         f"{thrust[k]:g} N at {pwm[k]:g} µs (the monotone fit would move a point by "
                         f"{float(moved.max()):.3g} N, more than the {allowed:.3g} N allowed, {MONOTONE_TOLERANCE:.0%} "
                         "of the largest thrust): check the sign and the order of the rows")


def csv_points(path: Path | str, source: str = "") -> CurvePoints:
    """A vehicle file's measured curve: the table at ``path`` (:func:`read_thrust_csv`), checked
    (:func:`check_table_points`). ``source`` names it in messages (default the path)."""
    pwm, thrust = read_thrust_csv(path)
    where = source or str(path)
    check_table_points(pwm, thrust, where)
    return CurvePoints(tuple(pwm), tuple(thrust), where, 0.0)


def quadratic_thrust_N(pwm_us: ArrayLike, k_forward_N: float, k_reverse_N: float, deadband_us: float) -> Any:
    """The parametric curve: ``T = k u |u|`` with ``u = (pwm_us − 1500) / 400`` clamped to [-1, 1],
    ``k = k_forward_N`` for u > 0, ``k_reverse_N`` for u < 0, and 0 N for ``|pwm_us − 1500| <= deadband_us``
    (N; a scalar gives a float)."""
    value = np.asarray(pwm_us, dtype=float)
    u = np.clip((value - PWM_NEUTRAL_US) / PWM_HALF_RANGE_US, -1.0, 1.0)
    k = np.where(u > 0.0, float(k_forward_N), float(k_reverse_N))
    thrust = np.where(np.abs(value - PWM_NEUTRAL_US) <= deadband_us, 0.0, k * u * np.abs(u))
    return _shape_like(thrust, value.ndim == 0)


def quadratic_tabulation_error_N(k_forward_N: float, k_reverse_N: float,
                                 step_us: float = TABULATION_STEP_US) -> float:
    """Bound of ``|table − formula|`` of :func:`quadratic_points` between its points, N: linear interpolation of
    ``k u²`` over ``h`` µs, ``h² T'' / 8`` with ``T'' = 2 k / 400²`` per µs² (not within :data:`EDGE_STEP_US`
    of a dead-band edge, where the formula jumps)."""
    return max(k_forward_N, k_reverse_N) * step_us ** 2 / (4.0 * PWM_HALF_RANGE_US ** 2)


def quadratic_points(k_forward_N: float, k_reverse_N: float, deadband_us: float, source: str = "quadratic",
                     step_us: float = TABULATION_STEP_US) -> CurvePoints:
    """The parametric curve (:func:`quadratic_thrust_N`) tabulated every ``step_us`` from 1100 to 1900 µs and at
    both dead-band edges: at ``1500 ± deadband_us`` (0 N) and :data:`EDGE_STEP_US` beyond (the formula's value
    there), so the table's dead band is the formula's.

    Raises
    ------
    CurveError
        ``k_forward_N`` or ``k_reverse_N`` not a finite number > 0 (the reverse one is a magnitude), or
        ``deadband_us`` outside [0, 200] µs; the message names the parameter and the fix.
    """
    for field, k in (("k_forward_N", k_forward_N), ("k_reverse_N", k_reverse_N)):
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k <= 0:
            hint = " (the thrust at full reverse as a magnitude: drop the minus sign)" if (
                field == "k_reverse_N" and isinstance(k, (int, float)) and k < 0) else ""
            raise CurveError(f"{source}: {field} = {k!r}: must be a finite number > 0, the thrust (N) at "
                             f"{'full forward' if field == 'k_forward_N' else 'full reverse'}{hint}")
    half = PWM_HALF_RANGE_US / 2.0
    if isinstance(deadband_us, bool) or not isinstance(deadband_us, (int, float)) or not (
            math.isfinite(deadband_us) and 0.0 <= deadband_us <= half):
        raise CurveError(f"{source}: deadband_us = {deadband_us!r}: must be within [0, {half:g}] µs, the half-width "
                         "of the band around 1500 µs that gives no thrust (the T200's is 28–36 µs)")
    if not (isinstance(step_us, (int, float)) and 0.0 < step_us <= PWM_HALF_RANGE_US):
        raise CurveError(f"{source}: tabulation step {step_us!r} µs must be in (0, {PWM_HALF_RANGE_US:g}]")
    n = int(round((PWM_MAX_US - PWM_MIN_US) / step_us))
    grid = PWM_MIN_US + step_us * np.arange(n + 1)
    grid[-1] = PWM_MAX_US
    edges = [PWM_NEUTRAL_US - deadband_us, PWM_NEUTRAL_US + deadband_us]
    if deadband_us > 0.0:
        edges += [PWM_NEUTRAL_US - deadband_us - EDGE_STEP_US, PWM_NEUTRAL_US + deadband_us + EDGE_STEP_US]
    pwm = np.unique(np.concatenate([grid, edges, [PWM_NEUTRAL_US]]))
    thrust = np.asarray(quadratic_thrust_N(pwm, k_forward_N, k_reverse_N, deadband_us), dtype=float)
    return CurvePoints(tuple(pwm.tolist()), tuple(thrust.tolist()), source,
                       quadratic_tabulation_error_N(float(k_forward_N), float(k_reverse_N), step_us))


def _check_limits(name: str, max_forward_N: Any, max_reverse_N: Any) -> None:
    for field, value in (("max_forward_N", max_forward_N), ("max_reverse_N", max_reverse_N)):
        if value is None or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise CurveError(f"curve {name!r} needs {field} as a finite number > 0, got {value!r}")


def _limit(name: str, field: str, value: float | None, capability: float) -> float:
    if value is None:
        return capability
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise CurveError(f"curve {name!r}: {field} must be a finite number > 0, got {value!r}")
    if value > capability + LIMIT_SLACK_N:
        raise CurveError(f"curve {name!r} produces at most {capability:.3f} N ({field}); "
                         f"{value!r} N is beyond it: lower the limit or choose another curve")
    return min(float(value), capability)


def _isotonic(values: np.ndarray) -> np.ndarray:
    """Least-squares non-decreasing fit (pool-adjacent-violators), equal weights."""
    blocks: list[list[float]] = []  # [sum, count] of pooled runs
    for value in values:
        blocks.append([float(value), 1.0])
        while len(blocks) > 1 and blocks[-2][0] * blocks[-1][1] > blocks[-1][0] * blocks[-2][1]:
            total, count = blocks.pop()
            blocks[-1][0] += total
            blocks[-1][1] += count
    return np.concatenate([np.full(int(count), total / count) for total, count in blocks])


def _monotone_fit(name: str, pwm: np.ndarray, thrust: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Monotone fit of the table, and the indices of the dead-band edges."""
    if pwm.ndim != 1 or pwm.shape != thrust.shape or pwm.size < 3:
        raise CurveError(f"table {name!r}: pwm and thrust must be 1-D of equal length >= 3")
    if not (np.all(np.isfinite(pwm)) and np.all(np.isfinite(thrust)) and np.all(np.diff(pwm) > 0)):
        raise CurveError(f"table {name!r}: values must be finite and PWM strictly increasing")
    centre = np.flatnonzero(pwm == PWM_NEUTRAL_US)
    if centre.size != 1 or thrust[centre[0]] != 0.0:
        raise CurveError(f"table {name!r}: needs a row at {PWM_NEUTRAL_US:g} µs with zero thrust")
    lo = hi = int(centre[0])
    while lo > 0 and thrust[lo - 1] == 0.0:
        lo -= 1
    while hi < pwm.size - 1 and thrust[hi + 1] == 0.0:
        hi += 1
    if lo == 0 or hi == pwm.size - 1 or np.any(thrust[:lo] >= 0) or np.any(thrust[hi + 1:] <= 0):
        raise CurveError(f"table {name!r}: expected negative thrust below the dead band "
                         "and positive thrust above it")
    # The signs checked above keep every pooled run on one side of the dead band,
    # so the fit is exactly 0 on [lo, hi].
    fit = _isotonic(thrust)
    for i in range(hi + 1, fit.size):  # forward: strictly increasing away from the edge
        fit[i] = max(fit[i], fit[i - 1] + POOLED_SLOPE_N)
    for i in range(lo - 1, -1, -1):  # reverse: strictly decreasing away from the edge
        fit[i] = min(fit[i], fit[i + 1] - POOLED_SLOPE_N)
    return pwm.copy(), fit, lo, hi


def table_path(name: str) -> Path:
    """The shipped table of measured curve ``name`` (one of :data:`TABLE_CURVE_NAMES`):
    a CSV in ``mixers/data/``, columns described in its README."""
    if name not in _TABLE_FILES:
        raise CurveError(f"{name!r} is not a measured curve; measured curves: {', '.join(TABLE_CURVE_NAMES)}")
    return _DATA_DIR / _TABLE_FILES[name]


def get_curve(name: str, *, max_forward_N: float | None = None,
              max_reverse_N: float | None = None) -> ThrustCurve:
    """Build the thrust curve called ``name``.

    Parameters
    ----------
    name : str
        One of :data:`CURVE_NAMES`.
    max_forward_N, max_reverse_N : float, optional
        Thruster limits, N (magnitudes, > 0). Required for ``"linear"`` (they define
        u = ±1). For a measured curve they default to the table's extremes and may
        not exceed them by more than :data:`LIMIT_SLACK_N`.

    Raises
    ------
    CurveError
        Unknown name (the message lists the known ones) or invalid limits.
    """
    if name == "linear":
        return LinearCurve(max_forward_N, max_reverse_N)  # type: ignore[arg-type]
    if name in _TABLE_FILES:
        return TableCurve.from_csv(name, table_path(name), max_forward_N=max_forward_N, max_reverse_N=max_reverse_N)
    raise CurveError(f"unknown thrust curve {name!r}; known curves: {', '.join(CURVE_NAMES)}")


def curve_of(thruster: Any) -> ThrustCurve:
    """The curve of one thruster record (:class:`mixers.geometry.Thruster`: its ``curve`` name and limits, and
    the points of a vehicle file's curve, ``curve_points``, when it names one)."""
    points = getattr(thruster, "curve_points", None)
    if points is not None:
        return TableCurve.from_points(thruster.curve, points, max_forward_N=thruster.max_forward_N,
                                      max_reverse_N=thruster.max_reverse_N)
    return get_curve(thruster.curve, max_forward_N=thruster.max_forward_N, max_reverse_N=thruster.max_reverse_N)


class CurveGroup(NamedTuple):
    """Thrusters that share a curve and limits.

    Attributes
    ----------
    curve : ThrustCurve
    index : numpy.ndarray of int, shape (k,)
        Their positions in the vehicle's thruster order.
    """

    curve: ThrustCurve
    index: np.ndarray


def curve_groups(thrusters: Iterable[Any]) -> list[CurveGroup]:
    """The thrusters (:class:`mixers.geometry.Thruster` records) grouped by curve and limits, in
    order of first appearance: a vehicle's command is converted with one call per group
    (``u[g.index] = g.curve.thrust_to_normalised(thrust_N[g.index])``; the conversions are
    element-wise, so the numbers are those of one call per thruster)."""
    groups: dict[tuple, list[int]] = {}
    first: dict[tuple, Any] = {}
    for i, t in enumerate(thrusters):
        key = (t.curve, getattr(t, "curve_points", None), t.max_forward_N, t.max_reverse_N)
        groups.setdefault(key, []).append(i)
        first.setdefault(key, t)
    return [CurveGroup(curve_of(first[key]), np.array(index)) for key, index in groups.items()]
