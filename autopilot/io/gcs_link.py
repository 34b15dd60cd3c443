"""The ground station's own MAVLink endpoint (``autopilot run --gcs URL``): a second link beside the vehicle's.

Built on :class:`~autopilot.io.mavlink_link.MavlinkLink` (the same transports, parser, read budget, ``poll`` /
``read`` / ``send`` / ``close`` / ``reopen``, so the runner reads it per cycle as it reads the vehicle's, and
:class:`autopilot.logs.recorder.RecordingLink` records it unchanged), with two differences:

* **No vehicle-system filter.** The vehicle link keeps the vehicle's address fixed and drops messages that claim
  the vehicle's system id from elsewhere; a ground station is any system (255 for QGroundControl and MAVProxy).
  Here every message passes, or, with ``allowed_sysids``, only those of the allowed systems (the others are
  dropped and counted: ``GcsLinkStats.foreign_dropped``).
* **Several ground stations on ``udpin``.** Each address that sent an accepted message is a client for
  ``client_timeout_s`` (:data:`CLIENT_TIMEOUT_S`, 10 s: ten of a ground station's 1 Hz heartbeats) after it was last
  heard; :meth:`GcsLink.send` sends to every live client (QGroundControl and a pymavlink script at once). A client
  that stays silent longer is forgotten (``clients_expired``), so we do not send into a closed port for ever.
  ``udpout`` sends to its destination (the ground station listens: QGroundControl's default ``udpin:0.0.0.0:14550``),
  ``tcp`` to the one connection, a serial device to the device.

URLs as for the vehicle link: ``udpin:127.0.0.1:14550`` (we listen), ``udpout:192.168.2.1:14550`` (we send to a
listening ground station), ``tcp:HOST:PORT``, ``/dev/ttyUSB0,57600``.

Recording and replay: wrap it with the run recorder like the vehicle link. Its inbound messages must stay apart
from the vehicle link's (a broadcast command means our component here, the flight controller there:
:mod:`autopilot.gcs.commands`), e.g. in a second tlog of the run directory.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Iterable

from auv.wire.mavlink import pack
from autopilot.io.mavlink_link import _TRANSIENT, READ_BUDGET_S, LinkIOError, LinkStats, MavlinkLink

__all__ = ["GcsLink", "GcsLinkStats", "CLIENT_TIMEOUT_S", "installed_version"]

CLIENT_TIMEOUT_S = 10.0
"""udpin: a ground station's address is sent to until it has been silent this long (s)."""


@dataclass
class GcsLinkStats(LinkStats):
    foreign_dropped: int = 0  # messages from systems not in allowed_sysids
    clients_added: int = 0  # udpin: ground-station addresses learned
    clients_expired: int = 0  # udpin: addresses forgotten after client_timeout_s of silence


class GcsLink(MavlinkLink):
    """The ground station's endpoint (see the module docstring).

    Parameters
    ----------
    url : str
    system_id, component_id : our MAVLink ids (:func:`autopilot.gcs.identity.our_identity`).
    allowed_sysids : systems whose messages pass (None: all).
    client_timeout_s : udpin: silence (s) after which a client address is forgotten.
    read_budget_s : as :class:`MavlinkLink` (CPU time of one read).
    clock : seconds (default ``time.monotonic``), for the clients' silence.
    """

    def __init__(self, url: str, system_id: int, component_id: int, allowed_sysids: Iterable[int] | None = None,
                 client_timeout_s: float = CLIENT_TIMEOUT_S, read_budget_s: float | None = READ_BUDGET_S,
                 clock: Callable[[], float] = time.monotonic, cpu_clock: Callable[[], float] = time.thread_time):
        # peer_system -1 matches no message, so the vehicle link's address lock never engages
        super().__init__(url, system_id, component_id, peer_system=-1, peer_relearn_s=None,
                         read_budget_s=read_budget_s, clock=clock, cpu_clock=cpu_clock)
        self.allowed = None if allowed_sysids is None else frozenset(int(s) for s in allowed_sysids)
        self.client_timeout_s = float(client_timeout_s)
        self.stats = GcsLinkStats(parser=self.parser.stats)
        self._clients: dict[tuple, float] = {}  # udpin: address → last heard (clock s)

    @property
    def clients(self) -> list[tuple]:
        """The ground-station addresses we send to now (udpin: live clients; udpout: the destination)."""
        if self.kind == "udpout":
            return [self._dest]
        self._expire(self._clock())
        return list(self._clients)

    def _expire(self, now: float) -> None:
        for a, t in list(self._clients.items()):
            if now - t > self.client_timeout_s:
                del self._clients[a]
                self.stats.clients_expired += 1

    def _screen(self, msgs: list, addr: tuple) -> list:
        """The messages of one datagram from ``addr`` that pass ``allowed_sysids``; ``addr`` becomes a client."""
        if self.allowed is not None:
            kept = [m for m in msgs if m.get_srcSystem() in self.allowed]
            self.stats.foreign_dropped += len(msgs) - len(kept)
        else:
            kept = msgs
        if kept and self.kind == "udpin":
            if addr not in self._clients:
                self.stats.clients_added += 1
            self._clients[addr] = self._clock()
            self._peer = addr  # the read budget favours the newest ground station's datagrams
        return kept

    def send(self, msg) -> bool:
        """Send to every ground station (udpin: each live client); False if it reached none."""
        if self.kind != "udpin":
            return super().send(msg)
        buf = pack(self.mav, msg)  # once: every client sees the same sequence numbers (no false packet loss)
        clients = self.clients  # packed also without one: the run's gcs.tlog holds every message we made
        if not clients:
            self.stats.send_dropped += 1
            return False
        st, sent = self.stats, 0
        for a in clients:
            try:
                self._sock.sendto(buf, a)
                sent += 1
            except OSError as exc:
                if exc.errno not in _TRANSIENT:
                    raise LinkIOError(f"{self.url}: send failed: {exc}") from None
                st.send_errors += 1
        if sent:
            st.messages_out += 1
            st.bytes_out += len(buf) * sent
        return sent > 0


def installed_version(dist: str = "nnauv-autopilot") -> str:
    """The installed package version (for AUTOPILOT_VERSION), ``"0.0.0"`` when the package is not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "0.0.0"
