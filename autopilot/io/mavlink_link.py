"""MAVLink link: bytes on a transport ↔ parsed messages, with counters and typed errors.

The interface (:class:`Link`) is four calls: ``poll(timeout_s)`` (wait until
something is readable), ``read(max_datagrams)`` (parsed messages, non-blocking),
``send(msg)`` and ``close()``, plus ``stats``. :class:`MavlinkLink` opens a
pymavlink ``mavutil`` connection string and then reads and writes the transport
itself, parsing with :class:`auv.wire.mavlink.Parser` (one datagram at a
time on UDP, so a truncated frame cannot swallow the next one).
:class:`FakeLink` is the in-memory equivalent for tests.

Connection strings: ``udpin:HOST:PORT`` (listen; replies go to the vehicle's
address, learned from the first datagram carrying a message from
``peer_system``, so a stray sender never receives commands), ``udpout:HOST:PORT``
(send to a listener; bound to 127.0.0.1 when the destination is loopback),
``tcp:HOST:PORT``, or a serial device ``/dev/ttyACM0[,BAUD]``.

Who may talk (UDP). The vehicle's address is fixed once known: on ``udpin`` by the
first datagram carrying a message from ``peer_system``, on ``udpout`` it is the
destination. After that, a message that claims ``peer_system`` but comes from
another address is dropped and counted (``LinkStats.spoofed_dropped``), unless it
carries a valid MAVLink 2 signature (signing enabled on the link,
:func:`auv.wire.signing.enable_on_link`): then it is the vehicle, and on ``udpin``
replies follow it to the new address (``peer_changes``). Messages of other systems
(a ground station's commands) pass, whatever their address. A vehicle that
legitimately changes address without signing (its companion router restarted on
another port) is re-learned on ``udpin`` only after the fixed address has been
silent for ``peer_relearn_s`` (:data:`PEER_RELEARN_S`, 5 s: by then every input is
stale and the loop is in FAILSAFE, so a new address is never taken mid-flight);
counted in ``peer_changes``. This stops cross-talk and a careless sender, not an
attacker: anyone on the network can forge a UDP source address. Against that, sign.

Floods. :meth:`MavlinkLink.read` parses everything until it has used ``budget_s`` of
CPU time (default ``read_budget_s`` = :data:`READ_BUDGET_S`); past it, datagrams from
the vehicle's address are still parsed and the others are read and dropped unparsed
(counted in ``overload_dropped``), so the vehicle's own datagrams are not queued behind
a flood; past twice the budget the call returns and the rest waits in the socket (what
the socket buffer cannot hold the kernel drops: ``/proc/net/udp``). So one call costs
the loop at most about twice the budget of CPU, whatever arrives. CPU time, not wall
time: a call that was only preempted (its wall time spent asleep, under load) has used
none of its budget, so it drops nothing (an operator's command from a ground station
at another address) and does not leave the vehicle's newest frame in the socket.
"""
from __future__ import annotations

import errno
import select
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Protocol

from auv.wire.mavlink import Parser, new_codec, pack

__all__ = ["Link", "LinkError", "LinkOpenError", "LinkIOError", "LinkStats", "MavlinkLink", "MemoryLink", "FakeLink",
           "PEER_RELEARN_S", "READ_BUDGET_S"]

UDP_MAX = 65535
_TRANSIENT = (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED, errno.ENOBUFS, errno.EINTR)
PEER_RELEARN_S = 5.0
"""udpin: silence (s) of the vehicle's fixed address after which another address claiming its id is taken (unsigned).
5 s: longer than any staleness limit (≤ 1 s) and the heartbeat timeout, so the loop is in FAILSAFE by then."""
READ_BUDGET_S = 0.001
"""CPU time (s) a :meth:`MavlinkLink.read` parses everything for; it returns after twice this. A tenth of a 100 Hz
period: the vehicle's own frame (3–7 messages) parses in about 0.2 ms, a flood datagram in 25–40 µs (measured:
pymavlink, this 2-core machine), and the runner calls read again while it waits for the next deadline."""
_BUDGET_EVERY = 8  # datagrams between two readings of the CPU clock (time.thread_time is a system call, ~3 µs)


class LinkError(Exception):
    """Base of the link's errors."""


class LinkOpenError(LinkError):
    """The connection string is invalid or the transport cannot be opened."""


class LinkIOError(LinkError):
    """The transport failed while open (closed socket, device unplugged)."""


