"""Our MAVLink identity per route (autopilot/gcs/identity.py).

Oracles: the firmware rules the scheme rests on, restated here from ArduPilot's and PX4's source (cited in
docs/ground-station.md) and from the HIL plant's ArduSub emulation (hil_plant/firmware/ardusub.py, which the
routes' tests fly): a scheme is right if the emulated firmware accepts what the route sends from the ids chosen."""
import pytest

from auv.wire.mavlink import mavlink2
from autopilot.gcs.identity import (ERROR, INFO, OK, WARN, ROUTE_FIRMWARE, collisions,
                                    gcs_sysid_of, our_identity)
from autopilot.routes.registry import ROUTE_NAMES

AP, PX4 = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink2.MAV_AUTOPILOT_PX4
GCS = mavlink2.MAV_TYPE_GCS


def test_every_route_has_a_scheme():
    assert set(ROUTE_FIRMWARE) == set(ROUTE_NAMES)


@pytest.mark.parametrize("route", ["hil", "ardusub-servo", "ardusub-lua", "px4-actuator", "can"])
def test_default_is_the_vehicles_system_and_the_onboard_computer(route):
    i = our_identity(route, 7, AP if route.startswith("ardusub") else PX4)
    assert i.ids == (7, 191) == (7, mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER)
    assert not i.shares_gcs_sysid and not i.explicit and not i.warnings
    assert any("component 191" in r for r in i.reasons)


def test_ardusub_rc_speaks_as_the_ground_stations_system():
    assert our_identity("ardusub-rc", 1, AP).ids == (255, 191)  # before the parameters: ArduPilot's default
    assert our_identity("ardusub-rc", 1, AP, {"SYSID_MYGCS": 200.0}).ids == (200, 191)
    assert our_identity("ardusub-rc", 1, AP, {"MAV_GCS_SYSID": 250.0, "MAV_GCS_SYSID_HI": 255.0}).ids == (250, 191)
    i = our_identity("ardusub-rc", 1, AP)
    assert i.shares_gcs_sysid and any("handle_rc_channels_override" in r for r in i.reasons)


def test_the_emulated_ardusub_accepts_what_each_route_sends_from_the_chosen_id():
    """hil_plant/firmware/ardusub.py's rules (SYSID_MYGCS for RC overrides, NNT_SYSID for the script): the
    scheme's id passes them with the defaults the route's vehicle setup writes."""
    from types import SimpleNamespace

    from hil_plant.firmware.ardusub import ArduSubFirmware
    from hil_plant.firmware.params import ParamTable
    from autopilot.routes.registry import make_route
    from tests.test_autopilot_bad_input import VEH

    def emulated_is_gcs(params, sysid):
        return ArduSubFirmware.is_gcs(SimpleNamespace(p=lambda n, d=None: params.get(n, d)), sysid)

    for over in ({}, {"SYSID_MYGCS": 200.0}, {"MAV_GCS_SYSID": 250.0, "MAV_GCS_SYSID_HI": 255.0}):
        p = ParamTable("ardusub", over).values
        rc = our_identity("ardusub-rc", 1, AP, p)
        assert emulated_is_gcs(p, rc.system_id), (over, rc.ids)  # its RC overrides are taken
        assert not emulated_is_gcs(p, our_identity("ardusub-servo", 1, AP, p).system_id)  # the default is not a GCS
    p = ParamTable("ardusub", {}).values
    lua = our_identity("ardusub-lua", 1, AP, p)
    setup = make_route("ardusub-lua", VEH, system_id=lua.system_id).vehicle_setup()
    assert setup["NNT_SYSID"] == lua.system_id == 1
    check = next(c for c in lua.checks if c.names == ("NNT_SYSID",))
    assert check.judge({"NNT_SYSID": 1.0})[0] == OK and check.judge({"NNT_SYSID": 255.0})[0] == ERROR


def test_checks_judge_parameters():
    rc = our_identity("ardusub-rc", 1, AP, {"SYSID_MYGCS": 255.0})
    gcs_id, fs = rc.checks
    assert gcs_id.judge({"SYSID_MYGCS": 255.0})[0] == OK
    lvl, text = gcs_id.judge({"SYSID_MYGCS": 254.0})
    assert lvl == ERROR and "SYSID_MYGCS 254" in text and "set SYSID_MYGCS" in text
    assert gcs_id.judge({"MAV_GCS_SYSID": 250.0, "MAV_GCS_SYSID_HI": 255.0})[0] == OK  # 4.7 range
    assert gcs_id.judge({"MAV_GCS_SYSID": 250.0, "MAV_GCS_SYSID_HI": 252.0})[0] == ERROR
    assert gcs_id.judge({}) is None  # not ArduPilot: nothing to say
    assert fs.judge({"FS_GCS_ENABLE": 0.0})[0] == OK
    lvl, text = fs.judge({"FS_GCS_ENABLE": 2.0})
    assert lvl == WARN and "ground station's loss" in text
    assert gcs_sysid_of({"SYSID_MYGCS": float("nan")}) is None


def test_explicit_ids_are_honoured_and_their_risks_said():
    i = our_identity("hil", 1, AP, requested=(255, None))
    assert i.ids == (255, 191) and i.explicit
    assert any("SYSID_ENFORCE" in w for w in i.warnings) is False  # 255 is ArduSub's ground station: accepted
    i = our_identity("ardusub-servo", 1, AP, {"SYSID_MYGCS": 255.0}, requested=(42, 200))
    assert i.ids == (42, 200) and any("SYSID_ENFORCE" in w for w in i.warnings)
    i = our_identity("ardusub-servo", 1, AP, {"SYSID_MYGCS": 255.0}, requested=(255, None))
    assert i.shares_gcs_sysid and any("FS_GCS_ENABLE" in r for r in i.reasons)


@pytest.mark.parametrize("bad", [(1, 1), (0, None), (256, None), (None, 0), (None, 300)])
def test_invalid_ids_are_refused(bad):
    with pytest.raises(ValueError):
        our_identity("hil", 1, AP, requested=bad)
    with pytest.raises(ValueError):
        our_identity("no-such-route", 1, AP)


def test_collisions_with_what_was_heard():
    me = our_identity("hil", 1, AP)
    heard = {(1, 1): mavlink2.MAV_TYPE_SUBMARINE, (255, 190): GCS, (255, 230): GCS}
    out = collisions(me, heard)
    assert [lvl for lvl, _ in out] == [OK, OK]  # QGroundControl's and MAVProxy's default ids: no collision
    out = collisions(me, {**heard, (1, 191): GCS})
    err = [t for lvl, t in out if lvl == ERROR]
    assert len(err) == 1 and "(1, 191)" in err[0] and "--component-id 192" in err[0]
    out = collisions(me, {(1, 191): mavlink2.MAV_TYPE_ONBOARD_CONTROLLER})  # another program, or an echo
    assert out[0][0] == ERROR and "echoes" in out[0][1]
    rc = our_identity("ardusub-rc", 1, AP)
    lvl, text = collisions(rc, {(255, 190): GCS}, {"FS_GCS_ENABLE": 1.0})[0]
    assert lvl == INFO and "as the route needs" in text and "FS_GCS_ENABLE" in text
    explicit = our_identity("hil", 1, AP, requested=(255, None))
    assert collisions(explicit, {(255, 190): GCS})[0][0] == WARN
    assert collisions(explicit, {(255, 191): GCS})[0][0] == ERROR
