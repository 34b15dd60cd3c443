"""Parameter values: validation, pending changes, and their application between cycles without a jump.

:class:`ParamStore` holds, per parameter of a :class:`~autopilot.params.table.ParamTable`, the accepted value
(what PARAM_VALUE reports). :meth:`ParamStore.set` validates a request and, if it is accepted, makes it
*pending*; :meth:`ParamStore.apply`, called by the runner between cycles with the loop time, makes the pending
changes take effect in the pipeline's law, the safety monitor, or an external owner, and advances the ramps.

Validation (in this order; the first failure is the reason): the name is known; it may change now
(``readonly`` never, ``idle`` only while the loop is not ACTIVE: ``SetContext.engaged``); the value is a finite
number; a switch is 0 or 1; it is in the range (or the off value); the configuration it makes is valid
(:class:`~autopilot.core.law.LawConfig` / :class:`~autopilot.core.nn.NNConfig` /
:class:`~autopilot.safety.config.SafetyConfig` built with it: e.g. a minimum depth below the maximum); a
projection bound keeps 25 % of room above the weights now (``W_MAX_ROOM``: a bound below them would project
the weights at the next update, a step in the estimate, and the weights may grow between the set and the
apply); a gain of the sampled loops passes :class:`~autopilot.params.gain_check.GainCheck` at the run's loop
delay. A value equal in float32 to the value in use is accepted as no change (a GCS echoes what it read,
rounded to float32: it must not start a ramp).

No jump (``RAMP_S``): a gain that multiplies an error (λ1, λ2, λ3, ρ1, ν_k, the attitude gains, the command
filter's limits, the PID's gains) moves from the value flown to the new one along a smoothstep
``v0 + (v1 − v0)·(3τ² − 2τ³)``, ``τ = (t − t0)/RAMP_S``: the command follows the gain continuously with no
step, and its change per period is at most 1.5·Δ/RAMP_S·dt times the error the gain multiplies. Measured on
paper-helix with thrusters at 100 Hz, a change at t = 10 s, the largest period-to-period change of the wrench
over [9.95, 13) s against the same window of the run without the change (T_x 0.176 N, τ_z 2.33 N·m; the helix
turns there); tests/test_params_ramp.py:

==========================  =====================  =====================  =====================
change                      in one step            ramped over 1 s        ramped over 2 s
==========================  =====================  =====================  =====================
λ1 32 → 64                  24.3 N, 565 N·m        0.178 N, 2.62 N·m      0.183 N, 2.46 N·m
ρ1 0.048 → 0.1              28.6 N, 114 N·m        0.159 N, 0.24 N·m      0.040 N, 0.05 N·m
λ2 3e4 → 1.5e4              0.163 N, 5.99 N·m      0.163 N, 2.34 N·m      0.163 N, 2.34 N·m
λ3 2000 → 1000 (τ_x)        2.71 N·m               0.003 N·m              0.015 N·m
==========================  =====================  =====================  =====================

2 s keeps every change within 6 % of the run's own largest change per period (1 s: 12 %). Adaptation gains, leakage and projection bounds act on the weights' rates,
not on the command, and apply at once; so do the failsafes' settings and the external owners' values (the
guidance re-plans from its reference state itself). A new request for a parameter being ramped starts a new
ramp from the value flown. Before the loop first engages (``apply(..., ramp=False)``: a ``--params`` file
loaded before the run) every change applies at once.

Records: every change that takes effect returns a :class:`ParamRecord` (``apply``: it starts, with its ramp
time; ``done``: its ramp ended; ``refused``: it could not be applied after all, and the value was put back), for
the cycle log and the event log. Deterministic: apply reads only its arguments (no clock), so a replay that
feeds the same PARAM_SET messages at the same cycles flies the same gains, bit for bit.

Pure: no clock, no I/O.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from autopilot.core.law import LawConfig
from autopilot.core.pid import PIDConfig
from autopilot.params.gain_check import GainCheck
from autopilot.params.table import ParamDef, ParamTable, table_for
from autopilot.safety.config import SafetyConfig

__all__ = ["ParamStore", "SetResult", "SetContext", "ParamRecord", "context_of", "store_for", "RAMP_S",
           "W_MAX_ROOM"]

RAMP_S = 2.0
"""Ramp time (s) of a gain change (module docstring: measured)."""
W_MAX_ROOM = 1.25
"""A projection bound must be at least this times the weights' tr(ŴᵀŴ) (or tr(V̂ᵀV̂)) now."""


