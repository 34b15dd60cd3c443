"""Which mission items the autopilot flies, their checks, and their conversion to local NED legs.

Output: :mod:`autopilot.guidance.legs` (``Waypoint``, ``LoiterTime``, ``ChangeSpeed``), local NED, m, s, rad.

Commands flown (anything else is refused with MAV_MISSION_UNSUPPORTED):

* MAV_CMD_NAV_WAYPOINT: param1 hold (s, ≥ 0), param2 acceptance radius (m, ≥ 0; 0 = the vehicle's default),
  param3 pass-by orbit radius (only 0 or NaN: the guidance shapes the pass itself), param4 yaw (deg, NED
  heading, 0 = north, clockwise; NaN = along the direction of travel).
* MAV_CMD_NAV_LOITER_TIME: param1 time (s, ≥ 0), param3 radius (m; > 0 clockwise, < 0 counter-clockwise, as
  common.xml; 0 = the vehicle's default), param2 and param4 ignored.
* MAV_CMD_DO_CHANGE_SPEED: param1 speed type 0 or 1 (air/ground speed: both are read as the speed along the
  path; 2, 3 climb/descent refused), param2 speed (m/s, > 0; −2 = back to the vehicle's default → ``None``;
  −1 = "no change" per common.xml → no leg at all), param3 throttle ignored. Its frame is not read.
* Not flown: MAV_CMD_NAV_RETURN_TO_LAUNCH (the way home of an underwater vehicle, its depth profile and
  where it surfaces, is the site's decision, not a straight line: put a waypoint at home instead),
  takeoff/land, jumps, every other DO_ command.

Item 0 is home and is not flown (``item0_is_home``, the default, ArduPilot's convention, which QGroundControl
with an ArduPilot vehicle, MAVProxy and Mission Planner follow: their plans carry the home at seq 0); it is
stored and returned on download but not checked. PX4-style clients that put the first waypoint at seq 0 need
``item0_is_home=False``.

Frames of the position commands:

* MAV_FRAME_LOCAL_NED: x north, y east (m), z down (m): depth, as the law's η1.
* MAV_FRAME_LOCAL_OFFSET_NED: x, y, z relative to the previous position item (to the local origin for the
  first).
* MAV_FRAME_GLOBAL(_INT): latitude, longitude (deg), altitude AMSL (m, up): down = home_d − (alt − home_alt).
* MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT): altitude relative to home (m, up), so **a waypoint 5 m below home has
  z = −5** (how ArduSub's missions and QGroundControl show depth): down = home_d − alt.
* Local x/y beyond ``max_range_m`` are refused (MAV_MISSION_INVALID_PARAM5_X): MAVProxy 1.8.75 sends a local
  frame's x/y scaled by 1e7 (its ``wp_to_mission_item_int`` scales every command with a location as lat/lon)
  instead of common.xml's 1e4, so 10 m arrives as 10 km; with ``set wp_use_mission_int 0`` it sends float
  MISSION_ITEMs, which are exact. Global frames do not have the problem.
* Refused with MAV_MISSION_UNSUPPORTED_FRAME: terrain frames (no altimeter map), body frames, LOCAL_ENU,
  MAV_FRAME_MISSION for a position command; a global frame with no home, with the reason "no home position".

Global → local: ArduPilot's flat-earth ``Location::get_distance_NE`` (sphere of radius 6 378 100 m, east scaled
by cos of the mid latitude), so that a waypoint lands in the same local frame as ArduSub's own
LOCAL_POSITION_NED when :class:`Home` is its EKF origin or its HOME_POSITION (ArduPilot's EKF turns GPS fixes
into NE with the same formula). Measured (``tests/test_mission_convert.py``, 24 bearings, 1e-7° rounding):
against MAVProxy's rhumb-line ``mp_util.gps_distance``/``gps_bearing`` it agrees within 7 mm (the 1e-7°
quantisation) out to 10 km; against the great circle of the same sphere (pymavlink ``mavextra.gps_newpos``)
it differs by 0.09 m at 1 km, 0.33 m at 2 km and 2.1 m at 5 km at 47° N (3.4 m at 5 km at 60° N), growing as
the square of the distance. Items farther than ``max_range_m`` (5 km) from home are refused
(MAV_MISSION_INVALID_PARAM5_X). The sphere's radius against WGS-84's is a further scale error of up to 0.3 %,
the same in ArduSub's own frame, so it does not move a waypoint relative to the vehicle.

**The depth convention** (:func:`global_down_m`; the one place it is written, shared by DO_REPOSITION in
:mod:`autopilot.gcs.commands`): altitude is up, relative to home or AMSL as the frame says, and local down is
``home_d − (altitude above home)``: depth below home measured along the vertical, what a pressure sensor measures
(and so ArduSub's depth), not the down of home's tangent plane (which drops below the sea surface by d²/2R:
8 cm at 1 km). North and east come from :func:`global_ne_m`, and both callers refuse a position more than
:data:`MAX_RANGE_M` from home with the same reason (:func:`range_refusal`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from auv.wire.mavlink import mavlink2
from autopilot.guidance.legs import ChangeSpeed, Leg, LoiterTime, Waypoint
from autopilot.mission.items import MissionItem

__all__ = ["Home", "Refusal", "MissionRefused", "home_from_message", "ne_offset_m", "global_ne_m", "global_down_m",
           "range_refusal", "item_position_ned",
           "check_item", "to_legs", "FLOWN_COMMANDS", "LOCAL_POSITION_FRAMES", "GLOBAL_POSITION_FRAMES",
           "MAX_RANGE_M", "LOCATION_SCALING_FACTOR"]

RADIUS_OF_EARTH_M = 6378100.0  #: ArduPilot's sphere (AP_Math/definitions.h)
LOCATION_SCALING_FACTOR = RADIUS_OF_EARTH_M * math.pi / 180.0 * 1e-7
"""Metres per 1e-7 degree of latitude: 0.011131884502145034 (ArduPilot's LOCATION_SCALING_FACTOR)."""
MAX_RANGE_M = 5_000.0  #: farthest horizontal distance accepted: from home (global), from the origin (local), m

M = mavlink2
NAV_COMMANDS = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME})
FLOWN_COMMANDS = NAV_COMMANDS | {M.MAV_CMD_DO_CHANGE_SPEED}
LOCAL_POSITION_FRAMES = frozenset({M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED})
_AMSL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
_RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
GLOBAL_POSITION_FRAMES = _AMSL_FRAMES | _RELATIVE_FRAMES


