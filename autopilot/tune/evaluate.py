"""A candidate's campaign: the tune's campaign spec, and the evaluator that runs it for a set of gains.

The campaign is the campaign package's (:mod:`autopilot.campaign`): :func:`campaign_data` writes the spec a tune
flies as the dict :func:`autopilot.campaign.spec.parse_spec` reads (``[campaign]``, ``[axes.*]``), either the
default robust Monte-Carlo below or a spec file's with the tune's vehicle, controller, cases, duration and seed
put in. Every candidate flies the same cases (``CampaignSpec.with_overrides``: its gains on top of the
scenario's), so candidates are compared on the same draws.

The default axes (each only where the scenario has what it varies; docs/tuning.md): the scenario's seed (the
noise realisation and the NNs' initial weights), the plant's mass ×0.9–1.1, added mass ×0.8–1.2 and damping
×0.8–1.2 (the controller keeps the nominal model), Table 2 ×0.5–1.5, a steady current of 0–0.05 m/s from any
direction, sensor noise ×0.5–1.5, and the command delay fixed at the tune's delay.

:class:`CampaignEvaluator` runs a candidate's campaign with :func:`autopilot.campaign.run.run_campaign` on the
local process pool or Ray, all candidates' rows in one results store (``cases/`` of the tune's output): the rows
are keyed by the case's configuration, gains included, so a tune re-run with the same output directory reads
back every candidate it has already flown.
"""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Callable

from auv.config import Scenario
from autopilot.tune.gains import Gains

__all__ = ["campaign_data", "default_axes", "CampaignEvaluator", "TUNE_CONTROLLERS"]

TUNE_CONTROLLERS = ("mlnn", "slnn-s", "slnn-l", "pid")
"""The controllers a tune can tune: the NN laws (λ1, λ2, λ3 and ρ1, gated by the stability analysis) and the PID
baseline (its four loop gains: :mod:`autopilot.tune.pid_gains`)."""


def default_axes(sc: Scenario, delay_s: float | None) -> dict:
    """The default ``[axes.*]`` tables for scenario ``sc`` (module docstring)."""
    axes: dict = {"seed": {"range": [0, 2 ** 32 - 1]},
                  "mass": {"range": [0.9, 1.1]},
                  "added_mass": {"range": [0.8, 1.2]}}
    realistic = sc.plant_profile == "realistic"
    if realistic:
        axes["damping"] = {"range": [0.8, 1.2]}
    if sc.disturbance == "table2":
        axes["disturbance"] = {"range": [0.5, 1.5]}
    if realistic:
        axes["current_mps"] = {"range": [0.0, 0.05]}
        axes["current_dir_deg"] = {"range": [0.0, 360.0]}
    noise = sc.noise
    if any(float(getattr(noise, f)) != 0.0 for f in ("position_m", "velocity_mps", "rate_radps", "attitude_rad")):
        axes["noise"] = {"range": [0.5, 1.5]}
    if delay_s is not None and delay_s > 0.0:
        axes["delay_s"] = {"values": [float(delay_s)]}
    return axes


def campaign_data(name: str, scenario: str, vehicle: str | None, controller: str, duration_s: float, cases: int,
                  seed: int, delay_s: float | None, sc: Scenario, actuators: str = "thrusters",
                  base: dict | None = None) -> dict:
    """The tune's campaign as a spec dict.

    Parameters
    ----------
    name, scenario, vehicle, controller, duration_s, cases, seed : the ``[campaign]`` keys (``vehicle`` None:
        the scenario's; ``scenario`` a built-in name or an absolute path).
    delay_s : the command delay every case flies (None: the scenario's own).
    sc : the loaded scenario (which default axes apply).
    base : a spec file's tables (``--campaign``): its axes, ``[success]`` and ``[controller.*]`` are kept, its
        ``[campaign]`` keys overridden by the arguments (a Monte-Carlo of ``cases`` draws); None: the default
        axes (:func:`default_axes`).
    """
    src = copy.deepcopy(base) if base is not None else {"axes": default_axes(sc, delay_s)}
    data = {"campaign": src.pop("campaign", {}), **src}  # [campaign] first when written out
    camp = dict(data["campaign"])
    camp.update({"name": name, "scenario": scenario, "duration_s": float(duration_s), "controllers": [controller],
                 "actuators": actuators, "mode": "montecarlo", "cases": int(cases), "seed": int(seed)})
    camp.setdefault("description", f"autopilot tune: {controller} on {scenario}")
    if vehicle is not None:
        camp["vehicle"] = vehicle
    data["campaign"] = camp
    if base is not None and delay_s is not None and delay_s > 0.0:
        data.setdefault("axes", {})["delay_s"] = {"values": [float(delay_s)]}
    return data


class CampaignEvaluator:
    """``evaluator(gains, number) -> rows``: the candidate's campaign (module docstring).

    Parameters
    ----------
    spec : the tune's campaign (:class:`autopilot.campaign.spec.CampaignSpec`; the scenario's gains).
    cases_dir : the results store shared by all candidates (None: nothing written or read back).
    workers : local processes per campaign (None: all cores); ray : a Ray address (:func:`autopilot.campaign.backends.ray_session`) or None.
    progress : the campaign's per-case progress (``run_campaign``'s ``progress``).
    """

    def __init__(self, spec, cases_dir: Path | None = None, workers: int | None = None, ray: str | None = None,
                 progress: bool | Callable = False):
        self.spec, self.cases_dir, self.workers, self.ray, self.progress = spec, cases_dir, workers, ray, progress
        self.session = None  # a backend_session's (autopilot.campaign.backends), kept for every candidate
        self.ran = 0
        self.resumed = 0

    def spec_for(self, gains: Gains):
        """The campaign of ``gains`` (the spec with their ``[controller.all]``, or the PID's ``[controller.pid]``,
        on top)."""
        return self.spec.with_overrides(gains.overrides())

    def __call__(self, gains: Gains, number: int) -> list[dict]:
        from autopilot.campaign.run import run_campaign

        res = run_campaign(self.spec_for(gains), out_dir=self.cases_dir, workers=self.workers, ray=self.ray,
                           progress=self.progress, report=False, session=self.session)
        self.ran += res.ran
        self.resumed += res.resumed
        return res.rows