class SetResult(NamedTuple):
    """``(accepted, value, reason)``: the value is the new one, or the unchanged one when refused."""

    accepted: bool
    value: float
    reason: str


@dataclass(frozen=True)
class SetContext:
    """What validation needs of the run now (:func:`context_of` builds it from the pipeline).

    Attributes
    ----------
    engaged : the loop is ACTIVE (``idle`` parameters are refused).
    gain_check : the stability check at the run's loop delay (None: none, e.g. the PID).
    weights_sq : ``{"nn1": (tr ŴᵀŴ, tr V̂ᵀV̂), "nn2": …}`` now (None: not checked).
    """

    engaged: bool = False
    gain_check: GainCheck | None = None
    weights_sq: dict[str, tuple[float, float]] | None = None


@dataclass
class ParamRecord:
    """A change taking effect (module docstring, "Records")."""

    t: float
    name: str
    old: float
    new: float
    event: str  # "apply" | "done" | "refused"
    ramp_s: float = 0.0
    reason: str = ""

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class _Ramp:
    v0: float
    v1: float
    t0: float


def _f32_equal(a: float, b: float) -> bool:
    return bool(np.float32(a) == np.float32(b))


def context_of(pipeline, engaged: bool, delay_s: float | None = None, spread_s: float | None = None,
               min_gain_margin: float | None = None) -> SetContext:
    """The :class:`SetContext` of a :class:`~autopilot.pipeline.ControlPipeline` now: the stability check at the
    loop delay ``delay_s`` ± ``spread_s`` (default: what its gains were set for, ``pipeline.assumed_delay``, or
    the timing tracker's newest ``applied``), the weights' norms."""
    law = pipeline.law
    if not isinstance(getattr(law, "cfg", None), LawConfig):
        return SetContext(engaged)
    d0, s0 = getattr(pipeline, "assumed_delay", (0.0, 0.0))
    d = d0 if delay_s is None else float(delay_s)
    s = s0 if spread_s is None else float(spread_s)
    kw = {} if min_gain_margin is None else {"min_gain_margin": float(min_gain_margin)}
    check = GainCheck(pipeline.schedule_request(d, s), tuple(pipeline.gain_target), law.cfg.attitude_gain, **kw)
    w = {k: (float(np.vdot(nn.W, nn.W)), float(np.vdot(nn.V, nn.V))) for k, nn in (("nn1", law.nn1), ("nn2", law.nn2))}
    return SetContext(engaged, check, w)


