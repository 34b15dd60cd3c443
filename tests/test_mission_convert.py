"""Items → local NED legs: frames, home, the global → local conversion against independent oracles, the params.

Oracles: pymavlink's great circle (``mavextra.gps_newpos``, a point at a given bearing and distance), MAVProxy's
rhumb line (``mp_util.gps_distance`` / ``gps_bearing``), and hand-computed values (metres per degree of latitude
on ArduPilot's sphere, the sign of depth).
"""
import math

import pytest
from MAVProxy.modules.lib import mp_util
from pymavlink import mavextra

from auv.wire.mavlink import mavlink2 as M
from autopilot.guidance.legs import ChangeSpeed, LoiterTime, Waypoint
from autopilot.mission.convert import (Home, MissionRefused, check_item, home_from_message, ne_offset_m,
                                       to_legs)
from autopilot.mission.items import MissionItem

LAT0, LON0 = 47.3977419, 8.5455938
HOME = Home(LAT0, LON0, 488.0)
E7 = (round(LAT0 * 1e7), round(LON0 * 1e7))


def home_item():
    return MissionItem(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, x=E7[0], y=E7[1], z=488.0)


def glob(seq, lat, lon, z, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, **kw):
    return MissionItem(seq, frame, M.MAV_CMD_NAV_WAYPOINT, x=round(lat * 1e7), y=round(lon * 1e7), z=z, **kw)


def _worst_error(newpos, lat0, d_m):
    """Largest horizontal distance between our (north, east) and the oracle's over 24 bearings, m."""
    worst = 0.0
    for b in range(0, 360, 15):
        lat, lon = newpos(lat0, LON0, b, d_m)
        n, e = ne_offset_m(round(lat0 * 1e7), E7[1], round(lat * 1e7), round(lon * 1e7))
        worst = max(worst, math.hypot(n - d_m * math.cos(math.radians(b)), e - d_m * math.sin(math.radians(b))))
    return worst


@pytest.mark.parametrize("lat0, d_m, bound_m", [
    # measured 2026: 0.0048, 0.089, 0.334, 2.104 m at 47° N; 3.395 m at 5 km, 60° N. Bound: measured + 20 %
    # (+ 1 cm for the 1e-7° rounding of both ends, ≤ 6 mm measured at 100 m).
    (LAT0, 100.0, 0.0048 * 1.2 + 0.01), (LAT0, 1000.0, 0.089 * 1.2 + 0.01), (LAT0, 2000.0, 0.334 * 1.2 + 0.01),
    (LAT0, 5000.0, 2.104 * 1.2 + 0.01), (60.0, 5000.0, 3.395 * 1.2 + 0.01)])
def test_flat_earth_against_the_great_circle(lat0, d_m, bound_m):
    assert _worst_error(mavextra.gps_newpos, lat0, d_m) < bound_m


@pytest.mark.parametrize("lat0", [0.0, LAT0, 60.0])
def test_flat_earth_against_the_rhumb_line_out_to_ten_km(lat0):
    # the rhumb line of the same sphere is what the mid-latitude flat earth approximates: measured worst 7.2 mm
    # over 24 bearings and 100 m..10 km, the 1e-7° (1.1 cm) rounding of both ends; bound 15 mm (2× margin)
    for d in (100.0, 1000.0, 10000.0):
        for b in range(0, 360, 15):
            lat, lon = mp_util.gps_newpos(lat0, LON0, b, d)
            n, e = ne_offset_m(round(lat0 * 1e7), E7[1], round(lat * 1e7), round(lon * 1e7))
            dd, bb = mp_util.gps_distance(lat0, LON0, lat, lon), math.radians(mp_util.gps_bearing(lat0, LON0, lat, lon))
            assert math.hypot(n - dd * math.cos(bb), e - dd * math.sin(bb)) < 0.015


