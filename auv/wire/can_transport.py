"""CAN channel strings → python-can buses, and the loopback transport for machines without vcan.

One string selects the transport and its channel; :func:`parse_channel` checks
it (a :class:`CanChannelError` names what is wrong) and :func:`open_bus` returns
an open :class:`can.BusABC` (or raises :class:`CanOpenError`).

=====================================  ============================================================
channel string                         transport
=====================================  ============================================================
``socketcan:IFACE``                    Linux SocketCAN through python-can's ``socketcan`` interface:
                                       ``socketcan:can0`` (a real adapter with a kernel driver:
                                       candleLight/gs_usb, PCAN-USB, MCP2515, …) or
                                       ``socketcan:vcan0`` (a virtual kernel bus that every
                                       process on the machine can open).
``slcan:DEVICE[@BITRATE]``             A serial-line (LAWICEL) adapter through python-can's
                                       ``slcan`` interface, e.g. ``slcan:/dev/ttyACM0@1000000``.
                                       ``BITRATE`` is the **CAN** bit rate in bit/s (default
                                       1000000, DroneCAN's usual), one of 10000, 20000, 50000,
                                       100000, 125000, 250000, 500000, 750000, 1000000 (python-can
                                       itself reads ``@N`` in its channel as the serial baud rate;
                                       here the serial baud stays python-can's default, which USB
                                       CDC adapters ignore).
``virtual:NAME``                       python-can's in-process ``virtual`` bus (tests): every bus
                                       opened with the same NAME in one process sees the frames
                                       the others send (not its own).
``remote:ws://127.0.0.1:PORT/``        Cross-process on one machine without vcan (CI): a
(or ``remote:127.0.0.1:PORT``)         python-can-remote client of the loopback hub started with
                                       ``python -m auv.wire.can_hub --port PORT``, which relays
                                       every frame to every other connected client. The host must
                                       be in 127.0.0.0/8 or ``localhost``; nothing else is accepted.
=====================================  ============================================================

Setting up vcan on a Linux machine that has the module (root)::

    modprobe vcan
    ip link add dev vcan0 type vcan
    ip link set up vcan0
    candump -td vcan0          # optional, from can-utils: watch the frames

and a real adapter at DroneCAN's 1 Mbit/s::

    ip link set can0 up type can bitrate 1000000

Where there is no vcan (containers, CI: the kernel module cannot be loaded), start
the hub and point both processes at it::

    python -m auv.wire.can_hub --port 54701      # prints: can_hub ready remote:ws://127.0.0.1:54701/

and give ``remote:ws://127.0.0.1:54701/`` as the CAN channel to the autopilot and
to the plant (:class:`auv.wire.can_hub.HubProcess` does the first step from Python).

Errors: :class:`CanLinkError` (a :class:`can.CanError`) is the base of everything
this layer raises once a string is valid; :class:`CanOpenError` when the bus
cannot be opened. :class:`LoopbackBus` turns a lost connection into
:class:`can.CanOperationError`, as python-can's own interfaces report a failed
send or receive.
"""
from __future__ import annotations

import http.client
import ipaddress
import re
import socket
from dataclasses import dataclass
from urllib.parse import urlsplit

import can

__all__ = [
    "CanChannelError", "CanLinkError", "CanOpenError", "ChannelSpec", "LoopbackBus",
    "SLCAN_BITRATES", "TRANSPORTS", "is_loopback_host", "open_bus", "parse_channel",
]

TRANSPORTS: tuple[str, ...] = ("socketcan", "slcan", "virtual", "remote")
SLCAN_BITRATES: tuple[int, ...] = (10000, 20000, 50000, 100000, 125000, 250000, 500000, 750000, 1000000)
DEFAULT_SLCAN_BITRATE = 1000000  #: bit/s
SHUTDOWN_WAIT_S = 1.0  #: how long a LoopbackBus waits for the hub's close reply, s

_IFACE = re.compile(r"[A-Za-z0-9_.:-]{1,15}")  # Linux IFNAMSIZ = 16 with the NUL

_EXAMPLES = "socketcan:vcan0, slcan:/dev/ttyACM0@1000000, virtual:NAME, remote:ws://127.0.0.1:PORT/"


class CanLinkError(can.CanError):
    """The CAN link failed (cannot open, lost while running). The loop turns it into FAILSAFE."""


