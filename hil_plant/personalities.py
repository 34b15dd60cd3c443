"""Plant personalities: the HIL plant answers as a given firmware would, so every output route is tested in CI.

``hil-plant --personality NAME`` (``--param NAME=VALUE`` changes a parameter,
``NAME=none`` removes it):

``px4-hil`` (default)
    The plant as it always was: HIL_ACTUATOR_CONTROLS drive the ESCs (lockstep or
    realtime), ESC timeout ``--esc-timeout``. HEARTBEAT autopilot GENERIC with the
    HIL flag; parameter ``SYS_HITL = 1``.
``ardusub``
    ArduSub 4.5 as read from its source (GCS_Common.cpp, ArduSub failsafe.cpp,
    AP_ServoRelayEvents.cpp) and the route notes in :mod:`autopilot.routes`:

    * RC_CHANNELS_OVERRIDE only from system ``SYSID_MYGCS`` (or ``MAV_GCS_SYSID``
      [..``_HI``] if set); channels 1–8: UINT16_MAX ignored, 9–18: 0 and UINT16_MAX
      ignored; ``RC_OVERRIDE_TIME = 0`` disables overrides; after RC_OVERRIDE_TIME
      the last value *sticks* (no receiver); an override counts as pilot input.
      MANUAL_CONTROL from the ground station rewrites RC 1–11 (a simplified map).
    * Pilot-input failsafe: ``FS_PILOT_INPUT ≠ 0`` and no pilot input for
      ``FS_PILOT_TIMEOUT`` s → RC 1–6 = 1500 (once), disarm if 2.
    * Outputs by ``SERVOn_FUNCTION``: 51–66 pass RC input 1–16 through (not gated by
      arming, not clamped); 1 passes RC input n through; 0 holds the last
      DO_SET_SERVO value (1500 at boot); motors 33–40 output neutral 1500 (the plant
      does not emulate ArduSub's own controllers: they would get no pilot input).
    * MAV_CMD_DO_SET_SERVO: accepted on functions 0, 1, 51–66, value persists (on a
      passthrough until the RC input moves by more than 10 µs); else FAILED and
      "Channel N is already in use".
    * ``thrusters.lua`` when ``SCR_ENABLE = 1`` (NNT_* parameters present): the
      COMMAND_LONG MAV_CMD_USER_1 of route ``ardusub-lua``, with the script's
      semantics (sysid, enable, arm requirement, channel mask, clamp, per-output
      timeout ``NNT_TIMEOUT`` ms, NAMED_VALUE_FLOAT NNT_RX at 1 Hz).
    * HEARTBEAT SUBMARINE / ARDUPILOTMEGA, custom mode MANUAL; AUTOPILOT_VERSION
      4.5.7; default streams ATTITUDE 10 Hz, LOCAL_POSITION_NED 3 Hz (none with
      ``--param POSITION_SOURCE=0``: no position source / EKF origin), RAW_IMU
      2 Hz, SCALED_PRESSURE 2 Hz, the rest off until requested.
``px4``
    PX4 1.14: MAV_CMD_DO_SET_ACTUATOR (param7 = 0 → Actuator Set 1–6, acknowledged;
    NaN = disarmed value) drives outputs with ``PWM_MAIN_FUNCn = 301..306``, mapped
    −1..1 → PWM_MAIN_MINn..MAXn while armed, ``PWM_MAIN_DISn`` while disarmed; no
    timeout. Motors 101–108 output the disarmed value. HEARTBEAT SUBMARINE / PX4;
    PARAM_VALUE of integer parameters encoded bytewise (as PX4 does).

Every personality answers PARAM_REQUEST_READ (by name or index) and
PARAM_REQUEST_LIST, and MAV_CMD_REQUEST_MESSAGE for AUTOPILOT_VERSION. The
emulation runs on the firmware's clock (its ``millis()``): the plant's monotonic
clock realtime; in lockstep (``--mode lockstep``, the CI flights of every route)
plant time, as ArduPilot's SITL runs in lockstep with its simulator. In lockstep the
autopilot ends each frame's answer with a sync token (a HIL_ACTUATOR_CONTROLS that
is not armed, :func:`autopilot.codec.mavlink.encode_lockstep_sync`); the plant
steps on the firmware's outputs once it has arrived. Real firmware has no such
lockstep: a real vehicle is flown realtime.

Signing (``--signing-key FILE``): the plant signs what it sends and rejects
unsigned messages (unless ``--signing-allow-unsigned``); the key file format is
that of :mod:`autopilot.signing` (32 raw bytes or 64 hex characters).
"""
from __future__ import annotations

