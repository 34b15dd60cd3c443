"""``ardusub-lua``: a COMMAND_LONG to the vehicle's ``thrusters.lua`` script, with a vehicle-side timeout.

Message (every loop period): COMMAND_LONG, ``command`` = MAV_CMD_USER_1 (31010),
``param1..param6`` = PWM (µs, ``1500 + 400 u`` rounded, 1100–1900) of slots 1–6
(thruster ``i`` → slot ``i + 1``; unused slots NaN), ``param7`` = the slots' output
channels packed 4 bits each, ``Σ (channel_i − 1) · 16^i`` (exact in a float32: 24
bits). No acknowledgement (one command per period); the script reports itself with
NAMED_VALUE_FLOAT ``NNT_RX`` (commands applied) once a second. Neutral: 1500 µs.

The script (``autopilot/routes/lua/thrusters.lua``, shipped as package data; copy
it to the autopilot's SD card ``APM/scripts/``) drives each slot's output with
``SRV_Channels:set_output_pwm_chan_timeout(ch − 1, pwm, NNT_TIMEOUT)``: when our
commands stop, every output returns to its own function after ``NNT_TIMEOUT`` ms
(motor functions 33–38: ArduSub's mixer, neutral while disarmed or without pilot
input). It accepts a command only from system ``NNT_SYSID``, only for outputs in
``NNT_CHMASK``, only while armed if ``NNT_ARMREQ = 1``, and clamps to 1100–1900.

Vehicle side: ``SCR_ENABLE = 1`` (reboot), the script on the SD card (reboot), then
``NNT_ENABLE = 1``, ``NNT_SYSID`` = our ``--system-id``, ``NNT_CHMASK`` covering the
thruster outputs, ``NNT_TIMEOUT`` (default 300 ms). With ``NNT_ARMREQ = 1`` (default)
the autopilot arms the vehicle and the pilot's disarm stops the thrusters at once.
"""
from __future__ import annotations

import math
from importlib import resources

import numpy as np

from auv.wire.mavlink import mavlink2
from autopilot.routes.base import ERROR, INFO, OK, UNSAFE, WARN, CheckContext, Finding, Route, param_or_none

__all__ = ["ArduSubLuaRoute", "LUA_COMMAND", "pack_channels", "unpack_channels", "script_text", "SCRIPT_PARAMS"]

LUA_COMMAND = mavlink2.MAV_CMD_USER_1  #: 31010
SCRIPT_PARAMS = {"NNT_ENABLE": 1.0, "NNT_TIMEOUT": 300.0, "NNT_SYSID": 255.0, "NNT_CHMASK": 63.0, "NNT_ARMREQ": 1.0}
"""The script's parameters and their defaults (created by the script when it starts)."""


def pack_channels(channels) -> float:
    """Output channels (1..16, at most 6) → param7: ``Σ (ch_i − 1) · 16^i``."""
    if len(channels) > 6:
        raise ValueError("at most 6 slots")
    v = 0
    for i, ch in enumerate(channels):
        if not 1 <= ch <= 16:
            raise ValueError(f"channel {ch} outside 1..16")
        v += (ch - 1) << (4 * i)
    return float(v)


def unpack_channels(param7: float, n: int = 6) -> list[int]:
    """Inverse of :func:`pack_channels` (what the script does)."""
    v = int(param7)
    return [((v >> (4 * i)) & 0xF) + 1 for i in range(n)]


def script_text() -> str:
    """The shipped Lua script."""
    return resources.files("autopilot.routes").joinpath("lua/thrusters.lua").read_text()


class ArduSubLuaRoute(Route):
    """COMMAND_LONG MAV_CMD_USER_1 to thrusters.lua (ArduSub scripting; vehicle-side timeout)."""

    name = "ardusub-lua"
    arms = True
    personality = "ardusub"
    firmware = "ardusub"
    max_thrusters = 6

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self._param7 = pack_channels(self.channels)

    def encode(self, u: np.ndarray, armed: bool, t_s: float, lockstep: bool) -> list:
        p = [math.nan] * 6
        for i, pwm in enumerate(self.pwm_of(u, armed)):
            p[i] = float(pwm)
        return [mavlink2.MAVLink_command_long_message(self.target_system, self.target_component, LUA_COMMAND, 0,
                                                      *p, self._param7)]

    def chmask(self) -> int:
        return sum(1 << (c - 1) for c in self.channels)

    def vehicle_setup(self) -> dict[str, float]:
        return {"SCR_ENABLE": 1.0, "NNT_ENABLE": 1.0, "NNT_SYSID": float(self.system_id),
                "NNT_CHMASK": float(self.chmask()), "NNT_TIMEOUT": 300.0, "NNT_ARMREQ": 1.0,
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
            out.append(Finding(ERROR, "NNT_CHMASK", f"{mask} excludes thruster outputs {missing} "
                                                    f"(set {mask | self.chmask()})"))
        else:
            out.append(Finding(OK, "NNT_CHMASK", f"{mask} covers outputs {self.channels}"))
        tmo = param_or_none(params, "NNT_TIMEOUT")
        if tmo is not None and not 1 <= tmo <= 65535:
            out.append(Finding(ERROR, "NNT_TIMEOUT", f"{tmo:g} ms: the script rejects every command outside "
                                                     "1-65535 ms (keep it in 50-1000 ms)"))
        elif tmo is None or tmo > 1000:
            out.append(Finding(UNSAFE, "NNT_TIMEOUT", f"{tmo} ms: keep it in 50-1000 ms"))
        else:
            out.append(Finding(OK, "NNT_TIMEOUT", f"{tmo:g} ms: outputs return to their function after it"))
        arm = param_or_none(params, "NNT_ARMREQ")
        fs = param_or_none(params, "FS_PILOT_INPUT")
        if arm == 1 and fs == 2:
            out.append(Finding(WARN, "FS_PILOT_INPUT", "2 (disarm): without a joystick sending MANUAL_CONTROL the "
                                                       "vehicle disarms after FS_PILOT_TIMEOUT and, with NNT_ARMREQ "
                                                       "1, the script stops: keep the joystick or set 1"))
        for c in self.channels:
            f = param_or_none(params, f"SERVO{c}_FUNCTION")
            if f is not None and 51 <= f <= 66:
                out.append(Finding(UNSAFE, f"SERVO{c}_FUNCTION", f"{int(f)} (RC passthrough): after the timeout "
                                                                 "the output returns to the last RC override, "
                                                                 "which sticks; use the motor functions 33-38"))
            elif f is not None:
                out.append(Finding(INFO, f"SERVO{c}_FUNCTION", f"{int(f)}: the output's own function after the timeout"))
        return out

    def vehicle_timeout_s(self, params: dict) -> float | None:
        tmo = param_or_none(params, "NNT_TIMEOUT")
        return None if tmo is None or tmo <= 0 else tmo / 1000.0
