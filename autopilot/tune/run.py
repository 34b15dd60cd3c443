"""A whole tune: the problem from the request, the first design, the search, the files (``autopilot tune``).

:func:`prepare` loads the scenario and the vehicle, builds the loops (:func:`autopilot.tune.context.loop_context`),
the first design (:func:`autopilot.tune.design.first_design`), the starting point and the campaign spec;
:func:`run_tune` runs the search on it (an evaluator may be injected: tests, or another way to fly the cases)
and writes the output directory (:mod:`autopilot.tune.output`). ``autopilot/cli/tune.py`` is the command line
around it.
"""
from __future__ import annotations

import dataclasses
import math
import time
import tomllib
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from auv.config import Scenario, Vehicle, builtin_scenarios, load_scenario, load_vehicle
from auv.config.validate import ConfigError
from autopilot.campaign.backends import backend_session
from autopilot.core.pid import PIDConfig
from autopilot.core.schedule import MIN_GAIN_MARGIN
from autopilot.tune.context import LoopContext, loop_context
from autopilot.tune.cost import CostWeights, robust_cost
from autopilot.tune.design import Design, DesignRules, first_design, inside_margin
from autopilot.tune.evaluate import TUNE_CONTROLLERS, CampaignEvaluator, campaign_data
from autopilot.tune.gains import Gains, GainsError, gains_of_overrides
from autopilot.tune.margins import loop_margins
from autopilot.tune.pid_gains import PidGains, pid_gate, pid_gains_of_config, pid_gains_of_overrides, pid_search_box
from autopilot.tune.search import TrialRecord, TuneResult, search

__all__ = ["TuneRequest", "Prepared", "TuneOutcome", "prepare", "run_tune", "default_scenario", "START_CHOICES",
           "load_start", "scenario_of_spec"]

START_CHOICES = ("design", "scenario")
"""``--start``: the first design, the scenario's gains, or else a path to a gains file."""


@dataclass(frozen=True)
class TuneRequest:
    """What to tune and how (the command line's options; docs/tuning.md).

    Attributes
    ----------
    scenario : a built-in scenario or a path; vehicle : a built-in vehicle or a path (None: the scenario's).
    controller : an NN law or the PID (:data:`autopilot.tune.evaluate.TUNE_CONTROLLERS`).
    delay_s : the loop delay the design and the gate are for and the campaign's command delay (None: the
        scenario's); spread_s : the delay range's half-width the margins must hold over.
    budget : campaigns to run (the start included); cases : Monte-Carlo draws per campaign; duration_s : each case's.
    seed : the sampler's and the campaign's draws' seed.
    start : ``design``, ``scenario`` or a gains file (``[controller.all]``; the PID's ``[controller.pid]``).
    campaign : a campaign spec file whose axes to fly instead of the default ones (None).
    box : the search range's factor about the start.
    weights : the cost's.
    baseline : also fly the scenario's own gains on the campaign, for comparison.
    """

    scenario: str
    vehicle: str | None = None
    controller: str = "mlnn"
    delay_s: float | None = None
    spread_s: float = 0.0
    budget: int = 30
    cases: int = 8
    duration_s: float = 60.0
    seed: int = 0
    start: str = "design"
    campaign: str | None = None
    box: float = 4.0
    weights: CostWeights = field(default_factory=CostWeights)
    baseline: bool = True
    actuators: str = "thrusters"
    rules: DesignRules = field(default_factory=DesignRules)


@dataclass
class Prepared:
    """A tune ready to search: the loaded inputs, the loops, the first design, the start and the campaign."""

    request: TuneRequest
    scenario: Scenario
    vehicle: Vehicle
    ctx: LoopContext
    design: Design | None  #: None for the PID (its rule is the start)
    start: Gains | PidGains
    start_note: str
    spec_data: dict
    spec: object | None
    capacity_N: float | None


