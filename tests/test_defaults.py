"""Default gains are written once: the class defaults are what ships, and the loader adds none of its own.

The homes: the law's gains are the defaults of ``LawConfig`` (``autopilot/core/law.py``), the values both
networks share those of ``NNConfig``, the filter's those of ``FilterConfig``, the PID's those of
``PIDConfig``; a scenario's defaults are the defaults of the ``Scenario`` dataclasses. Each test below
compares two things that could be edited apart: the code against the gains the README documents, the
controllers against the class defaults, the loader's tables against the controller's config classes,
the loader's results against the dataclass defaults, the built controllers against the scenario files.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import re
import tomllib
from pathlib import Path

import pytest

from auv.config import (
    _CONTROLLER_SECTIONS, _FILTER_KEYS, _FILTER_KINDS, _VELOCITY_BETWEEN_FIXES, HelixRef, Initial, NoiseLevels, Scenario,
    builtin_scenarios, load_scenario, load_vehicle, resolve,
)
from autopilot.core.controllers import CONTROLLERS, default_law_config, make_controller
from autopilot.core.estimator import FILTER_KINDS, VELOCITY_BETWEEN_FIXES, FilterConfig
from autopilot.core.law import LawConfig
from autopilot.core.nn import NNConfig
from autopilot.core.pid import CascadedPID, PIDConfig
from autopilot.pipeline import ControlPipeline, model_of

ROOT = Path(__file__).resolve().parents[1]
DT = 0.01
MODEL = model_of(load_vehicle("paper"))

# The shipped MLNN gains, as README.md states them ("Gains", "ν ≈ v̇2d", "The right inverse L", "NN sizes")
# and as the command filter was tuned (README, the far starts). Written here as the oracle: changing a
# shipped gain means changing it in LawConfig, here and in the README together.
SHIPPED = {
    "lambda1": 32.0, "lambda2": 3.0e4, "lambda3": 2000.0, "rho": (0.048, 0.0, 0.0),
    "t_ref_N": 1000.0, "w_ref_radps": 0.1, "nu_k": 100.0,
    "command_filter": True, "v2d_max": (1.0, 1.0, 10.0), "v2d_rate_max": (3.0, 3.0, 10.0), "seed": 0,
    "attitude_gain": (1.0, 1.0),
}
SHIPPED_NN = {
    "nn1": {"n_in": 3, "n_hidden": 3, "n_out": 3, "activation": "sigmoid", "gamma_w": 10.0, "gamma_v": 1.0,
            "w_max": 1e5, "v_max": 1e3, "a1": 20.0, "a2": 30.0, "zeta": (100.0, 100.0, 100.0),
            "varsigma": 0.1, "v_init_scale": 0.5, "leakage": "sigma", "leakage_gain": 1e-3},
    "nn2": {"n_in": 24, "n_hidden": 10, "n_out": 3, "activation": "sigmoid", "gamma_w": 5.0, "gamma_v": 0.5,
            "w_max": 1e5, "v_max": 1e3, "a1": 200.0, "a2": 300.0, "zeta": (50.0, 50.0, 50.0),
            "varsigma": 0.1, "v_init_scale": 0.5, "leakage": "sigma", "leakage_gain": 1e-3},
}


def test_law_class_defaults_are_the_shipped_gains():
    cfg = LawConfig()
    assert {k: getattr(cfg, k) for k in SHIPPED} == SHIPPED
    for net, want in SHIPPED_NN.items():
        assert dataclasses.asdict(getattr(cfg, net)) == want, net
    assert {f.name for f in dataclasses.fields(LawConfig)} == set(SHIPPED) | set(SHIPPED_NN)  # none unchecked


def _readme_number(text: str, symbol: str) -> float:
    """``SYMBOL = 32`` or ``SYMBOL = 3·10⁴`` in the README's gains line, as a float."""
    m = re.search(re.escape(symbol) + r" = ([0-9]+(?:\.[0-9]+)?)(?:·10([⁰¹²³⁴⁵⁶⁷⁸⁹]+))?", text)
    assert m is not None, f"README.md states no {symbol} = … in its gains line"
    exp = m.group(2)
    return float(m.group(1)) * (10.0 ** int(exp.translate(str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹", "0123456789"))) if exp else 1.0)


def test_readme_states_the_class_defaults():
    """The README's "Gains." paragraph against LawConfig(): a gain edited in one of them alone fails here."""
    text = (ROOT / "README.md").read_text()
    start = text.index("**Gains.**")
    line = text[start:text.index("\n*", start)]
    cfg = LawConfig()
    pairs = {"λ1": cfg.lambda1, "λ2": cfg.lambda2, "λ3": cfg.lambda3, "Γ_W1": cfg.nn1.gamma_w,
             "Γ_V1": cfg.nn1.gamma_v, "Γ_W2": cfg.nn2.gamma_w, "Γ_V2": cfg.nn2.gamma_v, "ς": cfg.nn1.varsigma}
    for symbol, value in pairs.items():
        assert _readme_number(line, symbol) == value, symbol
    rho = re.search(r"ρ = \[([^\]]*)\]", line)
    assert rho is not None and tuple(float(v) for v in rho.group(1).split(",")) == cfg.rho
    radii = re.search(r"switching radii ([0-9]+)/([0-9]+) and ([0-9]+)/([0-9]+)", line)
    assert radii is not None
    assert tuple(float(v) for v in radii.groups()) == (cfg.nn1.a1, cfg.nn1.a2, cfg.nn2.a1, cfg.nn2.a2)


def test_nn_defaults_are_exactly_what_both_shipped_networks_share():
    """An NNConfig field has a default iff the two shipped networks agree on it, and the default is that value."""
    nn1, nn2 = LawConfig().nn1, LawConfig().nn2
    for f in dataclasses.fields(NNConfig):
        shared = getattr(nn1, f.name) == getattr(nn2, f.name)
        has_default = f.default is not dataclasses.MISSING
        assert has_default == shared, f.name
        if has_default:
            assert f.default == getattr(nn1, f.name), f.name


def test_controllers_fly_the_class_defaults():
    assert default_law_config("mlnn") == LawConfig()
    law = make_controller("mlnn", MODEL, DT, seed=7)
    assert law.cfg == dataclasses.replace(LawConfig(), seed=7)
    base = LawConfig()
    for name, div in (("slnn-l", 1.0), ("slnn-s", 10.0)):  # README "Baselines": the MLNN's Γ_W, and 10x smaller
        cfg = default_law_config(name)
        assert cfg.nn1.gamma_w == base.nn1.gamma_w / div and cfg.nn2.gamma_w == base.nn2.gamma_w / div
        assert cfg.nn1.gamma_v == cfg.nn2.gamma_v == 0.0  # V̂ fixed
        back = dataclasses.replace(cfg, nn1=base.nn1, nn2=base.nn2)
        assert back == base, f"{name} differs from the MLNN in more than Γ"
        assert dataclasses.replace(cfg.nn1, gamma_w=base.nn1.gamma_w, gamma_v=base.nn1.gamma_v) == base.nn1
        assert dataclasses.replace(cfg.nn2, gamma_w=base.nn2.gamma_w, gamma_v=base.nn2.gamma_v) == base.nn2


def test_pid_uses_the_law_error_definitions_and_its_class_defaults():
    pid = make_controller("pid", MODEL, DT)
    assert pid.cfg == PIDConfig()
    assert pid._lambda1 == LawConfig().lambda1 and tuple(pid._rho) == LawConfig().rho
    # CascadedPID's own keyword defaults repeat λ1 and ρ (autopilot/core/pid.py): while they exist they must
    # not drift (make_controller always passes them, so dropping the defaults would end the repetition).
    params = inspect.signature(CascadedPID).parameters
    for key, want in (("lambda1", LawConfig().lambda1), ("rho", LawConfig().rho)):
        default = params[key].default
        assert default is inspect.Parameter.empty or (tuple(default) if key == "rho" else default) == want, key


def test_loader_tables_match_the_controller_config_classes():
    """auv.config imports no controller code, so its lists of sections, filter keys and kinds are checked here."""
    assert set(_CONTROLLER_SECTIONS) == {"all", *CONTROLLERS} and len(_CONTROLLER_SECTIONS) == len(CONTROLLERS) + 1
    assert {k: t.__name__ for k, t in _FILTER_KEYS.items()} == {f.name: f.type for f in dataclasses.fields(FilterConfig)}
    assert tuple(_FILTER_KINDS) == tuple(FILTER_KINDS)
    assert tuple(_VELOCITY_BETWEEN_FIXES) == tuple(VELOCITY_BETWEEN_FIXES)


def _minimal(tmp_path) -> Scenario:
    p = tmp_path / "minimal.toml"
    p.write_text('[scenario]\nname = "minimal"\nduration_s = 1.0\n')
    return load_scenario(str(p))


def test_loader_defaults_are_the_dataclass_defaults(tmp_path):
    sc = _minimal(tmp_path)
    assert sc.reference == HelixRef() and sc.noise == NoiseLevels() and sc.initial == Initial()
    assert HelixRef().omega_radps == math.pi / 300.0  # the paper's helix: one turn in 600 s
    for f in dataclasses.fields(Scenario):
        if f.default is not dataclasses.MISSING:
            assert getattr(sc, f.name) == f.default, f.name
        elif f.default_factory is not dataclasses.MISSING:
            assert getattr(sc, f.name) == f.default_factory(), f.name
    # A start at rest defaults to thrusters off (the one default that depends on another key).
    p = tmp_path / "rest.toml"
    p.write_text('[scenario]\nname = "rest"\nduration_s = 1.0\n[initial]\nvelocity = "rest"\n')
    assert load_scenario(str(p)).initial.thrusters == "off"


def test_a_scenario_without_gains_flies_the_class_defaults(tmp_path):
    sc = _minimal(tmp_path)
    pipe = ControlPipeline(load_vehicle(sc.vehicle), sc, "mlnn", DT, actuators="thrusters")
    assert pipe.law.cfg == dataclasses.replace(LawConfig(), seed=sc.seed)
    assert pipe.filter.cfg == FilterConfig()


def _expected(base, over: dict):
    """``base`` with the TOML table ``over`` written into it (a second formulation of the override rule)."""
    changes = {}
    for key, val in over.items():
        cur = getattr(base, key)
        if isinstance(val, dict):
            changes[key] = _expected(cur, val)
        elif isinstance(cur, tuple):
            changes[key] = tuple(float(v) for v in val)
        else:
            changes[key] = type(cur)(val)
    return dataclasses.replace(base, **changes)


def _check_keeps_its_gains(name: str) -> None:
    raw = tomllib.loads(resolve(name, "scenario").read_text()).get("controller", {})
    sc = load_scenario(name)
    for ctrl in ("mlnn", "slnn-s", "slnn-l"):
        want = _expected(_expected(default_law_config(ctrl), raw.get("all", {})), raw.get(ctrl, {}))
        got = make_controller(ctrl, MODEL, DT, sc.controller, source=sc.source, seed=sc.seed).cfg
        assert got == dataclasses.replace(want, seed=sc.seed), (name, ctrl)
    pid = make_controller("pid", MODEL, DT, sc.controller, source=sc.source)
    assert pid.cfg == _expected(PIDConfig(), raw.get("pid", {}))
    law_all = _expected(LawConfig(), raw.get("all", {}))
    assert pid._lambda1 == law_all.lambda1 and tuple(pid._rho) == law_all.rho


@pytest.mark.parametrize("name", builtin_scenarios())
def test_scenario_files_keep_the_gains_they_set(name):
    """Each built-in scenario's law = the class defaults with exactly the file's [controller.*] values written in."""
    _check_keeps_its_gains(name)


def test_every_kind_of_controller_table_is_kept(tmp_path):
    """The built-ins set only [controller.all]: a file with per-controller tables too, nested and tuple values."""
    p = tmp_path / "gains.toml"
    p.write_text('[scenario]\nname = "gains"\nduration_s = 1.0\n'
                 '[controller.all]\nlambda3 = 700\nrho = [0.1, 0, 0]\n[controller.all.nn2]\ngamma_w = 2.0\n'
                 '[controller.mlnn]\nnu_k = 50.0\n[controller.mlnn.nn1]\nzeta = [1, 2, 3]\n'
                 '[controller.slnn-s]\ncommand_filter = false\n[controller.pid]\nkp_pos = 0.5\n')
    _check_keeps_its_gains(str(p))
    assert make_controller("mlnn", MODEL, DT, load_scenario(str(p)).controller).cfg.nn1.zeta == (1.0, 2.0, 3.0)


def test_lag_compensation_can_be_turned_off_in_the_scenario(tmp_path):
    """``[controller] lag_compensation = false``: no lag inverse in the pipeline, and the schedule's loop model
    takes the lag as it is; a value that is not a boolean is refused naming the field."""
    import pytest

    from auv.config import load_vehicle
    from auv.config.validate import ConfigError
    from autopilot.pipeline import ControlPipeline

    src = (ROOT / "auv" / "config" / "scenarios" / "paper-helix.toml").read_text()
    off = tmp_path / "off.toml"
    off.write_text(src + "\n[controller]\nlag_compensation = false\n")
    sc = load_scenario(str(off))
    assert sc.lag_compensation is False and load_scenario("paper-helix").lag_compensation is True
    veh = load_vehicle("paper")
    on_pipe = ControlPipeline(veh, load_scenario("paper-helix"), "mlnn", 0.01, actuators="thrusters")
    off_pipe = ControlPipeline(veh, sc, "mlnn", 0.01, actuators="thrusters")
    assert on_pipe.lag is not None and off_pipe.lag is None
    assert off_pipe.schedule_request(0.0).timing.lag_compensation is False
    assert on_pipe.schedule_request(0.0).timing.lag_compensation is True
    bad = tmp_path / "bad.toml"
    bad.write_text(src + '\n[controller]\nlag_compensation = "no"\n')
    with pytest.raises(ConfigError, match="lag_compensation"):
        load_scenario(str(bad))
