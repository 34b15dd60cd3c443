"""``ardusub-lua``: a COMMAND_LONG to the vehicle's ``thrusters.lua`` script, with a vehicle-side timeout.

Message (every loop period, up to 12 thrusters in one message, not acknowledged):
COMMAND_LONG, ``command`` = MAV_CMD_USER_2 (31011; the layout before this one used
MAV_CMD_USER_1, which the script ignores), ``param7`` = the outputs it drives as a
bitmask (bit ``c − 1`` = output ``c``, 1..65535). Its set bits in ascending output
order are the *slots*; thruster ``i`` is in the slot of its ``channel``. Two slots
share one param: ``param_k = 1000 · (pwm_{2k−1} − 1000) + (pwm_{2k} − 1000)`` with
``pwm`` in whole µs (``1500 + 400 u`` rounded, 1100–1900), so ``500500`` is two
neutral slots and ``700300`` is 1700 µs and 1300 µs (at most 999999: exact in a
float32); the half of a pair without a slot is 0 and a param without a slot NaN.
:func:`encode_slots` / :func:`decode_slots` are the two directions. The script
reports itself with NAMED_VALUE_FLOAT ``NNT_RX`` (commands applied) once a second.
Neutral: 1500 µs in every slot.

A command is applied whole or not at all (one message carries every thruster, so a
lost message leaves the previous command in force on every output alike, never half
of one): the script refuses it if ``param7`` is not an integer 1..65535, names an
output outside ``NNT_CHMASK`` or more than 12 outputs, or if a param that carries a
slot is not an integer 0..999999.

The script (``autopilot/routes/lua/thrusters.lua``, shipped as package data; copy
it to the autopilot's SD card ``APM/scripts/``) drives each slot's output with
``SRV_Channels:set_output_pwm_chan_timeout``. When our commands stop, each output
holds its last command ``NNT_TIMEOUT`` ms (to the script's next run, every 5 ms), then:

* ``NNT_FALLBACK = 0`` (default): the script holds the output at **neutral** (1500 µs,
  renewed every run), until a new command, a disarm (``NNT_ARMREQ = 1``) or
  ``NNT_ENABLE`` ≠ 1 hands the outputs back to their functions. ArduSub's mixer does
  not get them back on its own: in STABILIZE or DEPTH_HOLD it would thrust by itself.
  If the script itself stopped (a Lua error), the last override would end
  ``NNT_TIMEOUT`` + 50 ms after the command (a neutral hold 50 ms after it was last
  renewed) and the output return to its function.
* ``NNT_FALLBACK = 1``: an explicit choice to hand the outputs back to their own
  function (motor functions 33–40: ArduSub's mixer) after ``NNT_TIMEOUT``.

It accepts a command only from system ``NNT_SYSID``, only while armed if
``NNT_ARMREQ = 1`` (and releases every output on a disarm), and clamps to 1100–1900.

Vehicle side: ``SCR_ENABLE = 1`` (reboot), the script on the SD card (reboot), then
``NNT_ENABLE = 1``, ``NNT_SYSID`` = our ``--system-id``, ``NNT_CHMASK`` covering the
thruster outputs, ``NNT_TIMEOUT`` (default 300 ms), ``NNT_FALLBACK = 0``. With
``NNT_ARMREQ = 1`` (default) the autopilot arms the vehicle and the pilot's disarm
stops the thrusters at once. A script without ``NNT_FALLBACK`` is the older one (the
MAV_CMD_USER_1 layout): ``autopilot check`` says so.
"""
from __future__ import annotations

import math
from importlib import resources

import numpy as np

from auv.wire.mavlink import mavlink2
from autopilot.routes.base import ERROR, INFO, OK, UNSAFE, WARN, CheckContext, Finding, Route, param_or_none

__all__ = ["ArduSubLuaRoute", "LUA_COMMAND", "MAX_SLOTS", "encode_slots", "decode_slots", "script_text",
           "SCRIPT_PARAMS"]

LUA_COMMAND = mavlink2.MAV_CMD_USER_2  #: 31011
MAX_SLOTS = 12  #: six params of two slots
PAIR_MAX = 999_999  #: the largest param value the script accepts
SCRIPT_PARAMS = {"NNT_ENABLE": 1.0, "NNT_TIMEOUT": 300.0, "NNT_SYSID": 255.0, "NNT_CHMASK": 63.0, "NNT_ARMREQ": 1.0,
                 "NNT_FALLBACK": 0.0}
"""The script's parameters and their defaults (created by the script when it starts)."""


