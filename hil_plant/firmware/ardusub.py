"""The ``ardusub`` personality's firmware: ArduSub 4.5 as seen from the MAVLink link.

:class:`ArduSubFirmware` emulates, as read from ArduSub's source and the route
notes in :mod:`autopilot.routes` (the full list: :mod:`hil_plant.firmware.personalities`):

* RC_CHANNELS_OVERRIDE from the ground station (``SYSID_MYGCS`` or
  ``MAV_GCS_SYSID``[..``_HI``]), ``RC_OVERRIDE_TIME``, sticky last values;
  MANUAL_CONTROL mapped onto RC 1–11 (simplified); both count as pilot input;
* the pilot-input failsafe (``FS_PILOT_INPUT``, ``FS_PILOT_TIMEOUT``);
* the outputs by ``SERVOn_FUNCTION`` (RC passthrough 51–66 and 1, DO_SET_SERVO
  values on 0, neutral motors 33–40) and MAV_CMD_DO_SET_SERVO;
* thrusters.lua (``SCR_ENABLE = 1``): MAV_CMD_USER_1 of route ``ardusub-lua``
  with the script's checks, clamp and per-output ``NNT_TIMEOUT``, its release of
  the outputs on a disarm (``NNT_ARMREQ = 1``), and its NAMED_VALUE_FLOAT NNT_RX
  at 1 Hz. The script itself runs against this emulation in
  ``tests/test_lua_script.py``; what the emulation leaves out: the script handles
  a command at its next run (every 5 ms), not when it arrives, and its receive
  queue holds 10 messages (a burst of more within one run loses the newest).

Also ArduSub's version (AUTOPILOT_VERSION) and default stream rates, which
:class:`~hil_plant.firmware.personalities.PersonalityLink` uses.
"""
from __future__ import annotations

import math

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from hil_plant.firmware.base import PWM_NEUTRAL, _Firmware

__all__ = ["ArduSubFirmware", "UINT16_MAX", "LUA_COMMAND", "LUA_CHMASK_MAX", "LUA_LAYOUT_MAX", "RCIN_DEADZONE_US",
           "ARDUSUB_VERSION", "ARDUSUB_STREAM_HZ"]

UINT16_MAX = 65535
LUA_COMMAND = mavlink2.MAV_CMD_USER_1
LUA_CHMASK_MAX = 0xFFFF  #: NNT_CHMASK: 16 outputs
LUA_LAYOUT_MAX = 0xFFFFFF  #: param7: six 4-bit slots
RCIN_DEADZONE_US = 10  #: RC change that releases a DO_SET_SERVO value on a passthrough output
ARDUSUB_VERSION = (4, 5, 7)
ARDUSUB_STREAM_HZ = {"ATTITUDE": 10.0, "LOCAL_POSITION_NED": 3.0, "RAW_IMU": 2.0, "SCALED_PRESSURE": 2.0,
                     "SYS_STATUS": 1.0, "ATTITUDE_QUATERNION": -1, "HIGHRES_IMU": -1}
"""ArduSub's default stream rates (Hz; −1 = off until requested)."""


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
        self.lua: dict[int, tuple[int, float, int]] = {}  # output → (pwm µs, set at s, NNT_TIMEOUT ms)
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
        if p("NNT_ENABLE") != 1 or m.get_srcSystem() != p("NNT_SYSID", 255):
            self.count("lua_ignored")
            return
        if p("NNT_ARMREQ") == 1 and not self.armed:
            self.count("lua_ignored_disarmed")
            return
        timeout, mask, layout = p("NNT_TIMEOUT", 0), p("NNT_CHMASK", 0), m.param7
        if not (1 <= timeout < UINT16_MAX + 1 and 0 <= mask < LUA_CHMASK_MAX + 1):
            self.count("lua_ignored")
            return
        if not (math.isfinite(layout) and layout == int(layout) and 0 <= layout <= LUA_LAYOUT_MAX):
            self.count("lua_ignored")
            return
        timeout_ms, mask, packed = math.floor(timeout), math.floor(mask), int(layout)
        for i, pwm in enumerate((m.param1, m.param2, m.param3, m.param4, m.param5, m.param6)):
            if not math.isfinite(pwm):  # NaN: slot unused; ±inf: not a PWM, unused too
                continue
            ch = ((packed >> (4 * i)) & 0xF) + 1
            if (mask >> (ch - 1)) & 1:
                self.lua[ch] = (int(math.floor(max(1100.0, min(1900.0, pwm)) + 0.5)), now_s, timeout_ms)
                self.driven = True
        self.lua_applied += 1

    def _lua_pwm(self, ch: int, now_s: float) -> int | None:
        """thrusters.lua's PWM on output ``ch`` at ``now_s``, None once its override has ended.

        The override holds while less than NNT_TIMEOUT has passed (elapsed time rounded to the µs, so that
        a clock in float seconds ends it on the same loop as the vehicle's loop count does), and ends at
        once on a disarm when NNT_ARMREQ = 1.
        """
        lua = self.lua.get(ch)
        if lua is None:
            return None
        if self.p("NNT_ARMREQ") == 1 and not self.armed:
            self.lua.clear()  # the script releases every output it drives
            return None
        pwm, set_s, timeout_ms = lua
        return pwm if round((now_s - set_s) * 1e6) < timeout_ms * 1000 else None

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
        lua = self._lua_pwm(ch, now_s)
        if lua is not None:
            return lua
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