class CanOpenError(CanLinkError):
    """A valid channel string whose bus cannot be opened (no such interface, no hub listening, …)."""


class CanChannelError(ValueError):
    """A channel string that does not parse; the message says what is allowed."""


@dataclass(frozen=True)
class ChannelSpec:
    """A parsed channel string.

    Attributes
    ----------
    transport : str
        One of :data:`TRANSPORTS`.
    channel : str
        Interface name (socketcan), serial device (slcan), bus name (virtual), or
        the hub's URL ``ws://127.x.y.z:PORT/`` (remote).
    bitrate : int or None
        CAN bit rate, bit/s (slcan only).
    """

    transport: str
    channel: str
    bitrate: int | None = None

    def __str__(self) -> str:
        return f"{self.transport}:{self.channel}" + (f"@{self.bitrate}" if self.bitrate else "")


def is_loopback_host(host: str) -> bool:
    """True for ``localhost`` and IPv4 addresses in 127.0.0.0/8 (the only hosts the remote transport accepts)."""
    if host == "localhost":
        return True
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return False
    return address.version == 4 and address.is_loopback


def _bad(text: str, problem: str) -> CanChannelError:
    return CanChannelError(f"CAN channel {text!r}: {problem} (examples: {_EXAMPLES})")


def _parse_remote(text: str, rest: str) -> str:
    url = rest if "://" in rest else f"ws://{rest}"
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as exc:
        raise _bad(text, f"bad hub address ({exc})") from None
    if parts.scheme != "ws":
        raise _bad(text, f"the hub speaks plain ws:// on loopback, not {parts.scheme}://")
    host = parts.hostname or ""
    if not is_loopback_host(host):
        raise _bad(text, f"host {host!r} is not a loopback address; the hub listens on 127.0.0.0/8 only")
    if port is None or not 1 <= port <= 65535:
        raise _bad(text, "expected a port in 1..65535, e.g. remote:ws://127.0.0.1:54701/")
    if parts.query or parts.fragment or parts.path not in ("", "/"):
        raise _bad(text, "expected ws://HOST:PORT/ with no path")
    host = "127.0.0.1" if host == "localhost" else host
    return f"ws://{host}:{port}/"


def parse_channel(text: str) -> ChannelSpec:
    """Parse a channel string (see the module docstring's table).

    Raises
    ------
    CanChannelError
        Unknown transport, missing or malformed channel, a non-loopback hub host,
        an unsupported slcan bit rate.
    """
    if not isinstance(text, str) or ":" not in text:
        raise _bad(str(text), "expected TRANSPORT:CHANNEL with TRANSPORT one of " + ", ".join(TRANSPORTS))
    transport, _, rest = text.partition(":")
    if transport not in TRANSPORTS:
        raise _bad(text, f"unknown transport {transport!r}; known: {', '.join(TRANSPORTS)}")
    if not rest or rest != rest.strip():
        raise _bad(text, "missing channel after the colon (or stray spaces)")
    if transport == "socketcan":
        if not _IFACE.fullmatch(rest):
            raise _bad(text, "expected a network interface name of at most 15 characters, e.g. can0 or vcan0")
        return ChannelSpec("socketcan", rest)
    if transport == "slcan":
        device, sep, rate = rest.rpartition("@") if "@" in rest else (rest, "", "")
        if not device:
            raise _bad(text, "missing serial device, e.g. slcan:/dev/ttyACM0@1000000")
        bitrate = DEFAULT_SLCAN_BITRATE
        if sep:
            if not rate.isdigit() or int(rate) not in SLCAN_BITRATES:
                raise _bad(text, f"CAN bit rate {rate!r} not one of {', '.join(map(str, SLCAN_BITRATES))}")
            bitrate = int(rate)
        return ChannelSpec("slcan", device, bitrate)
    if transport == "virtual":
        return ChannelSpec("virtual", rest)
    return ChannelSpec("remote", _parse_remote(text, rest))


