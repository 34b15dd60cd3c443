"""Who is on the other end: wait for the vehicle's HEARTBEAT before anything is decided.

``autopilot run`` calls :func:`wait_for_vehicle` on its (recorded) link before the loop, and hands what
it read to the loop, which ingests it first (so the tlog, the loop and replay see the same messages). The answer decides the safe
defaults (:mod:`autopilot.preflight.real_vehicle`): a simulation (the HIL plant, or PX4 in HITL: both set
``MAV_MODE_FLAG_HIL_ENABLED``) may fly a scenario's path about the local origin; anything else is a real
vehicle.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2

__all__ = ["VehicleHello", "wait_for_vehicle", "AUTOPILOT_NAMES"]

AUTOPILOT_NAMES = {
    mavlink2.MAV_AUTOPILOT_GENERIC: "generic", mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot",
    mavlink2.MAV_AUTOPILOT_PX4: "PX4", mavlink2.MAV_AUTOPILOT_INVALID: "none",
}


@dataclass(frozen=True)
class VehicleHello:
    """The vehicle's first HEARTBEAT."""

    system: int
    component: int
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int

    @classmethod
    def of(cls, m) -> "VehicleHello":
        return cls(m.get_srcSystem(), m.get_srcComponent(), int(m.type), int(m.autopilot), int(m.base_mode),
                   int(m.custom_mode))

    @property
    def simulated(self) -> bool:
        """The vehicle says it is a simulation (HIL enabled: the HIL plant, PX4 in HITL)."""
        return bool(self.base_mode & mavlink2.MAV_MODE_FLAG_HIL_ENABLED)

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    def describe(self) -> str:
        ap = AUTOPILOT_NAMES.get(self.autopilot, f"autopilot {self.autopilot}")
        kind = mavlink2.enums["MAV_TYPE"][self.mav_type].name if self.mav_type in mavlink2.enums["MAV_TYPE"] \
            else f"type {self.mav_type}"
        sim = ", HIL enabled (a simulation)" if self.simulated else ""
        return f"{ap} {kind} (system {self.system}, component {self.component}{sim})"


def wait_for_vehicle(link, system: int, component: int, timeout_s: float | None = None,
                     console: Callable[[str], None] | None = None, should_stop: Callable[[], bool] | None = None,
                     now: Callable[[], float] = time.monotonic) -> tuple[VehicleHello | None, list]:
    """``(hello, read)``: the first HEARTBEAT from ``(system, component)`` on ``link`` (None after ``timeout_s``,
    None = no limit, or when ``should_stop()``) and every message read up to and including it, in order (the
    loop ingests them first: :meth:`autopilot.loop.runner.Runner.preload`; in lockstep they include the
    plant's first frame). Our own HEARTBEAT goes out every 0.5 s meanwhile (a vehicle on ``udpin`` learns
    our address from it); every 5 s the console is told what we wait for."""
    read: list = []
    t0 = now()
    next_hb = next_note = t0
    while True:
        t = now()
        if should_stop is not None and should_stop():
            return None, read
        if timeout_s is not None and t - t0 >= timeout_s:
            return None, read
        if t >= next_hb:
            next_hb = t + 0.5
            link.send(codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_STATE_STANDBY))
        if t >= next_note + 5.0 and console is not None:
            next_note = t
            console(f"waiting for a HEARTBEAT from system {system}, component {component} "
                    f"({t - t0:.0f} s): is the vehicle on, the URL right, --vehicle-system-id its id?")
        if link.poll(0.1):
            msgs = link.read(1000)
            for i, m in enumerate(msgs):
                if (m.get_type() == "HEARTBEAT" and m.get_srcSystem() == system
                        and m.get_srcComponent() == component):
                    read.extend(msgs)  # the rest of this read too: the loop ingests them in order
                    return VehicleHello.of(m), read
            read.extend(msgs)
            del read[:-5000]  # a long wait on a busy link keeps only the newest