@dataclass
class TuneOutcome:
    """What :func:`run_tune` did: the search's result, the baseline (the scenario's gains on the same campaign;
    None when not flown), the files written and the wall time."""

    prepared: Prepared
    result: TuneResult
    baseline: TrialRecord | None
    files: dict
    wall_s: float

    def summary(self) -> dict:
        """The outcome as one JSON-able object (``tune.json``, ``--json``)."""
        p, r = self.prepared, self.result
        best = r.best
        req = p.request
        out = {
            "vehicle": p.vehicle.name, "vehicle_source": p.vehicle.source, "scenario": p.scenario.name,
            "controller": req.controller, "rate_hz": 1.0 / p.ctx.dt, "delay_s": p.ctx.timing.delay_s,
            "spread_s": p.ctx.spread_s, "lag_s": p.ctx.timing.lag_s, "budget": req.budget, "seed": req.seed,
            "cases": req.cases, "duration_s": req.duration_s, "box": req.box,
            "weights": dataclasses.asdict(req.weights), "margin": MIN_GAIN_MARGIN,
            "design": p.design.as_dict() if p.design is not None else None, "gains_searched": list(p.start.PARAMS),
            "start": r.start.as_dict(), "start_note": p.start_note,
            "best": best.as_dict() if best is not None else None,
            "baseline": self.baseline.as_dict() if self.baseline is not None else None,
            "search_box": {k: list(v) for k, v in r.box.items()},
            "counts": {s: sum(1 for t in r.trials if t.state == s) for s in ("complete", "pruned", "rejected")},
            "trials": [t.as_dict() for t in r.trials],
            "files": {k: str(v) for k, v in self.files.items()}, "wall_s": self.wall_s,
        }
        out["best_at_box_edge"] = r.at_box_edge()
        if best is not None and isinstance(best.gains, Gains):
            out["best_margins"] = loop_margins(p.ctx, best.gains)
            out["best_floor_m"] = best.gains.floor_m(float(p.ctx.base.M[0]))
        elif best is not None:
            out["best_config"] = best.gains.config_values()
        return out


def default_scenario(vehicle: str | None) -> tuple[str, str]:
    """The scenario to tune ``vehicle`` on when none is given, and a note: a built-in scenario flying a vehicle of
    the same name (``<name>-helix`` first), else ``bluerov-helix`` (realistic plant, noise, thrusters) with the
    vehicle put in."""
    if vehicle is None:
        return "bluerov-helix", ""
    name = load_vehicle(vehicle).name
    mine = [s for s in builtin_scenarios() if load_scenario(s).vehicle == name]
    if mine:
        pick = f"{name}-helix" if f"{name}-helix" in mine else sorted(mine)[0]
        return pick, ""
    return "bluerov-helix", (f"no built-in scenario flies {name!r}: tuning it on bluerov-helix's path, plant and "
                             "noise (give --scenario for your own)")