def _name(enum: str, value: int) -> str:
    e = mavlink2.enums[enum].get(value)
    return e.name if e is not None else f"{enum} {value}"


@dataclass(frozen=True)
class Home:
    """The reference of the global → local conversion.

    ``lat_deg``, ``lon_deg``, ``alt_amsl_m``: home's global position; ``ned_m``: where home is in the local NED
    frame the law flies (HOME_POSITION's x, y, z; zeros when home is the local origin: GPS_GLOBAL_ORIGIN,
    ``--home LAT,LON``).
    """

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float = 0.0
    ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        vals = (self.lat_deg, self.lon_deg, self.alt_amsl_m, *self.ned_m)
        if not all(math.isfinite(v) for v in vals) or abs(self.lat_deg) > 90 or abs(self.lon_deg) > 180:
            raise ValueError(f"home {self} is not a position (|lat| ≤ 90°, |lon| ≤ 180°, finite)")


def home_from_message(msg) -> Home:
    """:class:`Home` from HOME_POSITION (lat/lon degE7, altitude mm AMSL, x/y/z its local NED position) or
    GPS_GLOBAL_ORIGIN (the local origin itself)."""
    lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
    if msg.get_type() == "HOME_POSITION":
        return Home(lat, lon, alt, (float(msg.x), float(msg.y), float(msg.z)))
    if msg.get_type() == "GPS_GLOBAL_ORIGIN":
        return Home(lat, lon, alt)
    raise TypeError(f"not a home message: {msg.get_type()}")


def ne_offset_m(lat0_e7: int, lon0_e7: int, lat_e7: int, lon_e7: int) -> tuple[float, float]:
    """(north, east) in metres from (lat0, lon0) to (lat, lon), all degE7: ArduPilot's flat earth."""
    dlon = lon_e7 - lon0_e7
    if dlon > 1_800_000_000:
        dlon -= 3_600_000_000
    elif dlon < -1_800_000_000:
        dlon += 3_600_000_000
    scale = max(math.cos(math.radians((lat0_e7 + lat_e7) / 2 * 1e-7)), 0.01)
    return (lat_e7 - lat0_e7) * LOCATION_SCALING_FACTOR, dlon * LOCATION_SCALING_FACTOR * scale


@dataclass(frozen=True)
class Refusal:
    """Why item ``seq`` was refused: ``result`` a MAV_MISSION_RESULT, ``reason`` for the operator."""

    seq: int
    result: int
    reason: str

    def __str__(self) -> str:
        return f"item {self.seq}: {self.reason} ({_name('MAV_MISSION_RESULT', self.result)})"


