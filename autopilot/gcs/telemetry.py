"""What our component sends a ground station: HEARTBEAT, AUTOPILOT_VERSION, POSITION_TARGET_LOCAL_NED, NAMED_VALUE_FLOAT.

Pure builders and a rate limiter; every time is passed in (s, the loop clock; ``time_boot_ms`` fields are that
time in ms, as the vehicle link's messages carry it). Frames and units: NED, m, m/s, m/s², rad.

**The mode numbers** (HEARTBEAT ``custom_mode``, and what SET_MODE / MAV_CMD_DO_SET_MODE ask for:
:mod:`autopilot.gcs.commands`), defined here once (:class:`CustomMode`). Where a mode means what an ArduSub mode
means, it has ArduSub's number (``ArduSub/mode.h``, pymavlink ``mavutil.mode_mapping_sub``), so a script or a
ground station that already speaks ArduSub's numbers asks for the right thing: AUTO 3, GUIDED 4, HOLD 16
(ArduSub's POSHOLD). PATH 32 (no ArduSub mode) is the scenario file's reference path (the paper's helix), what
``autopilot demo`` and the paper scenarios fly.

**HEARTBEAT** (1 Hz): ``type`` MAV_TYPE_ONBOARD_CONTROLLER (PX4 then counts it as the mission computer's,
QGroundControl lists it as component 191 of the vehicle), ``autopilot`` MAV_AUTOPILOT_INVALID (MAVLink's value
for a component that is not the flight controller: ground stations do not take us for a second vehicle);
``base_mode`` = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | GUIDED_ENABLED, | AUTO_ENABLED in AUTO, | SAFETY_ARMED while
the loop commands thrust (ACTIVE); ``system_status`` = the loop's mode: WAIT_SENSORS → MAV_STATE_STANDBY, ACTIVE →
MAV_STATE_ACTIVE, FAILSAFE → MAV_STATE_CRITICAL, ending the run (operator stop) → MAV_STATE_FLIGHT_TERMINATION.

**AUTOPILOT_VERSION** (on MAV_CMD_REQUEST_MESSAGE 148 or MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
``capabilities`` = :data:`CAPABILITIES` (MISSION_INT, PARAM_FLOAT, SET_POSITION_TARGET_LOCAL_NED, COMMAND_INT,
MAVLINK2), ``flight_sw_version`` = the package version as MAVLink packs it (major, minor, patch bytes, then
FIRMWARE_VERSION_TYPE), ``uid`` as given.

**POSITION_TARGET_LOCAL_NED** (the reference the law tracks, default 2 Hz): MAV_FRAME_LOCAL_NED, η_d, η̇_d, η̈_d;
``type_mask`` marks yaw and yaw rate ignored (the law has no heading reference: the underactuated vehicle turns to
follow the path) unless a yaw is given, and never sets the FORCE bit (η̈_d is an acceleration).

**NAMED_VALUE_FLOAT** (default 2 Hz, names of at most 10 characters): ``E1`` ‖e1‖ (m), ``W1``, ``V1``, ``W2``,
``V2`` the Frobenius norms ‖Ŵ1‖, ‖V̂1‖, ‖Ŵ2‖, ‖V̂2‖ of the law's networks (the cycle log's ``w_norms``);
non-finite values (no networks: the PID baseline) are not sent.

Why these rates: with the defaults (heartbeat 1 Hz, reference 2 Hz, values 2 Hz) the component sends 367 bytes/s
(measured: :func:`bytes_per_second`, a 100 Hz loop over 10 s, MAVLink 2 unsigned: HEARTBEAT 21 B, the target 63 B,
each value 22 B), 6.4 % of a 57600-baud telemetry radio (5760 B/s), so the vehicle's own telemetry keeps the link
(with the reference at 5 Hz it was 556 B/s, 9.7 %); on a tether it is nothing. At 2 Hz a 0.2 m/s reference is
drawn every 0.1 m, finer than a ground station's map shows it.
"""
from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass, field
from typing import Sequence

from auv.wire.mavlink import mavlink2

__all__ = ["CustomMode", "LOOP_STATES", "CAPABILITIES", "RateLimiter", "heartbeat", "base_mode_of",
           "system_status_of", "flight_sw_version_of", "autopilot_version", "position_target",
           "named_values", "NAMED_VALUE_NAMES", "TelemetrySample", "Telemetry", "bytes_per_second",
           "POSITION_TARGET_MASK", "weight_norms_of"]


class CustomMode(enum.IntEnum):
    """HEARTBEAT ``custom_mode`` of our component (see the module docstring for why these numbers)."""

    AUTO = 3  #: ArduSub AUTO: the uploaded mission, then HOLD
    GUIDED = 4  #: ArduSub GUIDED: go to the target of SET_POSITION_TARGET_LOCAL_NED / MAV_CMD_DO_REPOSITION
    HOLD = 16  #: ArduSub POSHOLD: station keeping about the pose at engage
    PATH = 32  #: the scenario's reference path (the paper's helix); no ArduSub mode has this number