def _read_toml(path: str, what: str) -> dict:
    p = Path(path)
    try:
        with open(p, "rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {what}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None


def scenario_of_spec(path: str) -> str:
    """A campaign spec file's ``[campaign] scenario`` (a path made absolute from the spec's folder)."""
    camp = _read_toml(path, "the campaign spec").get("campaign", {})
    sc = camp.get("scenario") if isinstance(camp, dict) else None
    if not isinstance(sc, str):
        raise ConfigError(f"{path}: campaign.scenario: missing (a built-in scenario or a path), or give --scenario")
    if sc.endswith(".toml") or "/" in sc:
        p = Path(sc).expanduser()
        return str(p if p.is_absolute() else (Path(path).resolve().parent / p).resolve())
    return sc


def load_start(path: str, base: Gains) -> Gains:
    """The gains of a file's ``[controller.all]`` (a ``gains.toml`` of an earlier tune, or a scenario) on top of
    ``base``."""
    p = Path(path)
    data = _read_toml(path, "the starting gains")
    ctrl = data.get("controller")
    if not isinstance(ctrl, dict) or not isinstance(ctrl.get("all"), dict):
        raise ConfigError(f"{p}: no [controller.all] table (the gains to start from: lambda1, lambda2, lambda3, rho)")
    try:
        return gains_of_overrides(ctrl, base, str(p))
    except GainsError as exc:
        raise ConfigError(str(exc)) from None


def _check_request(req: TuneRequest) -> None:
    if req.controller not in TUNE_CONTROLLERS:
        raise ConfigError(f"--controller {req.controller}: a tune tunes {', '.join(TUNE_CONTROLLERS)}")
    checks = [("--budget", req.budget, req.budget >= 1), ("--cases", req.cases, req.cases >= 1),
              ("--duration", req.duration_s, math.isfinite(req.duration_s) and req.duration_s > 0.0),
              ("--box", req.box, math.isfinite(req.box) and req.box > 1.0),
              ("--delay-spread", req.spread_s, math.isfinite(req.spread_s) and 0.0 <= req.spread_s <= 1.0)]
    if req.delay_s is not None:
        checks.append(("--delay", req.delay_s, math.isfinite(req.delay_s) and 0.0 <= req.delay_s <= 2.0))
    allowed = {"--budget": "an integer >= 1", "--cases": "an integer >= 1", "--duration": "seconds > 0",
               "--box": "a factor > 1", "--delay-spread": "0-1 s", "--delay": "0-2 s"}
    for name, value, ok in checks:
        if not ok:
            raise ConfigError(f"{name} {value!r}: expected {allowed[name]}")



def _prepare_nn(req: TuneRequest, sc: Scenario, veh: Vehicle):
    """The NN laws' loops, first design and start (inside the margin)."""
    ctx = loop_context(sc, veh, req.controller, delay_s=req.delay_s, spread_s=req.spread_s,
                       actuators=req.actuators)
    design = first_design(ctx, sc.noise, req.rules)
    note = ""
    if req.start == "design":
        start = design.gains
        note = "the first design"
    elif req.start == "scenario":
        start = ctx.configured
        note = f"{sc.name}'s gains"
    else:
        start = load_start(req.start, ctx.configured)
        note = f"the gains of {req.start}"
    inside, backed, why, ok = inside_margin(ctx, start, req.rules.margin)
    if backed is not None:
        note += (f", short of the margin ({why}): λ2 × {backed[0]:.3g}, λ3 × {backed[1]:.3g} as the gain schedule "
                 "would fly them")
        start = inside
    if not ok:
        raise ConfigError(f"the starting gains ({note}) keep no gain margin of {req.rules.margin:g} even lowered by "
                          "the gain schedule: start from the first design (--start design)")
    return ctx, design, start, note


def _prepare_pid(req: TuneRequest, sc: Scenario, veh: Vehicle):
    """The PID's start: its rule (PIDConfig's defaults, the "design"), the scenario's ``[controller.pid]`` or a
    file's; the loops' timing is the NN law's context (the same period, delay, lag and predictor: the gate reads
    only those). No first design beyond the rule: ``design`` is None."""
    ctx = loop_context(sc, veh, "mlnn", delay_s=req.delay_s, spread_s=req.spread_s, actuators=req.actuators)
    if req.start == "design":
        start, note = pid_gains_of_config(PIDConfig()), "the PID's rule (autopilot/core/pid.py)"
    elif req.start == "scenario":
        start, note = _pid_start(sc.controller, f"{sc.name}"), f"{sc.name}'s PID gains"
    else:
        ctrl = _read_toml(req.start, "the starting gains").get("controller")
        if not isinstance(ctrl, dict) or not isinstance(ctrl.get("pid"), dict):
            raise ConfigError(f"{req.start}: no [controller.pid] table (the PID gains to start from: "
                              "kp_pos, kd_pos, kp_att, kp_rate)")
        start, note = _pid_start(ctrl, req.start), f"the gains of {req.start}"
    check = pid_gate(ctx, start, req.rules.margin)
    if not check.ok:
        raise ConfigError(f"the starting gains ({note}) are short of the gate: {check.reason}")
    return ctx, None, start, note


def _pid_start(tables, where: str) -> PidGains:
    try:
        return pid_gains_of_overrides(tables if isinstance(tables, dict) else {}, where)
    except GainsError as exc:
        raise ConfigError(str(exc)) from None

def prepare(req: TuneRequest, build_spec: bool = True) -> Prepared:
    """Load and check everything a tune needs (:class:`ConfigError` naming the file or option on bad input).

    ``build_spec`` False skips the campaign spec (an injected evaluator flies the candidates itself).
    """
    _check_request(req)
    sc = load_scenario(req.scenario)
    veh = load_vehicle(req.vehicle or sc.vehicle)
    if req.actuators == "thrusters" and not veh.thrusters:
        raise ConfigError(f"{veh.source}: no [[thrusters]]: a tune flies the vehicle through its thrusters")
    if req.delay_s is not None:  # as the offline simulator flies a command delay: whole control periods
        periods = round(req.delay_s * sc.rate_hz)
        if abs(periods - req.delay_s * sc.rate_hz) > 1e-6:
            raise ConfigError(f"--delay {req.delay_s:g}: the campaign flies whole control periods of "
                              f"{1e3 / sc.rate_hz:g} ms ({sc.name} at {sc.rate_hz:g} Hz): give "
                              f"{periods / sc.rate_hz:g}, and --delay-spread for the rest")
    if req.controller == "pid":
        ctx, design, start, note = _prepare_pid(req, sc, veh)
    else:
        ctx, design, start, note = _prepare_nn(req, sc, veh)
    base = _read_toml(req.campaign, "the campaign spec") if req.campaign is not None else None
    name = f"tune-{veh.name}-{sc.name}"
    data = campaign_data(name, req.scenario, req.vehicle, req.controller, req.duration_s, req.cases, req.seed,
                         req.delay_s, sc, req.actuators, base)
    spec = None
    if build_spec:
        from autopilot.campaign.spec import parse_spec

        spec = parse_spec(data, req.campaign or f"autopilot tune {name}",
                          base_dir=Path(req.campaign).resolve().parent if req.campaign else None)
    cap = sum(float(t.max_forward_N) for t in veh.thrusters) if req.actuators == "thrusters" else None
    return Prepared(req, sc, veh, ctx, design, start, note, data, spec, cap)


def run_tune(prep: Prepared, out_dir: Path | None, evaluator: Callable[[Gains, int], list[dict]] | None = None,
             workers: int | None = None, ray: str | None = None, progress: Callable | None = None,
             case_progress: bool | Callable = False) -> TuneOutcome:
    """Search and write the output (module docstring).

    Parameters
    ----------
    out_dir : the output directory (None: nothing written; the injected evaluator's rows only).
    evaluator : ``evaluator(gains, number) -> rows``; default the campaign's (:class:`CampaignEvaluator`, all
        candidates' cases in ``out_dir/cases``).
    workers, ray : where the campaign's cases run (:func:`autopilot.campaign.run.run_campaign`).
    progress : ``progress(record, best, evaluated)`` after each candidate (:func:`autopilot.tune.search.search`).
    case_progress : the campaign's per-case progress.
    """
    t0 = time.perf_counter()
    req = prep.request
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
    campaign_eval = None
    if evaluator is None:
        if prep.spec is None:
            raise ValueError("no evaluator and no campaign spec (prepare(build_spec=True))")
        campaign_eval = CampaignEvaluator(prep.spec, out_dir / "cases" if out_dir is not None else None,
                                          workers=workers, ray=ray, progress=case_progress)
        evaluator = campaign_eval
    with backend_session(workers, ray) if campaign_eval is not None else nullcontext() as session:
        if campaign_eval is not None:
            campaign_eval.session = session  # one pool (or Ray session) for every trial's campaign
        extra = {}
        if isinstance(prep.start, PidGains):
            extra = {"gate": lambda g: pid_gate(prep.ctx, g, req.rules.margin),
                     "bounds": pid_search_box(prep.ctx, prep.start, req.box, req.rules.margin)}
        result = search(evaluator, prep.ctx, prep.start, req.budget, seed=req.seed, weights=req.weights,
                        capacity_N=prep.capacity_N, box=req.box, margin=req.rules.margin, progress=progress,
                        **extra)
        baseline = None
        if req.baseline:
            configured = (_pid_start(prep.scenario.controller, prep.scenario.name)
                          if isinstance(prep.start, PidGains) else prep.ctx.configured)
            same = [t for t in result.trials if t.state != "pruned" and t.gains.as_dict() == configured.as_dict()]
            if same:
                baseline = same[0]
            else:
                tb = time.perf_counter()
                rows = evaluator(configured, -1)
                cost = robust_cost(rows, req.weights, prep.capacity_N)
                baseline = TrialRecord(-1, configured, "rejected" if cost.rejected else "complete", cost,
                                       cost.rejected or "", time.perf_counter() - tb, rows)
    files: dict = {}
    outcome = TuneOutcome(prep, result, baseline, files, 0.0)
    if out_dir is not None:
        from autopilot.tune.output import gains_section, toml_text, write_json, write_trials_csv

        write_trials_csv(out_dir / "trials.csv", [t.as_dict() for t in result.trials], prep.start.PARAMS)
        files["trials"] = out_dir / "trials.csv"
        if result.best is not None:
            best = result.best
            (out_dir / "gains.toml").write_text(gains_section(best.gains, header_of(outcome)))
            files["gains"] = out_dir / "gains.toml"
            data = dict(prep.spec_data)
            ctrl = {k: dict(v) for k, v in data.get("controller", {}).items()}
            for k, v in best.gains.overrides().items():
                ctrl[k] = {**ctrl.get(k, {}), **v}
            data["controller"] = ctrl
            spec_path = out_dir / "campaign.toml"
            spec_path.write_text(toml_text(data, "the campaign the tuned gains were judged on (autopilot tune)\n"
                                                 f"autopilot campaign {spec_path}  re-runs it"))
            files["campaign"] = spec_path
            if campaign_eval is not None:
                from autopilot.campaign.report import write_report
                from autopilot.campaign.spec import load_spec

                spec_best = load_spec(spec_path)
                written = write_report(spec_best, best.rows, out_dir, ran=0, resumed=len(best.rows),
                                       wall_s=time.perf_counter() - t0)
                files.update({f"report_{k}": v for k, v in written.items() if isinstance(v, Path)})
        outcome.wall_s = time.perf_counter() - t0
        files["json"] = out_dir / "tune.json"
        write_json(out_dir / "tune.json", outcome.summary())
    outcome.wall_s = time.perf_counter() - t0
    return outcome


def header_of(outcome: TuneOutcome) -> str:
    """The comment lines of ``gains.toml``: what was tuned, on what, and what it scored."""
    p, r = outcome.prepared, outcome.result
    req, best = p.request, r.best
    lines = [f"autopilot tune: {req.controller} on {p.vehicle.name} ({p.vehicle.source}), scenario {p.scenario.name}",
             f"{1.0 / p.ctx.dt:g} Hz, loop delay {1e3 * p.ctx.timing.delay_s:g} ms ± {1e3 * p.ctx.spread_s:g} ms, "
             f"thruster lag {1e3 * p.ctx.timing.lag_s:g} ms; {req.cases} cases × {req.duration_s:g} s, seed {req.seed}, "
             f"{r.evaluated} campaigns ({sum(1 for t in r.trials if t.state == 'pruned')} candidates pruned)"]
    if best is not None and best.cost is not None:
        c = best.cost
        lines.append(f"cost {c.value:.4g} m: p90 error {c.error_q_m:.4g} m"
                     + (f", p90 saturated {100 * c.saturation_q:.3g} %" if c.saturation_q is not None else "")
                     + (f", thrust used {100 * c.energy_use:.3g} %" if c.energy_use is not None else ""))
        s = r.start
        if s.cost is not None and s.state == "complete":
            lines.append(f"start ({p.start_note}): cost {s.cost.value:.4g} m, p90 error {s.cost.error_q_m:.4g} m")
        b = outcome.baseline
        if b is not None and b.cost is not None and b.state == "complete":
            lines.append(f"the scenario's gains on the same campaign: cost {b.cost.value:.4g} m, "
                         f"p90 error {b.cost.error_q_m:.4g} m")
        if isinstance(best.gains, Gains):
            lines.append(f"every loop keeps a gain margin of {MIN_GAIN_MARGIN:g} (autopilot.core.stability); "
                         f"designed floor M_x rho1/lambda1 = {best.gains.floor_m(float(p.ctx.base.M[0])):.3g} m")
        else:
            lines.append(f"the rate loop keeps a gain margin of {MIN_GAIN_MARGIN:g} (autopilot.tune.pid_gains); "
                         "ki_* and the vertical loops by the PID's rule from these four")
        edge = r.at_box_edge()
        if edge:
            lines.append(f"at the edge of the search box ({', '.join(edge)}): a search from these gains "
                         "(--start this file, a smaller --box) may go further")
    return "\n".join(lines)
