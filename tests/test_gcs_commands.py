"""Parsing a ground station's commands (autopilot/gcs/commands.py).

Messages are built as another system would (``mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)``) and
parsed back from their bytes, so the fields are what crosses the wire (float32). Oracles: the MAVLink definitions
(pymavlink's enums) for the numbers; MAVProxy's rhumb line (``mp_util.gps_distance`` / ``gps_bearing``) and
hand-computed metres per degree for the global → local conversion; the mission conversion for "the same point"."""
import math

import pytest
from MAVProxy.modules.lib import mp_util

from auv.wire.mavlink import mavlink2
from autopilot.gcs.commands import GoTo, Pose, Refused, RequestMessage, SetMode, parse
from autopilot.gcs.telemetry import CustomMode
from autopilot.mission.convert import Home, to_legs
from autopilot.mission.items import MissionItem, item_from_message

US = (1, 191)
ALLOWED = (255,)
T = mavlink2


def wire(msg, sys=255, comp=190):
    """``msg`` packed by system ``sys`` and parsed back."""
    mav = mavlink2.MAVLink(None, srcSystem=sys, srcComponent=comp)
    buf = msg.pack(mav)
    return mavlink2.MAVLink(None).parse_char(buf)


def long(cmd, *p, tc=191, ts=1, sys=255):
    p = list(p) + [0.0] * (7 - len(p))
    return wire(T.MAVLink_command_long_message(ts, tc, cmd, 0, *p), sys=sys)


def cint(cmd, frame, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0, tc=191):
    return wire(T.MAVLink_command_int_message(1, tc, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z))


def target(frame, mask, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, yaw=0.0, tc=191, sys=255):
    return wire(T.MAVLink_set_position_target_local_ned_message(0, 1, tc, frame, mask, x, y, z, vx, vy, vz,
                                                                0, 0, 0, yaw, 0), sys=sys)


POS_ONLY = (T.POSITION_TARGET_TYPEMASK_VX_IGNORE | T.POSITION_TARGET_TYPEMASK_VY_IGNORE
            | T.POSITION_TARGET_TYPEMASK_VZ_IGNORE | T.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | T.POSITION_TARGET_TYPEMASK_AY_IGNORE | T.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | T.POSITION_TARGET_TYPEMASK_YAW_IGNORE | T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
XY_IGN = T.POSITION_TARGET_TYPEMASK_X_IGNORE | T.POSITION_TARGET_TYPEMASK_Y_IGNORE
POSE = Pose((10.0, -5.0, 3.0), math.pi / 2)  # heading east
# Flat earth vs MAVProxy's rhumb line: worst 7.2 mm out to 10 km with the 1e-7° rounding of both ends
# (tests/test_mission_convert.py); measured here at most 0.12 mm (3.0 km N, 3.9 km W). Bound 15 mm, 2× the worst.
RHUMB_BOUND_M = 0.015


def test_mode_numbers_are_ardusubs_where_the_meaning_is():
    """Published ArduSub numbers (pymavlink's mode_mapping_sub, from ArduSub's mode.h) for AUTO, GUIDED, POSHOLD."""
    from pymavlink import mavutil
    sub = {v: k for k, v in mavutil.mode_mapping_sub.items()}
    assert (CustomMode.AUTO, CustomMode.GUIDED, CustomMode.HOLD) == (sub["AUTO"], sub["GUIDED"], sub["POSHOLD"])
    assert CustomMode.PATH not in mavutil.mode_mapping_sub


@pytest.mark.parametrize("mode", list(CustomMode))
def test_do_set_mode_long_and_int_and_set_mode(mode):
    for m in (long(T.MAV_CMD_DO_SET_MODE, T.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode)),
              cint(T.MAV_CMD_DO_SET_MODE, 0, T.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode))):
        p = parse(m, US, ALLOWED)
        assert p.action == SetMode(mode, 255)
        assert (p.ack.command, p.ack.result, p.ack.target_system, p.ack.target_component) == (
            T.MAV_CMD_DO_SET_MODE, T.MAV_RESULT_ACCEPTED, 255, 190)
    sm = wire(T.MAVLink_set_mode_message(1, T.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode)))
    assert parse(sm, US, ALLOWED) is None  # no component field: only on our own endpoint
    p = parse(sm, US, ALLOWED, accept_broadcast=True)
    assert p.action == SetMode(mode, 255) and p.ack.command == T.MAVLINK_MSG_ID_SET_MODE == 11


