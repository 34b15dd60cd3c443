"""The loop's announcements kept in memory: the first ones and the newest ones, never more.

Every mode change, fault and stop is announced (:meth:`autopilot.loop.runner.Runner._announce`):
sent as STATUSTEXT (so the tlog has every one), printed, and kept here for the run's
summary. A loop that flaps between modes for an hour would otherwise keep an
ever-longer list; :class:`EventLog` keeps the first :data:`HEAD` and the newest
:data:`TAIL` and counts the rest.
"""
from __future__ import annotations

__all__ = ["EventLog", "HEAD", "TAIL"]

HEAD = 100
TAIL = 400


class EventLog(list):
    """A list of ``(t_s, text)`` that keeps the first ``head`` items and the newest ``tail`` ones.

    It is a ``list`` (the summary serialises it as one); :attr:`total` counts every item appended,
    :attr:`dropped` those no longer held (between the first and the newest).
    """

    def __init__(self, head: int = HEAD, tail: int = TAIL):
        super().__init__()
        self.head, self.tail = head, tail
        self.total = 0

    @property
    def dropped(self) -> int:
        return self.total - len(self)

    def append(self, item) -> None:
        super().append(item)
        self.total += 1
        if len(self) > self.head + self.tail:
            del self[self.head]