import math
import struct
import time
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.codec import mavlink as codec
from autopilot.codec.mavlink import mavlink2
from autopilot.signing import SigningError, enable_on_link, load_key
from autopilot.config import ConfigError

__all__ = ["PERSONALITIES", "attach", "PersonalityLink", "ArduSubFirmware", "Px4Firmware", "ParamTable",
           "default_params", "parse_param", "load_signing_key", "SCRIPT_PARAM_DEFAULTS", "PwmOutputs"]

PERSONALITIES = ("px4-hil", "ardusub", "px4")
UINT16_MAX = 65535
PWM_NEUTRAL = 1500
LUA_COMMAND = mavlink2.MAV_CMD_USER_1
SCRIPT_PARAM_DEFAULTS = {"NNT_ENABLE": 1.0, "NNT_TIMEOUT": 300.0, "NNT_SYSID": 255.0, "NNT_CHMASK": 63.0,
                         "NNT_ARMREQ": 1.0}
"""thrusters.lua's parameters and defaults (the script's add_param calls; a test keeps them equal)."""
RCIN_DEADZONE_US = 10  #: RC change that releases a DO_SET_SERVO value on a passthrough output
ARDUSUB_VERSION = (4, 5, 7)
PX4_VERSION = (1, 14, 3)
ARDUSUB_STREAM_HZ = {"ATTITUDE": 10.0, "LOCAL_POSITION_NED": 3.0, "RAW_IMU": 2.0, "SCALED_PRESSURE": 2.0,
                     "SYS_STATUS": 1.0, "ATTITUDE_QUATERNION": -1, "HIGHRES_IMU": -1}
"""ArduSub's default stream rates (Hz; −1 = off until requested)."""


# ------------------------------------------------------------------ parameters


def default_params(personality: str) -> dict[str, float]:
    if personality == "ardusub":
        p = {f"SERVO{n}_FUNCTION": float(32 + n if n <= 6 else 0) for n in range(1, 17)}  # BlueROV: motors 1-6
        p.update({"SYSID_THISMAV": 1.0, "SYSID_MYGCS": 255.0, "RC_OVERRIDE_TIME": 3.0, "FS_PILOT_INPUT": 2.0,
                  "FS_PILOT_TIMEOUT": 3.0, "FS_GCS_ENABLE": 0.0, "MOT_PWM_MIN": 1100.0, "MOT_PWM_MAX": 1900.0,
                  "SCR_ENABLE": 0.0, "POSITION_SOURCE": 1.0})
        return p
    if personality == "px4":
        p = {}
        for n in range(1, 9):
            p.update({f"PWM_MAIN_FUNC{n}": float(100 + n), f"PWM_MAIN_MIN{n}": 1100.0, f"PWM_MAIN_MAX{n}": 1900.0,
                      f"PWM_MAIN_DIS{n}": 1500.0})
        p.update({"SYS_HITL": 0.0, "NAV_DLL_ACT": 0.0, "COM_DL_LOSS_T": 10.0, "MAV_SYS_ID": 1.0})
        return p
    return {"SYS_HITL": 1.0}


def parse_param(text: str) -> tuple[str, float | None]:
    """``NAME=VALUE`` (VALUE ``none`` removes the parameter)."""
    name, sep, value = text.partition("=")
    name = name.strip().upper()
    if not sep or not name or len(name) > 16:
        raise ValueError(f"{text!r}: expected NAME=VALUE (NAME at most 16 characters)")
    if value.strip().lower() == "none":
        return name, None
    try:
        return name, float(value)
    except ValueError:
        raise ValueError(f"{text!r}: value {value!r} is not a number") from None


