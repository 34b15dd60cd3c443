"""Battery failsafe: the vehicle's pack voltage or remaining capacity low for a while → latched neutral.

Reads what ArduSub and PX4 send:

* SYS_STATUS ``voltage_battery`` (mV; ``UINT16_MAX`` = unknown, and 0, which ArduPilot sends with
  no battery monitor configured) and ``battery_remaining`` (%; −1 = unknown);
* BATTERY_STATUS ``voltages[10]`` (mV per cell; ``UINT16_MAX`` = not a cell. A monitor without
  cell voltages puts the pack voltage in cell 0, split over cells 0 and 1 above 65.534 V: the
  pack voltage is the sum of the valid entries) and ``battery_remaining``, per battery ``id``.

Each source (SYS_STATUS, BATTERY_STATUS id 0, id 1, …) keeps its newest reading; the battery is
*low* while any source is below ``battery_min_v`` or ``battery_min_pct``. Low continuously for
``battery_debounce_s`` (the times the messages arrived) → the fault. An unknown value changes
nothing (neither low nor good: the source keeps its last known one).

Latched, not recoverable: at neutral the load goes and the voltage comes back above the
threshold, so a recovering failsafe would fly again, sag, trip, and cycle until the pack is
flat. A low pack does not heal during a dive.
"""
from __future__ import annotations

from auv.wire.mavlink import mavlink2

__all__ = ["BatteryFailsafe", "UINT16_UNKNOWN"]

UINT16_UNKNOWN = 0xFFFF
"""MAVLink's "unknown" for uint16 voltages (mV)."""


def pack_voltage_v(m) -> float | None:
    """The pack voltage (V) of a SYS_STATUS or BATTERY_STATUS, None when the message says it is unknown."""
    kind = m.get_type()
    if kind == "SYS_STATUS":
        mv = int(m.voltage_battery)
        return None if mv in (0, UINT16_UNKNOWN) else mv / 1000.0
    cells = [int(v) for v in m.voltages if int(v) != UINT16_UNKNOWN]
    total = sum(cells)
    return total / 1000.0 if total > 0 else None


def remaining_pct(m) -> float | None:
    r = int(m.battery_remaining)
    return None if r < 0 or r > 100 else float(r)


class BatteryFailsafe:
    """See the module docstring. ``on_message(m, wall_s)`` → the fault text the first time it trips, else None."""

    def __init__(self, min_v: float | None, min_pct: float | None, debounce_s: float):
        self.min_v, self.min_pct, self.debounce_s = min_v, min_pct, debounce_s
        self.readings: dict[str, tuple[float | None, float | None]] = {}  # source → (V, %)
        self.low_since_s: float | None = None
        self.fault: str | None = None

    @property
    def enabled(self) -> bool:
        return self.min_v is not None or self.min_pct is not None

    def _low(self) -> str | None:
        """Why the battery is low now (the first source below a threshold), or None."""
        for src, (v, pct) in self.readings.items():
            if self.min_v is not None and v is not None and v < self.min_v:
                return f"{src} {v:.2f} V < {self.min_v:g} V"
            if self.min_pct is not None and pct is not None and pct < self.min_pct:
                return f"{src} {pct:.0f} % < {self.min_pct:g} %"
        return None

    def on_message(self, m, wall_s: float) -> tuple[str | None, str | None]:
        """``(fault, warning)``: the fault text when it trips (once), a warning when a low reading starts."""
        if not self.enabled or self.fault is not None:
            return None, None
        kind = m.get_type()
        if kind == "SYS_STATUS":
            src = "battery"
        elif kind == "BATTERY_STATUS":
            if int(m.battery_function) not in (mavlink2.MAV_BATTERY_FUNCTION_UNKNOWN,
                                               mavlink2.MAV_BATTERY_FUNCTION_ALL,
                                               mavlink2.MAV_BATTERY_FUNCTION_PROPULSION):
                return None, None  # an avionics or payload battery is not what the thrusters run on
            src = f"battery {int(m.id)}"
        else:
            return None, None
        v, pct = pack_voltage_v(m), remaining_pct(m)
        if v is None and pct is None:
            return None, None  # says nothing: neither low nor good
        old_v, old_pct = self.readings.get(src, (None, None))
        self.readings[src] = (old_v if v is None else v, old_pct if pct is None else pct)
        why = self._low()
        if why is None:
            self.low_since_s = None
            return None, None
        warning = None
        if self.low_since_s is None:
            self.low_since_s = wall_s
            warning = f"battery low ({why}): failsafe if it stays low {self.debounce_s:g} s"
        if wall_s - self.low_since_s >= self.debounce_s - 1e-9:  # times in float seconds: 0.6 - 0.5 < 0.1
            self.fault = why + (f" for {wall_s - self.low_since_s:.1f} s" if self.debounce_s > 0 else "")
            return self.fault, None
        return None, warning
