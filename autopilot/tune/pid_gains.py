"""The PID baseline's gains a tune searches over: the cascade's four loop gains, the rest by its own rule.

The cascade (:mod:`autopilot.core.pid`) has nine gains, but its rule ties them to four bandwidths: the integrators
put their zero a factor 4 below their loop (``ki = k² / 4``) and the vertical loops, actuated directly, run at
twice the horizontal ones (``kp_depth = 2 kp_pos``, ``kv_depth = 2 kd_pos``). :class:`PidGains` keeps that rule
and searches the four: the horizontal position P ``kp_pos``, the horizontal velocity P ``kd_pos``, the attitude P
``kp_att`` and the rate P ``kp_rate``: as many as the NN laws' λ1, λ2, λ3 and ρ1, so each family gets the same
search with the same budget (issue 15's honest baselines).

The gate (:func:`pid_gate`): the rate loop ``I ω̇ = I kp_rate Δω`` sampled at ``dt`` is the NN law's rate loop
with ``λ3 dt / I`` = ``kp_rate dt`` on every axis, so the same closed form bounds it
(:func:`autopilot.tune.design.critical_gain` at the periods the predictor misses, in the lagged form when the
thrusters have a lag, as the first design reads it): a candidate whose ``kp_rate dt`` times the margin (2) reaches the
critical gain is pruned without a simulation. The outer loops are not analysed (the cascade's separations are
the rule's); a candidate they destabilise diverges in its campaign and is rejected there.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from autopilot.core.pid import PIDConfig
from autopilot.core.schedule import MIN_GAIN_MARGIN
from autopilot.tune.context import LoopContext
from autopilot.tune.design import critical_gain, residual_periods
from autopilot.tune.gains import GainsError, check_positive, round_sig
from autopilot.tune.margins import MarginCheck

__all__ = ["PidGains", "PID_PARAMS", "pid_gate", "pid_search_box", "pid_gains_of_config", "pid_gains_of_overrides",
           "rate_critical_gain"]

PID_PARAMS = ("kp_pos", "kd_pos", "kp_att", "kp_rate")
"""The searched gains, in order (PIDConfig's names and units: 1/s)."""


@dataclass(frozen=True)
class PidGains:
    """The cascade's four loop gains (1/s); :meth:`config_values` derives the other five by the rule."""

    kp_pos: float
    kd_pos: float
    kp_att: float
    kp_rate: float
    PARAMS: ClassVar[tuple[str, ...]] = PID_PARAMS

    def __post_init__(self):
        check_positive(self, PID_PARAMS)

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in PID_PARAMS}

    def config_values(self) -> dict[str, float]:
        """The nine PIDConfig gains: these four and the rule's integrators and vertical loops (module docstring)."""
        kv_depth = 2.0 * self.kd_pos
        derived = {"ki_pos": self.kd_pos ** 2 / 4.0, "kp_depth": 2.0 * self.kp_pos, "kv_depth": kv_depth,
                   "ki_depth": kv_depth ** 2 / 4.0, "ki_rate": self.kp_rate ** 2 / 4.0}
        out = {**self.as_dict(), **{k: round_sig(v, 6) for k, v in derived.items()}}  # flown as written
        return {k: out[k] for k in ("kp_pos", "kd_pos", "ki_pos", "kp_depth", "kv_depth", "ki_depth", "kp_att",
                                    "kp_rate", "ki_rate")}

    def overrides(self) -> dict[str, dict]:
        """The ``[controller.pid]`` table that flies these gains."""
        return {"pid": self.config_values()}

    def from_values(self, values: dict[str, float]) -> "PidGains":
        return PidGains(**{p: float(values[p]) for p in PID_PARAMS})

    def replace(self, **values: float) -> "PidGains":
        return PidGains(**{**self.as_dict(), **values})

    def rounded(self, digits: int = 4) -> "PidGains":
        return PidGains(**{k: round_sig(v, digits) for k, v in self.as_dict().items()})

    def label(self) -> str:
        return " ".join(f"{p} {getattr(self, p):.4g}" for p in PID_PARAMS)


def pid_gains_of_config(cfg: PIDConfig) -> PidGains:
    """The four searched gains of a configuration (its other five are not read: a tune flies the rule's)."""
    return PidGains(**{p: float(getattr(cfg, p)) for p in PID_PARAMS})


def pid_gains_of_overrides(over: dict, where: str) -> PidGains:
    """The gains of a ``[controller.pid]`` table over PIDConfig's defaults (keys it leaves out keep them)."""
    t = over.get("pid", {}) if isinstance(over, dict) else {}
    if not isinstance(t, dict):
        raise GainsError(f"{where}: controller.pid: expected a table of gains")
    known = {f.name for f in dataclasses.fields(PIDConfig)}
    bad = sorted(set(t) - known)
    if bad:
        raise GainsError(f"{where}: controller.pid.{bad[0]}: unknown field (known: {', '.join(sorted(known))})")
    d = pid_gains_of_config(PIDConfig()).as_dict()
    for key in PID_PARAMS:
        if key in t:
            v = t[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise GainsError(f"{where}: controller.pid.{key}: expected a number, got {v!r}")
            d[key] = float(v)
    try:
        return PidGains(**d)
    except GainsError as exc:
        raise GainsError(f"{where}: controller.pid: {exc}") from None


def rate_critical_gain(ctx: LoopContext) -> float:
    """The sampled rate loop's critical ``kp_rate dt`` in the context's timing (module docstring)."""
    return critical_gain(residual_periods(ctx), lagged=ctx.timing.lag_s > 0.0)  # as the first design reads it


def pid_gate(ctx: LoopContext, g: PidGains, margin: float = MIN_GAIN_MARGIN) -> MarginCheck:
    """The rate loop keeps a gain margin of ``margin`` (module docstring)."""
    crit = rate_critical_gain(ctx)
    loop_gain = g.kp_rate * ctx.dt
    if loop_gain * margin >= crit:
        return MarginCheck(False, "rate", ctx.timing.delay_s,
                           f"rate loop: kp_rate dt × {margin:g} = {loop_gain * margin:.3f} ≥ the critical "
                           f"{crit:.3f} (kp_rate below {crit / (margin * ctx.dt):.4g})")
    return MarginCheck(True)


def pid_search_box(ctx: LoopContext, start: PidGains, box: float, margin: float = MIN_GAIN_MARGIN) -> dict:
    """Each gain from ``start / box`` to ``start · box``; ``kp_rate``'s high end at the gate's edge (never below
    the start's own)."""
    if not box > 1.0:
        raise ValueError(f"box must be > 1 (got {box})")
    out = {p: (getattr(start, p) / box, getattr(start, p) * box) for p in PID_PARAMS}
    edge = rate_critical_gain(ctx) / (margin * ctx.dt) * (1.0 - 1e-9)
    lo, hi = out["kp_rate"]
    out["kp_rate"] = (lo, max(start.kp_rate, min(hi, edge)))
    return out