class ParamStore:
    """See the module docstring.

    Parameters
    ----------
    table : the parameters.
    configs : the loaded configuration each ``path`` head refers to: ``{"law": LawConfig, "pid": PIDConfig,
        "safety": SafetyConfig}`` (those the table uses); the base that candidate values are validated on.
    ramp_s : ramp time of the gains that step the command.
    """

    def __init__(self, table: ParamTable, configs: dict[str, Any], ramp_s: float = RAMP_S):
        if not ramp_s > 0.0:
            raise ValueError(f"ramp_s must be > 0 (got {ramp_s!r})")
        self.table = table
        self.configs = dict(configs)
        self.ramp_s = float(ramp_s)
        self.values: dict[str, float] = {d.name: d.default for d in table}
        self._pending: dict[str, float] = {}  # name → value, in the order accepted
        self._ramps: dict[str, _Ramp] = {}

    # ------------------------------------------------------------------ reading

    def get(self, name: str) -> float:
        """The accepted value (what PARAM_VALUE reports; a ramp may still be on its way to it)."""
        return self.values[name]

    def __len__(self) -> int:
        return len(self.table)

    @property
    def pending(self) -> list[tuple[str, float]]:
        return list(self._pending.items())

    @property
    def ramping(self) -> list[str]:
        return list(self._ramps)

    # ------------------------------------------------------------------ candidates

    def _configs_with(self, values: dict[str, float]) -> dict[str, Any]:
        """The configurations with the given parameter values (raises ValueError as they validate)."""
        law, pid, safety = self.configs.get("law"), self.configs.get("pid"), self.configs.get("safety")
        law_c: dict[str, Any] = {}
        nn_c: dict[str, dict[str, Any]] = {"nn1": {}, "nn2": {}}
        pid_c: dict[str, Any] = {}
        fs_c: dict[str, Any] = {}
        for name, v in values.items():
            d = self.table[name]
            head = d.path[0]
            if head == "law":
                fld = d.path[1]
                if len(d.path) > 2:
                    cur = list(law_c.get(fld, getattr(law, fld)))
                    cur[d.path[2]] = v
                    law_c[fld] = tuple(cur)
                else:
                    law_c[fld] = v
            elif head in ("nn1", "nn2"):
                nn_c[head][d.path[1]] = v
            elif head == "pid":
                pid_c[d.path[1]] = v
            elif head == "safety":
                fld = d.path[1]
                val = None if (d.off is not None and v == d.off) else (bool(v) if d.kind == "bool" else v)
                if len(d.path) > 2:
                    base = fs_c.get(fld, getattr(safety, fld)) or (None, None, None)
                    cur = list(base)
                    cur[d.path[2]] = val
                    fs_c[fld] = None if all(x is None for x in cur) else tuple(cur)
                else:
                    fs_c[fld] = val
        out = dict(self.configs)
        if law is not None and (law_c or nn_c["nn1"] or nn_c["nn2"]):
            for k in ("nn1", "nn2"):
                if nn_c[k]:
                    law_c[k] = dataclasses.replace(getattr(law, k), **nn_c[k])
            out["law"] = dataclasses.replace(law, **law_c)
        if pid is not None and pid_c:
            out["pid"] = dataclasses.replace(pid, **pid_c)
        if safety is not None and fs_c:
            out["safety"] = dataclasses.replace(safety, **fs_c)
        return out

    def _targets(self) -> dict[str, float]:
        """Every parameter's accepted value that is not the loaded configuration's (what the configs lack)."""
        return {n: v for n, v in self.values.items() if v != self.table[n].default}

    # ------------------------------------------------------------------ validation

    def validate(self, name: str, value, context: SetContext) -> str:
        """Why ``value`` cannot be set now ('' when it can); see the module docstring."""
        d = self.table.by_name.get(name)
        if d is None:
            return f"{name}: unknown parameter"
        if d.change == "readonly":
            return f"{name} is read-only: {d.reason}"
        if d.change == "idle" and context.engaged:
            return f"{name} changes only while the loop is not active: {d.reason}"
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            return f"{name}: {value!r} is not a number"
        v = float(value)
        if not math.isfinite(v):
            return f"{name}: {v} is not finite"
        if d.kind == "bool" and v not in (0.0, 1.0):
            return f"{name}: {v:g} is not 0 or 1"
        if not (d.min <= v <= d.max or (d.off is not None and v == d.off)):
            return f"{name}: {v:g} outside {d.range_text()}"
        values = self._targets()
        values[name] = v
        try:
            cand = self._configs_with(values)
        except (ValueError, TypeError) as exc:
            return f"{name}: {v:g} refused: {exc}"
        head = d.path[0]
        if head in ("nn1", "nn2") and d.path[1] in ("w_max", "v_max") and context.weights_sq is not None:
            now = context.weights_sq[head][0 if d.path[1] == "w_max" else 1]
            if v < W_MAX_ROOM * now:
                return (f"{name}: {v:g} below {W_MAX_ROOM:g} x the weights now ({now:.4g}): it would project them "
                        f"(a step); set at least {W_MAX_ROOM * now:.4g}")
        if d.stability and context.gain_check is not None:
            law = cand["law"]
            change = {"lambda1": law.lambda1, "lambda2": law.lambda2, "lambda3": law.lambda3, "rho1": law.rho[0],
                      "nu_k": law.nu_k, "attitude_gain": tuple(law.attitude_gain)}
            key = {"lambda1": "lambda1", "lambda2": "lambda2", "lambda3": "lambda3", "rho": "rho1", "nu_k": "nu_k",
                   "attitude_gain": "attitude_gain"}[d.path[1]]
            g = context.gain_check
            now = {"lambda1": g.nominal.lambda1, "lambda2": g.nominal.lambda2, "lambda3": g.nominal.lambda3,
                   "rho1": g.nominal.rho1, "nu_k": g.nominal.nu_k, "attitude_gain": tuple(g.nominal.attitude_gain)}
            changed = {k: val for k, val in change.items() if val != now[k]}
            if key not in changed:
                changed[key] = change[key]
            res = g.check(changed)
            if not res.ok:
                hint = ""
                if res.in_use_fails:
                    hint = " (the gains in use fail there too: lower the gains in use first)"
                elif res.suggestion is not None:
                    s = res.suggestion if not isinstance(res.suggestion, tuple) else res.suggestion[d.path[2]]
                    cur = self._flown_nominal(d, g)
                    if _f32_equal(s, cur) or abs(s - cur) <= 1e-3 * abs(v - cur):
                        hint = f": {name} cannot move that way from {cur:g} at this loop delay"
                    else:
                        word = "lower" if s < v else "raise"
                        hint = f": {word} {name} to {'<=' if s < v else '>='} {_round_towards(s, v)}"
                return f"{name}: {v:g} refused, {res.reason}{hint}"
        return ""

    @staticmethod
    def _flown_nominal(d: ParamDef, g: GainCheck) -> float:
        fld = {"rho": "rho1"}.get(d.path[1], d.path[1])
        v = getattr(g.nominal, fld)
        return float(v[d.path[2]] if isinstance(v, tuple) else v)

    # ------------------------------------------------------------------ setting

    def set(self, name: str, value, context: SetContext) -> SetResult:
        """Validate and, if accepted, make pending (:meth:`apply` makes it take effect)."""
        why = self.validate(name, value, context)
        if why:
            return SetResult(False, self.values.get(name, math.nan), why)
        v = float(value)
        if _f32_equal(v, self.values[name]):  # an echo of the value in use: no change
            return SetResult(True, self.values[name], "")
        self.values[name] = v
        self._pending[name] = v
        return SetResult(True, v, "")

    def snapshot(self) -> tuple:
        """The accepted values and the pending changes (not the ramps), for :meth:`restore`."""
        return dict(self.values), dict(self._pending)

    def restore(self, snap: tuple) -> None:
        """Back to a :meth:`snapshot` (sets accepted since, not yet applied, are dropped)."""
        self.values, self._pending = dict(snap[0]), dict(snap[1])

    def set_many(self, values: dict[str, float], context: SetContext) -> list[str]:
        """All or nothing: the errors, one per bad entry; none kept when any."""
        errors = []
        snap = self.snapshot()
        for name, v in values.items():
            r = self.set(name, v, context)
            if not r.accepted:
                errors.append(r.reason)
        if errors:
            self.restore(snap)
        return errors

    # ------------------------------------------------------------------ applying

    def apply(self, pipeline, safety, t: float, ramp: bool = True) -> list[ParamRecord]:
        """Between cycles, at loop time ``t`` (s): the pending changes start, the ramps advance. ``pipeline``:
        the :class:`~autopilot.pipeline.ControlPipeline` (None: no controller parameters); ``safety``: the
        :class:`~autopilot.safety.monitor.SafetyMonitor` (None: none). ``ramp`` False: everything at once (before
        the loop first engages)."""
        if not self._pending and not self._ramps:
            return []
        records: list[ParamRecord] = []
        now: dict[str, float] = {}  # name → value to fly from this cycle on
        for name, v in self._pending.items():
            d = self.table[name]
            old = self._flown(d, pipeline, safety)
            if d.ramp and ramp and pipeline is not None and not _f32_equal(old, v):
                self._ramps[name] = _Ramp(old, v, t)
                records.append(ParamRecord(t, name, old, v, "apply", self.ramp_s))
            else:
                self._ramps.pop(name, None)
                now[name] = v
                records.append(ParamRecord(t, name, old, v, "apply"))
        self._pending.clear()
        for name, r in list(self._ramps.items()):
            tau = (t - r.t0) / self.ramp_s
            if tau >= 1.0:
                now[name] = r.v1
                del self._ramps[name]
                records.append(ParamRecord(t, name, r.v0, r.v1, "done", self.ramp_s))
            elif tau > 0.0:
                now[name] = r.v0 + (r.v1 - r.v0) * (tau * tau * (3.0 - 2.0 * tau))
        if now:
            records += self._write(now, pipeline, safety, t)
        return records

    def _flown(self, d: ParamDef, pipeline, safety) -> float:
        """The value in effect now (a ramp's current value; the configuration's)."""
        head = d.path[0]
        if head == "ext":
            return float(self.table.external[d.name].get())
        if head == "safety":
            obj = safety.cfg if safety is not None else self.configs.get("safety")
        elif head in ("law", "pid"):
            obj = pipeline.law.cfg if pipeline is not None else self.configs.get(head)
        elif head in ("nn1", "nn2"):
            obj = getattr(pipeline.law.cfg if pipeline is not None else self.configs["law"], head)
        else:
            return d.default
        v = getattr(obj, d.path[1])
        if len(d.path) > 2:
            v = None if v is None else v[d.path[2]]
        if v is None:
            return d.off
        return float(v)

    def _write(self, now: dict[str, float], pipeline, safety, t: float) -> list[ParamRecord]:
        """Fly the values ``now`` (the configuration's the store keeps follows)."""
        records: list[ParamRecord] = []
        ext = {n: v for n, v in now.items() if self.table[n].path[0] == "ext"}
        for n, v in ext.items():
            try:
                self.table.external[n].set(v)
            except ValueError as exc:
                old = float(self.table.external[n].get())
                self.values[n] = old
                records.append(ParamRecord(t, n, old, v, "refused", reason=str(exc)))
        rest = {n: v for n, v in now.items() if n not in ext}
        if not rest:
            return records
        # the configurations flown: the ramps' current values on the configurations in use
        base = dict(self.configs)
        if pipeline is not None:
            cfg = pipeline.law.cfg
            base["law" if isinstance(cfg, LawConfig) else "pid"] = cfg
        if safety is not None:
            base["safety"] = safety.cfg
        saved, self.configs = self.configs, base
        try:
            new = self._configs_with(rest)
        finally:
            self.configs = saved
        heads = {self.table[n].path[0] for n in rest}
        if pipeline is not None and heads & {"law", "nn1", "nn2"}:
            law = pipeline.law
            for k in ("nn1", "nn2"):  # the bound may have come below the weights since the set: refuse it
                nn, c = getattr(law, k), new["law"]
                b = getattr(c, k)
                if float(np.vdot(nn.W, nn.W)) > b.w_max or float(np.vdot(nn.V, nn.V)) > b.v_max:
                    for n in [n for n in rest if self.table[n].path[0] == k]:
                        old = self._flown(self.table[n], pipeline, safety)
                        self.values[n] = old
                        records.append(ParamRecord(t, n, old, rest[n], "refused",
                                                   reason="the weights grew above the bound before it applied"))
                    new["law"] = dataclasses.replace(c, **{k: getattr(law.cfg, k)})
            law.set_gains(new["law"])
        if pipeline is not None and "pid" in heads:
            pipeline.law.cfg = new["pid"]
        if "safety" in heads:
            if safety is not None:
                safety.reconfigure(new["safety"])
            else:
                self.configs["safety"] = new["safety"]
        if pipeline is None and heads & {"law", "nn1", "nn2", "pid"}:
            for k in ("law", "pid"):
                if k in new:
                    self.configs[k] = new[k]
        return records


