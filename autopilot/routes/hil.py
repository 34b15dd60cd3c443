"""``hil``: HIL_ACTUATOR_CONTROLS, the hardware-in-the-loop route (the HIL plant, or PX4 in HITL).

Message: HIL_ACTUATOR_CONTROLS, ``controls[channel − 1] = u`` (normalised, −1..1),
``mode`` with MAV_MODE_FLAG_SAFETY_ARMED while ACTIVE, ``flags`` bit 0 in
lockstep, ``time_usec`` = the frame time it answers. Neutral: all zeros, not armed.

Vehicle side: the HIL plant needs nothing. PX4 consumes HIL_ACTUATOR_CONTROLS only
in HITL/SITL (``SYS_HITL = 1``), where it is PX4 that *sends* them to a simulator:
pointing this route at a real PX4 flight does nothing. Timeout: the plant stops the
thrusters after ``--esc-timeout`` (0.2 s) without a command.
"""
from __future__ import annotations

import numpy as np

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from autopilot.routes.base import ERROR, OK, CheckContext, Finding, Route

__all__ = ["HilRoute"]

PLANT_ESC_TIMEOUT_S = 0.2  #: the HIL plant's default ESC timeout (hil_plant --esc-timeout)


class HilRoute(Route):
    """HIL_ACTUATOR_CONTROLS to the HIL plant (lockstep or realtime)."""

    name = "hil"
    arms = True
    lockstep_sync = False  # HIL_ACTUATOR_CONTROLS answers the frame itself
    personality = "px4-hil"
    firmware = "hil"

    def encode(self, u: np.ndarray, armed: bool, t_s: float, lockstep: bool) -> list:
        controls = codec.controls_by_channel(u, self.channels)
        return [codec.encode_actuator_controls(t_s, controls, armed, lockstep)]

    def params_to_read(self) -> list[str]:
        return ["SYS_HITL"]

    def check_params(self, params: dict, ctx: CheckContext) -> list[Finding]:
        if ctx.autopilot != mavlink2.MAV_AUTOPILOT_PX4:
            return [Finding(OK, "HIL vehicle", "HIL_ACTUATOR_CONTROLS go to a simulator or the HIL plant")]
        if params.get("SYS_HITL") != 1:
            return [Finding(ERROR, "SYS_HITL", f"is {params.get('SYS_HITL')}: PX4 ignores HIL_ACTUATOR_CONTROLS "
                                               "outside HITL (use --output px4-actuator on a real vehicle)")]
        return [Finding(OK, "SYS_HITL", "1 (HITL)")]

    def vehicle_timeout_s(self, params: dict) -> float | None:
        return PLANT_ESC_TIMEOUT_S
