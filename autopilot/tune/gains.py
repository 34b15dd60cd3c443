"""The gains a tune searches over: λ1, λ2, λ3 and ρ1 of the backstepping law (docs/design.md §4).

:class:`Gains` is one candidate; :meth:`Gains.overrides` is the ``[controller.all]`` table that flies it (the
shape of a scenario's or a campaign spec's ``[controller.*]`` tables, :func:`autopilot.core.controllers.make_controller`),
:func:`gains_of_overrides` reads one back (a ``--start FILE``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

__all__ = ["Gains", "PARAMS", "gains_of_overrides", "GainsError", "round_sig", "check_positive"]

PARAMS = ("lambda1", "lambda2", "lambda3", "rho1")
"""The searched gains, in order: λ1 (position), λ2 (velocity), λ3 (rate), ρ1 (m/s, the first entry of ρ)."""


def round_sig(x: float, digits: int = 4) -> float:
    """``x`` to ``digits`` significant digits (the precision gains are written and flown with)."""
    return float(f"{float(x):.{digits}g}")


class GainsError(ValueError):
    """A gains table that is not a set of positive, finite λ1, λ2, λ3 and ρ."""


def check_positive(gains, names: tuple[str, ...]) -> None:
    """:class:`GainsError` naming the first of ``names`` that is not a positive finite number on ``gains``."""
    for name in names:
        v = getattr(gains, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
            raise GainsError(f"{name} must be a positive finite number (got {v!r})")


@dataclass(frozen=True)
class Gains:
    """One set of the law's gains (``LawConfig.lambda1``, ``lambda2``, ``lambda3``, ``rho``).

    Attributes
    ----------
    lambda1, lambda2, lambda3 : the law's gains (SI, as ``LawConfig``'s).
    rho1 : ρ1 (m/s); ``rho_rest`` ρ2, ρ3 (kept as the scenario has them, normally 0).
    """

    lambda1: float
    lambda2: float
    lambda3: float
    rho1: float
    rho_rest: tuple[float, float] = (0.0, 0.0)
    PARAMS: ClassVar[tuple[str, ...]] = PARAMS

    def __post_init__(self):
        check_positive(self, PARAMS)

    def as_dict(self) -> dict[str, float]:
        """``{lambda1, lambda2, lambda3, rho1}`` as floats."""
        return {name: float(getattr(self, name)) for name in PARAMS}

    def overrides(self) -> dict[str, dict]:
        """The ``[controller.*]`` tables that fly these gains: ``{"all": {lambda1, lambda2, lambda3, rho}}``."""
        return {"all": {"lambda1": float(self.lambda1), "lambda2": float(self.lambda2),
                        "lambda3": float(self.lambda3),
                        "rho": [float(self.rho1), float(self.rho_rest[0]), float(self.rho_rest[1])]}}

    def floor_m(self, Mx: float) -> float:
        """The law's designed position-error floor ``M_x ρ1/λ1`` (m; docs/design.md §4.8)."""
        return Mx * self.rho1 / self.lambda1

    def from_values(self, values: dict[str, float]) -> "Gains":
        """Gains of the same kind with the searched ``values`` (ρ2, ρ3 kept)."""
        return Gains(rho_rest=self.rho_rest, **{p: float(values[p]) for p in PARAMS})

    def label(self) -> str:
        return f"λ1 {self.lambda1:.4g} λ2 {self.lambda2:.4g} λ3 {self.lambda3:.4g} ρ1 {self.rho1:.3g}"

    def replace(self, **values: float) -> "Gains":
        d = {**self.as_dict(), **values}
        return Gains(rho_rest=self.rho_rest, **d)

    def rounded(self, digits: int = 4) -> "Gains":
        """The same gains to ``digits`` significant digits."""
        return Gains(rho_rest=self.rho_rest, **{k: round_sig(v, digits) for k, v in self.as_dict().items()})


def gains_of_overrides(over: dict, base: "Gains", where: str) -> Gains:
    """The gains of a ``[controller.all]`` table on top of ``base`` (keys it leaves out keep ``base``'s).

    Parameters
    ----------
    over : ``{"all": {...}}`` (a scenario's or a gains file's ``controller`` tables); only ``all`` is read.
    where : what an error names (file and table).
    """
    t = over.get("all", {}) if isinstance(over, dict) else {}
    if not isinstance(t, dict):
        raise GainsError(f"{where}: controller.all: expected a table of gains")
    d = base.as_dict()
    rest = base.rho_rest
    for key in ("lambda1", "lambda2", "lambda3"):
        if key in t:
            v = t[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise GainsError(f"{where}: controller.all.{key}: expected a number, got {v!r}")
            d[key] = float(v)
    if "rho" in t:
        v = t["rho"]
        if (not isinstance(v, (list, tuple)) or len(v) != 3
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
            raise GainsError(f"{where}: controller.all.rho: expected a list of 3 numbers, got {v!r}")
        d["rho1"], rest = float(v[0]), (float(v[1]), float(v[2]))
    try:
        return Gains(rho_rest=rest, **d)
    except GainsError as exc:
        raise GainsError(f"{where}: controller.all: {exc}") from None
