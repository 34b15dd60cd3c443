"""Pilot takeover: the vehicle disarmed, or switched to another mode, after the loop engaged → latched neutral.

The pilot's ways to take the vehicle back are the vehicle's own: disarm it, or switch its flight
mode (ArduSub: MANUAL → STABILIZE, ALT_HOLD, SURFACE …; and the vehicle's own failsafes do the
same: ArduSub's battery and leak failsafes switch to SURFACE). Both show in the vehicle's
HEARTBEAT (``base_mode`` bit MAV_MODE_FLAG_SAFETY_ARMED, ``custom_mode``). From then on the
autopilot must stop commanding at once, say so, and not fly again on its own: without this the
runner, seeing the vehicle disarmed while ACTIVE, re-armed it every 0.5 s, overriding the
pilot's disarm.

Rules, from :meth:`TakeoverFailsafe.engage` (the runner calls it when the loop goes ACTIVE; later
calls change nothing until :meth:`release`):

* the custom mode at engage (or at the first HEARTBEAT after it) is the loop's; any other mode
  → the fault;
* once the vehicle has been seen armed after engage (the runner arms it, or the pilot did), a
  HEARTBEAT without the armed bit → the fault. A vehicle that was never armed is not a takeover
  (the arm request may still be on its way).

Latched: the pilot has the vehicle; only the operator's release (MAV_CMD_COMPONENT_ARM_DISARM
``param1 = 1`` to the autopilot, :mod:`autopilot.safety.operator`) or a restart flies again, and
:meth:`release` re-arms the watch at the next engage.
"""
from __future__ import annotations

from auv.wire.mavlink import mavlink2

__all__ = ["TakeoverFailsafe", "mode_name"]


def mode_name(custom_mode: int | None, autopilot: int | None = None) -> str:
    """ArduSub's mode name for ``custom_mode`` (HEARTBEAT of an ArduPilot vehicle), else the number."""
    if custom_mode is None:
        return "unknown"
    if autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        e = mavlink2.enums["SUB_MODE"].get(int(custom_mode))
        if e is not None and custom_mode != mavlink2.SUB_MODE_ENUM_END:
            return e.name.removeprefix("SUB_MODE_")
    return f"custom_mode {int(custom_mode)}"


class TakeoverFailsafe:
    """See the module docstring."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.armed: bool | None = None  # the newest HEARTBEAT's
        self.custom_mode: int | None = None
        self.autopilot: int | None = None
        self.engaged = False
        self.engage_mode: int | None = None
        self.armed_since_engage = False
        self.fault: str | None = None

    def engage(self) -> None:
        if self.engaged:
            return
        self.engaged = True
        self.engage_mode = self.custom_mode
        self.armed_since_engage = bool(self.armed)

    def release(self) -> None:
        self.engaged = False
        self.fault = None

    def on_heartbeat(self, m) -> str | None:
        """The vehicle's (autopilot component's) HEARTBEAT; the fault text when it trips, else None."""
        self.armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        self.custom_mode = int(m.custom_mode)
        self.autopilot = int(m.autopilot)
        if not (self.enabled and self.engaged) or self.fault is not None:
            return None
        if self.engage_mode is None:
            self.engage_mode = self.custom_mode
        if self.armed:
            self.armed_since_engage = True
        elif self.armed_since_engage:
            self.fault = "pilot took over: vehicle disarmed"
            return self.fault
        if self.custom_mode != self.engage_mode:
            self.fault = (f"pilot took over: mode {mode_name(self.engage_mode, self.autopilot)} -> "
                          f"{mode_name(self.custom_mode, self.autopilot)}")
            return self.fault
        return None