class MissionRefused(ValueError):
    """A mission that cannot be flown; ``errors`` are the :class:`Refusal` of every bad item."""

    def __init__(self, errors: Sequence[Refusal]):
        self.errors = tuple(errors)
        super().__init__("; ".join(str(e) for e in self.errors))


def _home_e7(home: Home) -> tuple[int, int]:
    return round(home.lat_deg * 1e7), round(home.lon_deg * 1e7)


def global_ne_m(home: Home, lat_e7: int, lon_e7: int) -> tuple[float, float]:
    """Local (north, east) in m of the global position (lat, lon in degE7): home's local position plus
    :func:`ne_offset_m` from home."""
    n, e = ne_offset_m(*_home_e7(home), lat_e7, lon_e7)
    return home.ned_m[0] + n, home.ned_m[1] + e


def global_down_m(home: Home, alt_m: float, relative_to_home: bool) -> float:
    """Local down (m) of an altitude (m, up): above home when ``relative_to_home``, else AMSL (the depth
    convention of the module docstring)."""
    up = alt_m if relative_to_home else alt_m - home.alt_amsl_m
    return home.ned_m[2] - up


def range_refusal(home: Home, lat_e7: int, lon_e7: int, max_range_m: float = MAX_RANGE_M) -> str | None:
    """Why a global position cannot be flown from ``home`` (farther than ``max_range_m``), or None."""
    d = math.hypot(*ne_offset_m(*_home_e7(home), lat_e7, lon_e7))
    if d > max_range_m:
        return f"{d:.0f} m from home: more than {max_range_m:.0f} m, beyond the flat-earth conversion"
    return None


