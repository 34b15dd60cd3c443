"""``ardusub-servo``: MAV_CMD_DO_SET_SERVO per thruster output (ArduSub).

Messages (every loop period): one COMMAND_LONG MAV_CMD_DO_SET_SERVO per thruster,
``param1`` = output channel (1-based), ``param2`` = ``1500 + 400 u`` µs rounded,
clamped to 1100–1900. Neutral: 1500 µs on each. ArduSub answers each with a
COMMAND_ACK (six per period: mind a slow telemetry link).

Vehicle side (ArduPilot AP_ServoRelayEvents.cpp): DO_SET_SERVO is accepted only
on outputs whose ``SERVOn_FUNCTION`` is 0 (disabled), 1 (RCPassThru) or 51–66
(RCIN1–16); anything else (e.g. a motor, 33–40) is refused with "Channel N is
already in use". Set ``SERVO<ch>_FUNCTION = 0``: with a passthrough function an RC
input change (a joystick) overwrites the value. There is **no timeout**: the value
persists until the next command, also across a disarm. If our link drops, the
thrusters keep their last command: only the autopilot's own failsafes, its exit
and the stall watchdog send neutral, and all of them need the link. Prefer
``ardusub-lua`` (vehicle-side timeout) or ``ardusub-rc`` (pilot-input failsafe).
"""
from __future__ import annotations

import numpy as np

from auv.wire.mavlink import mavlink2
from autopilot.routes.base import ERROR, OK, UNSAFE, WARN, CheckContext, Finding, Route, param_or_none

__all__ = ["ArduSubServoRoute", "SERVO_ALLOWED_FUNCTIONS"]

SERVO_ALLOWED_FUNCTIONS = frozenset({0, 1, *range(51, 67)})
"""SERVOn_FUNCTION values on which ArduSub accepts MAV_CMD_DO_SET_SERVO."""


class ArduSubServoRoute(Route):
    """MAV_CMD_DO_SET_SERVO per thruster output (ArduSub; no vehicle-side timeout)."""

    name = "ardusub-servo"
    arms = False
    personality = "ardusub"
    firmware = "ardusub"

    def encode(self, u: np.ndarray, armed: bool, t_s: float, lockstep: bool) -> list:
        return [mavlink2.MAVLink_command_long_message(self.target_system, self.target_component,
                                                      mavlink2.MAV_CMD_DO_SET_SERVO, 0, float(ch), float(pwm),
                                                      0.0, 0.0, 0.0, 0.0, 0.0)
                for ch, pwm in zip(self.channels, self.pwm_of(u, armed))]

    def vehicle_setup(self) -> dict[str, float]:
        return {f"SERVO{c}_FUNCTION": 0.0 for c in self.channels}

    def check_params(self, params: dict, ctx: CheckContext) -> list[Finding]:
        out = []
        for c in self.channels:
            name = f"SERVO{c}_FUNCTION"
            have = param_or_none(params, name)
            if have is None:
                out.append(Finding(ERROR, name, f"not readable: output {c} does not exist on this board?"))
            elif int(have) not in SERVO_ALLOWED_FUNCTIONS:
                out.append(Finding(ERROR, name, f"is {int(have)}: ArduSub refuses DO_SET_SERVO on it "
                                                "(\"already in use\"); set 0"))
            elif int(have) != 0:
                out.append(Finding(WARN, name, f"is {int(have)} (passthrough): an RC input change overwrites "
                                               "the commanded value; 0 is safer"))
            else:
                out.append(Finding(OK, name, "0 (disabled: DO_SET_SERVO drives it)"))
        out.append(Finding(UNSAFE, "output timeout", "none: DO_SET_SERVO values persist; if the link drops the "
                                                     "thrusters keep their last command (prefer ardusub-lua)"))
        return out
