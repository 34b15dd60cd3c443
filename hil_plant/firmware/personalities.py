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
    * HEARTBEAT SUBMARINE / ARDUPILOTMEGA, custom mode MANUAL (19; another with
      ``hil-plant --flight-mode N`` or MAV_CMD_DO_SET_MODE, param1 with
      MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the mode: ArduSub's mode numbers,
      ArduSub/mode.h; the mode is reported only, the plant does not emulate
      ArduSub's controllers); AUTOPILOT_VERSION
      4.5.7; default streams ATTITUDE 10 Hz, LOCAL_POSITION_NED 3 Hz (none with
      ``--param POSITION_SOURCE=0``: no position source / EKF origin), RAW_IMU
      2 Hz, SCALED_PRESSURE 2 Hz, the rest off until requested.
``px4``
    PX4 1.14: MAV_CMD_DO_SET_ACTUATOR (param7 = 0 → Actuator Set 1–6, acknowledged;
    NaN = disarmed value) drives outputs with ``PWM_MAIN_FUNCn = 301..306``, mapped
    −1..1 → PWM_MAIN_MINn..MAXn while armed, ``PWM_MAIN_DISn`` while disarmed; no
    timeout. Motors 101–112 output the disarmed value. HEARTBEAT SUBMARINE / PX4,
    custom mode main mode MANUAL (``1 << 16``; MAV_CMD_DO_SET_MODE param2 main mode,
    param3 sub mode, or ``--flight-mode`` the whole custom mode); PARAM_VALUE of
    integer parameters encoded bytewise (as PX4 does).

The frame of ``ardusub`` and ``px4`` (their FRAME_CONFIG / CA_ROTOR_COUNT and
output functions) follows the plant's vehicle file: :mod:`hil_plant.firmware.params`.

Every personality answers PARAM_REQUEST_READ (by name or index) and
PARAM_REQUEST_LIST, and MAV_CMD_REQUEST_MESSAGE for AUTOPILOT_VERSION. The
emulation runs on the firmware's clock (its ``millis()``): the plant's monotonic
clock realtime; in lockstep (``--mode lockstep``, the CI flights of every route)
plant time, as ArduPilot's SITL runs in lockstep with its simulator. In lockstep the
autopilot ends each frame's answer with a sync token (a HIL_ACTUATOR_CONTROLS that
is not armed, :func:`auv.wire.mavlink.encode_lockstep_sync`); the plant
steps on the firmware's outputs once it has arrived. Real firmware has no such
lockstep: a real vehicle is flown realtime.

Signing (``--signing-key FILE``): the plant signs what it sends and rejects
unsigned messages (unless ``--signing-allow-unsigned``); the key file format is
that of :mod:`auv.wire.signing` (32 raw bytes or 64 hex characters).

Modules: :mod:`hil_plant.firmware.params` (parameter tables, ``--param``),
:mod:`hil_plant.firmware.base` (common firmware state, PWM outputs to the ESCs),
:mod:`hil_plant.firmware.ardusub` and :mod:`hil_plant.firmware.px4` (the firmware
emulations); this module: the link wrapper (:class:`PersonalityLink`: heartbeat,
parameters, AUTOPILOT_VERSION, streams), signing keys and :func:`attach`.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from auv.wire.signing import SigningError, enable_on_link, load_key
from auv.config.validate import ConfigError
from hil_plant.firmware.ardusub import ARDUSUB_STREAM_HZ, ARDUSUB_VERSION, ArduSubFirmware
from hil_plant.firmware.base import PwmOutputs, _Firmware
from hil_plant.firmware.params import SCRIPT_PARAM_DEFAULTS, ParamTable, default_params, parse_param
from hil_plant.firmware.px4 import PX4_VERSION, Px4Firmware

__all__ = ["PERSONALITIES", "attach", "PersonalityLink", "ArduSubFirmware", "Px4Firmware", "ParamTable",
           "default_params", "parse_param", "load_signing_key", "SCRIPT_PARAM_DEFAULTS", "PwmOutputs",
           "ARDUSUB_MODES", "DEFAULT_CUSTOM_MODE"]

