"""The ``ardusub`` personality's firmware: ArduSub 4.5 as seen from the MAVLink link.

:class:`ArduSubFirmware` emulates, as read from ArduSub's source and the route
notes in :mod:`autopilot.routes` (the full list: :mod:`hil_plant.firmware.personalities`):

* RC_CHANNELS_OVERRIDE from the ground station (``SYSID_MYGCS`` or
  ``MAV_GCS_SYSID``[..``_HI``]), ``RC_OVERRIDE_TIME``, sticky last values;
  MANUAL_CONTROL mapped onto RC 1–11 (simplified); both count as pilot input;
* the pilot-input failsafe (``FS_PILOT_INPUT``, ``FS_PILOT_TIMEOUT``);
* the outputs by ``SERVOn_FUNCTION`` (RC passthrough 51–66 and 1, DO_SET_SERVO
  values on 0, neutral motors 33–40) and MAV_CMD_DO_SET_SERVO;
* thrusters.lua (``SCR_ENABLE = 1``): MAV_CMD_USER_2 of route ``ardusub-lua`` (up
  to 12 slots, applied whole or not at all) with the script's checks and clamp; per
  output, ``NNT_TIMEOUT`` to the script's first run after it (runs every 5 ms from
  the command), then neutral held by the script (``NNT_FALLBACK = 0``) or the
  output's own function (``NNT_FALLBACK = 1``: the override lasts ``NNT_TIMEOUT``);
  its release of the outputs on a disarm (``NNT_ARMREQ = 1``) or ``NNT_ENABLE`` ≠ 1,
  and its NAMED_VALUE_FLOAT NNT_RX at 1 Hz. The script itself runs against this
  emulation in ``tests/test_lua_script.py``; what the emulation leaves out: the
  script handles a command at its next run (every 5 ms), not when it arrives (the
  emulation counts the runs from the command's arrival), its receive queue holds 10
  messages (a burst of more within one run loses the newest), and an override the
  script asked for before ``NNT_FALLBACK`` changed keeps the length it was given.
* the mixer on the motor outputs (33–40, 82–85): :meth:`ArduSubFirmware.mixer_pwm`,
  neutral (MANUAL without pilot input, or disarmed), a hook for a mode that thrusts.

Also ArduSub's version (AUTOPILOT_VERSION) and default stream rates, which
:class:`~hil_plant.firmware.personalities.PersonalityLink` uses.
"""
from __future__ import annotations

import math

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from hil_plant.firmware.base import PWM_NEUTRAL, _Firmware

__all__ = ["ArduSubFirmware", "UINT16_MAX", "LUA_COMMAND", "LUA_CHMASK_MAX", "LUA_MAX_SLOTS", "LUA_PAIR_MAX",
           "LUA_RUN_MS", "LUA_GUARD_MS", "RCIN_DEADZONE_US", "ARDUSUB_VERSION", "ARDUSUB_STREAM_HZ"]

