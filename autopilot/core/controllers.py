"""Named controllers with their default gains, and per-scenario overrides.

``mlnn`` is the paper's multilayer-NN law; ``slnn-s`` / ``slnn-l`` the
single-layer baselines (fixed random V̂, only Ŵ adapted) with smaller / larger
estimation gains; ``pid`` the cascaded PID. All four share λ1, λ2, λ3, ρ, the
right-inverse weights and the ν differentiator, so the comparison isolates the
approximators. The defaults are tuned for the paper vehicle (see README).
"""
from __future__ import annotations

import dataclasses
from typing import Any

from autopilot.core.law import LawConfig, NNBacksteppingLaw, VehicleModel
from autopilot.core.nn import NNConfig
from autopilot.core.pid import CascadedPID, PIDConfig

CONTROLLERS = ("mlnn", "slnn-s", "slnn-l", "pid")

# Command filter on v2d: roll/pitch rates within ±1 rad/s and ±3 rad/s², yaw rate within ±10 rad/s
# and ±10 rad/s² (the paper vehicle's 150 N·m of yaw moment gives 11 rad/s²). They never engage on
# paper-helix; on the far starts they stop the yaw bursts that diverged (README).
_LAW = LawConfig(lambda1=32.0, lambda2=3.0e4, lambda3=2000.0, rho=(0.048, 0.0, 0.0), nu_k=100.0,
                 command_filter=True, v2d_max=(1.0, 1.0, 10.0), v2d_rate_max=(3.0, 3.0, 10.0))
# MLNN estimation gains Γ_W1 = 10, Γ_V1 = 1, Γ_W2 = 5, Γ_V2 = 0.5. Larger Γ_W (100–300) gave slightly
# smaller ideal-actuator errors but adapted violently on the initial e2 = −ρ (f̂1 spikes of ±60 N in
# the first second), which through lagged, limited thrusters diverged within seconds (README).
_BASE = dataclasses.replace(
    _LAW,
    nn1=dataclasses.replace(_LAW.nn1, gamma_w=10.0, gamma_v=1.0),
    nn2=dataclasses.replace(_LAW.nn2, gamma_w=5.0, gamma_v=0.5),
)


def default_law_config(name: str) -> LawConfig:
    """Default :class:`LawConfig` of an NN controller."""
    if name == "mlnn":
        return _BASE
    if name in ("slnn-s", "slnn-l"):
        # SLNN-L: the MLNN's Γ_W with V̂ fixed (isolates the hidden layer's adaptation);
        # SLNN-S: 10x smaller Γ_W.
        gw1, gw2 = (1.0, 0.5) if name == "slnn-s" else (10.0, 5.0)
        return dataclasses.replace(
            _BASE,
            nn1=dataclasses.replace(_BASE.nn1, gamma_w=gw1, gamma_v=0.0),
            nn2=dataclasses.replace(_BASE.nn2, gamma_w=gw2, gamma_v=0.0),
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


def make_controller(name: str, model: VehicleModel, dt: float, overrides: dict[str, dict[str, Any]] | None = None,
                    source: str = "controller", seed: int = 0):
    """Build a controller by name; ``overrides`` is the scenario's ``[controller.*]`` tables.

    ``overrides["all"]`` applies to every NN law (and λ1, ρ to the PID's error
    definitions), then ``overrides[name]``.
    """
    overrides = overrides or {}
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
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
    return law
