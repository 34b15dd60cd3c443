"""Campaign specs: parsed, validated (each bad field named with its file), expanded into the expected cases.

Nothing here runs a simulation: the cases' counts, their determinism, their keys (stable: the documented
SHA-256 of the canonical JSON; distinct), the Monte-Carlo draws (within their ranges, paired across
controllers, each axis on its own stream) and the overrides' effect on the keys.
"""
import copy
import hashlib
import json
import math

import pytest

from auv.config.validate import ConfigError
from autopilot.campaign.axes import AXES
from autopilot.campaign.spec import CONTROLLERS, config_key, load_spec, parse_spec

BASE = {
    "campaign": {"name": "t", "scenario": "bluerov-helix", "duration_s": 1.0, "controllers": ["mlnn", "pid"],
                 "mode": "montecarlo", "cases": 50, "seed": 11},
    "axes": {"mass": {"range": [0.7, 1.3]}, "delay_s": {"range": [0.0, 0.05]},
             "thruster": {"values": ["none", "all"]}, "thruster_gain": {"range": [0.0, 1.0]},
             "seed": {"range": [0, 1000]}, "noise": {"values": [0.5, 2.0]}},
}
BLUEROV_THRUSTERS = ("surge_port", "surge_starboard", "heave_front_port", "heave_front_starboard", "heave_rear_port",
                     "heave_rear_starboard")


def spec_of(changes=None, drop=(), data=None):
    d = copy.deepcopy(data or BASE)
    for path in drop:
        *head, last = path.split(".")
        t = d
        for k in head:
            t = t[k]
        del t[last]
    for path, value in (changes or {}).items():
        *head, last = path.split(".")
        t = d
        for k in head:
            t = t.setdefault(k, {})
        t[last] = value
    return parse_spec(d, "/specs/t.toml")


def test_the_controllers_a_spec_may_name_are_the_controllers():
    from autopilot.core.controllers import CONTROLLERS as REAL

    assert CONTROLLERS == REAL