def item_position_ned(item: MissionItem, home: Home | None,
                      previous_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
    """Local NED position (m) of a position item in one of the flown frames (checked by :func:`check_item`)."""
    f = item.frame
    if f == M.MAV_FRAME_LOCAL_NED:
        return item.x / 1e4, item.y / 1e4, float(item.z)
    if f == M.MAV_FRAME_LOCAL_OFFSET_NED:
        px, py, pz = previous_ned_m
        return px + item.x / 1e4, py + item.y / 1e4, pz + float(item.z)
    if home is None:
        raise ValueError("no home position")
    return (*global_ne_m(home, item.x, item.y), global_down_m(home, float(item.z), f not in _AMSL_FRAMES))


def _finite(v: float) -> bool:
    return math.isfinite(v)


def check_item(item: MissionItem, home: Home | None, *, item0_is_home: bool = True,
               max_range_m: float = MAX_RANGE_M) -> Refusal | None:
    """Why ``item`` cannot be flown (None if it can). The same checks run on each item as it arrives
    (:class:`autopilot.mission.protocol.MissionServer`) and in :func:`to_legs`."""
    s, c, f = item.seq, item.command, item.frame

    def bad(result: int, reason: str) -> Refusal:
        return Refusal(s, result, reason)

    if item.mission_type != M.MAV_MISSION_TYPE_MISSION:
        return bad(M.MAV_MISSION_UNSUPPORTED, f"mission type {_name('MAV_MISSION_TYPE', item.mission_type)}: "
                                               "only flight missions (MAV_MISSION_TYPE_MISSION) are supported")
    if item0_is_home and s == 0:
        return None  # home: stored, not flown
    if c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return bad(M.MAV_MISSION_UNSUPPORTED, "return to launch is not flown: put a waypoint at home")
    if c not in FLOWN_COMMANDS:
        return bad(M.MAV_MISSION_UNSUPPORTED, f"command {c} ({_name('MAV_CMD', c)}) is not flown; flown: "
                                               "NAV_WAYPOINT, NAV_LOITER_TIME, DO_CHANGE_SPEED")
    p1, p2, p3, p4 = item.param1, item.param2, item.param3, item.param4
    if c == M.MAV_CMD_DO_CHANGE_SPEED:
        if p1 not in (0.0, 1.0):
            return bad(M.MAV_MISSION_INVALID_PARAM1, f"speed type {p1!r}: only 0 or 1 (speed along the path)")
        if not (_finite(p2) and (p2 > 0 or p2 in (-1.0, -2.0))):
            return bad(M.MAV_MISSION_INVALID_PARAM2, f"speed {p2!r} m/s: > 0, -1 (no change) or -2 (default)")
        return None
    # position commands
    if f not in LOCAL_POSITION_FRAMES and f not in GLOBAL_POSITION_FRAMES:
        return bad(M.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {_name('MAV_FRAME', f)}: use LOCAL_NED, "
                                                     "LOCAL_OFFSET_NED, GLOBAL(_INT) or GLOBAL_RELATIVE_ALT(_INT)")
    if c == M.MAV_CMD_NAV_WAYPOINT:
        if not (_finite(p1) and p1 >= 0):
            return bad(M.MAV_MISSION_INVALID_PARAM1, f"hold time {p1!r} s: finite and >= 0")
        if not (_finite(p2) and p2 >= 0):
            return bad(M.MAV_MISSION_INVALID_PARAM2, f"acceptance radius {p2!r} m: finite and >= 0")
        if not (math.isnan(p3) or p3 == 0):
            return bad(M.MAV_MISSION_INVALID_PARAM3, f"pass-by radius {p3!r} m: only 0 (or NaN) is flown")
        if math.isinf(p4):
            return bad(M.MAV_MISSION_INVALID_PARAM4, f"yaw {p4!r} deg: finite, or NaN for the travel direction")
    else:  # LOITER_TIME
        if not (_finite(p1) and p1 >= 0):
            return bad(M.MAV_MISSION_INVALID_PARAM1, f"loiter time {p1!r} s: finite and >= 0")
        if not _finite(p3):
            return bad(M.MAV_MISSION_INVALID_PARAM3, f"loiter radius {p3!r} m: finite")
    if not _finite(item.z):
        return bad(M.MAV_MISSION_INVALID_PARAM7, f"z {item.z!r}: finite")
    if f in LOCAL_POSITION_FRAMES and math.hypot(item.x, item.y) / 1e4 > max_range_m:
        # MAVProxy 1.8 sends local x/y ×1e7 (its wp_to_mission_item_int scales every located command as
        # lat/lon): 10 m arrives as 10 km. Refusing beyond the range catches it.
        return bad(M.MAV_MISSION_INVALID_PARAM5_X, f"{math.hypot(item.x, item.y) / 1e4:.0f} m: more than "
                                                    f"{max_range_m:.0f} m (MAVProxy: set wp_use_mission_int 0)")
    if f in GLOBAL_POSITION_FRAMES:
        if home is None:
            return bad(M.MAV_MISSION_UNSUPPORTED_FRAME, "no home position: a global frame needs the vehicle's "
                                                         "HOME_POSITION or GPS_GLOBAL_ORIGIN, or --home LAT,LON")
        if abs(item.x) > 900_000_000:
            return bad(M.MAV_MISSION_INVALID_PARAM5_X, f"latitude {item.x * 1e-7:.7f} deg: |lat| <= 90")
        if abs(item.y) > 1_800_000_000:
            return bad(M.MAV_MISSION_INVALID_PARAM6_Y, f"longitude {item.y * 1e-7:.7f} deg: |lon| <= 180")
        far = range_refusal(home, item.x, item.y, max_range_m)
        if far is not None:
            return bad(M.MAV_MISSION_INVALID_PARAM5_X, far)
    return None


def _yaw_rad(p4_deg: float) -> float | None:
    if math.isnan(p4_deg):
        return None
    a = math.remainder(math.radians(p4_deg), 2 * math.pi)  # (−π, π]
    return math.pi if a == -math.pi else a


def to_legs(items: Sequence[MissionItem], home: Home | None = None, *, item0_is_home: bool = True,
            max_range_m: float = MAX_RANGE_M) -> list[Leg]:
    """The legs the guidance flies, in item order, each with its item's ``seq``.

    Raises :class:`MissionRefused` listing every item that cannot be flown (seq, MAV_MISSION_RESULT, reason).
    Item 0 (home) gives no leg when ``item0_is_home``; DO_CHANGE_SPEED with speed −1 ("no change") gives none.
    """
    errors = [r for r in (check_item(it, home, item0_is_home=item0_is_home, max_range_m=max_range_m)
                          for it in items) if r is not None]
    if errors:
        raise MissionRefused(errors)
    legs: list[Leg] = []
    previous = (0.0, 0.0, 0.0)
    for it in items:
        if item0_is_home and it.seq == 0:
            continue
        if it.command == M.MAV_CMD_DO_CHANGE_SPEED:
            if it.param2 == -1.0:
                continue
            legs.append(ChangeSpeed(it.seq, None if it.param2 == -2.0 else float(it.param2)))
            continue
        pos = item_position_ned(it, home, previous)
        previous = pos
        if it.command == M.MAV_CMD_NAV_WAYPOINT:
            legs.append(Waypoint(it.seq, pos, acceptance_m=float(it.param2), hold_s=float(it.param1),
                                 yaw_rad=_yaw_rad(it.param4)))
        else:
            legs.append(LoiterTime(it.seq, pos, time_s=float(it.param1), radius_m=float(it.param3)))
    return legs