_INT_NAMES = ("_FUNCTION", "SYSID_", "FS_PILOT_INPUT", "FS_GCS_ENABLE", "MOT_PWM_", "SCR_ENABLE", "PWM_MAIN_",
              "SYS_HITL", "NAV_DLL_ACT", "COM_DL_LOSS_T", "MAV_SYS_ID", "POSITION_SOURCE", "MAV_GCS_SYSID")


class ParamTable:
    """The personality's parameters, answered over PARAM_REQUEST_READ / PARAM_REQUEST_LIST."""

    def __init__(self, personality: str, overrides: dict[str, float | None] | None = None):
        self.bytewise = personality == "px4"
        p = default_params(personality)
        overrides = dict(overrides or {})
        p.update({k: v for k, v in overrides.items() if v is not None})
        if personality == "ardusub" and p.get("SCR_ENABLE") == 1.0:  # the script creates its parameters
            for k, v in SCRIPT_PARAM_DEFAULTS.items():
                p.setdefault(k, v)
        for k, v in overrides.items():
            if v is None:
                p.pop(k, None)
        self.values = p
        self.names = list(p)

    def get(self, name: str, default=None):
        return self.values.get(name, default)

    def _type(self, name: str) -> int:
        if name.startswith("NNT_"):
            return mavlink2.MAV_PARAM_TYPE_REAL32
        if any(s in name for s in _INT_NAMES):
            return mavlink2.MAV_PARAM_TYPE_INT32 if self.bytewise else mavlink2.MAV_PARAM_TYPE_INT16
        return mavlink2.MAV_PARAM_TYPE_REAL32

    def value_message(self, name: str):
        i = self.names.index(name)
        v, typ = float(self.values[name]), self._type(name)
        if self.bytewise and typ == mavlink2.MAV_PARAM_TYPE_INT32:
            v = struct.unpack("<f", struct.pack("<i", int(v)))[0]  # PX4: the int32's bytes in the float
        return mavlink2.MAVLink_param_value_message(name.encode(), v, typ, len(self.names), i)

    def answer(self, m) -> list:
        if m.get_type() == "PARAM_REQUEST_LIST":
            return [self.value_message(n) for n in self.names]
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if m.param_index >= 0:
            return [self.value_message(self.names[m.param_index])] if m.param_index < len(self.names) else []
        return [self.value_message(name)] if name in self.values else []  # unknown: no answer (as ArduPilot)


# ------------------------------------------------------------------ outputs


class PwmOutputs:
    """What the plant's ESCs see from a PWM personality: ``target()`` like :class:`~hil_plant.vehicle_link.EscInput`.

    ``pwm_of(channel, now_s)`` is the firmware's output; the normalised ESC command
    is ``(pwm − 1500) / 400``. None until a thruster output first leaves neutral:
    the realtime plant holds its start until then (a flying start, as for the HIL
    route, whose plant waits for an armed command; a real vehicle does not wait).
    """

    def __init__(self, firmware, channels, now: Callable[[], float]):
        self.fw, self.channels, self.now = firmware, tuple(channels), now
        self.started = False

    def put(self, cmd, vehicle_armed: bool, plant_t_s: float) -> None:  # HIL_ACTUATOR_CONTROLS: not for us
        return None

    def answer(self, cmd, vehicle_armed: bool, plant_t_s: float) -> np.ndarray | None:
        """Lockstep: the firmware's outputs once the frame's route messages (then its sync token) are in."""
        return self.target(plant_t_s, vehicle_armed)

    def pwm(self) -> np.ndarray:
        t = self.now()
        return np.array([self.fw.pwm_of(ch, t) for ch in self.channels], float)

    def target(self, plant_t_s: float, vehicle_armed: bool) -> np.ndarray | None:
        if not self.fw.driven:
            return None
        pwm = self.pwm()
        if not self.started:
            if not (pwm != PWM_NEUTRAL).any():
                return None
            self.started = True
        return (pwm - PWM_NEUTRAL) / 400.0


