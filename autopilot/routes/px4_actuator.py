"""``px4-actuator``: MAV_CMD_DO_SET_ACTUATOR to "Peripheral via Actuator Set" outputs (PX4 1.14+).

Message (every loop period): COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR, ``param1..param6``
= ``u`` (−1..1) of Actuator Set 1–6 (thruster ``i`` → set ``i + 1``; unused NaN),
``param7 = 0`` (the index of the group 1–6). PX4's commander answers each with a
COMMAND_ACK. Neutral: 0 on each.

Vehicle side (PX4 FunctionActuatorSet.hpp): ``PWM_MAIN_FUNC<ch> = 301 + i``
(Peripheral via Actuator Set ``i + 1``) on thruster ``i``'s output, with
``PWM_MAIN_MIN<ch> = 1100``, ``PWM_MAIN_MAX<ch> = 1900`` (so 0 ↔ 1500 µs, as the
thrust curve assumes) and ``PWM_MAIN_DIS<ch> = 1500`` (disarmed = stop). The
autopilot arms the vehicle; disarmed, PX4 outputs the disarmed value. There is
**no timeout**: the last value stays while armed; a dropped link is bounded only by
PX4's own failsafes (data-link loss, ``NAV_DLL_ACT`` / ``COM_DL_LOSS_T``) if they disarm.
Direct actuator control over MAVLink (SET_ACTUATOR_CONTROL_TARGET) is gone since
PX4 1.14; HIL_ACTUATOR_CONTROLS is only for HITL (``--output hil``).

**Six thrusters at most**, and a vehicle with more is refused: MAVLink's
``param7`` is the index of a group of six (1 = actuators 7–12), but PX4 has only the
six functions Peripheral via Actuator Set 1–6 (``output_functions.yaml``, 301–306)
and ``FunctionActuatorSet::update()`` (``src/lib/mixer_module/functions/
FunctionActuatorSet.hpp``, PX4 1.14 to main) copies ``param1..param6`` only when
``(int)(param7 + 0.5) == 0`` and ignores every other index, so a second message
would leave thrusters 7+ silently stopped. For more thrusters on PX4 use
``--output can`` (DroneCAN ESCs the flight controller does not drive).
"""
from __future__ import annotations

import math

import numpy as np

from auv.wire.mavlink import mavlink2
from autopilot.routes.base import INFO, UNSAFE, WARN, CheckContext, Finding, Route, function_finding, param_or_none

__all__ = ["Px4ActuatorRoute", "ACTUATOR_SET1"]

ACTUATOR_SET1 = 301  #: PWM_MAIN_FUNCn of "Peripheral via Actuator Set 1"; set 6 = 306


class Px4ActuatorRoute(Route):
    """MAV_CMD_DO_SET_ACTUATOR (Actuator Set 1–6, −1..1) to PX4 (no vehicle-side timeout)."""

    name = "px4-actuator"
    arms = True
    personality = "px4"
    firmware = "px4"
    max_thrusters = 6
    max_thrusters_why = ("PX4 has six 'Peripheral via Actuator Set' functions (301-306) and ignores "
                         "DO_SET_ACTUATOR with an index other than 0 (autopilot/routes/px4_actuator.py); "
                         "use --output can with DroneCAN ESCs for more")

    def encode(self, u: np.ndarray, armed: bool, t_s: float, lockstep: bool) -> list:
        p = [math.nan] * 6
        for i, v in enumerate(u):
            p[i] = float(v)
        return [mavlink2.MAVLink_command_long_message(self.target_system, self.target_component,
                                                      mavlink2.MAV_CMD_DO_SET_ACTUATOR, 0, *p, 0.0)]

    def vehicle_setup(self) -> dict[str, float]:
        d = {}
        for i, c in enumerate(self.channels):
            d.update({f"PWM_MAIN_FUNC{c}": float(ACTUATOR_SET1 + i), f"PWM_MAIN_MIN{c}": 1100.0,
                      f"PWM_MAIN_MAX{c}": 1900.0, f"PWM_MAIN_DIS{c}": 1500.0})
        return d

    def params_to_read(self) -> list[str]:
        return [*self.vehicle_setup(), "NAV_DLL_ACT", "COM_DL_LOSS_T"]

    def check_params(self, params: dict, ctx: CheckContext) -> list[Finding]:
        out = []
        for i, c in enumerate(self.channels):
            out.append(function_finding(params, f"PWM_MAIN_FUNC{c}", ACTUATOR_SET1 + i,
                                        unreadable="not readable (output on PWM_AUX? not supported here)",
                                        wrong=f" (Peripheral via Actuator Set {i + 1}) for thruster {i + 1}",
                                        ok=f" (Actuator Set {i + 1})"))
            lo, hi, dis = (param_or_none(params, f"PWM_MAIN_{k}{c}") for k in ("MIN", "MAX", "DIS"))
            if (lo, hi) != (1100, 1900) and lo is not None:
                out.append(Finding(WARN, f"PWM_MAIN_MIN/MAX{c}", f"{lo:g}/{hi} µs: the thrust curve assumes "
                                                                 "1100/1900 (0 = 1500 µs)"))
            if dis is not None and dis != 1500:
                out.append(Finding(UNSAFE, f"PWM_MAIN_DIS{c}", f"{dis:g} µs: disarmed is not stop for a "
                                                               "bidirectional ESC (set 1500)"))
        out.append(Finding(UNSAFE, "output timeout", "none: Actuator Set values persist while armed; "
                                                     "a dropped link is bounded only by PX4's data-link failsafe"))
        act, t = param_or_none(params, "NAV_DLL_ACT"), param_or_none(params, "COM_DL_LOSS_T")
        if act is not None:
            out.append(Finding(INFO, "NAV_DLL_ACT", f"{int(act)}, COM_DL_LOSS_T {t} s"))
        return out