def encode_slots(channels, pwms) -> tuple[list[float], float]:
    """Output ``channels`` (1..16, distinct, at most 12) and their integer ``pwms`` (µs, 1000..1999) →
    ``(param1..param6, param7)`` of the message (module docstring)."""
    channels = [int(c) for c in channels]
    if len(channels) > MAX_SLOTS:
        raise ValueError(f"at most {MAX_SLOTS} slots")
    if len(set(channels)) != len(channels) or not all(1 <= c <= 16 for c in channels):
        raise ValueError(f"channels {channels}: distinct outputs 1..16 expected")
    by_channel = dict(zip(channels, (int(p) for p in pwms)))
    slots = [by_channel[c] for c in sorted(by_channel)]
    if not all(1000 <= p <= 1999 for p in slots):
        raise ValueError(f"PWM {slots}: 1000..1999 µs expected")
    params = [math.nan] * 6
    for k in range(0, len(slots), 2):
        second = slots[k + 1] - 1000 if k + 1 < len(slots) else 0
        params[k // 2] = float(1000 * (slots[k] - 1000) + second)
    return params, float(sum(1 << (c - 1) for c in channels))


def decode_slots(params, param7, chmask: int = 0xFFFF) -> dict[int, int] | None:
    """What the script makes of a message: output → PWM (µs, clamped to 1100..1900), or None if it refuses the
    whole command (module docstring; ``chmask``: ``NNT_CHMASK``)."""
    if not (math.isfinite(param7) and param7 == int(param7) and 1 <= param7 <= 0xFFFF):
        return None
    outputs = int(param7)
    if outputs & ~int(chmask):
        return None
    chans = [c for c in range(1, 17) if outputs >> (c - 1) & 1]
    if len(chans) > MAX_SLOTS:
        return None
    out = {}
    for k, c in enumerate(chans):
        v = params[k // 2]
        if not (math.isfinite(v) and v == int(v) and 0 <= v <= PAIR_MAX):
            return None
        offset = int(v) // 1000 if k % 2 == 0 else int(v) % 1000
        out[c] = max(1100, min(1900, 1000 + offset))
    return out


def script_text() -> str:
    """The shipped Lua script."""
    return resources.files("autopilot.routes").joinpath("lua/thrusters.lua").read_text()


class ArduSubLuaRoute(Route):
    """COMMAND_LONG MAV_CMD_USER_2 to thrusters.lua (ArduSub scripting; up to 12 thrusters; neutral after the
    vehicle-side timeout)."""

    name = "ardusub-lua"
    arms = True
    personality = "ardusub"
    firmware = "ardusub"
    max_thrusters = MAX_SLOTS
    max_thrusters_why = "one COMMAND_LONG carries 12 PWM slots (autopilot/routes/ardusub_lua.py)"

    def encode(self, u: np.ndarray, armed: bool, t_s: float, lockstep: bool) -> list:
        params, outputs = encode_slots(self.channels, self.pwm_of(u, armed))
        return [mavlink2.MAVLink_command_long_message(self.target_system, self.target_component, LUA_COMMAND, 0,
                                                      *params, outputs)]

    def chmask(self) -> int:
        return sum(1 << (c - 1) for c in self.channels)

    def vehicle_setup(self) -> dict[str, float]:
        return {"SCR_ENABLE": 1.0, "NNT_ENABLE": 1.0, "NNT_SYSID": float(self.system_id),
                "NNT_CHMASK": float(self.chmask()), "NNT_TIMEOUT": 300.0, "NNT_ARMREQ": 1.0, "NNT_FALLBACK": 0.0,
                "FS_PILOT_INPUT": 1.0}  # warn only: without a joystick, 2 would disarm (and stop the script)

    def params_to_read(self) -> list[str]:
        return [*self.vehicle_setup(), "FS_PILOT_TIMEOUT",
                *(f"SERVO{c}_FUNCTION" for c in self.channels)]

    def check_params(self, params: dict, ctx: CheckContext) -> list[Finding]:
        out = []
        scr = param_or_none(params, "SCR_ENABLE")
        if scr != 1:
            out.append(Finding(ERROR, "SCR_ENABLE", f"is {scr}: scripting is off (set 1, reboot)"))
        if param_or_none(params, "NNT_ENABLE") is None:
            out.append(Finding(ERROR, "thrusters.lua", "not running (no NNT_* parameters): copy it to "
                                                       "APM/scripts/ on the SD card and reboot"))
            return out
        out.append(Finding(OK, "thrusters.lua", "running (NNT_* parameters present)"))
        if param_or_none(params, "NNT_ENABLE") != 1:
            out.append(Finding(ERROR, "NNT_ENABLE", "is 0: the script ignores our commands"))
        sysid = param_or_none(params, "NNT_SYSID")
        if sysid is None or sysid != ctx.system_id:  # the script compares the value as it is (255.5 is nobody)
            out.append(Finding(ERROR, "NNT_SYSID", f"is {sysid}, our system id is {ctx.system_id}: "
                                                   "the script ignores our commands"))
        else:
            out.append(Finding(OK, "NNT_SYSID", f"{int(sysid)} (us)"))
        mask_raw = param_or_none(params, "NNT_CHMASK") or 0
        if not (0 <= mask_raw <= 65535 and mask_raw == int(mask_raw)):
            out.append(Finding(ERROR, "NNT_CHMASK", f"{mask_raw}: the script rejects every command (a whole "
                                                    f"number 0-65535; set {self.chmask()})"))
        mask = int(mask_raw) if 0 <= mask_raw <= 65535 else 0
        missing = [c for c in self.channels if not mask >> (c - 1) & 1]
        if missing:
            out.append(Finding(ERROR, "NNT_CHMASK", f"{mask} excludes thruster outputs {missing}: the script "
                                                    f"refuses every command (set {mask | self.chmask()})"))
        else:
            out.append(Finding(OK, "NNT_CHMASK", f"{mask} covers outputs {self.channels}"))
        fallback = param_or_none(params, "NNT_FALLBACK")
        after = "hold neutral" if fallback != 1 else "return to their function"
        tmo = param_or_none(params, "NNT_TIMEOUT")
        if tmo is not None and not 1 <= tmo <= 65535:
            out.append(Finding(ERROR, "NNT_TIMEOUT", f"{tmo:g} ms: the script rejects every command outside "
                                                     "1-65535 ms (keep it in 50-1000 ms)"))
        elif tmo is None or tmo > 1000:
            out.append(Finding(UNSAFE, "NNT_TIMEOUT", f"{tmo} ms: keep it in 50-1000 ms"))
        else:
            out.append(Finding(OK, "NNT_TIMEOUT", f"{tmo:g} ms: the outputs {after} after it"))
        if fallback is None:
            out.append(Finding(ERROR, "NNT_FALLBACK", "missing: the thrusters.lua on the SD card is an older one "
                                                      "(it listens for MAV_CMD_USER_1, not this autopilot's "
                                                      "MAV_CMD_USER_2, and hands the outputs to ArduSub's mixer "
                                                      "after NNT_TIMEOUT); copy the shipped script to APM/scripts/ "
                                                      "and reboot"))
        elif fallback == 1:
            out.append(Finding(UNSAFE, "NNT_FALLBACK", "1: after NNT_TIMEOUT the outputs go back to ArduSub's "
                                                       "mixer, which thrusts on its own in STABILIZE or DEPTH_HOLD "
                                                       "(set 0: the script holds neutral)"))
        else:
            out.append(Finding(OK, "NNT_FALLBACK", f"{fallback:g}: the script holds neutral after NNT_TIMEOUT "
                                                   "(until a disarm with NNT_ARMREQ 1, or NNT_ENABLE 0)"))
        arm = param_or_none(params, "NNT_ARMREQ")
        fs = param_or_none(params, "FS_PILOT_INPUT")
        if arm == 1 and fs == 2:
            out.append(Finding(WARN, "FS_PILOT_INPUT", "2 (disarm): without a joystick sending MANUAL_CONTROL the "
                                                       "vehicle disarms after FS_PILOT_TIMEOUT and, with NNT_ARMREQ "
                                                       "1, the script stops: keep the joystick or set 1"))
        for c in self.channels:
            f = param_or_none(params, f"SERVO{c}_FUNCTION")
            if f is not None and 51 <= f <= 66:
                out.append(Finding(UNSAFE, f"SERVO{c}_FUNCTION", f"{int(f)} (RC passthrough): when the script "
                                                                 "hands the output back (a disarm, NNT_FALLBACK 1) "
                                                                 "it returns to the last RC override, which "
                                                                 "sticks; use the motor functions 33-40"))
            elif f is not None:
                out.append(Finding(INFO, f"SERVO{c}_FUNCTION", f"{int(f)}: the output's own function when the "
                                                               "script hands it back"))
        return out

    def vehicle_timeout_s(self, params: dict) -> float | None:
        """``NNT_TIMEOUT`` (to the script's next run, 5 ms, not counted); None with ``NNT_FALLBACK = 1`` (ArduSub's
        mixer has the outputs then: neutral only in MANUAL without pilot input) or without the parameter."""
        tmo = param_or_none(params, "NNT_TIMEOUT")
        if param_or_none(params, "NNT_FALLBACK") in (None, 1.0):
            return None
        return None if tmo is None or tmo <= 0 else tmo / 1000.0
