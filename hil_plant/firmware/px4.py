"""The ``px4`` personality's firmware: PX4 1.14's MAV_CMD_DO_SET_ACTUATOR outputs.

:class:`Px4Firmware`: Actuator Set 1–6 (param7 = 0; acknowledged; NaN = the
disarmed value) drive the outputs with ``PWM_MAIN_FUNCn = 301..306``, −1..1 →
``PWM_MAIN_MINn..MAXn`` while armed, ``PWM_MAIN_DISn`` while disarmed, no
timeout; motors 101–108 output the disarmed value. Also PX4's version
(AUTOPILOT_VERSION). The personalities: :mod:`hil_plant.firmware.personalities`.
"""
from __future__ import annotations

import math

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from hil_plant.firmware.base import PWM_NEUTRAL, _Firmware

__all__ = ["Px4Firmware", "PX4_VERSION"]

PX4_VERSION = (1, 14, 3)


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
