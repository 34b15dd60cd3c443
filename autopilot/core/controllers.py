"""Named controllers built from the default gains, and per-scenario overrides.

``mlnn`` is the paper's multilayer-NN law; ``slnn-s`` / ``slnn-l`` the
single-layer baselines (fixed random V̂, only Ŵ adapted) with smaller / larger
estimation gains; ``pid`` the cascaded PID. All four share λ1, λ2, λ3, ρ, the
right-inverse weights and the ν differentiator, and the three NN laws also the
roll/pitch attitude feedback and the weights' leakage (σ acts on Ŵ alone where V̂ is
fixed), so the comparison isolates the approximators. The default gains are written once, as the defaults of
:class:`autopilot.core.law.LawConfig` (the ``mlnn`` gains) and
:class:`autopilot.core.pid.PIDConfig`; this module only states how the baselines differ.
"""
from __future__ import annotations

import dataclasses
from typing import Any

from autopilot.core.law import LawConfig, NNBacksteppingLaw, VehicleModel
from autopilot.core.nn import NNConfig
from autopilot.core.pid import CascadedPID, PIDConfig

CONTROLLERS = ("mlnn", "slnn-s", "slnn-l", "pid")

_BASE = LawConfig()
"""The shipped MLNN gains (the class defaults); the baselines and the PID's λ1, ρ derive from it."""


def default_law_config(name: str) -> LawConfig:
    """Default :class:`LawConfig` of an NN controller."""
    if name == "mlnn":
        return _BASE
    if name in ("slnn-s", "slnn-l"):
        # SLNN-L: the MLNN's Γ_W with V̂ fixed (isolates the hidden layer's adaptation);
        # SLNN-S: 10x smaller Γ_W.
        div = 10.0 if name == "slnn-s" else 1.0
        return dataclasses.replace(
            _BASE,
            nn1=dataclasses.replace(_BASE.nn1, gamma_w=_BASE.nn1.gamma_w / div, gamma_v=0.0),
            nn2=dataclasses.replace(_BASE.nn2, gamma_w=_BASE.nn2.gamma_w / div, gamma_v=0.0),
        )
    raise ValueError(f"no NN law called {name!r}")


class OverrideError(ValueError):
    """An override names a field the controller does not have, or a bad value."""


def _apply(obj: Any, over: dict[str, Any], where: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(obj)}
    changes: dict[str, Any] = {}
    for key, val in over.items():
        if key not in fields:
            raise OverrideError(f"{where}.{key}: unknown field (known: {', '.join(sorted(fields))})")
        cur = getattr(obj, key)
        if isinstance(cur, NNConfig):
            if not isinstance(val, dict):
                raise OverrideError(f"{where}.{key}: expected a table")
            changes[key] = _apply(cur, val, f"{where}.{key}")
        elif isinstance(cur, tuple):
            if not isinstance(val, (list, tuple)) or len(val) != len(cur):
                raise OverrideError(f"{where}.{key}: expected a list of {len(cur)} numbers, got {val!r}")
            changes[key] = tuple(float(v) for v in val)
        elif isinstance(cur, bool) or isinstance(cur, str):
            if type(val) is not type(cur):
                raise OverrideError(f"{where}.{key}: expected {type(cur).__name__}, got {val!r}")
            changes[key] = val
        elif isinstance(cur, int):
            if isinstance(val, bool) or not isinstance(val, int):
                raise OverrideError(f"{where}.{key}: expected an integer, got {val!r}")
            changes[key] = val
        else:
            if isinstance(val, bool) or not isinstance(val, (int, float)):
                raise OverrideError(f"{where}.{key}: expected a number, got {val!r}")
            changes[key] = float(val)
    try:
        return dataclasses.replace(obj, **changes)
    except ValueError as exc:
        raise OverrideError(f"{where}: {exc}") from None


ENGINES = ("reference", "fast")
"""How an NN law is computed: ``reference`` (:class:`~autopilot.core.law.NNBacksteppingLaw`, the readable
definition) or ``fast`` (:class:`~autopilot.core.fast_law.FastNNLaw`, compiled kernels started from it)."""


def make_controller(name: str, model: VehicleModel, dt: float, overrides: dict[str, dict[str, Any]] | None = None,
                    source: str = "controller", seed: int = 0, engine: str = "reference"):
    """Build a controller by name; ``overrides`` is the scenario's ``[controller.*]`` tables.

    ``overrides["all"]`` applies to every NN law (and λ1, ρ to the PID's error
    definitions), then ``overrides[name]``. ``engine`` (:data:`ENGINES`): ``fast`` gives the NN laws as
    :class:`~autopilot.core.fast_law.FastNNLaw` (the same law and initial weights; numba is imported only then);
    the PID is the same class with either.
    """
    overrides = overrides or {}
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r} (known: {', '.join(ENGINES)})")
    if name == "pid":
        law_cfg = _apply(_BASE, {k: v for k, v in overrides.get("all", {}).items()}, f"{source}: controller.all")
        pid_cfg = _apply(PIDConfig(), overrides.get("pid", {}), f"{source}: controller.pid")
        return CascadedPID(model, pid_cfg, dt, lambda1=law_cfg.lambda1, rho=law_cfg.rho)
    cfg = default_law_config(name)
    cfg = _apply(cfg, overrides.get("all", {}), f"{source}: controller.all")
    cfg = _apply(cfg, overrides.get(name, {}), f"{source}: controller.{name}")
    cfg = dataclasses.replace(cfg, seed=seed)
    law = NNBacksteppingLaw(model, cfg, dt)
    law.name = name
    if engine == "fast":
        from autopilot.core.fast_law import FastNNLaw  # numba: only for the fast engine

        return FastNNLaw.from_reference(law)
    return law