def test_mode_refusals_carry_the_result_and_the_reason():
    p = parse(long(T.MAV_CMD_DO_SET_MODE, T.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19), US, ALLOWED)  # ArduSub MANUAL
    assert isinstance(p.action, Refused) and p.ack.result == T.MAV_RESULT_DENIED and "19 unknown" in p.text
    assert "HOLD 16" in p.text  # the reason names ours
    # pymavlink's set_mode_px4 for PX4's AUTO.MISSION sends main 4, sub 4 (mavutil.px4_map): not our GUIDED
    from pymavlink import mavutil
    base, main, sub = mavutil.px4_map["MISSION"]
    p = parse(long(T.MAV_CMD_DO_SET_MODE, base, main, sub), US, ALLOWED)
    assert main == 4 and p.ack.result == T.MAV_RESULT_DENIED and "PX4's encoding" in p.text
    p = parse(long(T.MAV_CMD_DO_SET_MODE, T.MAV_MODE_FLAG_GUIDED_ENABLED, 4), US, ALLOWED)  # no custom flag
    assert p.ack.result == T.MAV_RESULT_UNSUPPORTED and "CUSTOM_MODE_ENABLED" in p.text
    p = parse(long(T.MAV_CMD_DO_SET_MODE, T.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, sys=42), US, ALLOWED)
    assert p.action == Refused(T.MAV_RESULT_DENIED, p.text, 42) and "system 42" in p.text and "255" in p.text
    assert p.ack.target_system == 42


def test_addressing_broadcasts_and_other_components_and_operator_commands():
    m = long(T.MAV_CMD_DO_SET_MODE, T.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, tc=1)  # the flight controller's
    assert parse(m, US, ALLOWED) is None and parse(m, US, ALLOWED, accept_broadcast=True) is None
    b = long(T.MAV_CMD_DO_SET_MODE, T.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, tc=0)  # broadcast to system 1
    assert parse(b, US, ALLOWED) is None  # the vehicle link: ArduSub's GUIDED, not ours
    assert parse(b, US, ALLOWED, accept_broadcast=True).action == SetMode(CustomMode.GUIDED, 255)
    assert parse(long(T.MAV_CMD_COMPONENT_ARM_DISARM, 0.0), US, ALLOWED) is None  # the operator gate's
    p = parse(long(T.MAV_CMD_DO_CHANGE_SPEED, 1, 0.5), US, ALLOWED)
    assert p.ack.result == T.MAV_RESULT_UNSUPPORTED and p.ack.command == T.MAV_CMD_DO_CHANGE_SPEED


def test_requests_for_our_version_from_anyone():
    for m in (long(T.MAV_CMD_REQUEST_MESSAGE, T.MAVLINK_MSG_ID_AUTOPILOT_VERSION, sys=42),
              long(T.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, sys=42)):
        p = parse(m, US, ALLOWED)
        assert p.action == RequestMessage(148, 42) and p.ack.result == T.MAV_RESULT_ACCEPTED
    p = parse(long(T.MAV_CMD_REQUEST_MESSAGE, T.MAVLINK_MSG_ID_SYS_STATUS), US, ALLOWED)
    assert p.ack.result == T.MAV_RESULT_UNSUPPORTED


def test_position_target_local_ned_and_its_mask():
    p = parse(target(T.MAV_FRAME_LOCAL_NED, POS_ONLY, 20.0, 0.0, 5.0), US, ALLOWED)
    assert p.ack is None and p.text is None  # MAVLink has no ack for this message
    assert p.action == GoTo((20.0, 0.0, 5.0), None, None, None, True, 255)
    # depth only: x, y ignored keep the current position; yaw given
    mask = (POS_ONLY | XY_IGN) & ~T.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    g = parse(target(T.MAV_FRAME_LOCAL_NED, mask, 99, 99, 8.0, yaw=1.0), US, ALLOWED, pose=POSE).action
    assert g.target_ned == (10.0, -5.0, 8.0) and g.yaw_rad == pytest.approx(1.0)
    assert "ignored axes keep the current position" in g.notes
    # acceleration given: not used, said so
    p = parse(target(T.MAV_FRAME_LOCAL_NED, POS_ONLY & ~T.POSITION_TARGET_TYPEMASK_AX_IGNORE, 1, 2, 3), US, ALLOWED)
    assert "acceleration/force not used" in p.text
    # velocity-only: refused, the law tracks positions
    vel_only = POS_ONLY | T.POSITION_TARGET_TYPEMASK_X_IGNORE | XY_IGN | T.POSITION_TARGET_TYPEMASK_Z_IGNORE
    vel_only &= ~(T.POSITION_TARGET_TYPEMASK_VX_IGNORE)
    p = parse(target(T.MAV_FRAME_LOCAL_NED, vel_only, vx=0.5), US, ALLOWED)
    assert isinstance(p.action, Refused) and p.action.result == T.MAV_RESULT_UNSUPPORTED and "velocity-only" in p.text


