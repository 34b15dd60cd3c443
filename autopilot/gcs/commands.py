"""What a ground station asks of our component, parsed: mode changes, go-to targets, message requests.

Pure: one message in, one :class:`Parsed` out (the action, the COMMAND_ACK to send, the text for a STATUSTEXT),
or None when the message is not for us. Frames and units: NED (m), heading ψ (rad, from north, positive to east),
speeds m/s; global positions (deg, m) are converted about a ``home`` given by the caller.

Which messages (each refused with a MAV_RESULT and a reason; nothing half-applied):

* **Mode**: ``MAV_CMD_DO_SET_MODE`` (COMMAND_LONG / COMMAND_INT) and ``SET_MODE``, ``base_mode`` with
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and ``custom_mode`` one of :class:`~autopilot.gcs.telemetry.CustomMode`
  (AUTO 3, GUIDED 4, HOLD 16, PATH 32) → :class:`SetMode`. No custom flag: MAV_RESULT_UNSUPPORTED; an unknown
  number, or a custom sub mode (param3 ≠ 0: PX4's main/sub encoding, as pymavlink's ``set_mode_px4`` sends it,
  whose main mode 4 would otherwise read as our GUIDED): MAV_RESULT_DENIED. SET_MODE has no component field and is acked as ArduPilot does, COMMAND_ACK with
  ``command`` = 11 (the message id).
* **SET_POSITION_TARGET_LOCAL_NED** → :class:`GoTo`. Frames: MAV_FRAME_LOCAL_NED and MAV_FRAME_BODY_NED (position
  absolute, NED; BODY_NED's velocity is body FRD), MAV_FRAME_LOCAL_OFFSET_NED (offset from ``pose``, NED axes),
  MAV_FRAME_BODY_OFFSET_NED and MAV_FRAME_BODY_FRD (offset and velocity in body FRD axes); any other frame is
  refused (global frames belong to SET_POSITION_TARGET_GLOBAL_INT). ``type_mask``: a position axis that is ignored
  keeps the current one (``pose``: a depth-only target holds the horizontal position); no position axis at all
  (velocity only) is refused, since the law tracks positions; velocity, when given, is passed on as the
  velocity wanted at the target; yaw, when given, is the heading wanted there (the underactuated vehicle turns to
  it on arrival; on the way it heads along its path); acceleration, force and yaw rate are not used and the text
  says so. A non-finite value in a used field refuses the target. This message has no acknowledgement in
  MAVLink: a refusal is a STATUSTEXT only (``Parsed.ack`` None).
* **MAV_CMD_DO_REPOSITION** → :class:`GoTo`: param1 speed (< 0 or NaN: the default), param2 bit
  MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (``GoTo.change_mode``: switch to GUIDED; without it, MAVLink says to move only
  if already in GUIDED: the caller decides), param4 yaw (NaN: the guidance's own heading). COMMAND_INT:
  MAV_FRAME_GLOBAL[_INT] (altitude above mean sea level), MAV_FRAME_GLOBAL_RELATIVE_ALT[_INT] (above home) with
  ``x``, ``y`` = lat, lon × 1e7, or MAV_FRAME_LOCAL_NED with ``x``, ``y`` = m × 1e4 (COMMAND_INT's local scaling);
  COMMAND_LONG: param5, 6 lat, lon (deg), param7 altitude above home (it cannot name a frame; float32 degrees are
  good to about 1 m, prefer COMMAND_INT). NaN (COMMAND_LONG) or INT32_MAX (COMMAND_INT) in x, y keeps the current
  horizontal position, NaN altitude the current depth. Global frames need ``home`` (else
  MAV_RESULT_TEMPORARILY_REJECTED), an :class:`autopilot.mission.convert.Home`, and are converted as a mission
  waypoint is (:func:`~autopilot.mission.convert.global_ne_m`, :func:`~autopilot.mission.convert.global_down_m`:
  ArduPilot's flat earth, in the frame of ArduSub's LOCAL_POSITION_NED, and the depth convention written in
  :mod:`autopilot.mission.convert`), so a reposition and a waypoint at the same latitude, longitude and altitude
  are the same NED point; farther than 5 km from home (``MAX_RANGE_M``) is refused (MAV_RESULT_DENIED) for the
  same reason as a mission item: the flat earth's error grows as the square of the distance (2.1 m at 5 km).
* **MAV_CMD_REQUEST_MESSAGE** (param1 = a message id in :data:`REQUESTABLE`) and
  **MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES** → :class:`RequestMessage`; answered to any system (it changes nothing).
* The operator's commands (:data:`OPERATOR_COMMANDS`: arm/disarm = release/hold, flight termination) are not
  parsed here: :class:`autopilot.safety.operator.OperatorGate` owns them, and :func:`parse` returns None.
  Any other command addressed to our component: MAV_RESULT_UNSUPPORTED.

Who may command: mode changes and targets only from ``allowed_sysids`` (others: MAV_RESULT_DENIED, naming the
system and the allowed ones). Which messages are ours: ``target_system`` = our system and ``target_component`` =
our component; a broadcast (component 0, and SET_MODE, which has no component) only with ``accept_broadcast``.
Why: on the vehicle's link, with our default id (the vehicle's system, component 191), a broadcast to the
vehicle's components (MAVProxy's default target component is 0) means the flight controller: ArduSub's mode
numbers are ours too (GUIDED 4, AUTO 3), and taking its DO_SET_MODE for ours would switch both. On our own
endpoint (``--gcs``) nobody else listens, so a broadcast is for us.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from autopilot.gcs.telemetry import CustomMode
from autopilot.mission.convert import Home, global_down_m, global_ne_m, range_refusal

__all__ = ["SetMode", "GoTo", "RequestMessage", "Refused", "Parsed", "Pose", "parse", "REQUESTABLE", "OPERATOR_COMMANDS", "MODE_NUMBERS", "INT32_MAX"]

INT32_MAX = 2 ** 31 - 1  #: COMMAND_INT x/y "not given"
REQUESTABLE = frozenset({mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
                         mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED})
"""Message ids MAV_CMD_REQUEST_MESSAGE may ask of us."""
OPERATOR_COMMANDS = frozenset({mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, mavlink2.MAV_CMD_DO_FLIGHTTERMINATION})
"""Commands the operator gate (autopilot/safety/operator.py) handles; :func:`parse` leaves them alone."""
MODE_NUMBERS = ", ".join(f"{m.name} {m.value}" for m in CustomMode)

_TM = mavlink2  # type-mask bits
_POS_BITS = (_TM.POSITION_TARGET_TYPEMASK_X_IGNORE, _TM.POSITION_TARGET_TYPEMASK_Y_IGNORE,
             _TM.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_BITS = (_TM.POSITION_TARGET_TYPEMASK_VX_IGNORE, _TM.POSITION_TARGET_TYPEMASK_VY_IGNORE,
             _TM.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_ACC_BITS = (_TM.POSITION_TARGET_TYPEMASK_AX_IGNORE, _TM.POSITION_TARGET_TYPEMASK_AY_IGNORE,
             _TM.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
_ABSOLUTE = {mavlink2.MAV_FRAME_LOCAL_NED: "LOCAL_NED", mavlink2.MAV_FRAME_BODY_NED: "BODY_NED"}
_OFFSET = {mavlink2.MAV_FRAME_LOCAL_OFFSET_NED: "LOCAL_OFFSET_NED", mavlink2.MAV_FRAME_BODY_OFFSET_NED:
           "BODY_OFFSET_NED", mavlink2.MAV_FRAME_BODY_FRD: "BODY_FRD"}
_BODY_VEL = {mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED, mavlink2.MAV_FRAME_BODY_FRD}
_BODY_POS = {mavlink2.MAV_FRAME_BODY_OFFSET_NED, mavlink2.MAV_FRAME_BODY_FRD}
_GLOBAL_MSL = {mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT}
_GLOBAL_REL = {mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


@dataclass(frozen=True)
class SetMode:
    mode: CustomMode
    sysid: int


@dataclass(frozen=True)
class GoTo:
    """Fly to ``target_ned`` (m, NED, every axis filled in); ``velocity_ned`` (m/s) wanted there or None;
    ``yaw_rad`` the heading wanted there or None (the guidance's own); ``speed_mps`` or None (the default);
    ``change_mode``: switch to GUIDED (SET_POSITION_TARGET_LOCAL_NED: True; DO_REPOSITION: its flag);
    ``notes``: what was given and not used."""

    target_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float] | None
    yaw_rad: float | None
    speed_mps: float | None
    change_mode: bool
    sysid: int
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class RequestMessage:
    msg_id: int
    sysid: int


@dataclass(frozen=True)
class Refused:
    result: int  # MAV_RESULT_*
    reason: str
    sysid: int


@dataclass(frozen=True)
class Parsed:
    """``action`` (:class:`SetMode`, :class:`GoTo`, :class:`RequestMessage` or :class:`Refused`), ``ack`` (the
    COMMAND_ACK to send back, None for SET_POSITION_TARGET_LOCAL_NED), ``text`` (for a STATUSTEXT: the refusal's
    reason, or what of a target was not used; None when there is nothing to say)."""

    action: object
    ack: object | None
    text: str | None


@dataclass(frozen=True)
class Pose:
    """Where the reference is now: ``position_ned`` (m), ``yaw_rad`` (heading, for the body frames: they are
    rotated by the heading only, the law keeping roll and pitch within a few degrees)."""

    position_ned: tuple[float, float, float]
    yaw_rad: float = 0.0


def _rot_yaw(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ack(m, command: int, result: int):
    return codec.command_ack(command, result, m.get_srcSystem(), m.get_srcComponent())


def _addressed(m, ours: tuple[int, int], accept_broadcast: bool) -> bool:
    ts = getattr(m, "target_system", None)
    if m.get_type() == "SET_MODE":
        return accept_broadcast and ts in (ours[0], 0)
    tc = getattr(m, "target_component", None)
    if ts == ours[0] and tc == ours[1]:
        return True
    return accept_broadcast and ts in (ours[0], 0) and tc == 0


def parse(m, ours: tuple[int, int], allowed_sysids: Iterable[int], *, pose: Pose | None = None,
          home: Home | None = None, accept_broadcast: bool = False) -> Parsed | None:
    """The ground station's message ``m`` (a pymavlink message) for our component ``ours`` = (sysid, compid), or
    None when it is not for us or not one of ours (see the module docstring). ``pose``: where the reference is
    (offset and body frames, ignored axes; without it those targets are refused); ``home``: for global frames."""
    kind = m.get_type()
    if kind not in ("COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED"):
        return None
    if not _addressed(m, ours, accept_broadcast):
        return None
    src = m.get_srcSystem()
    allowed = frozenset(int(s) for s in allowed_sysids)
    if kind == "SET_MODE":
        command = mavlink2.MAVLINK_MSG_ID_SET_MODE
        return _guard(m, command, src, allowed) or _mode(m, command, src, m.base_mode, m.custom_mode)
    if kind == "SET_POSITION_TARGET_LOCAL_NED":
        denied = _guard(m, None, src, allowed)
        return denied or _target(m, src, pose)
    cmd = m.command
    if cmd in OPERATOR_COMMANDS:
        return None
    if cmd == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        return Parsed(RequestMessage(mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, src),
                      _ack(m, cmd, mavlink2.MAV_RESULT_ACCEPTED), None)
    if cmd == mavlink2.MAV_CMD_REQUEST_MESSAGE:
        msg_id = m.param1
        if not math.isfinite(msg_id) or int(msg_id) != msg_id or int(msg_id) not in REQUESTABLE:
            return _refuse(m, cmd, src, mavlink2.MAV_RESULT_UNSUPPORTED,
                           f"message {msg_id:g} is not one we send on request (we send "
                           f"{', '.join(str(i) for i in sorted(REQUESTABLE))})")
        return Parsed(RequestMessage(int(msg_id), src), _ack(m, cmd, mavlink2.MAV_RESULT_ACCEPTED), None)
    if cmd == mavlink2.MAV_CMD_DO_SET_MODE:
        return _guard(m, cmd, src, allowed) or _mode(m, cmd, src, m.param1, m.param2, m.param3)
    if cmd == mavlink2.MAV_CMD_DO_REPOSITION:
        return _guard(m, cmd, src, allowed) or _reposition(m, src, pose, home)
    return _refuse(m, cmd, src, mavlink2.MAV_RESULT_UNSUPPORTED, f"command {cmd} is not supported by the autopilot")


def _refuse(m, command: int | None, src: int, result: int, reason: str) -> Parsed:
    return Parsed(Refused(result, reason, src), None if command is None else _ack(m, command, result), reason)


def _guard(m, command: int | None, src: int, allowed: frozenset) -> Parsed | None:
    if src in allowed:
        return None
    what = {None: "target", mavlink2.MAVLINK_MSG_ID_SET_MODE: "SET_MODE"}.get(command, f"command {command}")
    return _refuse(m, command, src, mavlink2.MAV_RESULT_DENIED,
                   f"{what} from system {src} refused (allowed: {', '.join(map(str, sorted(allowed))) or 'none'})")


def _mode(m, command: int, src: int, base_mode: float, custom_mode: float, sub_mode: float = 0.0) -> Parsed:
    if not (math.isfinite(base_mode) and math.isfinite(custom_mode)):
        return _refuse(m, command, src, mavlink2.MAV_RESULT_DENIED, "mode request with a non-finite value")
    if not int(base_mode) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return _refuse(m, command, src, mavlink2.MAV_RESULT_UNSUPPORTED,
                       f"base mode {int(base_mode)} without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: ask for a custom mode "
                       f"({MODE_NUMBERS})")
    if math.isfinite(sub_mode) and sub_mode != 0:
        return _refuse(m, command, src, mavlink2.MAV_RESULT_DENIED,
                       f"custom sub mode {sub_mode:g}: that is PX4's encoding (main {custom_mode:g}, sub "
                       f"{sub_mode:g}); ours has none ({MODE_NUMBERS})")
    n = int(custom_mode)
    if n != custom_mode or n not in CustomMode._value2member_map_:
        return _refuse(m, command, src, mavlink2.MAV_RESULT_DENIED,
                       f"mode {custom_mode:g} unknown (ours: {MODE_NUMBERS})")
    return Parsed(SetMode(CustomMode(n), src), _ack(m, command, mavlink2.MAV_RESULT_ACCEPTED), None)


def _target(m, src: int, pose: Pose | None) -> Parsed:
    frame, mask = m.coordinate_frame, m.type_mask
    if frame not in _ABSOLUTE and frame not in _OFFSET:
        name = mavlink2.enums["MAV_FRAME"][frame].name if frame in mavlink2.enums["MAV_FRAME"] else str(frame)
        return _refuse(m, None, src, mavlink2.MAV_RESULT_UNSUPPORTED,
                       f"target frame {name} not supported (LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED, "
                       "BODY_FRD)")
    pos_given = [not mask & b for b in _POS_BITS]
    vel_given = [not mask & b for b in _VEL_BITS]
    if not any(pos_given):
        return _refuse(m, None, src, mavlink2.MAV_RESULT_UNSUPPORTED,
                       "target without a position (velocity-only or acceleration-only): the autopilot tracks "
                       "positions, give x, y or z")
    pos = np.array([m.x, m.y, m.z], float)
    vel = np.array([m.vx, m.vy, m.vz], float)
    used = list(pos[pos_given]) + list(vel[vel_given]) + ([m.yaw] if not mask & _TM.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                                                         else [])
    if not all(math.isfinite(v) for v in used):
        return _refuse(m, None, src, mavlink2.MAV_RESULT_DENIED, "target with a non-finite value refused")
    needs_pose = frame in _OFFSET or not all(pos_given) or frame in _BODY_VEL
    if needs_pose and pose is None:
        return _refuse(m, None, src, mavlink2.MAV_RESULT_TEMPORARILY_REJECTED,
                       "target relative to the vehicle before the loop has a position: try again once engaged")
    here = np.array(pose.position_ned, float) if pose is not None else np.zeros(3)
    yaw_now = pose.yaw_rad if pose is not None else 0.0
    Rz = _rot_yaw(yaw_now)
    if frame in _OFFSET:
        off = np.where(pos_given, pos, 0.0)
        target = here + (Rz @ off if frame in _BODY_POS else off)
    else:
        target = np.where(pos_given, pos, here)
    velocity = None
    if any(vel_given):
        v = np.where(vel_given, vel, 0.0)
        velocity = tuple(float(x) for x in (Rz @ v if frame in _BODY_VEL else v))
    yaw = None if mask & _TM.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(m.yaw)
    notes = []
    if any(not mask & b for b in _ACC_BITS) or mask & _TM.POSITION_TARGET_TYPEMASK_FORCE_SET:
        notes.append("acceleration/force not used")
    if not mask & _TM.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE:
        notes.append("yaw rate not used")
    if not all(pos_given):
        notes.append("ignored axes keep the current position")
    text = f"target: {'; '.join(notes)}" if notes else None
    return Parsed(GoTo(tuple(float(x) for x in target), velocity, yaw, None, True, src, tuple(notes)), None, text)


def _reposition(m, src: int, pose: Pose | None, home: Home | None) -> Parsed:
    cmd = m.command
    speed = m.param1 if math.isfinite(m.param1) and m.param1 > 0 else None
    yaw = m.param4 if math.isfinite(m.param4) else None
    change = bool(int(m.param2) & mavlink2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) if math.isfinite(m.param2) else False
    if m.get_type() == "COMMAND_INT":
        frame = m.frame
        xy_given = m.x != INT32_MAX and m.y != INT32_MAX
        if frame == mavlink2.MAV_FRAME_LOCAL_NED:
            x, y, alt, local = m.x * 1e-4, m.y * 1e-4, m.z, True
        elif frame in _GLOBAL_MSL or frame in _GLOBAL_REL:
            x, y, alt, local = m.x * 1e-7, m.y * 1e-7, m.z, False
            lat_e7, lon_e7 = m.x, m.y  # exact: the same integers a MISSION_ITEM_INT carries
        else:
            name = mavlink2.enums["MAV_FRAME"][frame].name if frame in mavlink2.enums["MAV_FRAME"] else str(frame)
            return _refuse(m, cmd, src, mavlink2.MAV_RESULT_UNSUPPORTED,
                           f"DO_REPOSITION frame {name} not supported (GLOBAL, GLOBAL_RELATIVE_ALT, their _INT, "
                           "LOCAL_NED)")
        rel = frame in _GLOBAL_REL
    else:  # COMMAND_LONG: lat, lon in degrees, altitude above home
        x, y, alt, local, rel = m.param5, m.param6, m.param7, False, True
        xy_given = math.isfinite(x) and math.isfinite(y)
        if (math.isfinite(x) != math.isfinite(y)) or any(math.isinf(v) for v in (x, y, alt)):
            return _refuse(m, cmd, src, mavlink2.MAV_RESULT_DENIED, "DO_REPOSITION with a non-finite position")
        lat_e7, lon_e7 = (round(x * 1e7), round(y * 1e7)) if xy_given else (None, None)  # as a float MISSION_ITEM
    alt_given = math.isfinite(alt)
    if not (xy_given or alt_given):
        return _refuse(m, cmd, src, mavlink2.MAV_RESULT_DENIED, "DO_REPOSITION without a position")
    if pose is None and not (xy_given and alt_given):
        return _refuse(m, cmd, src, mavlink2.MAV_RESULT_TEMPORARILY_REJECTED,
                       "DO_REPOSITION keeping the current position before the loop has one: try again once engaged")
    here = np.array(pose.position_ned, float) if pose is not None else np.zeros(3)
    if local:
        north, east, down = x, y, alt
    else:
        if home is None:
            return _refuse(m, cmd, src, mavlink2.MAV_RESULT_TEMPORARILY_REJECTED,
                           "DO_REPOSITION in a global frame needs the home position, which is not known yet")
        if xy_given:
            if not (-90.0 <= x <= 90.0 and -180.0 <= y <= 180.0):
                return _refuse(m, cmd, src, mavlink2.MAV_RESULT_DENIED,
                               f"latitude/longitude {x:g}, {y:g} out of range")
            far = range_refusal(home, lat_e7, lon_e7)
            if far is not None:
                return _refuse(m, cmd, src, mavlink2.MAV_RESULT_DENIED, f"DO_REPOSITION {far}")
            north, east = global_ne_m(home, lat_e7, lon_e7)
        if alt_given:
            down = global_down_m(home, float(alt), rel)
    target = (float(north) if xy_given else float(here[0]), float(east) if xy_given else float(here[1]),
              float(down) if alt_given else float(here[2]))
    if not all(math.isfinite(v) for v in target):
        return _refuse(m, cmd, src, mavlink2.MAV_RESULT_DENIED, "DO_REPOSITION with a non-finite position")
    return Parsed(GoTo(target, None, yaw, speed, change, src), _ack(m, cmd, mavlink2.MAV_RESULT_ACCEPTED), None)