def test_one_e7_degree_of_latitude_is_1_11_cm_and_longitude_shrinks_with_cos_lat():
    # hand-computed: 2π · 6 378 100 m / 360° · 1e-7 = 0.0111318845 m; at 60° N a degree of longitude is half
    n, e = ne_offset_m(0, 0, 1000, 0)
    assert n == pytest.approx(11.1318845, rel=1e-8) and e == 0.0
    n, e = ne_offset_m(600_000_000, 0, 600_000_000, 1000)
    assert e == pytest.approx(11.1318845 * 0.5, rel=1e-8) and n == 0.0
    _, e = ne_offset_m(0, 1_799_999_000, 0, -1_799_999_000)  # across the antimeridian: 2000 e-7 east
    assert e == pytest.approx(2000 * 0.0111318845, rel=1e-8)


def test_depth_below_home_is_negative_altitude_in_relative_frames_and_positive_down_in_ned():
    # underwater: 5 m below home is z = −5 (altitude up, relative to home) and NED down = +5
    (leg,) = to_legs([home_item(), glob(1, LAT0, LON0, -5.0)], HOME)
    assert leg.pos_ned_m == (0.0, 0.0, 5.0)
    # AMSL: home at 488 m, an item at 480 m AMSL is 8 m below home
    (leg,) = to_legs([home_item(), glob(1, LAT0, LON0, 480.0, frame=M.MAV_FRAME_GLOBAL_INT)], HOME)
    assert leg.pos_ned_m[2] == pytest.approx(8.0)
    # legacy float frames are read the same way
    (leg,) = to_legs([home_item(), glob(1, LAT0, LON0, -3.0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT)], HOME)
    assert leg.pos_ned_m[2] == pytest.approx(3.0)


def test_home_away_from_the_local_origin_shifts_every_global_item():
    # HOME_POSITION as ArduSub sends it: home 3 m north, 4 m east, 1 m down of the EKF origin
    msg = M.MAVLink_home_position_message(E7[0], E7[1], 488000, 3.0, 4.0, 1.0, [1, 0, 0, 0], 0, 0, 0)
    home = home_from_message(msg)
    assert home.ned_m == (3.0, 4.0, 1.0) and home.alt_amsl_m == pytest.approx(488.0)
    north_100 = LAT0 + 100.0 / (0.011131884502145034 * 1e7)  # 100 m north, hand-computed
    (leg,) = to_legs([home_item(), glob(1, north_100, LON0, -5.0)], home)
    assert leg.pos_ned_m == pytest.approx((103.0, 4.0, 6.0), abs=0.006)  # 1e-7° rounding: 5.6 mm
    origin = home_from_message(M.MAVLink_gps_global_origin_message(E7[0], E7[1], 488000))
    assert origin.ned_m == (0.0, 0.0, 0.0)


def test_local_frames_and_offsets():
    items = [MissionItem(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT),
             MissionItem(1, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, x=100_000, y=-50_000, z=3.0),
             MissionItem(2, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_CMD_NAV_WAYPOINT, x=20_000, y=20_000, z=1.0),
             MissionItem(3, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_CMD_NAV_LOITER_TIME, param1=30.0, param3=-4.0,
                         x=0, y=-10_000, z=0.0)]
    legs = to_legs(items)  # no home needed for local frames
    assert [leg.pos_ned_m for leg in legs] == [(10.0, -5.0, 3.0), (12.0, -3.0, 4.0), (12.0, -4.0, 4.0)]
    assert legs[2] == LoiterTime(3, (12.0, -4.0, 4.0), time_s=30.0, radius_m=-4.0)  # < 0: counter-clockwise