def test_offset_and_body_frames_about_the_pose():
    """Heading east (ψ = π/2): body forward is NED east, body right is NED south."""
    g = parse(target(T.MAV_FRAME_LOCAL_OFFSET_NED, POS_ONLY, 1.0, 2.0, 0.5), US, ALLOWED, pose=POSE).action
    assert g.target_ned == pytest.approx((11.0, -3.0, 3.5))
    g = parse(target(T.MAV_FRAME_BODY_FRD, POS_ONLY, 4.0, 1.0, 0.0), US, ALLOWED, pose=POSE).action
    assert g.target_ned == pytest.approx((10.0 - 1.0, -5.0 + 4.0, 3.0), abs=1e-9)
    g = parse(target(T.MAV_FRAME_BODY_OFFSET_NED, POS_ONLY, 4.0, 0.0, 0.0), US, ALLOWED, pose=POSE).action
    assert g.target_ned == pytest.approx((10.0, -1.0, 3.0), abs=1e-9)
    # BODY_NED: position absolute, velocity body (forward 1 m/s = east)
    mask = POS_ONLY & ~T.POSITION_TARGET_TYPEMASK_VX_IGNORE & ~T.POSITION_TARGET_TYPEMASK_VY_IGNORE \
        & ~T.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    g = parse(target(T.MAV_FRAME_BODY_NED, mask, 5, 6, 7, vx=1.0), US, ALLOWED, pose=POSE).action
    assert g.target_ned == (5.0, 6.0, 7.0) and g.velocity_ned == pytest.approx((0.0, 1.0, 0.0), abs=1e-9)
    # relative target before the loop has a pose
    p = parse(target(T.MAV_FRAME_LOCAL_OFFSET_NED, POS_ONLY, 1, 0, 0), US, ALLOWED)
    assert p.action.result == T.MAV_RESULT_TEMPORARILY_REJECTED


@pytest.mark.parametrize("frame", [T.MAV_FRAME_GLOBAL, T.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, T.MAV_FRAME_MISSION,
                                   T.MAV_FRAME_LOCAL_ENU, 200])
def test_unsupported_target_frames_are_refused_with_their_name(frame):
    p = parse(target(frame, POS_ONLY, 1, 2, 3), US, ALLOWED, pose=POSE)
    assert isinstance(p.action, Refused) and p.action.result == T.MAV_RESULT_UNSUPPORTED
    if frame in T.enums["MAV_FRAME"]:
        assert T.enums["MAV_FRAME"][frame].name in p.text


def test_non_finite_and_foreign_targets_are_refused():
    for bad in (math.nan, math.inf):
        p = parse(target(T.MAV_FRAME_LOCAL_NED, POS_ONLY, bad, 0, 0), US, ALLOWED)
        assert p.action.result == T.MAV_RESULT_DENIED and "non-finite" in p.text
    # NaN in an ignored field is fine
    p = parse(target(T.MAV_FRAME_LOCAL_NED, POS_ONLY, 1, 2, 3, vx=math.nan), US, ALLOWED)
    assert isinstance(p.action, GoTo)
    p = parse(target(T.MAV_FRAME_LOCAL_NED, POS_ONLY, 1, 2, 3, sys=42), US, ALLOWED)
    assert p.action.result == T.MAV_RESULT_DENIED and p.ack is None


