"""Safety around the loop: vehicle-heartbeat and tracking-error failsafes, operator commands, the stall watchdog.

* :class:`SafetyMonitor` (pure; times passed in): the vehicle's HEARTBEAT must
  arrive at least every ``heartbeat_timeout_s`` of wall time (it is reported as a
  missing input, so the mode machine goes to FAILSAFE and recovers as for a
  stale sensor), and ``‖η1 − η_d‖`` must stay below ``max_tracking_error_m`` (a
  *latched* fault: neutral until the run is restarted, since re-engaging with a
  large error only trips it again).
* :class:`OperatorGate` (pure): COMMAND_LONG addressed to the autopilot is obeyed
  only from the configured system ids, answered with COMMAND_ACK either way:
  MAV_CMD_COMPONENT_ARM_DISARM ``param1 = 0`` → hold (FAILSAFE, neutral, latched),
  ``param1 = 1`` → release the hold; MAV_CMD_DO_FLIGHTTERMINATION ``param1 ≥ 0.5``
  → neutral and end the run. Anything else: MAV_RESULT_UNSUPPORTED.
* :class:`StallWatchdog`: the one thread of the autopilot. It watches a counter
  the loop advances every cycle; when it has not moved for ``timeout_s`` it sends
  the route's neutral messages (and nothing else, and touches no controller
  state), every ``timeout_s / 2`` until the loop moves again. Sends go through
  :class:`LockedLink`, so the loop and the watchdog never interleave a frame.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2

__all__ = ["SafetyConfig", "SafetyMonitor", "OperatorGate", "OperatorAction", "StallWatchdog", "LockedLink"]


@dataclass
class SafetyConfig:
    """Attributes
    ----------
    heartbeat_timeout_s : vehicle HEARTBEAT silence (wall s) before FAILSAFE; None = not checked.
    max_tracking_error_m : ‖η1 − η_d‖ (m) above which the loop latches FAILSAFE; None = no bound.
    command_sysids : system ids whose commands to the autopilot are obeyed.
    """

    heartbeat_timeout_s: float | None = 3.0
    max_tracking_error_m: float | None = None
    command_sysids: tuple[int, ...] = (255,)

    def __post_init__(self) -> None:
        if self.heartbeat_timeout_s is not None and not self.heartbeat_timeout_s > 0:
            raise ValueError(f"heartbeat_timeout_s must be > 0 (got {self.heartbeat_timeout_s})")
        if self.max_tracking_error_m is not None and not self.max_tracking_error_m > 0:
            raise ValueError(f"max_tracking_error_m must be > 0 (got {self.max_tracking_error_m})")


class SafetyMonitor:
    """Heartbeat and tracking-error failsafes (see the module docstring). Pure: wall times are passed in."""

    def __init__(self, cfg: SafetyConfig | None = None):
        self.cfg = cfg or SafetyConfig()
        self.last_heartbeat_s: float | None = None
        self.latched: str | None = None

    def on_heartbeat(self, wall_s: float) -> None:
        self.last_heartbeat_s = wall_s

    def missing(self, wall_s: float) -> list[str]:
        """``["vehicle heartbeat"]`` while it is overdue (or never came), else ``[]``."""
        lim = self.cfg.heartbeat_timeout_s
        if lim is None:
            return []
        if self.last_heartbeat_s is None or wall_s - self.last_heartbeat_s > lim:
            return ["vehicle heartbeat"]
        return []

    def tracking(self, err_m: float) -> str | None:
        """Latch a fault if the position error is beyond the bound (or not finite); the fault text or None."""
        lim = self.cfg.max_tracking_error_m
        if lim is not None and self.latched is None and not (math.isfinite(err_m) and err_m <= lim):
            self.latched = f"tracking error {err_m:.2f} m > {lim:g} m (latched)"
            return self.latched
        return None

    def hold(self, reason: str) -> None:
        self.latched = reason

    def release(self) -> None:
        self.latched = None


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

    def addressed_to_us(self, m) -> bool:
        return (m.get_type() == "COMMAND_LONG" and m.target_system == self.system_id
                and m.target_component in (0, self.component_id))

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


class LockedLink:
    """A link whose ``send`` is serialised by a lock (shared by the loop and the watchdog thread)."""

    def __init__(self, link):
        self._link = link
        self.lock = threading.Lock()

    def send(self, msg) -> bool:
        with self.lock:
            return self._link.send(msg)

    def __getattr__(self, name):
        return getattr(self._link, name)


@dataclass
class StallWatchdog:
    """Sends ``neutral()`` (a list of messages) through ``send`` while ``progress()`` stops changing.

    Parameters
    ----------
    progress : returns a value the loop changes every cycle (e.g. the cycle count).
    neutral : returns the route's neutral messages.
    send : sends one message (thread-safe, e.g. :meth:`LockedLink.send`).
    timeout_s : stall time before the first neutral (wall s).
    console : told once per stall.
    """

    progress: Callable[[], object]
    neutral: Callable[[], list]
    send: Callable[[object], object]
    timeout_s: float = 0.1
    console: Callable[[str], None] | None = None
    fired: int = 0
    stalls: int = 0
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> "StallWatchdog":
        if not self.timeout_s > 0:
            raise ValueError(f"watchdog timeout must be > 0 (got {self.timeout_s})")
        self._thread = threading.Thread(target=self._run, name="stall-watchdog", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        last, since = self.progress(), time.monotonic()
        stalled = False
        poll = self.timeout_s / 4
        while not self._stop.wait(poll):
            now, cur = time.monotonic(), self.progress()
            if cur != last:
                last, since, stalled = cur, now, False
                poll = self.timeout_s / 4
                continue
            if now - since < self.timeout_s:
                continue
            if not stalled:
                stalled = True
                self.stalls += 1
                if self.console is not None:
                    self.console(f"watchdog: loop stalled {now - since:.3f} s: sending neutral")
            try:
                for m in self.neutral():
                    self.send(m)
                self.fired += 1
            except Exception as exc:  # the link may be gone; keep watching
                if self.console is not None:
                    self.console(f"watchdog: neutral not sent: {exc}")
            poll = self.timeout_s / 2
