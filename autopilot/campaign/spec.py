"""A campaign spec: a scenario, controllers and axes (a grid or a seeded Monte-Carlo), and its cases.

``load_spec(path)`` reads a TOML file, :func:`parse_spec` the same from a dict; every error is a
:class:`auv.config.validate.ConfigError` naming the file, the field and the fix (docs/campaigns.md has every
key). :meth:`CampaignSpec.cases` expands the spec deterministically into :class:`Case` objects, each keyed by
a hash of its canonical JSON configuration (:func:`config_key`): the key is what a resumed campaign matches
its results on, and ``autopilot campaign SPEC --only KEY`` re-runs.

A grid is the product of the axes' ``values`` for each controller (cases whose configurations are equal, e.g.
two gains of ``thruster = "none"``, are kept once). A Monte-Carlo draws ``cases`` values of every axis (uniform
in ``range``, or uniformly among ``values``) from a stream of its own, ``SeedSequence([seed, crc32(axis)])``, so
adding an axis leaves the other axes' draws unchanged; draw ``i`` is the same for every controller (a paired
comparison; the configuration's ``draw`` column).
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import hashlib
import json
import math
import re
import tomllib
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from auv.config import Scenario, Vehicle, load_scenario, load_vehicle
from auv.config.validate import ConfigError, Table
from autopilot.campaign.axes import AXES, NO_THRUSTER, round_delay

__all__ = ["Axis", "Case", "CampaignSpec", "load_spec", "parse_spec", "config_key", "CONTROLLERS", "MODES",
           "ACTUATORS"]

CONTROLLERS = ("mlnn", "slnn-s", "slnn-l", "pid")
"""The controllers a spec may name: ``autopilot.core.controllers.CONTROLLERS`` (not imported here: ``autopilot
--help`` imports this module; tests/test_campaign_spec.py checks the two agree)."""

MODES = ("grid", "montecarlo")
ACTUATORS = ("thrusters", "ideal")
_OVERRIDE_SECTIONS = ("all",) + CONTROLLERS
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
MAX_CASES = 1_000_000
"""The most cases a spec may expand to (a typo guard: a grid's product grows fast)."""


@dataclass(frozen=True)
class Axis:
    """One varied axis: ``values`` (a grid's, or a Monte-Carlo's choices) or ``range`` (Monte-Carlo, uniform)."""

    name: str
    values: tuple | None = None
    range: tuple[float, float] | None = None


@dataclass(frozen=True)
class Case:
    """One run of a campaign: ``config`` is everything :func:`autopilot.campaign.case.run_case` needs (JSON-able);
    ``key`` the hex hash of its canonical JSON (:func:`config_key`); ``index`` its place in the spec's order."""

    key: str
    index: int
    controller: str
    config: dict


def config_key(config: dict) -> str:
    """The key of a case's configuration: the first 16 hex digits of SHA-256 of its canonical JSON (keys sorted,
    no spaces, floats as Python's shortest repr)."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@functools.lru_cache(maxsize=32)
def cached_scenario(name_or_path: str) -> Scenario:
    return load_scenario(name_or_path)


@functools.lru_cache(maxsize=32)
def cached_vehicle(name_or_path: str) -> Vehicle:
    return load_vehicle(name_or_path)


def nominal_vehicle(scenario: str, vehicle: str | None) -> Vehicle:
    """The controller's vehicle: the spec's ``vehicle``, else the scenario's."""
    return cached_vehicle(vehicle or cached_scenario(scenario).vehicle)


def plant_base_vehicle(scenario: str, vehicle: str | None) -> Vehicle:
    """The plant's vehicle before the axes: the scenario's ``[plant] vehicle``, else the controller's."""
    sc = cached_scenario(scenario)
    return cached_vehicle(sc.plant_vehicle) if sc.plant_vehicle else nominal_vehicle(scenario, vehicle)


def merge_overrides(base: dict, over: dict) -> dict:
    """``over``'s ``[controller.*]`` tables on top of ``base``'s: tables merged key by key (nested tables such as
    ``nn1`` too), any other value replaced. New dicts; the inputs are not changed."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge_overrides(out[k], v)
        else:
            out[k] = v
    return out


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed, validated campaign (docs/campaigns.md).

    Attributes
    ----------
    name, description : the campaign's (``name``: letters, digits, ``.``, ``_``, ``-``; the default output is
        ``runs/campaign-<name>/``).
    source : the spec file (or what :func:`parse_spec` was told), for messages and the reproducing commands.
    scenario : a built-in scenario name or an absolute path to a scenario file.
    vehicle : the controller's (and the plant's nominal) vehicle, None: the scenario's.
    duration_s : each run's length (s).
    controllers : names of ``autopilot.core.controllers.CONTROLLERS``.
    actuators : ``thrusters`` (mixer and the plant's thrusters) or ``ideal`` (the plant gets the law's wrench).
    mode : ``grid`` or ``montecarlo``; ``cases_per_controller``: the spec's ``cases``, draws per controller
        (Monte-Carlo; None for a grid; not named ``cases``, which is the method that expands the spec);
        ``seed``: the draws' seed.
    axes : the varied axes, in the canonical order of :data:`autopilot.campaign.axes.AXES`.
    controller_overrides : the spec's ``[controller.*]`` tables (a scenario's shape and meaning), applied on top
        of the scenario's own.
    threshold_m : the success threshold on the true position error over the last half (m); None: the
        "left the path" threshold of :func:`autopilot.report.path_threshold_m` for each controller's floor.
    """

    name: str
    description: str
    source: str
    scenario: str
    vehicle: str | None
    duration_s: float
    controllers: tuple[str, ...]
    actuators: str
    mode: str
    cases_per_controller: int | None
    seed: int
    axes: tuple[Axis, ...]
    controller_overrides: dict = field(default_factory=dict)
    threshold_m: float | None = None

    def _overrides_for(self, controller: str) -> dict:
        """The spec's override tables that reach ``controller`` (``all`` and its own): another controller's
        gains are not in its key, so changing them re-runs only that controller's cases."""
        return {k: v for k, v in self.controller_overrides.items() if k in ("all", controller) and v}

    def _config(self, controller: str, values: dict, draw: int | None) -> dict:
        cfg = {"scenario": self.scenario, "vehicle": self.vehicle, "controller": controller,
               "actuators": self.actuators, "duration_s": self.duration_s,
               "overrides": self._overrides_for(controller), "success_threshold_m": self.threshold_m,
               "axes": values}
        if draw is not None:
            cfg["draw"] = draw
        return cfg

    def _normalise(self, values: dict, rate_hz: float) -> dict:
        v = dict(values)
        if "delay_s" in v:
            v["delay_s"] = round_delay(v["delay_s"], rate_hz)
        if v.get("thruster") == NO_THRUSTER:
            v["thruster_gain"] = 1.0  # no weak thruster: its gain changes nothing
        return v

    def draws(self) -> list[dict]:
        """The axis values of each case of one controller (the same for every controller), in order."""
        rate = cached_scenario(self.scenario).rate_hz
        if self.mode == "grid":
            names = [a.name for a in self.axes]
            out = [dict(zip(names, combo)) for combo in itertools.product(*(a.values for a in self.axes))]
        else:
            import numpy as np

            cols: dict[str, list] = {}
            for a in self.axes:
                rng = np.random.default_rng(np.random.SeedSequence([self.seed, zlib.crc32(a.name.encode())]))
                n = self.cases_per_controller
                if a.values is not None:
                    cols[a.name] = [a.values[int(i)] for i in rng.integers(0, len(a.values), size=n)]
                elif AXES[a.name].kind == "int":
                    cols[a.name] = [int(i) for i in rng.integers(int(a.range[0]), int(a.range[1]) + 1, size=n)]
                else:
                    cols[a.name] = [float(x) for x in rng.uniform(a.range[0], a.range[1], size=n)]
            out = [{name: cols[name][i] for name in cols} for i in range(self.cases_per_controller)]
        return [self._normalise(v, rate) for v in out]

    def cases(self) -> list[Case]:
        """Every case, deterministically: for each controller (the spec's order), each draw or grid point.
        A grid point equal to an earlier one (after rounding the delay to periods, or a gain of no thruster)
        is kept once."""
        draws = self.draws()
        out: list[Case] = []
        seen: set[str] = set()
        for controller in self.controllers:
            for i, values in enumerate(draws):
                cfg = self._config(controller, values, i if self.mode == "montecarlo" else None)
                key = config_key(cfg)
                if key in seen:
                    continue
                seen.add(key)
                out.append(Case(key=key, index=len(out), controller=controller, config=cfg))
        return out

    def with_overrides(self, controller_overrides: dict) -> "CampaignSpec":
        """The same cases with other gains: ``controller_overrides`` (``[controller.*]`` tables) on top of the
        spec's own (merged as on a scenario's). The keys change for the controllers they reach."""
        merged = merge_overrides(self.controller_overrides, controller_overrides)
        _check_overrides(merged, self.source, self.scenario, self.vehicle, self.controllers)
        return dataclasses.replace(self, controller_overrides=merged)

    def column_names(self) -> list[str]:
        """The configuration columns of a result row (after ``key``), in order."""
        cols = ["controller", "scenario", "vehicle", "actuators", "duration_s"]
        if self.mode == "montecarlo":
            cols.append("draw")
        return cols + [a.name for a in self.axes] + ["overrides", "success_threshold_m"]


# ------------------------------------------------------------------ parsing


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign TOML file (relative scenario and vehicle paths are the file's neighbours)."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the campaign spec: {exc.strerror}") from None
    return parse_spec(data, str(p), base_dir=p.resolve().parent)


def _resolve_ref(t: Table, key: str, base_dir: Path | None) -> str:
    """A scenario or vehicle: a built-in name as it is, a path (``.toml`` or with a ``/``) made absolute."""
    text = t.str(key)
    if text.endswith(".toml") or "/" in text:
        p = Path(text).expanduser()
        if not p.is_absolute():
            p = (base_dir or Path.cwd()) / p
        return str(p.resolve())
    return text


def _is_jsonable(v) -> bool:
    if isinstance(v, dict):
        return all(isinstance(k, str) and _is_jsonable(x) for k, x in v.items())
    if isinstance(v, list):
        return all(_is_jsonable(x) for x in v)
    if isinstance(v, float):
        return math.isfinite(v)
    return isinstance(v, (str, int, bool))


def _check_overrides(over: dict, source: str, scenario: str, vehicle: str | None, controllers) -> None:
    """Each controller built with the merged overrides on the nominal vehicle: a bad gain is an error now,
    naming the spec file and the field (``controller.NAME.FIELD``), not a failed case later."""
    from autopilot.core.controllers import OverrideError, make_controller
    from autopilot.pipeline import model_of

    for sec, tab in over.items():
        if sec not in _OVERRIDE_SECTIONS:
            raise ConfigError(f"{source}: controller.{sec}: unknown controller section (known: "
                              f"{', '.join(_OVERRIDE_SECTIONS)})")
        if not isinstance(tab, dict):
            raise ConfigError(f"{source}: controller.{sec}: expected a table of gains, e.g. [controller.{sec}] "
                              "lambda1 = 50.0")
        if not _is_jsonable(tab):
            raise ConfigError(f"{source}: controller.{sec}: gains must be numbers, strings, booleans, lists or "
                              "tables (no dates, no NaN)")
    sc = cached_scenario(scenario)
    model = model_of(nominal_vehicle(scenario, vehicle))
    merged = merge_overrides(sc.controller, over)
    for name in controllers:
        try:
            make_controller(name, model, 1.0 / sc.rate_hz, merged, source=source, seed=sc.seed)
        except OverrideError as exc:
            raise ConfigError(f"{exc} (applied on top of the scenario's [controller] tables)") from None


def _axis(a: Table, name: str, mode: str, thruster_names: tuple[str, ...]) -> Axis:
    d = AXES[name]
    if not isinstance(a.data[name], dict):
        raise a.error(name, f"expected a table: [axes.{name}] with values = [...] or range = [lo, hi] "
                            f"(got {a.data[name]!r})")
    t = a.sub(name)
    has_v, has_r = t.raw("values", None) is not None, t.raw("range", None) is not None  # (both known fields)
    if has_v == has_r:
        raise t.error("values", "give exactly one of values = [...] (a grid's points, or a Monte-Carlo's choices) "
                                "or range = [lo, hi] (Monte-Carlo, uniform)")
    rng_text = f"[{d.lo:g}, {d.hi:g}]" if d.lo is not None else ""
    if has_r:
        if mode == "grid":
            raise t.error("range", "a grid takes values = [...] (mode = \"montecarlo\" draws from a range)")
        if d.kind == "choice":
            raise t.error("range", f"{name} takes values = [names] (thruster names, \"all\" or \"none\")")
        if d.kind == "int":
            raw = t.raw("range")
            if (not isinstance(raw, list) or len(raw) != 2
                    or not all(isinstance(x, int) and not isinstance(x, bool) for x in raw)):
                raise t.error("range", f"expected two integers [lo, hi], got {raw!r}")
            lo, hi = raw
            if not d.lo <= lo <= hi <= d.hi:
                raise t.error("range", f"{raw!r} out of range (lo <= hi, both in [0, {int(d.hi)}])")
            t.check_unknown()
            return Axis(name, range=(int(lo), int(hi)))
        lo, hi = t.vector("range", 2, lo=d.lo, hi=d.hi)
        if not lo <= hi:
            raise t.error("range", f"[{lo!r}, {hi!r}]: lo must not exceed hi")
        t.check_unknown()
        return Axis(name, range=(lo, hi))
    raw = t.raw("values")
    if not isinstance(raw, list) or not raw:
        raise t.error("values", f"expected a non-empty list, got {raw!r}")
    vals: list = []
    for i, x in enumerate(raw):
        where = f"values[{i}]"
        if d.kind == "choice":
            if not isinstance(x, str):
                raise t.error(where, f"expected a thruster name, \"all\" or \"none\", got {x!r}")
            if x == "all":
                vals.extend(thruster_names)
                continue
            if x != NO_THRUSTER and x not in thruster_names:
                raise t.error(where, f"{x!r}: no such thruster on the plant's vehicle (known: "
                                     f"{', '.join(thruster_names) or 'none'}; or \"all\", \"none\")")
            vals.append(x)
        elif d.kind == "int":
            if isinstance(x, bool) or not isinstance(x, int) or not d.lo <= x <= d.hi:
                raise t.error(where, f"expected an integer in [0, {int(d.hi)}], got {x!r}")
            vals.append(int(x))
        else:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                raise t.error(where, f"expected a number, got {x!r}")
            if not d.lo <= float(x) <= d.hi:
                raise t.error(where, f"{x!r} out of range (allowed {rng_text})")
            vals.append(float(x))
    if len(set(vals)) != len(vals):
        raise t.error("values", f"{raw!r} lists a value twice")
    t.check_unknown()
    return Axis(name, values=tuple(vals))


def _axis_needs(axes: dict[str, Axis], a: Table, sc: Scenario, actuators: str) -> None:
    """What an axis needs of the scenario, the actuators or another axis (else it would silently do nothing)."""
    def nonzero(ax: Axis) -> bool:
        return any(v != 0 for v in ax.values) if ax.values is not None else ax.range[1] > 0

    pairs = (("thruster", "thruster_gain"), ("thruster_gain", "thruster"), ("current_dir_deg", "current_mps"),
             ("start_bearing_deg", "start_offset_m"))
    for name, other in pairs:
        if name in axes and other not in axes:
            raise a.error(name, f"needs [axes.{other}] too")
    for other in ("mass", "buoyancy"):
        if "mass_trimmed" in axes and other in axes:
            raise a.error("mass_trimmed", f"keeps the net weight by changing the buoyancy: it cannot be combined "
                                          f"with [axes.{other}] (use one or the other)")
    if "thruster" in axes and actuators != "thrusters":
        raise a.error("thruster", "a weak thruster needs actuators = \"thrusters\" (ideal actuators have none)")
    for name in ("damping", "cob"):
        if name in axes and sc.plant_profile != "realistic":
            raise a.error(name, f"the scenario's plant profile is {sc.plant_profile!r}, which has no "
                                f"{'damping' if name == 'damping' else 'restoring moment'}: the axis would change "
                                "nothing (use a scenario with [plant] profile = \"realistic\")")
    if "current_mps" in axes and nonzero(axes["current_mps"]) and sc.plant_profile != "realistic":
        raise a.error("current_mps", f"a current needs the plant's damping ([plant] profile = \"realistic\"; "
                                     f"{sc.source} has {sc.plant_profile!r})")
    if "disturbance" in axes and sc.disturbance != "table2":
        raise a.error("disturbance", f"{sc.source} has no disturbance ([disturbance] type = {sc.disturbance!r}): "
                                     "the scale would change nothing")
    if "noise" in axes and not any(dataclasses.astuple(sc.noise)):
        raise a.error("noise", f"{sc.source} has no sensor noise ([noise] levels all 0): the factor would change "
                               "nothing (use a scenario with noise, e.g. bluerov-helix)")


def parse_spec(data: dict, source: str, base_dir: Path | None = None) -> CampaignSpec:
    """Validate a campaign from a dict (a parsed TOML file; ``tune`` builds specs this way).

    Parameters
    ----------
    data : the spec's tables: ``[campaign]``, ``[axes.*]``, ``[success]``, ``[controller.*]``.
    source : what errors and reproducing commands name (the file, or a description).
    base_dir : where relative scenario and vehicle paths are (default: the working directory).
    """
    root = Table(data, source)
    c = root.sub("campaign", required=True)
    name = c.str("name")
    if not _NAME.match(name):
        raise c.error("name", f"{name!r}: letters, digits, '.', '_' and '-' only (it names runs/campaign-<name>/)")
    description = c.str("description", "")
    scenario = _resolve_ref(c, "scenario", base_dir)
    try:
        sc = cached_scenario(scenario)
    except ConfigError as exc:
        raise c.error("scenario", str(exc)) from None
    vehicle = _resolve_ref(c, "vehicle", base_dir) if c.raw("vehicle", None) is not None else None
    try:
        pveh = plant_base_vehicle(scenario, vehicle)
        nominal_vehicle(scenario, vehicle)
    except ConfigError as exc:
        raise c.error("vehicle", str(exc)) from None
    duration = c.float("duration_s", sc.duration_s, lo=0.0, lo_open=True, hi=1e6)
    raw_ctrl = c.raw("controllers", ["mlnn"])
    if not isinstance(raw_ctrl, list) or not raw_ctrl or not all(isinstance(x, str) for x in raw_ctrl):
        raise c.error("controllers", f"expected a non-empty list of names ({', '.join(CONTROLLERS)}), got {raw_ctrl!r}")
    for x in raw_ctrl:
        if x not in CONTROLLERS:
            raise c.error("controllers", f"{x!r}: unknown controller (known: {', '.join(CONTROLLERS)})")
    if len(set(raw_ctrl)) != len(raw_ctrl):
        raise c.error("controllers", f"{raw_ctrl!r} names a controller twice")
    actuators = c.str("actuators", "thrusters", choices=ACTUATORS)
    if actuators == "thrusters" and not pveh.thrusters:
        raise c.error("actuators", f"{pveh.source} has no [[thrusters]]: use actuators = \"ideal\"")
    mode = c.str("mode", "grid", choices=MODES)
    if mode == "montecarlo":
        cases = c.int("cases", lo=1, hi=MAX_CASES)
        seed = c.int("seed", 0, lo=0, hi=2 ** 63 - 1)
    else:
        for k in ("cases", "seed"):
            if c.has(k):
                raise c.error(k, "only for mode = \"montecarlo\" (a grid runs every combination of the values)")
        cases, seed = None, 0
    c.check_unknown()

    a = root.sub("axes")
    names = list(a.data)
    for n in names:
        if n not in AXES:
            raise a.error(n, f"unknown axis (known: {', '.join(AXES)})")
    thruster_names = tuple(t.name for t in pveh.thrusters)
    parsed = {n: _axis(a, n, mode, thruster_names) for n in AXES if n in a.data}
    _axis_needs(parsed, a, sc, actuators)
    axes = tuple(parsed.values())
    a.check_unknown()
    if mode == "grid":
        n_cases = len(raw_ctrl) * math.prod(len(ax.values) for ax in axes)
        if n_cases > MAX_CASES:
            raise a.error(names[0], f"the grid has {n_cases} cases (more than {MAX_CASES}): fewer values")

    s = root.sub("success")
    threshold = (s.float("max_pos_err_m", lo=0.0, lo_open=True, hi=1e3) if s.raw("max_pos_err_m", None) is not None
                 else None)
    s.check_unknown()

    ct = root.sub("controller")
    over = dict(ct.data)
    for k in over:
        ct.raw(k)
    root.check_unknown()
    _check_overrides(over, source, scenario, vehicle, raw_ctrl)
    return CampaignSpec(name=name, description=description, source=source, scenario=scenario, vehicle=vehicle,
                        duration_s=duration, controllers=tuple(raw_ctrl), actuators=actuators, mode=mode,
                        cases_per_controller=cases, seed=seed, axes=axes, controller_overrides=over,
                        threshold_m=threshold)
