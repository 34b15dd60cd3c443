"""The robust cost of a candidate: one number from its campaign's rows (docs/tuning.md, "The cost").

``cost = q90(max_pos_err_last_half_m) + w_sat · q90(saturated_fraction) + w_energy · mean(energy_Ns / (T · ΣT_max))``

* the error: the true position error, its maximum over the last half of each case (the campaign's
  ``max_pos_err_last_half_m``), and of those the 90th percentile over the cases (``numpy.percentile``, linear):
  a candidate is judged on its bad cases, not its mean;
* saturation: the fraction of periods a thruster saturated, its 90th percentile over the cases, in metres per
  unit fraction (``w_sat`` = 0.05 m: 10 % of the time saturated costs as much as 5 mm of error);
* energy: ``∫ Σ|T_i| dt`` over the case's duration ``T`` and the thrusters' summed capacity ``Σ T_max`` (the mean
  fraction of the available thrust used; 0 to 1), its mean over the cases (``w_energy`` = 0.01 m per unit: a
  tie-breaker). Left out when the capacity is not known (ideal actuators: ``capacity_N`` None).

**No divergence allowed.** A candidate with any case diverged (the campaign's ``diverged``, which includes an
exception in the run), or a metric missing or not finite, is *rejected*: :attr:`Cost.rejected` says why and its
value is infinite. A rejected candidate can never be the result.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CostWeights", "Cost", "robust_cost", "ERROR", "SATURATION", "ENERGY"]

ERROR = "max_pos_err_last_half_m"
SATURATION = "saturated_fraction"
ENERGY = "energy_Ns"


@dataclass(frozen=True)
class CostWeights:
    """The cost's quantile and weights (module docstring)."""

    quantile: float = 0.9
    saturation_m: float = 0.05
    energy_m: float = 0.01

    def __post_init__(self):
        if not 0.0 <= self.quantile <= 1.0:
            raise ValueError(f"quantile must be in [0, 1] (got {self.quantile})")
        if self.saturation_m < 0.0 or self.energy_m < 0.0:
            raise ValueError("the cost's weights must be >= 0")


@dataclass(frozen=True)
class Cost:
    """A candidate's cost and its terms.

    Attributes
    ----------
    value : the cost (m); ``math.inf`` when rejected.
    rejected : why the candidate is rejected (None: it is not).
    error_q_m : the error's quantile (m); ``saturation_q``: the saturated fraction's; ``energy_use``: the mean
        fraction of the thrust capacity used (None when not known).
    n : cases; ``diverged``: how many diverged.
    """

    value: float
    rejected: str | None
    error_q_m: float | None
    saturation_q: float | None
    energy_use: float | None
    n: int
    diverged: int

    def as_dict(self) -> dict:
        return {"cost_m": None if math.isinf(self.value) else self.value, "rejected": self.rejected,
                "error_q_m": self.error_q_m, "saturation_q": self.saturation_q, "energy_use": self.energy_use,
                "n": self.n, "diverged": self.diverged}


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def robust_cost(rows: list[dict], weights: CostWeights = CostWeights(), capacity_N: float | None = None) -> Cost:
    """The cost of a candidate from its campaign's rows (module docstring).

    Parameters
    ----------
    rows : the campaign's rows (:func:`autopilot.campaign.run.run_campaign`'s ``rows``): each with
        ``diverged``, ``max_pos_err_last_half_m``, ``saturated_fraction`` (None with ideal actuators),
        ``energy_Ns`` and ``duration_s``.
    capacity_N : the thrusters' summed capacity ``Σ max_forward_N`` (N); None leaves the energy out.
    """
    n = len(rows)
    if n == 0:
        return Cost(math.inf, "no cases", None, None, None, 0, 0)
    diverged = sum(1 for r in rows if r.get("diverged"))
    if diverged:
        where = [f"{r.get('key', '?')}" + (f" at {r['diverged_at_s']:.1f} s" if _finite(r.get("diverged_at_s")) else "")
                 for r in rows if r.get("diverged")][:3]
        return Cost(math.inf, f"diverged in {diverged} of {n} cases ({', '.join(where)})", None, None, None, n,
                    diverged)
    err = [r.get(ERROR) for r in rows]
    if not all(_finite(e) for e in err):
        return Cost(math.inf, f"{ERROR} missing or not finite", None, None, None, n, 0)
    q = weights.quantile * 100.0
    e_q = float(np.percentile(np.array(err, float), q))
    sat = [r.get(SATURATION) for r in rows]
    if all(s is None for s in sat):
        s_q = None
    elif all(_finite(s) for s in sat):
        s_q = float(np.percentile(np.array(sat, float), q))
    else:
        return Cost(math.inf, f"{SATURATION} missing in some cases", None, None, None, n, 0)
    use = None
    if capacity_N is not None and capacity_N > 0.0:
        fr = []
        for r in rows:
            en, dur = r.get(ENERGY), r.get("duration_s")
            if not (_finite(en) and _finite(dur) and dur > 0.0):
                return Cost(math.inf, f"{ENERGY} or duration_s missing or not finite", None, None, None, n, 0)
            fr.append(en / (dur * capacity_N))
        use = float(np.mean(fr))
    value = e_q + weights.saturation_m * (s_q or 0.0) + weights.energy_m * (use or 0.0)
    return Cost(value, None, e_q, s_q, use, n, 0)