class _Firmware:
    """Common state: parameters, the link (arming), counters, replies to send."""

    def __init__(self, params: ParamTable, link, now: Callable[[], float], log):
        self.params, self.link, self.now, self.log = params, link, now, log
        self.counters: dict[str, int] = {}
        self.driven = False
        self.boot_s = now()

    def count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    @property
    def armed(self) -> bool:
        return self.link.armed

    def disarm(self, why: str) -> None:
        if self.link.armed:
            self.link.armed = False
            self.log(f"disarmed: {why}")

    def tick(self, now_s: float) -> list:
        return []

    def handle(self, m, now_s: float) -> list | None:
        """Replies to ``m``, or None if this firmware does not handle it."""
        return None


class ArduSubFirmware(_Firmware):
    """ArduSub's RC override, pilot-input failsafe, outputs, DO_SET_SERVO and thrusters.lua (module docstring)."""

    def __init__(self, params, link, now, log):
        super().__init__(params, link, now, log)
        self.rc_in: list[int | None] = [None] * 18
        self.override_ms: list[float | None] = [None] * 18
        self.last_pilot_input_s = self.boot_s
        self.pilot_failsafe = False
        self.servo_value: dict[int, int] = {}  # DO_SET_SERVO values by output channel
        self.ign_small: dict[int, int] = {}  # output → RC value when DO_SET_SERVO took it over
        self.lua: dict[int, tuple[int, float]] = {}  # output → (pwm, expiry s)
        self.lua_applied = 0
        self._next_report_s = self.boot_s + 1.0

    # ------------------------------------------------------------ ids and parameters

    def p(self, name: str, default=None):
        return self.params.get(name, default)

    def is_gcs(self, sysid: int) -> bool:
        if self.p("MAV_GCS_SYSID") is not None:
            lo = int(self.p("MAV_GCS_SYSID"))
            return lo <= sysid <= max(lo, int(self.p("MAV_GCS_SYSID_HI", lo) or lo))
        return sysid == int(self.p("SYSID_MYGCS", 255))

    def _function(self, ch: int) -> int:
        return int(self.p(f"SERVO{ch}_FUNCTION", 0))

    # ------------------------------------------------------------ messages

    def handle(self, m, now_s: float) -> list | None:
        kind = m.get_type()
        if kind == "RC_CHANNELS_OVERRIDE":
            return self._override(m, now_s)
        if kind == "MANUAL_CONTROL":
            return self._manual_control(m, now_s)
        if kind == "COMMAND_LONG":
            if m.command == mavlink2.MAV_CMD_DO_SET_SERVO:
                return self._set_servo(m)
            if m.command == LUA_COMMAND and self.p("NNT_ENABLE") is not None:
                self._lua(m, now_s)
                return []  # blocked by the script: no ack
        return None

    def _override(self, m, now_s: float) -> list:
        if not self.is_gcs(m.get_srcSystem()):
            self.count("override_wrong_sysid")
            return []
        if m.target_system not in (0, self.link.system_id):
            self.count("override_other_target")
            return []
        self.last_pilot_input_s = now_s  # ArduSub: an override is pilot input
        if self.p("RC_OVERRIDE_TIME", 3.0) == 0:
            self.count("override_disabled")
            return []
        vals = [getattr(m, f"chan{i + 1}_raw") for i in range(18)]
        for i, v in enumerate(vals):
            if v == UINT16_MAX or (i >= 8 and v == 0):
                continue
            if v == 0 or (i >= 8 and v == UINT16_MAX - 1):
                continue  # release to the receiver: there is none, the last value sticks
            self._set_rc(i, int(v), now_s)
        self.count("override_accepted")
        return []

    def _set_rc(self, i: int, v: int, now_s: float) -> None:
        self.rc_in[i] = v
        self.override_ms[i] = now_s
        if i < 6 or self._rc_drives_thruster(i):
            self.driven = True

    def _rc_drives_thruster(self, i: int) -> bool:
        return any(self._function(ch) in (51 + i,) for ch in range(1, 17))

    def _manual_control(self, m, now_s: float) -> list:
        if not self.is_gcs(m.get_srcSystem()):
            return []
        self.last_pilot_input_s = now_s
        # ArduSub's joystick map (simplified): x forward → RC5, y lateral → RC6, z throttle (0..1000) → RC3,
        # r yaw → RC4; RC1/RC2 (pitch/roll) neutral; RC7..11 neutral.
        chans = [1500, 1500, 1100 + 0.8 * m.z, 1500 + 0.4 * m.r, 1500 + 0.4 * m.x, 1500 + 0.4 * m.y] + [1500] * 5
        for i, v in enumerate(chans):
            self._set_rc(i, int(round(v)), now_s)
        self.count("manual_control")
        return []

    def _set_servo(self, m) -> list:
        ch, pwm = int(m.param1), int(m.param2)
        ack = lambda r: [codec.command_ack(m.command, r, m.get_srcSystem(), m.get_srcComponent())]  # noqa: E731
        if not 1 <= ch <= 16:
            return ack(mavlink2.MAV_RESULT_FAILED)
        f = self._function(ch)
        if f not in (0, 1) and not 51 <= f <= 66:
            self.count("servo_refused")
            return [codec.statustext(mavlink2.MAV_SEVERITY_INFO, f"ServoRelayEvent: Channel {ch} is already in use"),
                    *ack(mavlink2.MAV_RESULT_FAILED)]
        self.servo_value[ch] = pwm
        rc = self._rc_of_output(ch)
        self.ign_small[ch] = self.rc_in[rc] if rc is not None and self.rc_in[rc] is not None else PWM_NEUTRAL
        self.driven = True
        self.count("servo_accepted")
        return ack(mavlink2.MAV_RESULT_ACCEPTED)

    def _lua(self, m, now_s: float) -> None:
        p = self.p
        if p("NNT_ENABLE") != 1 or m.get_srcSystem() != int(p("NNT_SYSID", 255)):
            self.count("lua_ignored")
            return
        if p("NNT_ARMREQ") == 1 and not self.armed:
            self.count("lua_ignored_disarmed")
            return
        timeout_ms = math.floor(p("NNT_TIMEOUT", 0))
        if timeout_ms <= 0 or not math.isfinite(m.param7):
            self.count("lua_ignored")
            return
        packed, mask = int(math.floor(m.param7 + 0.5)), int(math.floor(p("NNT_CHMASK", 0)))
        for i, pwm in enumerate((m.param1, m.param2, m.param3, m.param4, m.param5, m.param6)):
            if not math.isfinite(pwm):
                continue
            ch = ((packed >> (4 * i)) & 0xF) + 1
            if (mask >> (ch - 1)) & 1:
                self.lua[ch] = (int(math.floor(max(1100.0, min(1900.0, pwm)) + 0.5)), now_s + timeout_ms / 1000.0)
                self.driven = True
        self.lua_applied += 1

    # ------------------------------------------------------------ time and outputs

    def tick(self, now_s: float) -> list:
        out = []
        fs = int(self.p("FS_PILOT_INPUT", 0))
        if fs == 0:
            self.pilot_failsafe = False
        elif now_s < self.last_pilot_input_s + float(self.p("FS_PILOT_TIMEOUT", 3.0)):
            self.pilot_failsafe = False
        elif not self.pilot_failsafe:
            self.pilot_failsafe = True
            self.count("pilot_failsafe")
            out.append(codec.statustext(mavlink2.MAV_SEVERITY_CRITICAL, "Lost manual control"))
            for i in range(6):  # set_neutral_controls(): RC 1-6 to 1500
                self.rc_in[i] = PWM_NEUTRAL
                self.override_ms[i] = now_s
            if fs == 2:
                self.disarm("pilot input failsafe")
        if self.p("NNT_ENABLE") is not None and now_s >= self._next_report_s:
            self._next_report_s = now_s + 1.0
            out.append(mavlink2.MAVLink_named_value_float_message(int((now_s - self.boot_s) * 1e3) & 0xFFFFFFFF,
                                                                 b"NNT_RX", float(self.lua_applied)))
        return out

    def _rc_of_output(self, ch: int) -> int | None:
        f = self._function(ch)
        if 51 <= f <= 66:
            return f - 51
        if f == 1:
            return ch - 1
        return None

    def pwm_of(self, ch: int, now_s: float) -> int:
        lua = self.lua.get(ch)
        if lua is not None and now_s < lua[1]:
            return lua[0]
        rc = self._rc_of_output(ch)
        if rc is not None:
            v = self.rc_in[rc]
            if ch in self.ign_small:
                if v is None or abs(v - self.ign_small[ch]) <= RCIN_DEADZONE_US:
                    return self.servo_value[ch]
                del self.ign_small[ch]  # the RC input moved: passthrough again
            return PWM_NEUTRAL if v is None else v  # unclamped, not gated by arming
        if self._function(ch) == 0:
            return self.servo_value.get(ch, PWM_NEUTRAL)
        return PWM_NEUTRAL  # motors and other functions: ArduSub's mixer, neutral without pilot input


