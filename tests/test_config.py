"""Configuration: built-ins load; bad files give errors naming the file, the field and the range."""
import pytest

from auv.config.validate import ConfigError
from auv.config import builtin_scenarios, builtin_vehicles, load_scenario, load_vehicle
from autopilot.core.controllers import OverrideError, make_controller
from autopilot.pipeline import model_of


def test_builtins_load():
    assert {"paper", "bluerov"} <= set(builtin_vehicles())
    assert {"paper-helix", "paper-helix-noise", "paper-far-1", "paper-far-2", "paper-far-3"} <= set(builtin_scenarios())
    for v in builtin_vehicles():
        veh = load_vehicle(v)
        assert len(veh.thrusters) == (8 if v == "bluerov2-heavy" else 6)  # VECTORED_6DOF: 8 motors
    for s in builtin_scenarios():
        load_scenario(s)


def test_paper_vehicle_values():
    v = load_vehicle("paper")
    assert v.M[0] == pytest.approx(54.54 + 7.6e-3)
    assert v.net_weight_N == pytest.approx(54.54 * 9.81 - 53.4)


def test_far_start_is_mapped_to_ned():
    # Paper (z-up) [100, 20, −50] → NED [100, −20, 50].
    assert load_scenario("paper-far-2").initial.position_ned_m == (100.0, -20.0, 50.0)


def _write(tmp_path, text, name="bad.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_out_of_range_names_file_field_and_range(tmp_path):
    p = _write(tmp_path, '[scenario]\nname = "x"\nduration_s = -5\n')
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert "bad.toml" in msg and "scenario.duration_s" in msg and "allowed" in msg


def test_unknown_field_and_type_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"noise\.positon_m: unknown field"):
        load_scenario(_write(tmp_path, '[scenario]\nname = "x"\nduration_s = 5\n[noise]\npositon_m = 0.1\n'))
    with pytest.raises(ConfigError, match=r"vehicle\.mass_kg: expected a number"):
        load_vehicle(_write(tmp_path, '[vehicle]\nname = "v"\nmass_kg = "heavy"\ninertia_kgm2 = [1,1,1]\n', "v.toml"))
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_vehicle(_write(tmp_path, "[vehicle\n", "broken.toml"))
    with pytest.raises(ConfigError, match="unknown scenario"):
        load_scenario("no-such-scenario")


def test_controller_override_errors_name_the_field():
    model = model_of(load_vehicle("paper"))
    with pytest.raises(OverrideError, match=r"controller\.mlnn\.lambda9: unknown field"):
        make_controller("mlnn", model, 0.01, {"mlnn": {"lambda9": 1.0}}, source="s.toml")
    with pytest.raises(OverrideError, match=r"s\.toml: controller\.mlnn\.nn1: activation .relu."):
        make_controller("mlnn", model, 0.01, {"mlnn": {"nn1": {"activation": "relu"}}}, source="s.toml")