@dataclass
class LinkStats:
    datagrams_in: int = 0
    bytes_in: int = 0
    messages_in: int = 0
    messages_out: int = 0
    bytes_out: int = 0
    send_dropped: int = 0  # no peer known yet (udpin before the vehicle spoke)
    send_errors: int = 0  # transient errors (ECONNREFUSED, ENOBUFS)
    spoofed_dropped: int = 0  # messages claiming the vehicle's id from another address (unsigned), dropped
    peer_changes: int = 0  # the vehicle's address re-learned (after silence, or signed from a new address)
    overload_dropped: int = 0  # datagrams from other addresses dropped unparsed past the read budget
    parser: object = field(default=None)

    def as_dict(self) -> dict:
        d = {k: v for k, v in vars(self).items() if k != "parser"}
        if self.parser is not None:
            d.update(vars(self.parser))
        return d


class Link(Protocol):
    stats: LinkStats

    def poll(self, timeout_s: float) -> bool: ...

    def read(self, max_datagrams: int = 1000, budget_s: float | None = None) -> list: ...

    def send(self, msg) -> bool: ...

    def close(self) -> None: ...


def _is_loopback(host: str) -> bool:
    return host == "localhost" or host.startswith("127.")


class MavlinkLink:
    """A live link (see the module docstring for connection strings).

    Parameters
    ----------
    url : str
    system_id, component_id : int
        Our MAVLink ids (the header of everything we send).
    peer_system : int
        System id of the vehicle: on ``udpin`` its datagrams set the reply address.
    peer_relearn_s : float or None
        ``udpin``: silence of the vehicle's address (s) after which an unsigned datagram from another
        address claiming ``peer_system`` moves it (None: never; see the module docstring).
    read_budget_s : float or None
        Default parse budget of :meth:`read` (s; None: no budget).
    clock : callable returning seconds (default ``time.monotonic``), for the peer's silence.
    cpu_clock : callable returning this thread's CPU time (s; default ``time.thread_time``), for the read budget.
    """

    def __init__(self, url: str, system_id: int = 255, component_id: int = 191, peer_system: int = 1,
                 peer_relearn_s: float | None = PEER_RELEARN_S, read_budget_s: float | None = READ_BUDGET_S,
                 clock: Callable[[], float] = time.monotonic, cpu_clock: Callable[[], float] = time.thread_time):
        from pymavlink import mavutil

        self.url = url
        self.peer_system = peer_system
        self.peer_relearn_s = peer_relearn_s
        self.read_budget_s = read_budget_s
        self._clock = clock
        self._cpu_clock = cpu_clock
        self.mav = new_codec(system_id, component_id)
        self._peer: tuple | None = None
        self._peer_heard_s = 0.0
        kind, _, rest = url.partition(":")
        self.kind = {"udp": "udpin"}.get(kind, kind)
        try:
            if self.kind in ("udpin", "udpout"):
                host, port = _host_port(rest)
                self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._sock.setblocking(False)
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
                if self.kind == "udpin":
                    self._sock.bind((host, port))
                else:
                    self._dest = (socket.gethostbyname(host), port)
                    if _is_loopback(host):
                        self._sock.bind(("127.0.0.1", 0))
                    self._peer = self._dest
                self._conn = None
                self.parser = Parser(datagram=True)
            elif self.kind == "tcp":
                host, port = _host_port(rest)
                self._sock = socket.create_connection((host, port), timeout=2.0)
                self._sock.setblocking(False)
                self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._conn = None
                self.parser = Parser(datagram=False)
            elif url.startswith("/dev/") or url.upper().startswith("COM"):
                dev, _, baud = url.partition(",")
                self._conn = mavutil.mavlink_connection(dev, baud=int(baud or 115200), source_system=system_id,
                                                        source_component=component_id)
                self._sock = None
                self.kind = "serial"
                self.parser = Parser(datagram=False)
            else:
                raise LinkOpenError(f"{url!r}: unsupported connection string (udpin:, udpout:, tcp:, /dev/…)")
        except LinkOpenError:
            raise
        except (OSError, ValueError, ImportError) as exc:
            raise LinkOpenError(f"{url!r}: cannot open: {exc}") from None
        self.stats = LinkStats(parser=self.parser.stats)

    @property
    def local_address(self) -> tuple | None:
        """(host, port) we are bound to (UDP/TCP), e.g. to learn an ephemeral port."""
        return self._sock.getsockname() if self._sock is not None else None

    def fileno(self) -> int:
        return self._sock.fileno() if self._sock is not None else self._conn.fd

    def poll(self, timeout_s: float) -> bool:
        try:
            r, _, _ = select.select([self.fileno()], [], [], max(0.0, timeout_s))
        except (OSError, ValueError) as exc:
            raise LinkIOError(f"{self.url}: poll failed: {exc}") from None
        return bool(r)

    @property
    def peer(self) -> tuple | None:
        """The vehicle's (host, port) on UDP: learned (udpin) or the destination (udpout); None before."""
        return self._peer

    def read(self, max_datagrams: int = 1000, budget_s: float | None = None) -> list:
        """Parsed messages of up to ``max_datagrams`` datagrams (non-blocking).

        ``budget_s`` (default ``read_budget_s``): CPU time after which datagrams from addresses other than the
        vehicle's are read and dropped unparsed (``overload_dropped``), and after twice which the call returns;
        see the module docstring.
        """
        out: list = []
        st = self.stats
        udp = self.kind in ("udpin", "udpout")
        budget = self.read_budget_s if budget_s is None else budget_s
        cpu = self._cpu_clock
        c_end = c_hard = None
        if budget is not None and udp:
            c_end = cpu() + budget
            c_hard = c_end + budget
        over = last = False
        for i in range(max_datagrams):
            try:
                if udp:
                    data, addr = self._sock.recvfrom(UDP_MAX)
                elif self.kind == "tcp":
                    data, addr = self._sock.recv(UDP_MAX), None
                    if not data:
                        raise LinkIOError(f"{self.url}: peer closed the connection")
                else:
                    data, addr = self._conn.recv(4096), None
                    if not data:
                        break
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno in _TRANSIENT:
                    st.send_errors += exc.errno == errno.ECONNREFUSED
                    break
                raise LinkIOError(f"{self.url}: receive failed: {exc}") from None
            st.datagrams_in += 1
            st.bytes_in += len(data)
            if c_end is not None and i % _BUDGET_EVERY == _BUDGET_EVERY - 1:
                c = cpu()
                over, last = c > c_end, c > c_hard  # past twice the budget: the rest waits in the socket
            if over and addr != self._peer:
                st.overload_dropped += 1
                if last:
                    break
                continue
            msgs = self.parser.feed(data)
            if udp and msgs:
                msgs = self._screen(msgs, addr)
            st.messages_in += len(msgs)
            out.extend(msgs)
            if last:
                break
        return out

    def _screen(self, msgs: list, addr: tuple) -> list:
        """The messages of one datagram from ``addr`` that may pass (see "Who may talk" in the module docstring)."""
        ps = self.peer_system
        if addr == self._peer:
            self._peer_heard_s = self._clock()
            return msgs
        if not any(m.get_srcSystem() == ps for m in msgs):
            return msgs  # another system (a ground station): the runner decides
        st = self.stats
        if self._peer is None:  # udpin: the first datagram of the vehicle
            self._peer, self._peer_heard_s = addr, self._clock()
            return msgs
        now = self._clock()
        if self.kind == "udpin" and self.peer_relearn_s is not None and now - self._peer_heard_s >= self.peer_relearn_s:
            self._peer, self._peer_heard_s = addr, now
            st.peer_changes += 1
            return msgs
        kept = [m for m in msgs if m.get_srcSystem() != ps or m.get_signed()]
        st.spoofed_dropped += len(msgs) - len(kept)
        if self.kind == "udpin" and any(m.get_srcSystem() == ps for m in kept):  # signed: it is the vehicle
            self._peer, self._peer_heard_s = addr, now
            st.peer_changes += 1
        return kept

    def send(self, msg) -> bool:
        """Send one message; False if it could not go out (no peer yet, transient error)."""
        buf = pack(self.mav, msg)
        st = self.stats
        try:
            if self.kind in ("udpin", "udpout"):
                if self._peer is None:
                    st.send_dropped += 1
                    return False
                self._sock.sendto(buf, self._peer)
            elif self.kind == "tcp":
                self._sock.sendall(buf)
            else:
                self._conn.write(buf)
        except OSError as exc:
            if exc.errno in _TRANSIENT:
                st.send_errors += 1
                return False
            raise LinkIOError(f"{self.url}: send failed: {exc}") from None
        st.messages_out += 1
        st.bytes_out += len(buf)
        return True

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
        if self._conn is not None:
            self._conn.close()

    def reopen(self) -> None:
        """Open the transport again after a :class:`LinkIOError` (the loop calls this with back-off): TCP
        reconnects, a serial device is reopened, UDP gets a new socket bound as before. The counters, the
        parser (and its signing state), the peer and its lock are kept. Raises :class:`LinkIOError`."""
        from pymavlink import mavutil

        try:
            self.close()
        except OSError:
            pass
        rest = self.url.partition(":")[2]
        try:
            if self.kind == "tcp":
                host, port = _host_port(rest)
                sock = socket.create_connection((host, port), timeout=2.0)
                sock.setblocking(False)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._sock = sock
            elif self.kind == "serial":
                dev, _, baud = self.url.partition(",")
                self._conn = mavutil.mavlink_connection(dev, baud=int(baud or 115200),
                                                        source_system=self.mav.srcSystem,
                                                        source_component=self.mav.srcComponent)
            else:
                host, port = _host_port(rest)
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.setblocking(False)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
                if self.kind == "udpin":
                    sock.bind((host, port))
                elif _is_loopback(host):
                    sock.bind(("127.0.0.1", 0))
                self._sock = sock
        except (OSError, ValueError) as exc:
            raise LinkIOError(f"{self.url}: cannot reopen: {exc}") from None


