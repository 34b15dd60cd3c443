"""The stall watchdog (the autopilot's one thread) and the lock it sends through.

:class:`StallWatchdog` watches a counter the loop advances every cycle; when it has not moved for
``timeout_s`` it sends the route's neutral messages (and nothing else, and touches no controller
state), every ``timeout_s / 2`` until the loop moves again. Sends go through :class:`LockedLink`, so
the loop and the watchdog never interleave a frame.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable

__all__ = ["StallWatchdog", "LockedLink"]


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
