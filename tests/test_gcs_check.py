"""The preflight judges our identity against the live link (autopilot/preflight/identity_check.py).

Two vehicles: a scripted ArduSub on an in-memory link (hil_plant's ArduSub parameter table answering
PARAM_REQUEST_READ, a ground station's HEARTBEAT injected at chosen ids; simulated clock, no sockets), and the
HIL plant process with a pymavlink ground station on the same loopback port (the real transport)."""
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from auv.wire.mavlink import mavlink2
from autopilot.io.mavlink_link import FakeLink, MavlinkLink
from autopilot.loop.clock import SimulatedClock
from autopilot.preflight.check import run_check
from autopilot.preflight.gate import preflight_gate
from autopilot.routes.registry import make_route
from hil_plant.firmware.params import ParamTable
from tests.procs import end_processes
from tests.test_autopilot_bad_input import VEH
from tests.test_check import ENV

T = mavlink2


def scripted_ardusub(route_name, ours, gcs_ids=(), overrides=None):
    """A FakeLink whose vehicle (1, 1) is ArduSub with the route's setup; ground stations at ``gcs_ids``."""
    clock = SimulatedClock()
    route = make_route(route_name, VEH, system_id=ours[0])
    params = ParamTable("ardusub", {**route.vehicle_setup(), **(overrides or {})}, channels=route.channels).values
    hb = T.MAVLink_heartbeat_message(T.MAV_TYPE_SUBMARINE, T.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                     T.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19, T.MAV_STATE_STANDBY, 3)

    def answer(m):
        if m.get_type() == "HEARTBEAT":
            link.inject_msg(hb, 1, 1)
            for s, c in gcs_ids:
                link.inject_msg(T.MAVLink_heartbeat_message(T.MAV_TYPE_GCS, T.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3), s, c)
        elif m.get_type() == "PARAM_REQUEST_READ":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            if name in params:
                link.inject_msg(T.MAVLink_param_value_message(name.encode(), params[name], T.MAV_PARAM_TYPE_REAL32,
                                                              len(params), 0), 1, 1)

    link = FakeLink(peer_system=1, system_id=ours[0], component_id=ours[1], clock=clock, on_send=answer)
    return link, route, clock


def gate(route_name, ours, gcs_ids=(), overrides=None, requested=None):
    link, route, clock = scripted_ardusub(route_name, ours, gcs_ids, overrides)
    r = preflight_gate(link, route, timeout_s=3.0, system_id=ours[0], component_id=ours[1], requested=requested,
                       thruster_names=[t.name for t in VEH.thrusters], clock=lambda: clock.now_ns() / 1e9)
    return r, {(f.level, f.what): f.detail for f in r.report.findings if f.what.startswith("identity")}


def test_default_ids_beside_qgroundcontrol_and_mavproxy_are_fine():
    r, idf = gate("ardusub-lua", (1, 191), gcs_ids=[(255, 190), (255, 230)], requested=(None, None))
    assert r.report.identity["system"] == 1 and r.report.identity["component"] == 191
    assert not any(level == "error" for level, _ in idf), idf
    heard = {(h["system"], h["component"]) for h in r.report.identity["heard"]}
    assert heard == {(1, 1), (255, 190), (255, 230)}
    assert "NNT_SYSID: is" not in " ".join(r.reasons)  # the script's id matches the scheme's


def test_a_ground_station_at_our_ids_makes_the_gate_refuse_naming_both():
    r, _ = gate("ardusub-lua", (1, 191), gcs_ids=[(1, 191)])
    assert not r.ready
    reason = next(x for x in r.reasons if x.startswith("identity"))
    assert "a ground station speaks as (1, 191), our own id" in reason and "--component-id 192" in reason


def test_ardusub_rc_shares_the_ground_stations_system_and_says_what_that_costs():
    r, idf = gate("ardusub-rc", (255, 191), gcs_ids=[(255, 190)], overrides={"FS_GCS_ENABLE": 2.0},
                  requested=(None, None))
    assert ("info", "identity") in idf and "as the route needs" in " ".join(
        d for (lv, w), d in idf.items() if lv == "info")
    assert idf[("warn", "identity FS_GCS_ENABLE")].startswith("FS_GCS_ENABLE 2")
    assert not any(x.startswith("identity") for x in r.reasons)
    # the ground-station id is judged once, by the route's own finding, not again as an identity check
    assert not any(w == "identity SYSID_MYGCS" for _, w in idf)


def test_ardusub_rc_with_another_ground_station_id_the_scheme_follows_the_parameter():
    """SYSID_MYGCS 200: the scheme's id is (200, 191); a link opened as 255 is told so."""
    r, idf = gate("ardusub-rc", (255, 191), overrides={"SYSID_MYGCS": 200.0}, requested=(None, None))
    assert not r.ready and any("the scheme says (200, 191)" in x for x in r.reasons)


def test_check_against_the_hil_plant_with_a_pymavlink_ground_station():
    """The real transport: the plant (px4-hil personality) on udpout to our udpin port, and a pymavlink ground
    station sending its HEARTBEAT to the same port. At our own ids (explicit (255, 191)): an error naming both; as
    QGroundControl (255, 190) beside the automatic (1, 191): fine; at the vehicle's system id from its own address:
    the vehicle link's address lock drops it (autopilot/io/mavlink_link.py), and the check says so."""
    cases = (((255, 191), (255, 191), "error"), ((1, 191), (255, 190), "ok"), ((1, 191), (1, 191), "spoofed"))
    for ours, gcs_ids, want in cases:
        link = MavlinkLink("udpin:127.0.0.1:0", ours[0], ours[1], peer_system=1)
        port = link.local_address[1]
        plant = subprocess.Popen([sys.executable, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{port}", "--mode",
                                  "realtime", "--duration", "20", "--exit-with-parent", "--no-wait-arm"],
                                 env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=gcs_ids[0],
                                         source_component=gcs_ids[1])
        beat = {"next": 0.0}

        def clock():  # the ground station's 2 Hz heartbeat, driven from the check's own clock reads, once the
            now = time.monotonic()  # plant was heard (on udpin the first datagram of system 1 fixes the vehicle's address)
            if link.peer is not None and now >= beat["next"]:
                beat["next"] = now + 0.5
                gcs.mav.heartbeat_send(T.MAV_TYPE_GCS, T.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            return now

        requested = ours if ours == (255, 191) else (None, None)
        try:
            rep = run_check(link, make_route("hil", VEH, system_id=ours[0]), 100.0, 0.8, True, clock=clock,
                            system_id=ours[0], component_id=ours[1], requested=requested)
        finally:
            gcs.close()
            end_processes(plant)
            link.close()
        ident = [(f.level, f.detail) for f in rep.findings if f.what == "identity"]
        errors = [d for lv, d in ident if lv == "error"]
        if want == "error":
            assert errors and "a ground station speaks as (255, 191), our own id" in errors[0], ident
            assert not rep.ok
        elif want == "ok":
            assert not errors and any(lv == "ok" and "ground station (255, 190)" in d for lv, d in ident), ident
        else:
            assert not errors and any(lv == "warn" and "claimed the vehicle's system id 1" in d for lv, d in ident)
