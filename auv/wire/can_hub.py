"""Loopback CAN hub: relays CAN frames between processes on one machine, no vcan needed.

Run it::

    python -m auv.wire.can_hub --port 54701     # --port 0: any free port
    # stdout: can_hub ready remote:ws://127.0.0.1:54701/

then open ``remote:ws://127.0.0.1:54701/`` (see :mod:`auv.wire.can_transport`)
in every process that shares the bus: the autopilot's CAN output and the plant's
emulated ESCs. Every frame a client sends reaches every *other* client, as on a
CAN bus (no arbitration, no error frames, no bit timing: a frame is relayed as
soon as it arrives, in order per sender).

It is the server of python-can-remote (``can_remote.RemoteServer``): one thread
per client, each client attached to its own python-can ``virtual`` bus in the hub
process, all on one channel, so the virtual bus does the fan-out. This module
only pins what must not vary: it listens on 127.0.0.0/8 only (the package's
default is 0.0.0.0), and the bus type and channel are forced, so a client cannot
ask the hub to open a real interface. python-can-remote also serves a small
trace web page on the same port (plain GET); that is left as it is.

:class:`HubProcess` starts a hub as a child process (``sys.executable -m
auv.wire.can_hub``), waits for its ready line and stops it: for tests, the
benchmark and ``autopilot demo --output can``.
"""
from __future__ import annotations

import argparse
import logging
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

from auv.wire.can_transport import CanOpenError, is_loopback_host

__all__ = ["HubProcess", "READY_PREFIX", "main", "make_server"]

READY_PREFIX = "can_hub ready "  #: followed by the channel string, on one stdout line
HUB_BUS_CHANNEL = "autopilot-can-hub"  #: the virtual bus inside the hub process


def make_server(port: int = 0, host: str = "127.0.0.1"):
    """A python-can-remote server bound to ``host:port`` (loopback only), not yet serving.

    Raises
    ------
    ValueError
        ``host`` is not a loopback address.
    OSError
        The port cannot be bound.
    """
    if not is_loopback_host(host):
        raise ValueError(f"the CAN hub listens on loopback only (127.0.0.0/8), not {host!r}")
    from can_remote.server import RemoteServer

    host = "127.0.0.1" if host == "localhost" else host
    return RemoteServer(host, port, interface="virtual", channel=HUB_BUS_CHANNEL, receive_own_messages=False)


def _stop(signum, frame):  # SIGTERM → leave serve_forever like Ctrl-C
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m auv.wire.can_hub",
                                     description="Relay CAN frames between local processes (python-can-remote hub).")
    parser.add_argument("--port", type=int, default=54701, help="TCP port on the loopback interface (0: any free port)")
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to listen on (127.0.0.0/8 only)")
    parser.add_argument("--verbose", action="store_true", help="log client connections")
    args = parser.parse_args(argv)
    if not 0 <= args.port <= 65535:
        parser.error(f"--port {args.port}: expected 0..65535")
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="can_hub %(levelname)s %(message)s")
    try:
        server = make_server(args.port, args.host)
    except (ValueError, OSError) as exc:
        print(f"can_hub: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, _stop)
    host, port = server.server_address[:2]
    print(f"{READY_PREFIX}remote:ws://{host}:{port}/", flush=True)
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


class HubProcess:
    """A hub in a child process.

    Parameters
    ----------
    port : int
        0 = any free port (read it from :attr:`port` afterwards).
    timeout_s : float
        How long to wait for the ready line (wall clock, s).
    stderr : file or None
        Where the hub's stderr goes (None: inherited).

    Attributes
    ----------
    port : int
    channel : str
        ``remote:ws://127.0.0.1:PORT/``, for :func:`auv.wire.can_transport.open_bus`.
    url : str
        ``ws://127.0.0.1:PORT/`` (for ``can.Bus(interface="remote", channel=url)``).

    Raises
    ------
    CanOpenError
        The hub did not come up in time (its exit code and stderr are in the message when known).
    """

    def __init__(self, port: int = 0, timeout_s: float = 10.0, stderr=None):
        # cwd: the directory holding the autopilot package, so `-m` finds it in a source tree too
        self.proc = subprocess.Popen([sys.executable, "-m", "auv.wire.can_hub", "--port", str(int(port))],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=stderr, text=True,
                                     cwd=str(Path(__file__).resolve().parents[2]))
        try:
            line = self._ready_line(timeout_s)
        except BaseException:
            self.stop()
            raise
        self.channel = line[len(READY_PREFIX):].strip()
        self.url = self.channel[len("remote:"):]
        self.port = int(self.url.rstrip("/").rsplit(":", 1)[1])

    def _ready_line(self, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise CanOpenError(f"CAN hub did not report ready within {timeout_s} s")
            readable, _, _ = select.select([self.proc.stdout], [], [], remaining)
            if readable:
                line = self.proc.stdout.readline()
                if line.startswith(READY_PREFIX):
                    return line
                if not line:  # EOF: the hub exited
                    raise CanOpenError(f"CAN hub exited with code {self.proc.wait()} before it was ready")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        """Kill the hub at once (SIGKILL), as a crash would; for fault tests."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()

    def stop(self, timeout_s: float = 3.0) -> None:
        """Terminate the hub (SIGTERM, then SIGKILL after ``timeout_s``); idempotent."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()

    def __enter__(self) -> HubProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


if __name__ == "__main__":
    sys.exit(main())