class Px4Firmware(_Firmware):
    """PX4's Actuator Set outputs (module docstring)."""

    def __init__(self, params, link, now, log):
        super().__init__(params, link, now, log)
        self.data = [math.nan] * 6

    def handle(self, m, now_s: float) -> list | None:
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_DO_SET_ACTUATOR:
            if int(m.param7 + 0.5) == 0:
                self.data = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6]
                self.driven = True
            self.count("actuator_set")
            return [codec.command_ack(m.command, mavlink2.MAV_RESULT_ACCEPTED, m.get_srcSystem(), m.get_srcComponent())]
        return None

    def pwm_of(self, ch: int, now_s: float) -> int:
        p = self.params
        dis = p.get(f"PWM_MAIN_DIS{ch}", PWM_NEUTRAL)
        f = int(p.get(f"PWM_MAIN_FUNC{ch}", 0))
        if not self.armed or not 301 <= f <= 306:
            return dis
        v = self.data[f - 301]
        if not math.isfinite(v):
            return dis
        lo, hi = p.get(f"PWM_MAIN_MIN{ch}", 1000.0), p.get(f"PWM_MAIN_MAX{ch}", 2000.0)
        v = max(-1.0, min(1.0, v))
        return lo + (v + 1.0) * 0.5 * (hi - lo)