def _rhumb_ne(home, lat, lon):
    """(north, east) m from home by MAVProxy's rhumb line: what the flat earth approximates (within 7 mm out to
    10 km, tests/test_mission_convert.py)."""
    d = mp_util.gps_distance(home.lat_deg, home.lon_deg, lat, lon)
    b = math.radians(mp_util.gps_bearing(home.lat_deg, home.lon_deg, lat, lon))
    return d * math.cos(b), d * math.sin(b)


def test_do_reposition_global_relative_local_and_keep_current():
    home = Home(47.0, 8.0, 400.0)
    lat, lon = 47.0 + 1e-4, 8.0 + 2e-4
    want = _rhumb_ne(home, lat, lon)  # 11.1 m north, 15.2 m east
    p = parse(cint(T.MAV_CMD_DO_REPOSITION, T.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 1, 0, math.nan,
                   round(lat * 1e7), round(lon * 1e7), -10.0), US, ALLOWED, pose=POSE, home=home)
    g = p.action
    assert p.ack.result == T.MAV_RESULT_ACCEPTED and g.change_mode and g.speed_mps is None and g.yaw_rad is None
    assert g.target_ned[:2] == pytest.approx(want, abs=RHUMB_BOUND_M)
    assert g.target_ned[2] == pytest.approx(10.0)  # 10 m below home
    # AMSL altitude 395 m: 5 m deep; speed 0.3 m/s; yaw 1 rad
    g = parse(cint(T.MAV_CMD_DO_REPOSITION, T.MAV_FRAME_GLOBAL_INT, 0.3, 0, 0, 1.0, round(lat * 1e7),
                   round(lon * 1e7), 395.0), US, ALLOWED, pose=POSE, home=home).action
    assert g.target_ned[2] == pytest.approx(5.0) and g.speed_mps == pytest.approx(0.3) and not g.change_mode
    # INT32_MAX x, y: keep the horizontal position, change depth
    g = parse(cint(T.MAV_CMD_DO_REPOSITION, T.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=2 ** 31 - 1, y=2 ** 31 - 1,
                   z=-7.0), US, ALLOWED, pose=POSE, home=home).action
    assert g.target_ned == pytest.approx((10.0, -5.0, 7.0))
    # local frame: m × 1e4
    g = parse(cint(T.MAV_CMD_DO_REPOSITION, T.MAV_FRAME_LOCAL_NED, x=200000, y=-50000, z=4.0), US, ALLOWED).action
    assert g.target_ned == pytest.approx((20.0, -5.0, 4.0))
    # COMMAND_LONG: degrees in float32 params, altitude above home, NaN altitude keeps the depth
    g = parse(long(T.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, lon, math.nan), US, ALLOWED, pose=POSE,
              home=home).action
    assert g.target_ned[:2] == pytest.approx(want, abs=1.0) and g.target_ned[2] == 3.0  # float32 deg


def test_do_reposition_refusals():
    home = Home(47.0, 8.0, 400.0)
    p = parse(cint(T.MAV_CMD_DO_REPOSITION, T.MAV_FRAME_GLOBAL_INT, x=470000000, y=80000000, z=390.0), US, ALLOWED)
    assert p.ack.result == T.MAV_RESULT_TEMPORARILY_REJECTED and "home" in p.text
    p = parse(cint(T.MAV_CMD_DO_REPOSITION, T.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, x=1, y=1, z=1), US, ALLOWED,
              home=home)
    assert p.ack.result == T.MAV_RESULT_UNSUPPORTED and "GLOBAL_TERRAIN_ALT_INT" in p.text
    p = parse(long(T.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, math.inf, 8.0, 0.0), US, ALLOWED, pose=POSE, home=home)
    assert p.ack.result == T.MAV_RESULT_DENIED
    p = parse(long(T.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, 95.0, 8.0, 0.0), US, ALLOWED, pose=POSE, home=home)
    assert p.ack.result == T.MAV_RESULT_DENIED and "out of range" in p.text
    p = parse(long(T.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, 47.0, 8.0, 0.0, sys=7), US, ALLOWED, pose=POSE, home=home)
    assert p.ack.result == T.MAV_RESULT_DENIED and "system 7" in p.text


# HOME_POSITION as ArduSub sends it: home 3 m north, 4 m east, 1 m down of the EKF origin, 488 m AMSL
HOME_OFF = Home(47.3977419, 8.5455938, 488.0, (3.0, 4.0, 1.0))
E7_PER_M = 1 / (0.011131884502145034 * 1e7)  # degrees of latitude per metre on ArduPilot's sphere, hand-computed


