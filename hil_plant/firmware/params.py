"""Firmware parameters of the plant personalities: defaults, ``--param`` parsing, the PARAM_* answers.

:class:`ParamTable` holds a personality's parameters (:func:`default_params`, then
the ``--param NAME=VALUE`` overrides of :func:`parse_param`; ``NAME=none`` removes
one) and answers PARAM_REQUEST_READ (by name or index) and PARAM_REQUEST_LIST, as
ArduPilot does (an unknown name gets no answer) or, for ``px4``, with integer
parameters encoded bytewise. ArduSub with ``SCR_ENABLE = 1`` also has the
parameters thrusters.lua creates (:data:`SCRIPT_PARAM_DEFAULTS`). The
personalities themselves: :mod:`hil_plant.firmware.personalities`.

The emulated vehicle's frame follows the plant's thrusters (``channels``, the
output channel of each thruster of the plant's vehicle file, in file order), so
that ``autopilot check`` finds the firmware set up for the vehicle it flies:

* ``ardusub``: thruster ``i`` on output ``c`` → ``SERVOc_FUNCTION = 33 + i``
  (Motor ``i + 1``), every other output of 1–16 disabled (0); ``FRAME_CONFIG``
  the ArduSub frame with that many motors (:data:`ARDUSUB_FRAME_OF_COUNT`: 6 →
  1 VECTORED, 8 → 2 VECTORED_6DOF, 3 → 4 SIMPLEROV_3, else 7 CUSTOM);
  ``SERVOn_MIN/MAX/TRIM`` 1100/1900/1500 (ArduPilot's defaults).
* ``px4``: ``PWM_MAIN_FUNCc = 101 + i`` (Motor ``i + 1``), the other outputs of
  1–8 disabled (0); ``CA_ROTOR_COUNT`` = the number of thrusters.

``--param`` overrides any of it (a mismatched frame for a test: ``FRAME_CONFIG=2
SERVO7_FUNCTION=39 SERVO8_FUNCTION=40``). Without ``channels``: outputs 1–6.
"""
from __future__ import annotations

import struct

from auv.wire.mavlink import mavlink2

__all__ = ["ParamTable", "default_params", "parse_param", "SCRIPT_PARAM_DEFAULTS", "ARDUSUB_FRAME_OF_COUNT",
           "DEFAULT_CHANNELS"]

SCRIPT_PARAM_DEFAULTS = {"NNT_ENABLE": 1.0, "NNT_TIMEOUT": 300.0, "NNT_SYSID": 255.0, "NNT_CHMASK": 63.0,
                         "NNT_ARMREQ": 1.0, "NNT_FALLBACK": 0.0}
"""thrusters.lua's parameters and defaults (the script's add_param calls; a test keeps them equal).
``NNT_FALLBACK`` 0: the script holds neutral after ``NNT_TIMEOUT``; 1: the outputs go back to their functions."""


ARDUSUB_FRAME_OF_COUNT = {6: 1, 8: 2, 3: 4}
"""Thrusters → the ArduSub ``FRAME_CONFIG`` with that many motors (1 VECTORED, 2 VECTORED_6DOF, 4 SIMPLEROV_3;
AP_Motors6DOF::setup_motors); any other count: 7 CUSTOM."""
DEFAULT_CHANNELS = (1, 2, 3, 4, 5, 6)
"""The thruster outputs when the plant's are not given (a six-thruster vehicle on outputs 1–6)."""


def default_params(personality: str, channels=None) -> dict[str, float]:
    """The personality's parameters for thrusters on output ``channels`` (1-based, vehicle-file order)."""
    channels = tuple(int(c) for c in (DEFAULT_CHANNELS if channels is None else channels))
    motor_of = {c: i for i, c in enumerate(channels)}  # output → motor index (0-based)
    if personality == "ardusub":
        p = {}
        for n in range(1, 17):  # BlueROV: Motor i + 1 on the output of thruster i
            p[f"SERVO{n}_FUNCTION"] = float(33 + motor_of[n] if n in motor_of else 0)
        for n in range(1, 17):
            p.update({f"SERVO{n}_MIN": 1100.0, f"SERVO{n}_MAX": 1900.0, f"SERVO{n}_TRIM": 1500.0})
        p["FRAME_CONFIG"] = float(ARDUSUB_FRAME_OF_COUNT.get(len(channels), 7))
        p.update({"SYSID_THISMAV": 1.0, "SYSID_MYGCS": 255.0, "RC_OVERRIDE_TIME": 3.0, "FS_PILOT_INPUT": 2.0,
                  "FS_PILOT_TIMEOUT": 3.0, "FS_GCS_ENABLE": 0.0, "MOT_PWM_MIN": 1100.0, "MOT_PWM_MAX": 1900.0,
                  "SCR_ENABLE": 0.0, "POSITION_SOURCE": 1.0})
        return p
    if personality == "px4":
        p = {}
        for n in range(1, 9):
            p.update({f"PWM_MAIN_FUNC{n}": float(101 + motor_of[n] if n in motor_of else 0),
                      f"PWM_MAIN_MIN{n}": 1100.0, f"PWM_MAIN_MAX{n}": 1900.0, f"PWM_MAIN_DIS{n}": 1500.0})
        p["CA_ROTOR_COUNT"] = float(len(channels))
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
              "SYS_HITL", "NAV_DLL_ACT", "COM_DL_LOSS_T", "MAV_SYS_ID", "POSITION_SOURCE", "MAV_GCS_SYSID",
              "FRAME_CONFIG", "CA_ROTOR_COUNT", "_MIN", "_MAX", "_TRIM")


class ParamTable:
    """The personality's parameters, answered over PARAM_REQUEST_READ / PARAM_REQUEST_LIST."""

    def __init__(self, personality: str, overrides: dict[str, float | None] | None = None, channels=None):
        self.bytewise = personality == "px4"
        p = default_params(personality, channels)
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