PERSONALITIES = ("px4-hil", "ardusub", "px4")
ARDUSUB_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 7: "CIRCLE", 9: "SURFACE",
                 16: "POSHOLD", 19: "MANUAL", 20: "MOTOR_DETECT", 21: "SURFTRAK"}
"""ArduSub's flight modes (HEARTBEAT custom_mode; ArduSub/mode.h Mode::Number): DO_SET_MODE accepts these."""
DEFAULT_CUSTOM_MODE = {"ardusub": 19, "px4": 1 << 16, "px4-hil": 0}
"""The HEARTBEAT custom_mode at boot: ArduSub MANUAL, PX4 main mode MANUAL."""


# ------------------------------------------------------------------ the link


def _version(major: int, minor: int, patch: int) -> int:
    return (major << 24) | (minor << 16) | (patch << 8) | mavlink2.FIRMWARE_VERSION_TYPE_OFFICIAL


class PersonalityLink:
    """Wraps the plant's :class:`~hil_plant.link.vehicle_link.VehicleLink`: the firmware's message handling.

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
        self.custom_mode = DEFAULT_CUSTOM_MODE.get(personality, 0)
        # The inner link sends a HEARTBEAT of its own when it arms or disarms: it must be the personality's
        # (a generic, HIL-flagged, custom_mode-0 HEARTBEAT from an "ArduSub" reads as a mode change).
        inner.heartbeat = self.heartbeat
        if personality == "ardusub":
            if params.get("POSITION_SOURCE", 1) == 0:
                self.suppressed.add("LOCAL_POSITION_NED")  # no position source / EKF origin: never sent
            for name, hz in ARDUSUB_STREAM_HZ.items():
                inner._set_hz(name, hz)
            inner._defaults = dict(inner.intervals)

    def __getattr__(self, name):
        return getattr(self.__dict__["inner"], name)

    def __setattr__(self, name, value):
        if name in ("armed", "peer", "intervals", "clock_ns", "sensor_hz"):
            setattr(self.inner, name, value)
        else:
            self.__dict__[name] = value

    # ------------------------------------------------------------ sending

    def heartbeat(self) -> None:
        self.inner.send(self.heartbeat_message())

    def heartbeat_message(self):
        inner = self.inner
        armed = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if inner.armed else 0
        state = mavlink2.MAV_STATE_ACTIVE if inner.armed else mavlink2.MAV_STATE_STANDBY
        if self.personality == "ardusub":
            hb = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed,
                                                    self.custom_mode, state, 3)
        elif self.personality == "px4":
            hb = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_PX4,
                                                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed,
                                                    self.custom_mode, state, 3)
        else:
            hb = codec.vehicle_heartbeat(inner.armed)
        return hb

    def _set_mode(self, m) -> int:
        """MAV_CMD_DO_SET_MODE (param1 base mode with CUSTOM_MODE_ENABLED, param2 custom mode; PX4: param2 main
        mode, param3 sub mode) → the MAV_RESULT."""
        if not int(m.param1) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink2.MAV_RESULT_UNSUPPORTED
        if self.personality == "ardusub":
            mode = int(m.param2)
            if mode not in ARDUSUB_MODES:
                return mavlink2.MAV_RESULT_FAILED
            self.custom_mode = mode
        else:
            self.custom_mode = (int(m.param2) & 0xFF) << 16 | (int(m.param3) & 0xFF) << 24
        self.firmware.log(f"mode {self.custom_mode}")
        return mavlink2.MAV_RESULT_ACCEPTED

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
        if kind == "TIMESYNC":  # ArduSub and PX4 answer it with their boot clock; the plant with plant time
            inner.answer_timesync(m)
            return []
        if kind == "COMMAND_LONG" and m.target_system not in (0, inner.system_id):
            return []
        if kind == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_DO_SET_MODE and self.personality != "px4-hil":
            inner._ack(m, self._set_mode(m))
            inner.send(self.heartbeat_message())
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
    """The key file of :func:`auv.wire.signing.load_key` (32 raw bytes or 64 hex characters); a bad file is a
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
    params = ParamTable(name, getattr(cfg, "params", None) or {}, channels=channels)
    plink = PersonalityLink(link, name, params, now=now, log=log)
    if name == "px4-hil":
        return plink, esc
    return plink, PwmOutputs(plink.firmware, channels, plink.now)
