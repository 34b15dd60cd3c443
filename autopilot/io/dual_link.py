"""The vehicle's link and the ground station's own endpoint (``--gcs``) as one link for the loop.

``read`` returns the vehicle link's messages, then the ground-station link's, each of the latter marked
``via_gcs`` (:func:`via_gcs`): a broadcast means our component there and the flight controller on the vehicle's
link (:mod:`autopilot.gcs.commands`). ``send`` goes to the vehicle, ``send_gcs`` to the ground station(s).
``poll`` waits on both sockets. A transport error of the ground-station link is counted and the link reopened
on the next read, never a vehicle-link error (the loop's FAILSAFE is for the vehicle's inputs).
"""
from __future__ import annotations

import select

from autopilot.io.mavlink_link import LinkIOError

__all__ = ["DualLink", "via_gcs", "mark_gcs"]


def mark_gcs(m) -> None:
    """Mark a message as received on the ground station's endpoint."""
    m._via_gcs = True


def via_gcs(m) -> bool:
    """The message came on the ground station's endpoint (``--gcs``)."""
    return getattr(m, "_via_gcs", False)


class DualLink:
    """``vehicle`` and ``gcs`` links (see the module docstring)."""

    def __init__(self, vehicle, gcs):
        self.vehicle, self.gcs = vehicle, gcs
        self.gcs_errors = 0
        self._gcs_down = False

    @property
    def stats(self):
        return self.vehicle.stats

    def poll(self, timeout_s: float) -> bool:
        fds = [self.vehicle.fileno()]
        if not self._gcs_down:
            fds.append(self.gcs.fileno())
        try:
            r, _, _ = select.select(fds, [], [], max(0.0, timeout_s))
        except (OSError, ValueError) as exc:
            raise LinkIOError(f"poll failed: {exc}") from None
        return bool(r)

    def read(self, max_datagrams: int = 1000) -> list:
        msgs = self.vehicle.read(max_datagrams)
        try:
            if self._gcs_down:
                self.gcs.reopen()
                self._gcs_down = False
            extra = self.gcs.read(max_datagrams)
        except (LinkIOError, OSError):
            self.gcs_errors += 1
            self._gcs_down = True
            return msgs
        for m in extra:
            mark_gcs(m)
        return msgs + extra if extra else msgs

    def send(self, msg) -> bool:
        return self.vehicle.send(msg)

    def send_gcs(self, msg) -> bool:
        if self._gcs_down:
            return False
        try:
            return self.gcs.send(msg)
        except (LinkIOError, OSError):
            self.gcs_errors += 1
            self._gcs_down = True
            return False

    def reopen(self) -> None:
        self.vehicle.reopen()

    def fileno(self) -> int:
        return self.vehicle.fileno()

    def close(self) -> None:
        try:
            self.gcs.close()
        finally:
            self.vehicle.close()

    def __getattr__(self, name):  # peer, mav, parser, local_address … of the vehicle link
        return getattr(self.vehicle, name)