# ------------------------------------------------------------------ the link


def _version(major: int, minor: int, patch: int) -> int:
    return (major << 24) | (minor << 16) | (patch << 8) | mavlink2.FIRMWARE_VERSION_TYPE_OFFICIAL


class PersonalityLink:
    """Wraps the plant's :class:`~hil_plant.vehicle_link.VehicleLink`: the firmware's message handling.

    Everything the server uses (``poll``, ``send_bufs``, ``frame_datagrams``,
    ``armed``, ``counters`` …) is the wrapped link's; ``service`` and ``heartbeat``
    are the personality's.
    """

    def __init__(self, inner, personality: str, params: ParamTable, now: Callable[[], float] = time.monotonic,
                 log=None):
        self.__dict__["inner"] = inner
        self.personality = personality
        self.params = params
        self.now = now
        log = log or (lambda s: None)
        self.firmware = {"ardusub": ArduSubFirmware, "px4": Px4Firmware}.get(personality, _Firmware)(
            params, inner, now, log)
        self.suppressed: set[str] = set()
        if personality == "ardusub":
            if params.get("POSITION_SOURCE", 1) == 0:
                self.suppressed.add("LOCAL_POSITION_NED")  # no position source / EKF origin: never sent
            for name, hz in ARDUSUB_STREAM_HZ.items():
                inner._set_hz(name, hz)
            inner._defaults = dict(inner.intervals)

    def __getattr__(self, name):
        return getattr(self.__dict__["inner"], name)

    def __setattr__(self, name, value):
        if name in ("armed", "peer", "intervals"):
            setattr(self.inner, name, value)
        else:
            self.__dict__[name] = value

    # ------------------------------------------------------------ sending

    def heartbeat(self) -> None:
        inner = self.inner
        armed = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if inner.armed else 0
        state = mavlink2.MAV_STATE_ACTIVE if inner.armed else mavlink2.MAV_STATE_STANDBY
        if self.personality == "ardusub":
            hb = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed, 19, state, 3)
        elif self.personality == "px4":
            hb = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_PX4,
                                                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed, 1 << 16,
                                                    state, 3)
        else:
            hb = codec.vehicle_heartbeat(inner.armed)
        inner.send(hb)

    def frame_datagrams(self, frame, k: int, lockstep: bool) -> list[bytes]:
        if not self.suppressed:
            return self.inner.frame_datagrams(frame, k, lockstep)
        inner = self.inner
        bufs = []
        names = [n for n in inner.due(k, lockstep) if n not in self.suppressed]
        for msg in codec.sensor_messages(frame, names):
            if inner.dropout and inner._drop_rng.random() < inner.dropout:
                inner.counters["dropped"] += 1
                continue
            bufs.append(codec.pack(inner.mav, msg))
        return [b"".join(bufs)] if lockstep else bufs

    def autopilot_version(self):
        v = {"ardusub": _version(*ARDUSUB_VERSION), "px4": _version(*PX4_VERSION)}.get(self.personality, 0)
        caps = mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        if self.personality == "px4":
            caps = mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        return mavlink2.MAVLink_autopilot_version_message(caps, v, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)

    # ------------------------------------------------------------ receiving

    def service(self, max_datagrams: int = 1000) -> list:
        inner = self.inner
        out = []
        for m, rx_ns in inner.receive(max_datagrams):
            out.extend(self.dispatch(m, rx_ns))
        for reply in self.firmware.tick(self.now()):
            inner.send(reply)
        inner.counters.update(self.firmware.counters)
        return out

    def dispatch(self, m, rx_ns: int) -> list:
        """Handle one received message; HIL commands are returned to the server (px4-hil only)."""
        inner = self.inner
        kind = m.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            cmd = codec.decode_actuator_controls(m)
            if self.personality == "px4-hil" or cmd.sync:  # a sync token ends a lockstep answer (any route)
                return [(cmd, inner.armed, rx_ns)]
            self.firmware.count("hil_ignored")
            return []
        if kind in ("PARAM_REQUEST_READ", "PARAM_REQUEST_LIST"):
            if m.target_system in (0, inner.system_id):
                for r in self.params.answer(m):
                    inner.send(r)
            return []
        if kind == "REQUEST_DATA_STREAM":
            if m.target_system in (0, inner.system_id):
                inner._data_stream(m)
            return []
        if kind == "COMMAND_LONG" and m.target_system not in (0, inner.system_id):
            return []
        if kind == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            if int(m.param1) == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                inner._ack(m, mavlink2.MAV_RESULT_ACCEPTED)
                inner.send(self.autopilot_version())
            else:
                inner._ack(m, mavlink2.MAV_RESULT_UNSUPPORTED)
            return []
        replies = self.firmware.handle(m, self.now())
        if replies is not None:
            for r in replies:
                inner.send(r)
            return []
        if kind == "COMMAND_LONG":
            inner._command(m)  # arm/disarm, message intervals (the plant's own handling)
        return []