LOOP_STATES = {"WAIT_SENSORS": mavlink2.MAV_STATE_STANDBY, "ACTIVE": mavlink2.MAV_STATE_ACTIVE,
               "FAILSAFE": mavlink2.MAV_STATE_CRITICAL}
"""The loop's mode (autopilot.loop.state.Mode names) → HEARTBEAT ``system_status``."""

CAPABILITIES = (mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
"""AUTOPILOT_VERSION ``capabilities``: what our component implements (mission protocol with MISSION_ITEM_INT,
parameters as floats, SET_POSITION_TARGET_LOCAL_NED, COMMAND_INT, MAVLink 2)."""

_P = mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
POSITION_TARGET_MASK = _P
"""POSITION_TARGET_LOCAL_NED ``type_mask`` of the reference: position, velocity, acceleration valid; yaw, yaw rate
ignored (set when a yaw is given: then only the yaw rate is ignored)."""

NAMED_VALUE_NAMES = ("E1", "W1", "V1", "W2", "V2")
"""NAMED_VALUE_FLOAT names, in the order sent: ‖e1‖ (m), ‖Ŵ1‖, ‖V̂1‖, ‖Ŵ2‖, ‖V̂2‖ (Frobenius norms)."""


class RateLimiter:
    """``due(t_s)`` is True at most once per ``1 / rate_hz`` seconds of the times it is given (s).

    The first call is due; then the next due time advances by whole periods from the last one, so the mean rate
    is ``rate_hz`` whatever the caller's period (a 100 Hz loop asking a 3 Hz limiter sends every 33 or 34 cycles),
    and a caller that was away for several periods gets one message, not a burst. ``rate_hz`` ≤ 0: never due.
    """

    def __init__(self, rate_hz: float):
        if not math.isfinite(rate_hz):
            raise ValueError(f"rate {rate_hz} Hz is not finite")
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self._next: float | None = None

    def would_be_due(self, t_s: float) -> bool:
        """What :meth:`due` would answer, without taking the slot."""
        return self.period_s != math.inf and (self._next is None or t_s >= self._next)

    def due(self, t_s: float) -> bool:
        if self.period_s == math.inf:
            return False
        if self._next is None or t_s >= self._next:
            if self._next is None or t_s - self._next >= self.period_s:
                self._next = t_s + self.period_s  # first call, or away for a period or more: restart the grid
            else:
                self._next += self.period_s
            return True
        return False


def _ms(t_s: float) -> int:
    return int(round(t_s * 1e3)) & 0xFFFFFFFF


def base_mode_of(mode: CustomMode, active: bool) -> int:
    """HEARTBEAT ``base_mode`` for ``mode`` (module docstring); ``active``: the loop commands thrust."""
    b = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
    if mode is CustomMode.AUTO:
        b |= mavlink2.MAV_MODE_FLAG_AUTO_ENABLED
    if active:
        b |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    return b


def system_status_of(loop_mode: str, terminating: bool = False) -> int:
    """HEARTBEAT ``system_status`` for the loop's mode name (``WAIT_SENSORS``, ``ACTIVE``, ``FAILSAFE``)."""
    if terminating:
        return mavlink2.MAV_STATE_FLIGHT_TERMINATION
    try:
        return LOOP_STATES[loop_mode]
    except KeyError:
        raise ValueError(f"unknown loop mode {loop_mode!r} (known: {', '.join(LOOP_STATES)})") from None


def heartbeat(mode: CustomMode, loop_mode: str, terminating: bool = False):
    """Our HEARTBEAT (module docstring)."""
    mode = CustomMode(mode)
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID,
        base_mode_of(mode, loop_mode == "ACTIVE" and not terminating), int(mode),
        system_status_of(loop_mode, terminating), 3)


def flight_sw_version_of(version: str, fw_type: int = mavlink2.FIRMWARE_VERSION_TYPE_DEV) -> int:
    """``"0.1.0"`` → AUTOPILOT_VERSION ``flight_sw_version``: major, minor, patch in bytes 3..1, ``fw_type``
    (FIRMWARE_VERSION_TYPE_*) in byte 0. Non-numeric parts (``"1.2.0rc1"``) keep their leading digits."""
    parts = [int(m.group()) if (m := re.match(r"\d+", p)) else 0 for p in version.split(".")[:3]]
    parts += [0] * (3 - len(parts))
    if any(not 0 <= v <= 255 for v in parts):
        raise ValueError(f"version {version!r}: each part must be 0..255")
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | (int(fw_type) & 0xFF)


def autopilot_version(version: str, uid: int = 0, fw_type: int = mavlink2.FIRMWARE_VERSION_TYPE_DEV):
    """AUTOPILOT_VERSION for our component (module docstring); ``version`` the package version (e.g. ``"0.1.0"``)."""
    return mavlink2.MAVLink_autopilot_version_message(
        CAPABILITIES, flight_sw_version_of(version, fw_type), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
        int(uid) & 0xFFFFFFFFFFFFFFFF)


