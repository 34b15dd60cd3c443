"""Keeping the vehicle link: read it, notice when the transport fails, reopen it with back-off.

A transport error (:class:`~autopilot.io.mavlink_link.LinkIOError`: a TCP peer that closed, a serial adapter
unplugged) must not end the loop: the loop goes to FAILSAFE (the link's inputs are missing, the commands are
neutral) and the link is reopened after 0.5 s, then at doubling intervals up to 5 s. Time (ns on the loop
clock) is passed in; the announcements go through the callbacks the runner gives.
"""
from __future__ import annotations

from typing import Callable

from autopilot.io.mavlink_link import LinkIOError
from autopilot.loop.clock import NS_PER_S

__all__ = ["LinkKeeper", "RECONNECT_FIRST_S", "RECONNECT_MAX_S"]

RECONNECT_FIRST_S = 0.5
RECONNECT_MAX_S = 5.0
"""Reconnect back-off after a link error: 0.5 s, doubling, at most 5 s between attempts."""


class LinkKeeper:
    """Reads ``link``; on a :class:`LinkIOError` calls ``on_down(text)`` once, then retries ``link.reopen()``
    with back-off and calls ``on_up()`` when it works. ``counters`` (a Counter) gets link_errors, reconnects,
    reconnect_failures."""

    def __init__(self, link, counters, on_down: Callable[[str], None], on_up: Callable[[], None]):
        self.link = link
        self.counters = counters
        self.on_down, self.on_up = on_down, on_up
        self.error: str | None = None  # the transport's error while it is down
        self.last_reopen_error: str | None = None
        self._reopen_at_ns = 0
        self._backoff_s = RECONNECT_FIRST_S

    @property
    def down(self) -> bool:
        return self.error is not None

    def read(self, max_datagrams: int, now_ns: int) -> list:
        """The link's messages; [] while it is down (reconnect attempts with back-off)."""
        if self.error is not None:
            if now_ns < self._reopen_at_ns:
                return []
            reopen = getattr(self.link, "reopen", None)
            try:
                if reopen is None:
                    raise LinkIOError("this link cannot reconnect")
                reopen()
            except Exception as exc:  # noqa: BLE001 - still down: try again later
                self._backoff_s = min(2.0 * self._backoff_s, RECONNECT_MAX_S)
                self._reopen_at_ns = now_ns + round(self._backoff_s * NS_PER_S)
                self.counters["reconnect_failures"] += 1
                self.last_reopen_error = str(exc)
                return []
            self.error = None
            self._backoff_s = RECONNECT_FIRST_S
            self.counters["reconnects"] += 1
            self.on_up()
        try:
            return self.link.read(max_datagrams)
        except LinkIOError as exc:
            self.failed(exc, now_ns)
            return []

    def poll(self, timeout_s: float, now_ns: int) -> bool:
        """``link.poll``; False (and the link marked down) on a transport error."""
        try:
            return self.link.poll(timeout_s)
        except LinkIOError as exc:
            self.failed(exc, now_ns)
            return False

    def failed(self, exc: BaseException, now_ns: int) -> None:
        """The transport failed: mark it down (first time: ``on_down``), first reopen attempt in 0.5 s."""
        if self.error is None:
            self.error = str(exc)
            self._backoff_s = RECONNECT_FIRST_S
            self._reopen_at_ns = now_ns + round(RECONNECT_FIRST_S * NS_PER_S)
            self.counters["link_errors"] += 1
            self.on_down(self.error)