# ------------------------------------------------------------------ signing


def load_signing_key(path: str | Path) -> bytes:
    """The key file of :func:`autopilot.signing.load_key` (32 raw bytes or 64 hex characters); a bad file is a
    :class:`ConfigError` for the plant's command line."""
    try:
        return load_key(path)
    except SigningError as exc:
        raise ConfigError(str(exc)) from None


# ------------------------------------------------------------------ wiring


def attach(cfg, link, esc, channels, log=None, now: Callable[[], float] = time.monotonic):
    """The server's ``(link, esc)`` for ``cfg.personality`` (see :class:`hil_plant.server.PlantConfig`).

    ``now``: the firmware's clock (s): the monotonic clock realtime, plant time in lockstep.
    """
    name = getattr(cfg, "personality", "px4-hil")
    if name not in PERSONALITIES:
        raise ConfigError(f"personality {name!r} unknown (known: {', '.join(PERSONALITIES)})")
    key_path = getattr(cfg, "signing_key", None)
    if key_path:
        key = load_signing_key(key_path)
        allow = bool(getattr(cfg, "signing_allow_unsigned", False))
        enable_on_link(link, key, allow_unsigned=allow)
    params = ParamTable(name, getattr(cfg, "params", None) or {})
    plink = PersonalityLink(link, name, params, now=now, log=log)
    if name == "px4-hil":
        return plink, esc
    return plink, PwmOutputs(plink.firmware, channels, plink.now)