def _waypoint_ned(frame, lat, lon, z, as_int=True):
    """The NED point of a mission waypoint at (lat, lon, z), as uploaded: MISSION_ITEM_INT (degE7) or the legacy
    float MISSION_ITEM (float32 degrees), through the wire and the mission's own conversion."""
    if as_int:
        msg = T.MAVLink_mission_item_int_message(1, 191, 1, frame, T.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, math.nan,
                                                 round(lat * 1e7), round(lon * 1e7), z)
    else:
        msg = T.MAVLink_mission_item_message(1, 191, 1, frame, T.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, math.nan,
                                             lat, lon, z)
    home_item = MissionItem(0, T.MAV_FRAME_GLOBAL_INT, T.MAV_CMD_NAV_WAYPOINT)
    (leg,) = to_legs([home_item, item_from_message(wire(msg))], HOME_OFF)
    return leg.pos_ned_m


@pytest.mark.parametrize("north_m, east_m", [(100.0, 0.0), (-1500.0, 2500.0), (3000.0, -3900.0)])
def test_a_reposition_and_a_waypoint_at_the_same_global_position_are_the_same_ned_point(north_m, east_m):
    lat = HOME_OFF.lat_deg + north_m * E7_PER_M
    lon = HOME_OFF.lon_deg + east_m * E7_PER_M / math.cos(math.radians(HOME_OFF.lat_deg))
    x, y = round(lat * 1e7), round(lon * 1e7)
    cases = [  # (the reposition, the waypoint): relative altitude 5 m below home, AMSL 480 m (8 m below home)
        (cint(T.MAV_CMD_DO_REPOSITION, T.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 0, 0, math.nan, x, y, -5.0),
         _waypoint_ned(T.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat, lon, -5.0)),
        (cint(T.MAV_CMD_DO_REPOSITION, T.MAV_FRAME_GLOBAL_INT, -1, 0, 0, math.nan, x, y, 480.0),
         _waypoint_ned(T.MAV_FRAME_GLOBAL_INT, lat, lon, 480.0)),
        # float32 degrees on both sides: COMMAND_LONG (altitude above home) and the legacy MISSION_ITEM
        (long(T.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, -5.0),
         _waypoint_ned(T.MAV_FRAME_GLOBAL_RELATIVE_ALT, lat, lon, -5.0, as_int=False)),
    ]
    for m, waypoint in cases:
        g = parse(m, US, ALLOWED, pose=POSE, home=HOME_OFF).action
        assert isinstance(g, GoTo)
        assert g.target_ned == pytest.approx(waypoint, abs=1e-3)  # the millimetre (measured: identical, 0.0)
    # and where that is, by MAVProxy's rhumb line from home, plus home's local position
    rn, re = _rhumb_ne(HOME_OFF, x * 1e-7, y * 1e-7)
    g = parse(cases[0][0], US, ALLOWED, pose=POSE, home=HOME_OFF).action
    assert g.target_ned == pytest.approx((3.0 + rn, 4.0 + re, 1.0 + 5.0), abs=RHUMB_BOUND_M)


def test_a_reposition_beyond_five_km_is_refused_as_a_mission_item_is():
    from autopilot.mission.convert import check_item
    for d, ok in ((4990.0, True), (5010.0, False)):
        lat = HOME_OFF.lat_deg + d * E7_PER_M
        m = cint(T.MAV_CMD_DO_REPOSITION, T.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=round(lat * 1e7),
                 y=round(HOME_OFF.lon_deg * 1e7), z=-5.0)
        p = parse(m, US, ALLOWED, pose=POSE, home=HOME_OFF)
        item = MissionItem(1, T.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, T.MAV_CMD_NAV_WAYPOINT, x=round(lat * 1e7),
                           y=round(HOME_OFF.lon_deg * 1e7), z=-5.0)
        refusal = check_item(item, HOME_OFF)
        if ok:
            assert p.ack.result == T.MAV_RESULT_ACCEPTED and refusal is None
        else:
            assert p.ack.result == T.MAV_RESULT_DENIED and isinstance(p.action, Refused)
            assert refusal.reason in p.text and "5010 m from home" in p.text and "flat-earth" in p.text
