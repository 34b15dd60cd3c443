"""``check``'s reading of the Lua route's parameters agrees with what thrusters.lua accepts.

Oracle: the script itself (tests/test_lua_script.py runs it): it compares NNT_SYSID as a number (255.5 is
nobody), rejects every command when NNT_TIMEOUT is outside 1..65535 ms or NNT_CHMASK outside 0..65535.
"""
import pytest

from auv.config import load_vehicle
from autopilot.routes.ardusub_lua import ArduSubLuaRoute
from autopilot.routes.base import ERROR, OK, CheckContext


def _findings(**over):
    route = ArduSubLuaRoute(load_vehicle("paper").thrusters, 1, 1, 255, 1.0)
    params = {"SCR_ENABLE": 1, "NNT_ENABLE": 1, **route.vehicle_setup()}
    params.update(over)
    out: dict[str, set] = {}
    for f in route.check_params(params, CheckContext(system_id=255)):
        out.setdefault(f.what, set()).add(f.level)
    return out


def test_the_route_setup_passes():
    f = _findings()
    assert f["NNT_SYSID"] == f["NNT_CHMASK"] == f["NNT_TIMEOUT"] == {OK}


@pytest.mark.parametrize("name, value", [("NNT_SYSID", 255.5), ("NNT_TIMEOUT", 0.5), ("NNT_TIMEOUT", 70000),
                                         ("NNT_CHMASK", 70000), ("NNT_CHMASK", 63.5)])
def test_values_the_script_rejects_are_errors(name, value):
    assert ERROR in _findings(**{name: value})[name]
