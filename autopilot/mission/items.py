"""The stored mission item: a MISSION_ITEM_INT's fields, as the ground station sent them, and their wire forms.

The mission is kept exactly as received so that a download returns, bit for bit, what was uploaded
(the conversion to the local NED legs the guidance flies is :mod:`autopilot.mission.convert`'s).

Units of ``x``/``y`` (MAVLink ``MISSION_ITEM_INT``, common.xml):

* global frames (MAV_FRAME_GLOBAL*, and MAV_FRAME_MISSION with a location command): latitude/longitude in
  degrees × 1e7 (int32); 1e-7° is 1.1 cm of latitude;
* local frames (MAV_FRAME_LOCAL_*, MAV_FRAME_BODY_*): metres × 1e4 (the spec's factor: 0.1 mm steps);
* commands without a location (MAV_CMD_DO_*): the raw integer value of param5/param6.

``z`` is a float32 (m; altitude up in the global frames, down in MAV_FRAME_LOCAL_NED), ``param1..4`` float32.
:func:`xy_scale` is the one place those factors are chosen; the legacy float MISSION_ITEM and the WPL file
(:mod:`autopilot.mission.wpl`) carry ``x``/``y`` as plain degrees or metres and go through it.

Equality of two items compares the float fields as float32 bit patterns, so a NaN param4 (yaw "use the
default heading") equals itself, as it does on the wire.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, fields

from auv.wire.mavlink import mavlink2

__all__ = ["MissionItem", "BadItem", "LOCAL_FRAMES", "GLOBAL_XY_SCALE", "LOCAL_XY_SCALE", "has_location",
           "xy_scale", "item_from_message", "item_from_floats", "item_int_message", "item_float_message",
           "x_value", "y_value"]

GLOBAL_XY_SCALE = 1e7  #: MISSION_ITEM_INT x/y per degree in the global frames
LOCAL_XY_SCALE = 1e4  #: MISSION_ITEM_INT x/y per metre in the local frames (common.xml)

LOCAL_FRAMES = frozenset({
    mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_ENU, mavlink2.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED, mavlink2.MAV_FRAME_BODY_FRD,
    mavlink2.MAV_FRAME_LOCAL_FRD, mavlink2.MAV_FRAME_LOCAL_FLU})
"""Frames whose x/y are metres (scaled by 1e4 in MISSION_ITEM_INT)."""

_INT32 = 2 ** 31


class BadItem(ValueError):
    """A mission item that cannot even be stored (a legacy float x/y that is NaN or outside int32 once scaled, a
    float that does not fit a float32). ``result`` is the MAV_MISSION_RESULT to answer with."""

    def __init__(self, result: int, reason: str):
        super().__init__(reason)
        self.result = result
        self.reason = reason


def _f32(value: float, what: str, result: int) -> float:
    """``value`` rounded to float32 (NaN and ±inf kept; finite values beyond float32 refused)."""
    try:
        return struct.unpack("<f", struct.pack("<f", float(value)))[0]
    except (OverflowError, struct.error, TypeError, ValueError) as e:
        raise BadItem(result, f"{what} = {value!r} does not fit a float32") from e


def _bits(value: float) -> int:
    return struct.unpack("<I", struct.pack("<f", value))[0]


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One MISSION_ITEM_INT as stored: the message's fields without the target address.

    ``param1..4`` and ``z`` are float32 values (rounded on construction), ``x``/``y`` int32 in the units of
    :func:`xy_scale`.
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = mavlink2.MAV_MISSION_TYPE_MISSION

    def __post_init__(self):
        for name, result in (("param1", mavlink2.MAV_MISSION_INVALID_PARAM1),
                             ("param2", mavlink2.MAV_MISSION_INVALID_PARAM2),
                             ("param3", mavlink2.MAV_MISSION_INVALID_PARAM3),
                             ("param4", mavlink2.MAV_MISSION_INVALID_PARAM4),
                             ("z", mavlink2.MAV_MISSION_INVALID_PARAM7)):
            object.__setattr__(self, name, _f32(getattr(self, name), name, result))
        for name, result in (("x", mavlink2.MAV_MISSION_INVALID_PARAM5_X),
                             ("y", mavlink2.MAV_MISSION_INVALID_PARAM6_Y)):
            v = getattr(self, name)
            if not isinstance(v, int) or not -_INT32 <= v < _INT32:
                raise BadItem(result, f"{name} = {v!r} is not an int32")

    def _key(self) -> tuple:
        return tuple(_bits(getattr(self, f.name)) if isinstance(getattr(self, f.name), float) else getattr(self, f.name)
                     for f in fields(self))

    def __eq__(self, other) -> bool:
        return isinstance(other, MissionItem) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())


def has_location(command: int) -> bool:
    """Whether MAV_CMD ``command`` carries a position in param5..7 (pymavlink's ``has_location``, as MAVProxy's
    ``wp_to_mission_item_int`` decides; False for a command the dialect does not know)."""
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return bool(getattr(entry, "has_location", True)) if entry is not None else False


def xy_scale(frame: int, command: int) -> float:
    """MISSION_ITEM_INT x/y per unit of the float form (degrees or metres) for this frame and command."""
    if frame in LOCAL_FRAMES:
        return LOCAL_XY_SCALE
    return GLOBAL_XY_SCALE if has_location(command) else 1.0


def x_value(item: MissionItem) -> float:
    """``item.x`` in the float form: degrees (global), metres (local), or the raw value."""
    return item.x / xy_scale(item.frame, item.command)


def y_value(item: MissionItem) -> float:
    return item.y / xy_scale(item.frame, item.command)


def _scaled_int(value: float, scale: float, name: str, result: int) -> int:
    if not math.isfinite(value):
        raise BadItem(result, f"{name} = {value!r} is not finite")
    v = round(value * scale)
    if not -_INT32 <= v < _INT32:
        raise BadItem(result, f"{name} = {value!r} is outside int32 once scaled by {scale:g}")
    return int(v)


def item_from_floats(seq: int, frame: int, command: int, current: int, autocontinue: int,
                     param1: float, param2: float, param3: float, param4: float,
                     x: float, y: float, z: float,
                     mission_type: int = mavlink2.MAV_MISSION_TYPE_MISSION) -> MissionItem:
    """An item from the float form (legacy MISSION_ITEM, a WPL line): x/y in degrees or metres, rounded to the
    nearest MISSION_ITEM_INT step. Raises :class:`BadItem` on a non-finite or out-of-range x/y."""
    s = xy_scale(frame, command)
    return MissionItem(int(seq), int(frame), int(command), int(current), int(autocontinue),
                       param1, param2, param3, param4,
                       _scaled_int(x, s, "x", mavlink2.MAV_MISSION_INVALID_PARAM5_X),
                       _scaled_int(y, s, "y", mavlink2.MAV_MISSION_INVALID_PARAM6_Y),
                       z, int(mission_type))


def item_from_message(msg) -> MissionItem:
    """The stored form of a MISSION_ITEM_INT or a legacy MISSION_ITEM. Raises :class:`BadItem`."""
    mission_type = getattr(msg, "mission_type", mavlink2.MAV_MISSION_TYPE_MISSION)
    if msg.get_type() == "MISSION_ITEM_INT":
        return MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                           msg.param1, msg.param2, msg.param3, msg.param4, int(msg.x), int(msg.y), msg.z,
                           mission_type)
    if msg.get_type() == "MISSION_ITEM":
        return item_from_floats(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                                msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z, mission_type)
    raise TypeError(f"not a mission item: {msg.get_type()}")


def item_int_message(item: MissionItem, target_system: int, target_component: int):
    """MISSION_ITEM_INT carrying ``item`` to ``target_system``/``target_component``."""
    return mavlink2.MAVLink_mission_item_int_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current, item.autocontinue,
        item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z, item.mission_type)


def item_float_message(item: MissionItem, target_system: int, target_component: int):
    """Legacy MISSION_ITEM (float x/y: degrees or metres; float32 loses ~0.5 m of latitude precision)."""
    return mavlink2.MAVLink_mission_item_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current, item.autocontinue,
        item.param1, item.param2, item.param3, item.param4, x_value(item), y_value(item), item.z,
        item.mission_type)