def position_target(t_s: float, eta_d: Sequence[float], deta_d: Sequence[float], ddeta_d: Sequence[float],
                    yaw_rad: float | None = None):
    """POSITION_TARGET_LOCAL_NED of the reference at ``t_s`` (s): η_d (m), η̇_d (m/s), η̈_d (m/s²), NED.
    Raises ValueError on a non-finite value (nothing non-finite on the wire)."""
    vals = [float(v) for v in (*eta_d, *deta_d, *ddeta_d)]
    if len(vals) != 9 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"reference {vals}: nine finite values expected")
    mask = POSITION_TARGET_MASK
    yaw = 0.0
    if yaw_rad is not None:
        if not math.isfinite(yaw_rad):
            raise ValueError(f"yaw {yaw_rad} is not finite")
        mask &= ~mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        yaw = float(yaw_rad)
    return mavlink2.MAVLink_position_target_local_ned_message(_ms(t_s), mavlink2.MAV_FRAME_LOCAL_NED, mask,
                                                              *vals, yaw, 0.0)


def named_values(t_s: float, e1_norm_m: float, weight_norms: Sequence[float] = ()) -> list:
    """NAMED_VALUE_FLOAT ``E1`` and ``W1``, ``V1``, ``W2``, ``V2`` (in that order; see :data:`NAMED_VALUE_NAMES`),
    non-finite ones left out."""
    out = []
    for name, v in zip(NAMED_VALUE_NAMES, (e1_norm_m, *weight_norms)):
        if v is not None and math.isfinite(v):
            out.append(mavlink2.MAVLink_named_value_float_message(_ms(t_s), name.encode(), float(v)))
    return out


@dataclass(frozen=True)
class TelemetrySample:
    """What the loop knows at one cycle, for :meth:`Telemetry.messages` (SI, NED).

    ``mode``: the guidance mode; ``loop_mode``: ``WAIT_SENSORS`` / ``ACTIVE`` / ``FAILSAFE``; ``reference``:
    ``(η_d, η̇_d, η̈_d)`` or None before the loop engaged; ``e1_norm_m``: ‖e1‖ (NaN before);
    ``weight_norms``: ‖Ŵ1‖, ‖V̂1‖, ‖Ŵ2‖, ‖V̂2‖ (NaN without networks); ``terminating``: the run is ending."""

    mode: CustomMode
    loop_mode: str
    reference: tuple | None = None
    e1_norm_m: float = math.nan
    weight_norms: tuple = ()
    terminating: bool = False


@dataclass
class Telemetry:
    """The periodic messages of our component at their rates (Hz; ≤ 0 turns one off)."""

    heartbeat_hz: float = 1.0
    target_hz: float = 2.0
    values_hz: float = 2.0
    _limits: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self):
        self._limits = {"hb": RateLimiter(self.heartbeat_hz), "target": RateLimiter(self.target_hz),
                        "values": RateLimiter(self.values_hz)}

    def pending(self, t_s: float) -> bool:
        """A message is due at ``t_s``: when not, :meth:`messages` would send nothing and change nothing, so the
        caller need not build the sample (the loop asks every cycle; the messages go at 1–2 Hz)."""
        return any(r.would_be_due(t_s) for r in self._limits.values())

    def messages(self, t_s: float, s: TelemetrySample) -> list:
        """The messages due at ``t_s`` (s) for the state ``s``: HEARTBEAT, POSITION_TARGET_LOCAL_NED (once the
        reference exists), NAMED_VALUE_FLOAT."""
        out = []
        if self._limits["hb"].due(t_s):
            out.append(heartbeat(s.mode, s.loop_mode, s.terminating))
        if s.reference is not None and self._limits["target"].due(t_s):
            out.append(position_target(t_s, *s.reference))
        if self._limits["values"].due(t_s):
            out.extend(named_values(t_s, s.e1_norm_m, s.weight_norms))
        return out


def bytes_per_second(tel: Telemetry, sample: TelemetrySample, loop_hz: float = 100.0, seconds: float = 10.0,
                     mav=None) -> float:
    """Mean bytes/s :class:`Telemetry` sends with ``sample`` every cycle of a ``loop_hz`` loop (MAVLink 2, packed
    with ``mav``, default a fresh codec of system 1, component 191), over ``seconds``: the figure of the module
    docstring."""
    from auv.wire.mavlink import new_codec, pack

    mav = mav or new_codec(1, 191)
    n = int(round(seconds * loop_hz))
    total = sum(len(pack(mav, m)) for k in range(n) for m in tel.messages(k / loop_hz, sample))
    return total / seconds


def weight_norms_of(diag) -> tuple:
    """``(‖Ŵ1‖, ‖V̂1‖, ‖Ŵ2‖, ‖V̂2‖)`` from the law's diagnostics (``w1_norm`` … of
    :class:`autopilot.core.law` diagnostics), NaN where absent (the PID baseline)."""
    names = ("w1_norm", "v1_norm", "w2_norm", "v2_norm")
    return tuple(float(getattr(diag, n, math.nan)) for n in names)