UINT16_MAX = 65535
LUA_COMMAND = mavlink2.MAV_CMD_USER_2
LUA_CHMASK_MAX = 0xFFFF  #: NNT_CHMASK and param7: 16 outputs
LUA_MAX_SLOTS = 12  #: six params of two slots
LUA_PAIR_MAX = 999_999  #: a param carrying two slots: 1000 · (pwm_a − 1000) + (pwm_b − 1000)
LUA_RUN_MS = 5  #: the script's run interval
LUA_GUARD_MS = 50  #: NNT_FALLBACK 0: the command's override outlasts NNT_TIMEOUT by this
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
        self.lua: dict[int, tuple[int, float, int]] = {}  # output → (pwm µs, set at s, override ms)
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

    def _lua_timeout_ok(self) -> bool:
        return 1 <= self.p("NNT_TIMEOUT", 0) < UINT16_MAX + 1

    def _lua(self, m, now_s: float) -> None:
        p = self.p
        if p("NNT_ENABLE") != 1 or m.get_srcSystem() != p("NNT_SYSID", 255):
            self.count("lua_ignored")
            return
        if p("NNT_ARMREQ") == 1 and not self.armed:
            self.count("lua_ignored_disarmed")
            return
        mask = p("NNT_CHMASK", 0)
        if not (self._lua_timeout_ok() and 0 <= mask < LUA_CHMASK_MAX + 1):
            self.count("lua_ignored")
            return
        slots = self._lua_slots(m, math.floor(mask))
        if slots is None:
            self.count("lua_refused")
            return
        hold_ms = math.floor(p("NNT_TIMEOUT"))
        if p("NNT_FALLBACK") != 1:
            hold_ms = min(hold_ms + LUA_GUARD_MS, UINT16_MAX)
        for ch, pwm in slots:
            self.lua[ch] = (pwm, now_s, hold_ms)
            self.driven = True
        self.lua_applied += 1

    @staticmethod
    def _lua_slots(m, mask: int) -> list[tuple[int, int]] | None:
        """The command's (output, pwm) slots, or None: the script refuses the whole command."""
        outputs = m.param7
        if not (math.isfinite(outputs) and outputs == int(outputs) and 1 <= outputs <= LUA_CHMASK_MAX):
            return None
        outputs = int(outputs)
        if outputs & ~mask:
            return None
        chans = [ch for ch in range(1, 17) if outputs >> (ch - 1) & 1]
        if len(chans) > LUA_MAX_SLOTS:
            return None
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6)
        slots = []
        for k, ch in enumerate(chans):
            pair = params[k // 2]
            if not (math.isfinite(pair) and pair == int(pair) and 0 <= pair <= LUA_PAIR_MAX):
                return None
            offset = int(pair) // 1000 if k % 2 == 0 else int(pair) % 1000
            slots.append((ch, max(1100, min(1900, 1000 + offset))))
        return slots

    def _lua_pwm(self, ch: int, now_s: float) -> int | None:
        """thrusters.lua's PWM on output ``ch`` at ``now_s``, None once it has handed the output back.

        Elapsed time is rounded to the µs, so that a clock in float seconds ends an override on the same loop
        as the vehicle's loop count does. The command holds until the script's first run at least NNT_TIMEOUT
        after it (its runs every 5 ms from the command) and while its own override lasts; then the script
        holds neutral (NNT_FALLBACK ≠ 1) or releases the output (NNT_FALLBACK = 1). A disarm with NNT_ARMREQ
        = 1, or NNT_ENABLE ≠ 1, releases every output at once.
        """
        lua = self.lua.get(ch)
        if lua is None:
            return None
        if self.p("NNT_ENABLE") != 1 or (self.p("NNT_ARMREQ") == 1 and not self.armed):
            self.lua.clear()  # the script releases every output it drives
            return None
        pwm, set_s, hold_ms = lua
        elapsed_us = round((now_s - set_s) * 1e6)
        stale = not self._lua_timeout_ok()
        if not stale:
            runs = math.ceil(math.floor(self.p("NNT_TIMEOUT")) / LUA_RUN_MS)
            stale = elapsed_us >= runs * LUA_RUN_MS * 1000
        if stale and self.p("NNT_FALLBACK") == 1:
            del self.lua[ch]
            return None
        if stale:
            return PWM_NEUTRAL
        return pwm if elapsed_us < hold_ms * 1000 else None

    def mixer_pwm(self, ch: int, now_s: float) -> int:
        """ArduSub's mixer on motor output ``ch`` (SERVOn_FUNCTION 33–40, 82–85): neutral, as in MANUAL without
        pilot input and whenever disarmed. A hook: a test (or a flight-mode model) replaces it with a mixer that
        thrusts on its own, as STABILIZE and DEPTH_HOLD do."""
        return PWM_NEUTRAL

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
        f = self._function(ch)
        if f == 0:
            return self.servo_value.get(ch, PWM_NEUTRAL)
        if 33 <= f <= 40 or 82 <= f <= 85:
            return self.mixer_pwm(ch, now_s)
        return PWM_NEUTRAL  # other functions: not emulated
