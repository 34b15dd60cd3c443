"""One case of a campaign: its configuration → the scenario, vehicles and controller → one offline run → one row.

:func:`run_case` is the one place a campaign calls :func:`autopilot.sim.offline.simulate` (a process pool's
worker and a Ray task run exactly this function). The row holds the case's key and configuration columns and
its metrics:

* ``max_pos_err_last_half_m``: the true ‖η1 − η_path‖, its maximum over the last half (``autopilot.metrics``
  UB of the simulator's ``pos_err``); ``rmse_pos_err_m`` its RMSE over the whole run;
* ``ub_e1``, ``ub_e2``, ``ub_e3``, ``rmse_e1``: the law's errors (:func:`autopilot.report.run_summary`);
* ``saturated_fraction``: the fraction of periods in which a thruster saturated (None with ideal actuators);
* ``energy_Ns``: ``∫ Σ_i |T_i| dt`` over the plant's thrusters (the thrust commanded through their lag, before
  a weak thruster's gain), or with ideal actuators ``∫ (|T_x| + |T_z|) dt`` of the law's two forces (N·s);
* ``diverged`` (bool), ``diverged_at_s``; ``verdict`` (``on_path``, ``left_path``, ``diverged``) and ``success``:
  not diverged and ``max_pos_err_last_half_m <= threshold_m``, the spec's threshold or else the "left the path"
  one of :func:`autopilot.report.path_threshold_m` for the controller's designed floor (``floor_m``);
* ``time_to_converge_s``; ``error``: an exception the run raised (the case then counts as diverged; None
  normally); ``wall_s``: the case's wall time (the only column that differs between two runs of a case).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from auv.config import Scenario, Vehicle
from autopilot.campaign.axes import apply_axes
from autopilot.campaign.spec import (cached_scenario, config_key, merge_overrides, nominal_vehicle,
                                    plant_base_vehicle)
from autopilot.core.controllers import make_controller
from autopilot.metrics import rmse
from autopilot.pipeline import model_of
from autopilot.report import DIVERGE_POS_ERR_M, law_floor_m, path_threshold_m
from autopilot.sim.offline import simulate

__all__ = ["CaseInputs", "case_inputs", "run_case", "config_columns", "METRIC_COLUMNS"]

METRIC_COLUMNS = ("success", "verdict", "diverged", "diverged_at_s", "max_pos_err_last_half_m", "rmse_pos_err_m",
                  "ub_e1", "ub_e2", "ub_e3", "rmse_e1", "saturated_fraction", "energy_Ns", "time_to_converge_s",
                  "floor_m", "threshold_m", "error", "wall_s")
"""The metric columns of a row, in order (after the key and the configuration columns)."""


@dataclass(frozen=True)
class CaseInputs:
    """What one case runs: the scenario with the axes applied, the controller's (nominal) vehicle and the
    plant's (perturbed) one."""

    scenario: Scenario
    vehicle: Vehicle
    plant_vehicle: Vehicle
    controller: str
    actuators: str
    duration_s: float


def case_inputs(config: dict) -> CaseInputs:
    """The objects of one case from its configuration (:attr:`autopilot.campaign.spec.Case.config`)."""
    base = cached_scenario(config["scenario"])
    over = config.get("overrides") or {}
    sc = dataclasses.replace(base, controller=merge_overrides(base.controller, over)) if over else base
    veh = nominal_vehicle(config["scenario"], config.get("vehicle"))
    sc, pveh = apply_axes(sc, plant_base_vehicle(config["scenario"], config.get("vehicle")), config.get("axes", {}))
    return CaseInputs(scenario=sc, vehicle=veh, plant_vehicle=pveh, controller=config["controller"],
                      actuators=config["actuators"], duration_s=float(config["duration_s"]))


def config_columns(config: dict) -> dict:
    """The configuration as flat columns: the axes by name, the overrides as they are (a dict)."""
    out = {k: v for k, v in config.items() if k != "axes"}
    out.update(config.get("axes", {}))
    return out


def _floor_m(inp: CaseInputs) -> float | None:
    """The controller's designed floor ``‖M ρ‖/λ1`` (m) with the case's gains, on the nominal model."""
    sc = inp.scenario
    law = make_controller(inp.controller, model_of(inp.vehicle), 1.0 / sc.rate_hz, sc.controller,
                          source=sc.source, seed=sc.seed)
    return law_floor_m(law)


def _f(x) -> float | None:
    return None if x is None else float(x)


def run_case(config: dict) -> dict:
    """Run one case and return its row (module docstring); never raises on a diverging run.

    Parameters
    ----------
    config : a case's configuration (:attr:`autopilot.campaign.spec.Case.config`, JSON-able).

    Returns
    -------
    dict
        ``key``, the configuration columns (:func:`config_columns`), then :data:`METRIC_COLUMNS`.
    """
    t0 = time.perf_counter()
    row = {"key": config_key(config), **config_columns(config)}
    inp = case_inputs(config)
    floor = _floor_m(inp)
    own = config.get("success_threshold_m")
    threshold = float(own) if own is not None else path_threshold_m(floor)
    m = {k: None for k in METRIC_COLUMNS}
    m.update(floor_m=floor, threshold_m=threshold)
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging run's overflow: counted, not printed
            res = simulate(inp.scenario, inp.controller, vehicle=inp.vehicle, duration_s=inp.duration_s,
                           record=False, actuators=inp.actuators, plant_vehicle=inp.plant_vehicle)
    except Exception as exc:  # a numerical failure the simulator does not catch: the case failed, not the campaign
        m.update(diverged=True, verdict="diverged", success=False, error=f"{type(exc).__name__}: {exc}")
    else:
        s = res.summary()
        a = res.arrays
        dt = 1.0 / res.rate_hz
        err = _f(s["max_pos_err_last_half_m"])
        diverged = res.diverged_at_s is not None or err is None or not err < DIVERGE_POS_ERR_M
        if "thrust" in a:
            energy = float(np.abs(a["thrust"]).sum() * dt)
        else:
            energy = float(np.abs(a["wrench"][:, :2]).sum() * dt)
        verdict = "diverged" if diverged else ("on_path" if err <= threshold else "left_path")
        m.update(success=verdict == "on_path", verdict=verdict, diverged=diverged,
                 diverged_at_s=_f(res.diverged_at_s), max_pos_err_last_half_m=err,
                 rmse_pos_err_m=float(rmse(a["pos_err"])) if a["pos_err"].size else None,
                 ub_e1=_f(s["ub"][0]), ub_e2=_f(s["ub"][1]), ub_e3=_f(s["ub"][2]), rmse_e1=_f(s["rmse"][0]),
                 saturated_fraction=_f(s.get("thruster_saturation_fraction")), energy_Ns=energy,
                 time_to_converge_s=_f(s["time_to_converge_s"]))
    m["wall_s"] = time.perf_counter() - t0
    row.update({k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in m.items()})
    return row
