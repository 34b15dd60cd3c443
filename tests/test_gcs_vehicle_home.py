"""Without ``--home``, the vehicle's GPS_GLOBAL_ORIGIN / HOME_POSITION is the home of global-frame missions.

In process: the component built as ``autopilot run`` builds it (vehicle system 1), a global mission uploaded and
refused while there is no home (MAV_MISSION_UNSUPPORTED_FRAME, the protocol's answer), then the vehicle's
GPS_GLOBAL_ORIGIN heard, the same upload accepted and its waypoint in the local frame where ArduPilot's flat earth
puts it. Oracle: the offset computed here from the WGS84 radius the way ArduPilot's ``Location::get_distance_NE``
does (``LOCATION_SCALING_FACTOR`` 0.011131884502145034 m per 1e-7 degree, longitude scaled by cos(lat)).
A message of another system, or one after ``--home`` was given, changes nothing.
"""
from __future__ import annotations

import math

from auv.config import load_scenario, load_vehicle
from auv.wire.mavlink import mavlink2 as M
from autopilot.gcs.build import build_component
from autopilot.pipeline import ControlPipeline

GCS = M.MAVLink(None, srcSystem=255, srcComponent=190)
LAT0, LON0 = 47.3977419, 8.5455938
SCALE = 0.011131884502145034  # m per 1e-7 degree of latitude (ArduPilot's LOCATION_SCALING_FACTOR)


def _as_from(mav, msg):
    return M.MAVLink(None).parse_buffer(msg.pack(mav))[0]


def _component(options):
    sc = load_scenario("bluerov-helix")
    veh = load_vehicle(sc.vehicle)
    pipe = ControlPipeline(veh, sc, "mlnn", 1.0 / sc.rate_hz, actuators="thrusters")
    return build_component({"vehicle_system_id": 1, **options}, veh, pipe, None, None, (1, 191), via_gcs_link=True)


def _upload(comp, lat, lon):
    """A two-item global mission (home, one waypoint 5 m deep); the MISSION_ACK result."""
    items = [(0, 0.0, 0.0, 0.0), (1, lat, lon, -5.0)]
    replies = comp.handle(_as_from(GCS, M.MAVLink_mission_count_message(1, 191, len(items), 0)), 0.0, True).replies
    for k in range(len(items)):
        assert replies and replies[-1].get_type() == "MISSION_REQUEST_INT", replies
        seq, la, lo, z = items[k]
        msg = M.MAVLink_mission_item_int_message(1, 191, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 0, 1,
                                                 0, 1.0, 0, float("nan"), round(la * 1e7), round(lo * 1e7), z, 0)
        replies = comp.handle(_as_from(GCS, msg), 0.0, True).replies
        acks = [r for r in replies if r.get_type() == "MISSION_ACK"]
        if acks:
            return acks[0].type
    raise AssertionError("no MISSION_ACK")


def _origin(sysid):
    return _as_from(M.MAVLink(None, srcSystem=sysid, srcComponent=1),
                    M.MAVLink_gps_global_origin_message(round(LAT0 * 1e7), round(LON0 * 1e7), 408000, 0))


def test_the_vehicle_origin_is_home_for_global_items_when_none_was_given():
    comp = _component({})
    lat, lon = LAT0 + 30e-6, LON0 - 20e-6
    assert _upload(comp, lat, lon) == M.MAV_MISSION_UNSUPPORTED_FRAME  # no home yet: refused, nothing kept
    assert comp.missions.items == ()
    assert comp.handle(_origin(42), 0.0) is None and comp.home is None  # not the vehicle: ignored
    assert comp.handle(_origin(1), 0.0) is None  # the vehicle's: taken, and passed on to the runner
    assert _upload(comp, lat, lon) == M.MAV_MISSION_ACCEPTED
    wp = comp.missions.legs[-1]
    dlat, dlon = round(lat * 1e7) - round(LAT0 * 1e7), round(lon * 1e7) - round(LON0 * 1e7)
    north = dlat * SCALE
    east = dlon * SCALE * math.cos(math.radians((round(lat * 1e7) + round(LAT0 * 1e7)) / 2 * 1e-7))
    assert abs(wp.pos_ned_m[0] - north) < 0.01 and abs(wp.pos_ned_m[1] - east) < 0.01, (wp, north, east)
    assert abs(wp.pos_ned_m[2] - 5.0) < 1e-6  # 5 m below home (relative altitude −5)


def test_a_given_home_is_never_replaced_by_the_vehicle():
    comp = _component({"home": "10.0,20.0"})
    comp.handle(_origin(1), 0.0)
    assert (comp.home.lat_deg, comp.home.lon_deg) == (10.0, 20.0)