def _round_towards(s: float, v: float) -> str:
    """``s`` to 4 significant digits, rounded away from ``v`` (a suggestion that still passes)."""
    if s == 0.0 or not math.isfinite(s):
        return f"{s:g}"
    e = math.floor(math.log10(abs(s))) - 3
    q = 10.0 ** e
    r = math.floor(s / q) * q if s < v else math.ceil(s / q) * q
    return f"{r:.4g}"


def store_for(pipeline, safety_cfg: SafetyConfig, external=(), ramp_s: float = RAMP_S) -> ParamStore:
    """The table and the store of a run: the pipeline's controller as loaded, ``safety_cfg``, ``external``
    (:class:`~autopilot.params.table.ExternalParam`, e.g. the guidance's limits)."""
    scale = float(getattr(pipeline.allocator, "limit_scale", 1.0)) if pipeline.allocator is not None else 1.0
    table = table_for(pipeline, safety_cfg, external, thrust_scale=scale)
    cfg = pipeline.law.cfg
    configs: dict[str, Any] = {"safety": safety_cfg}
    configs["law" if isinstance(cfg, LawConfig) else "pid"] = cfg
    if not isinstance(cfg, (LawConfig, PIDConfig)):
        raise TypeError(f"no parameters for a controller configured by {type(cfg).__name__}")
    return ParamStore(table, configs, ramp_s)
