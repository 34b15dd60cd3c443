"""Leak failsafe: the vehicle reports a leak → latched neutral.

What ArduSub sends, from its source (ArduSub/failsafe.cpp, ``Sub::failsafe_leak_check``): while
the leak detector (``LEAK1_PIN`` …) reads wet, ``gcs().send_text(MAV_SEVERITY_CRITICAL, "Leak
Detected")``, again every 20 s; nothing when it dries. That STATUSTEXT is the only report:
SYS_STATUS has no leak sensor bit (ArduSub/GCS_Sub.cpp ``update_vehicle_sensor_status_flags``
sets gyro, accel, pressure, GPS, optical flow, terrain, rangefinder), and HEARTBEAT's
``system_status`` goes CRITICAL on ``any_failsafe_triggered()``, which does not include the leak
(ArduSub/Sub.h). ArduSub's own action (``FS_LEAK_ENABLE``: warn only by default, or surface) is
the vehicle's; ours is to stop commanding.

So: a STATUSTEXT from the vehicle whose text contains "leak detected" (any case) → the fault.
Latched: a leak does not heal, and the vehicle never says that it has dried.
"""
from __future__ import annotations

__all__ = ["LeakFailsafe", "LEAK_TEXT"]

LEAK_TEXT = "leak detected"
"""ArduSub's text ("Leak Detected"), compared case-folded."""


def statustext_of(m) -> str:
    t = m.text
    if isinstance(t, (bytes, bytearray)):
        t = t.decode("ascii", "replace")
    return t.rstrip("\x00").strip()


class LeakFailsafe:
    """See the module docstring. ``on_message(m)`` → the fault text the first time, else None."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.fault: str | None = None

    def on_message(self, m) -> str | None:
        if not self.enabled or self.fault is not None or m.get_type() != "STATUSTEXT":
            return None
        text = statustext_of(m)
        if LEAK_TEXT in text.casefold():
            self.fault = f"vehicle leak: {text}"
            return self.fault
        return None