def test_a_spec_file_is_read_with_its_defaults(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[campaign]\nname = "x"\nscenario = "paper-helix"\n[axes.mass]\nvalues = [0.8, 1.2]\n')
    s = load_spec(f)
    assert (s.name, s.scenario, s.vehicle, s.source) == ("x", "paper-helix", None, str(f))
    assert s.duration_s == 600.0  # the scenario's
    assert s.controllers == ("mlnn",) and s.actuators == "thrusters" and s.mode == "grid"
    assert s.cases_per_controller is None and s.threshold_m is None and s.controller_overrides == {}
    assert [c.config["axes"] for c in s.cases()] == [{"mass": 0.8}, {"mass": 1.2}]


def test_a_relative_scenario_path_is_the_spec_files_neighbour(tmp_path):
    from auv.config import SCENARIO_DIR

    (tmp_path / "mine.toml").write_text((SCENARIO_DIR / "paper-helix.toml").read_text())
    (tmp_path / "s.toml").write_text('[campaign]\nname = "x"\nscenario = "mine.toml"\n')
    assert load_spec(tmp_path / "s.toml").scenario == str((tmp_path / "mine.toml").resolve())


def test_a_file_that_is_not_toml_is_named(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[campaign\n")
    with pytest.raises(ConfigError, match=f"{f}: not valid TOML"):
        load_spec(f)


BAD = [
    ({"campaign.name": "a b"}, (), "campaign.name"),
    ({"campaign.scenario": "no-such-scenario"}, (), "campaign.scenario"),
    ({"campaign.vehicle": "no-such-vehicle"}, (), "campaign.vehicle"),
    ({"campaign.duration_s": -1.0}, (), "campaign.duration_s"),
    ({"campaign.controllers": ["mlnn", "lqr"]}, (), "campaign.controllers"),
    ({"campaign.controllers": ["pid", "pid"]}, (), "campaign.controllers"),
    ({"campaign.actuators": "jets"}, (), "campaign.actuators"),
    ({"campaign.mode": "random"}, (), "campaign.mode"),
    ({}, ("campaign.cases",), "campaign.cases"),
    ({"campaign.cases": 0}, (), "campaign.cases"),
    ({"campaign.colour": "red"}, (), "campaign.colour"),
    ({"axes.gravity": {"values": [1.0]}}, (), "axes.gravity"),
    ({"axes.mass": [0.7, 1.3]}, (), "axes.mass"),
    ({"axes.mass": {"range": [0.7, 30.0]}}, (), "axes.mass.range[1]"),
    ({"axes.mass": {"range": [1.3, 0.7]}}, (), "axes.mass.range"),
    ({"axes.mass": {"range": [0.7, 1.3], "values": [1.0]}}, (), "axes.mass.values"),
    ({"axes.mass": {"range": [0.7, 1.3], "step": 0.1}}, (), "axes.mass.step"),
    ({"axes.mass": {"values": []}}, (), "axes.mass.values"),
    ({"axes.mass": {"values": [1.0, "heavy"]}}, (), "axes.mass.values[1]"),
    ({"axes.mass": {"values": [1.0, 1.0]}}, (), "axes.mass.values"),
    ({"axes.thruster": {"values": ["none", "propeller"]}}, (), "axes.thruster.values[1]"),
    ({}, ("axes.thruster_gain",), "axes.thruster"),
    ({"axes.seed": {"range": [0.5, 10]}}, (), "axes.seed.range"),
    ({"axes.current_dir_deg": {"range": [0, 90]}}, (), "axes.current_dir_deg"),
    ({"success.max_pos_err_m": 0.0}, (), "success.max_pos_err_m"),
    ({"success.when": "always"}, (), "success.when"),
    ({"controller.mlnn": {"lambda9": 1.0}}, (), "controller.mlnn.lambda9"),
    ({"controller.lqr": {"q": 1.0}}, (), "controller.lqr"),
    ({"plots": {"dpi": 90}}, (), "plots"),
]


@pytest.mark.parametrize("changes, drop, field", BAD, ids=[b[2] + (":missing" if b[1] else "") for b in BAD])
def test_a_bad_field_is_named_with_the_file(changes, drop, field):
    with pytest.raises(ConfigError) as info:
        spec_of(changes, drop)
    msg = str(info.value)
    assert msg.startswith("/specs/t.toml: ") and f" {field}" in msg, msg


def test_the_grid_and_the_montecarlo_keys_do_not_mix():
    grid = {"campaign": {"name": "g", "scenario": "bluerov-helix", "mode": "grid"},
            "axes": {"mass": {"range": [0.7, 1.3]}}}
    with pytest.raises(ConfigError, match="axes.mass.range: a grid takes values"):
        parse_spec(grid, "g.toml")
    grid["axes"]["mass"] = {"values": [1.0]}
    grid["campaign"]["cases"] = 3
    with pytest.raises(ConfigError, match="campaign.cases: only for mode"):
        parse_spec(grid, "g.toml")


@pytest.mark.parametrize("scenario, axis, value, says", [
    ("paper-helix", "current_mps", {"range": [0.0, 0.1]}, "realistic"),  # the paper profile has no damping
    ("paper-helix", "damping", {"values": [0.7]}, "no damping"),
    ("paper-helix", "cob", {"values": [0.7]}, "restoring moment"),
    ("paper-helix", "noise", {"values": [2.0]}, "no sensor noise"),
])
def test_an_axis_that_would_change_nothing_is_refused(scenario, axis, value, says):
    d = {"campaign": {"name": "x", "scenario": scenario, "mode": "montecarlo", "cases": 2}, "axes": {axis: value}}
    with pytest.raises(ConfigError, match=f"axes.{axis}: .*{says}"):
        parse_spec(d, "x.toml")


def test_a_weak_thruster_needs_thrusters():
    with pytest.raises(ConfigError, match="axes.thruster: .*actuators"):
        spec_of({"campaign.actuators": "ideal"})


def test_a_grid_is_the_product_of_its_values_with_equal_points_kept_once():
    d = {"campaign": {"name": "g", "scenario": "bluerov-helix", "duration_s": 1.0, "controllers": ["mlnn", "pid"]},
         "axes": {"mass": {"values": [0.7, 1.0, 1.3]}, "thruster": {"values": ["none", "surge_port"]},
                  "thruster_gain": {"values": [0.0, 0.5]}, "delay_s": {"values": [0.0, 0.004, 0.02]}}}
    cases = parse_spec(d, "g.toml").cases()
    # per controller: 3 masses × (none + surge_port × 2 gains) × (0 s, 0.02 s): 0.004 s is 0 whole 10 ms periods
    assert len(cases) == 2 * 3 * 3 * 2
    assert [c.index for c in cases] == list(range(len(cases)))
    assert [c.controller for c in cases] == ["mlnn"] * 18 + ["pid"] * 18
    assert {c.config["axes"]["delay_s"] for c in cases} == {0.0, 0.02}
    none = [c.config["axes"] for c in cases if c.config["axes"]["thruster"] == "none"]
    assert len(none) == 2 * 3 * 2 and all(v["thruster_gain"] == 1.0 for v in none)
    # "all" names every thruster of the plant's vehicle
    d["axes"]["thruster"] = {"values": ["all"]}
    assert {c.config["axes"]["thruster"] for c in parse_spec(d, "g.toml").cases()} == set(BLUEROV_THRUSTERS)


def test_the_montecarlo_draws_stay_in_their_ranges():
    s = spec_of()
    cases = s.cases()
    assert len(cases) == 2 * 50
    mlnn = [c.config for c in cases if c.controller == "mlnn"]
    assert [c["draw"] for c in mlnn] == list(range(50))
    v = {name: [c["axes"][name] for c in mlnn] for name in mlnn[0]["axes"]}
    assert set(v) == {"mass", "delay_s", "thruster", "thruster_gain", "seed", "noise"}
    assert all(0.7 <= x <= 1.3 for x in v["mass"])
    assert max(v["mass"]) - min(v["mass"]) > 0.5 * 0.6  # 50 uniform draws spread over the range (seeded)
    assert all(0.0 <= x <= 0.05 and abs(x * 100 - round(x * 100)) < 1e-9 for x in v["delay_s"])  # whole periods
    assert all(isinstance(x, int) and 0 <= x <= 1000 for x in v["seed"])
    assert set(v["noise"]) == {0.5, 2.0}
    assert set(v["thruster"]) <= {"none", *BLUEROV_THRUSTERS} and "none" in v["thruster"]
    for name, gain in zip(v["thruster"], v["thruster_gain"]):
        assert gain == 1.0 if name == "none" else 0.0 <= gain <= 1.0
    # paired: draw i is the same plant for every controller
    pid = [c.config for c in cases if c.controller == "pid"]
    assert [c["axes"] for c in pid] == [c["axes"] for c in mlnn]


def test_the_cases_are_deterministic_and_their_keys_distinct():
    a, b = spec_of().cases(), spec_of().cases()
    assert [(c.key, c.config) for c in a] == [(c.key, c.config) for c in b]
    assert len({c.key for c in a}) == len(a)
    c = a[7]
    canonical = json.dumps(c.config, sort_keys=True, separators=(",", ":"))
    assert c.key == config_key(c.config) == hashlib.sha256(canonical.encode()).hexdigest()[:16]
    assert spec_of({"campaign.seed": 12}).cases()[7].key != c.key  # another seed, other draws


def test_a_key_is_pinned():
    """The key of a fixed configuration never changes (a resumed campaign matches its rows on it)."""
    cfg = {"scenario": "bluerov-helix", "vehicle": None, "controller": "mlnn", "actuators": "thrusters",
           "duration_s": 600.0, "overrides": {}, "success_threshold_m": None, "axes": {"mass": 1.3}, "draw": 0}
    assert config_key(cfg) == "d8146a0cce26df4a"


def test_adding_an_axis_leaves_the_other_axes_draws_alone():
    before = spec_of().draws()
    after = spec_of({"axes.inertia": {"range": [0.7, 1.3]}}).draws()
    assert [{k: v for k, v in d.items() if k != "inertia"} for d in after] == before
    assert all(0.7 <= d["inertia"] <= 1.3 for d in after)


def test_overrides_change_the_keys_of_the_controllers_they_reach():
    s = spec_of()
    t = s.with_overrides({"mlnn": {"lambda1": 40.0}})
    assert t.controller_overrides == {"mlnn": {"lambda1": 40.0}}
    assert [c.config["axes"] for c in t.cases()] == [c.config["axes"] for c in s.cases()]  # same cases
    for a, b in zip(s.cases(), t.cases()):
        assert (a.key != b.key) == (a.controller == "mlnn")
        assert b.config["overrides"] == ({"mlnn": {"lambda1": 40.0}} if b.controller == "mlnn" else {})
    u = t.with_overrides({"all": {"lambda2": 1200.0}, "mlnn": {"nn1": {"gamma_w": 5.0}}})
    assert u.controller_overrides == {"mlnn": {"lambda1": 40.0, "nn1": {"gamma_w": 5.0}}, "all": {"lambda2": 1200.0}}
    assert all(a.key != b.key for a, b in zip(t.cases(), u.cases()))
    with pytest.raises(ConfigError, match="controller.pid.kp_nope"):
        s.with_overrides({"pid": {"kp_nope": 1.0}})


def test_every_axis_has_a_range_and_a_meaning():
    for a in AXES.values():
        assert a.kind in ("scale", "value", "int", "choice") and a.doc
        if a.kind != "choice":
            assert a.lo is not None and a.hi is not None and a.lo < a.hi and math.isfinite(a.hi)