def _host_port(rest: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise LinkOpenError(f"{rest!r}: expected HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise LinkOpenError(f"{rest!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise LinkOpenError(f"{rest!r}: port {p} out of range")
    return host, p


class MemoryLink:
    """What the in-memory links (:class:`FakeLink`, :class:`autopilot.replay.link.ReplayLink`) do with what is
    sent: pack it with our ids (``mav``) and count it in ``stats`` as the live link does, keep what
    :meth:`_kept` makes of it in ``sent``, hand that to ``on_send`` (if not None); nothing goes anywhere.
    After :meth:`close`, ``send`` raises :class:`LinkIOError` ("<what> closed").
    """

    what = "memory link"
    mav: object
    stats: LinkStats
    sent: list
    on_send: Callable | None
    closed: bool

    def _kept(self, msg, buf: bytes):
        """What ``sent`` keeps of ``msg`` packed as ``buf``."""
        raise NotImplementedError

    def send(self, msg) -> bool:
        if self.closed:
            raise LinkIOError(f"{self.what} closed")
        buf = pack(self.mav, msg)
        kept = self._kept(msg, buf)
        self.sent.append(kept)
        self.stats.messages_out += 1
        self.stats.bytes_out += len(buf)
        if self.on_send is not None:
            self.on_send(kept)
        return True

    def close(self) -> None:
        self.closed = True


class FakeLink(MemoryLink):
    """In-memory link for tests: datagrams in, parsed messages out.

    ``inject(bytes)`` queues a raw datagram (garbage and bad frames go through the
    same :class:`Parser` as live traffic); ``inject_msg(msg, system, component)``
    packs a message as that sender. Everything sent is packed, parsed back and
    appended to ``sent``; ``on_send(msg)``, if given, may inject replies (a fake
    vehicle). ``poll`` never blocks: with nothing queued it advances ``clock`` (a
    :class:`~autopilot.loop.clock.SimulatedClock`) by the timeout, as a real wait would.
    """

    what = "fake link"

    def __init__(self, peer_system: int = 1, system_id: int = 255, component_id: int = 191, clock=None,
                 on_send: Callable | None = None):
        self.peer_system = peer_system
        self.mav = new_codec(system_id, component_id)
        self.parser = Parser(datagram=True)
        self.stats = LinkStats(parser=self.parser.stats)
        self.inbox: deque[bytes] = deque()
        self.sent: list = []
        self.clock = clock
        self.on_send = on_send
        self._senders: dict[tuple[int, int], object] = {}
        self._echo = Parser(datagram=True)
        self.closed = False

    def inject(self, data: bytes) -> None:
        self.inbox.append(bytes(data))

    def inject_msg(self, msg, system: int = 1, component: int = 1) -> None:
        key = (system, component)
        if key not in self._senders:
            self._senders[key] = new_codec(system, component)
        self.inject(pack(self._senders[key], msg))

    def poll(self, timeout_s: float) -> bool:
        if not self.inbox and self.clock is not None:
            self.clock.advance(max(0.0, timeout_s))
        return bool(self.inbox)

    def read(self, max_datagrams: int = 1000, budget_s: float | None = None) -> list:
        """Up to ``max_datagrams`` queued datagrams, parsed (``budget_s`` is accepted and ignored: no wall time here)."""
        out: list = []
        for _ in range(min(max_datagrams, len(self.inbox))):
            data = self.inbox.popleft()
            self.stats.datagrams_in += 1
            self.stats.bytes_in += len(data)
            msgs = self.parser.feed(data)
            self.stats.messages_in += len(msgs)
            out.extend(msgs)
        return out

    def _kept(self, msg, buf: bytes):
        (echo,) = self._echo.feed(buf)  # what the vehicle would parse
        return echo

    def sent_of(self, kind: str) -> list:
        return [m for m in self.sent if m.get_type() == kind]