def open_bus(channel: str | ChannelSpec, **options) -> can.BusABC:
    """Open the bus a channel string (or spec) names.

    Parameters
    ----------
    channel : str or ChannelSpec
    **options
        Passed to the python-can interface (e.g. ``can_filters``,
        ``receive_own_messages`` for socketcan/virtual).

    Raises
    ------
    CanChannelError
        The string does not parse.
    CanOpenError
        The bus cannot be opened.
    """
    spec = channel if isinstance(channel, ChannelSpec) else parse_channel(channel)
    if spec.transport == "remote":
        return LoopbackBus(spec.channel, **options)
    kwargs = dict(options)
    if spec.bitrate is not None:
        kwargs["bitrate"] = spec.bitrate
    try:
        return can.Bus(interface=spec.transport, channel=spec.channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise CanOpenError(f"cannot open CAN {spec}: {exc}") from exc


# --------------------------------------------------------------------------------------- loopback transport

try:  # python-can-remote: imported lazily so socketcan/slcan/virtual users do not need it
    from can_remote.client import RemoteBus as _RemoteBus
    from can_remote.websocket import WebsocketClosed as _WebsocketClosed
except ImportError:  # pragma: no cover - exercised only without the package
    _RemoteBus = None
    _WebsocketClosed = None


if _RemoteBus is not None:
    class LoopbackBus(_RemoteBus):
        """python-can-remote client restricted to loopback, with python-can's error types.

        Differences from ``can_remote.RemoteBus``: the URL must be a loopback
        address; ``TCP_NODELAY`` is set (a RawCommand is two frames back to back,
        and Nagle would hold the second one for the first one's ACK); a lost
        connection raises :class:`can.CanOperationError` from ``send``/``recv``
        instead of ``BrokenPipeError``/``WebsocketClosed``, and every later call
        raises it at once; ``shutdown`` never blocks for more than
        :data:`SHUTDOWN_WAIT_S` and never raises.

        Parameters
        ----------
        url : str
            ``ws://127.x.y.z:PORT/``.
        """

        def __init__(self, url: str, **config):
            host = urlsplit(url).hostname or ""
            if not is_loopback_host(host):
                raise CanOpenError(f"{url}: the loopback transport connects to 127.0.0.0/8 only")
            self._lost: str | None = None
            self._is_shutdown = True  # until BusABC.__init__ has run: nothing to shut down if connecting fails
            try:
                super().__init__(url, **config)
                self.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except (OSError, can.CanError, AssertionError, http.client.HTTPException, _WebsocketClosed) as exc:
                sock = getattr(self, "socket", None)
                if sock is not None:
                    sock.close()
                self._is_shutdown = True
                raise CanOpenError(f"cannot connect to the CAN hub at {url}: {exc!r} "
                                   "(is `python -m auv.wire.can_hub` running on that port?)") from None

        @property
        def lost(self) -> str | None:
            """Why the connection was lost, or None while it is up."""
            return self._lost

        def _fail(self, what: str, exc: BaseException) -> can.CanOperationError:
            self._lost = f"{what} failed: {exc}"
            return can.CanOperationError(f"CAN hub {self.channel}: {self._lost}")

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            if self._lost is not None:
                raise can.CanOperationError(f"CAN hub {self.channel}: connection lost ({self._lost})")
            try:
                super().send(msg, timeout)
            except (OSError, _WebsocketClosed) as exc:
                raise self._fail("send", exc) from None

        def recv(self, timeout: float | None = None) -> can.Message | None:
            if self._lost is not None:
                raise can.CanOperationError(f"CAN hub {self.channel}: connection lost ({self._lost})")
            try:
                return super().recv(timeout)
            except (OSError, ValueError, _WebsocketClosed) as exc:  # ValueError: select on a closed socket
                raise self._fail("receive", exc) from None

        def shutdown(self) -> None:
            if self._is_shutdown:
                return
            try:
                if self._lost is None:
                    self.remote_protocol.close()  # websocket CLOSE, then half-close; wait for the hub's CLOSE
                    for _ in range(max(1, round(SHUTDOWN_WAIT_S / 0.1))):
                        self.remote_protocol.recv(0.1)
            except (OSError, ValueError, can.CanError, _WebsocketClosed):
                pass
            finally:
                try:
                    self.socket.close()
                except OSError:
                    pass
                can.BusABC.shutdown(self)
else:  # pragma: no cover
    class LoopbackBus:  # type: ignore[no-redef]
        """Placeholder when python-can-remote is not installed."""

        def __init__(self, url: str, **config):
            raise CanOpenError("the remote: transport needs the python-can-remote package "
                               "(pip install 'python-can-remote>=0.3')")
