"""Commands addressed to the autopilot, obeyed only from the configured system ids.

COMMAND_LONG addressed to the autopilot is answered with COMMAND_ACK either way:
MAV_CMD_COMPONENT_ARM_DISARM ``param1 = 0`` → hold (FAILSAFE, neutral, latched),
``param1 = 1`` → release the hold (and any latched failsafe); MAV_CMD_DO_FLIGHTTERMINATION
``param1 ≥ 0.5`` → neutral and end the run. Anything else: MAV_RESULT_UNSUPPORTED. Pure.

Addressed to us means ``target_system`` = our system and ``target_component`` = our component. A broadcast
(``target_component`` 0, and then also ``target_system`` 0) only with ``accept_broadcast``, which the caller
passes for messages from our own ground-station endpoint (``--gcs``), as :func:`autopilot.gcs.commands.parse`
does. Why: our component shares the vehicle's system id (component 191, ``autopilot/gcs/identity.py``), and
MAVProxy's default target component is 0, so on the vehicle's link a broadcast ``arm throttle`` / ``disarm`` is
meant for the flight controller: taking it as ours would turn a pilot's DISARM into our operator hold (and an ARM
into a release of our latched failsafe).
"""
from __future__ import annotations

from dataclasses import dataclass

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2

__all__ = ["OperatorGate", "OperatorAction"]


@dataclass(frozen=True)
class OperatorAction:
    kind: str  # "hold", "release", "terminate", "refused", "unsupported"
    sysid: int
    text: str


class OperatorGate:
    """Commands to the autopilot, obeyed only from ``allowed`` system ids (see the module docstring)."""

    def __init__(self, system_id: int, component_id: int, allowed=(255,)):
        self.system_id, self.component_id = system_id, component_id
        self.allowed = frozenset(int(s) for s in allowed)
        self.refused = 0

    def addressed_to_us(self, m, accept_broadcast: bool = False) -> bool:
        """A COMMAND_LONG for our (system, component); a broadcast only with ``accept_broadcast`` (our own
        ``--gcs`` endpoint; see the module docstring)."""
        if m.get_type() != "COMMAND_LONG":
            return False
        if m.target_system == self.system_id and m.target_component == self.component_id:
            return True
        return accept_broadcast and m.target_system in (0, self.system_id) and m.target_component == 0

    def handle(self, m) -> tuple[object, OperatorAction]:
        """``(COMMAND_ACK, action)`` for a COMMAND_LONG addressed to us."""
        src = m.get_srcSystem()
        ack = lambda r: codec.command_ack(m.command, r, src, m.get_srcComponent())  # noqa: E731
        if src not in self.allowed:
            self.refused += 1
            return ack(mavlink2.MAV_RESULT_DENIED), OperatorAction(
                "refused", src, f"command {m.command} from system {src} refused (allowed: {sorted(self.allowed)})")
        if m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 < 0.5:
                return ack(mavlink2.MAV_RESULT_ACCEPTED), OperatorAction("hold", src, f"operator hold from system {src}")
            return ack(mavlink2.MAV_RESULT_ACCEPTED), OperatorAction("release", src, f"operator release from system {src}")
        if m.command == mavlink2.MAV_CMD_DO_FLIGHTTERMINATION and m.param1 >= 0.5:
            return ack(mavlink2.MAV_RESULT_ACCEPTED), OperatorAction("terminate", src,
                                                                     f"operator stop from system {src}")
        return ack(mavlink2.MAV_RESULT_UNSUPPORTED), OperatorAction("unsupported", src, f"command {m.command}")