def test_waypoint_params_and_yaw():
    def leg(**kw):
        (w,) = to_legs([MissionItem(0, M.MAV_FRAME_LOCAL_NED, 16),
                        MissionItem(1, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, **kw)])
        return w
    w = leg(param1=12.0, param2=0.5, param4=90.0)
    assert isinstance(w, Waypoint) and w.hold_s == 12.0 and w.acceptance_m == 0.5
    assert w.yaw_rad == pytest.approx(math.pi / 2)  # 90° = east, clockwise from north, NED heading
    assert leg(param4=270.0).yaw_rad == pytest.approx(-math.pi / 2)
    assert leg(param4=180.0).yaw_rad == pytest.approx(math.pi)
    assert leg(param4=math.nan).yaw_rad is None
    assert leg(param3=math.nan).pos_ned_m == (0.0, 0.0, 0.0)  # NaN pass-by radius: unused


def test_change_speed():
    base = [MissionItem(0, M.MAV_FRAME_LOCAL_NED, 16)]

    def speed(p2, p1=1.0):
        return to_legs(base + [MissionItem(1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=p1, param2=p2)])
    assert speed(0.75) == [ChangeSpeed(1, 0.75)]
    assert speed(0.75, p1=0.0) == [ChangeSpeed(1, 0.75)]
    assert speed(-2.0) == [ChangeSpeed(1, None)]  # back to the vehicle's default
    assert speed(-1.0) == []  # "no change" (common.xml): nothing to fly


def test_item_zero_is_home_unless_told_otherwise():
    items = [MissionItem(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, x=10_000),
             MissionItem(1, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, x=20_000)]
    assert [leg.seq for leg in to_legs(items)] == [1]
    assert [leg.pos_ned_m[0] for leg in to_legs(items, item0_is_home=False)] == [1.0, 2.0]
    # a home item at seq 0 in a global frame is not converted, so a local mission needs no home position
    # (param4 = 0 is a yaw of 0°, north, as common.xml says; NaN would leave the heading to the guidance)
    assert to_legs([home_item(), items[1]]) == [Waypoint(1, (2.0, 0.0, 0.0), yaw_rad=0.0)]


def test_refusals_list_every_bad_item():
    items = [home_item(), glob(1, LAT0, LON0, -5.0),
             MissionItem(2, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_RETURN_TO_LAUNCH),
             MissionItem(3, M.MAV_FRAME_LOCAL_ENU, M.MAV_CMD_NAV_WAYPOINT)]
    with pytest.raises(MissionRefused) as e:
        to_legs(items)  # no home
    assert [(r.seq, r.result) for r in e.value.errors] == [
        (1, M.MAV_MISSION_UNSUPPORTED_FRAME), (2, M.MAV_MISSION_UNSUPPORTED), (3, M.MAV_MISSION_UNSUPPORTED_FRAME)]
    assert "no home position" in e.value.errors[0].reason and "item 1" in str(e.value)
    fence = MissionItem(1, M.MAV_FRAME_GLOBAL_INT, 5001, mission_type=M.MAV_MISSION_TYPE_FENCE)
    assert check_item(fence, HOME).result == M.MAV_MISSION_UNSUPPORTED


def test_the_range_limit_is_five_km_from_home():
    inside = LAT0 + 4990.0 / (0.011131884502145034 * 1e7)
    outside = LAT0 + 5010.0 / (0.011131884502145034 * 1e7)
    assert check_item(glob(1, inside, LON0, -5.0), HOME) is None
    assert check_item(glob(1, outside, LON0, -5.0), HOME).result == M.MAV_MISSION_INVALID_PARAM5_X


def test_local_items_beyond_five_km_are_refused_as_mavproxys_int_scaling_would_send_them():
    # MAVProxy 1.8's wp_to_mission_item_int sends local x = int(12.25 m × 1e7): read at 1e4 a unit, 12 250 m
    ok = MissionItem(1, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, x=122_500, y=-75_000, z=3.0)
    quirk = MissionItem(1, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, x=122_500_000, y=-75_000_000, z=3.0)
    assert check_item(ok, None) is None
    r = check_item(quirk, None)
    assert r.result == M.MAV_MISSION_INVALID_PARAM5_X and "wp_use_mission_int" in r.reason
