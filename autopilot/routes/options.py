"""Command-line options of the output routes and the safety layer, and their wiring for ``autopilot run``.

``autopilot run`` gains: ``--output ROUTE``, ``--dry-run``, ``--thrust-scale``,
``--heartbeat-timeout``, ``--max-tracking-error``, ``--watchdog-timeout``,
``--command-sysid``, ``--signing-key``, ``--allow-unsigned``, ``--can``, ``--can-node-id``. :func:`build_live`
turns them into the objects the :class:`~autopilot.loop.runner.Runner` takes.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass

from autopilot.routes.registry import ROUTE_NAMES, DryRun, make_route
from autopilot.safety import LockedLink, OperatorGate, SafetyConfig, SafetyMonitor, StallWatchdog
from auv.wire.signing import enable_on_link, load_key

__all__ = ["add_output_argument", "add_run_arguments", "add_signing_arguments", "add_can_arguments", "build_live",
           "open_can_output", "Live"]


def add_output_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--output", choices=ROUTE_NAMES, default="hil",
                   help="output route: how thruster commands reach the vehicle (see docs/first-dive.md)")


def add_signing_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key (32 bytes raw or 64 hex): sign everything, reject unsigned input")
    p.add_argument("--allow-unsigned", action="store_true", help="with --signing-key: also accept unsigned messages")


def _fraction(text: str) -> float:
    v = float(text)
    if not 0.0 < v <= 1.0:
        raise argparse.ArgumentTypeError(f"{text}: must be in (0, 1]")
    return v


def _positive_or_off(text: str) -> float | None:
    if text.lower() in ("off", "none", "0"):
        return None
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text}: must be > 0 (or 'off')")
    return v


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    add_output_argument(p)
    p.add_argument("--dry-run", action="store_true",
                   help="run and log everything, send no actuator message and no arm command")
    p.add_argument("--thrust-scale", type=_fraction, default=1.0, metavar="F",
                   help="fraction of each thruster's limits (first dives: 0.3); enforced by the mixer and the route")
    p.add_argument("--heartbeat-timeout", type=_positive_or_off, default=3.0, metavar="S",
                   help="FAILSAFE after this long without a vehicle HEARTBEAT (default 3; 'off')")
    p.add_argument("--max-tracking-error", type=_positive_or_off, default=None, metavar="M",
                   help="latched FAILSAFE when |position - reference| exceeds this (default off)")
    p.add_argument("--watchdog-timeout", type=_positive_or_off, default=0.1, metavar="S",
                   help="realtime: a thread sends neutral if the loop stalls this long (default 0.1; 'off')")
    p.add_argument("--command-sysid", type=int, action="append", default=None, metavar="ID",
                   help="system id whose commands to the autopilot are obeyed (repeatable; default 255)")
    add_signing_arguments(p)
    add_can_arguments(p)


def add_can_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--can", default=None, metavar="CHANNEL",
                   help="with --output can: the CAN bus (socketcan:can0, socketcan:vcan0, slcan:/dev/ttyACM0, "
                        "remote:ws://127.0.0.1:PORT/; see README, 'CAN')")
    p.add_argument("--can-node-id", type=int, default=10, metavar="N", help="our DroneCAN node id (default 10)")


def open_can_output(route, vehicle, channel: str | None, node_id: int = 10) -> None:
    """Open the CAN bus of a ``can`` route (ValueError naming the option and the cause)."""
    from autopilot.io.can_output import CanThrusterOutput
    from auv.wire.can_transport import CanLinkError

    if not channel:
        raise ValueError("--output can needs --can CHANNEL (socketcan:can0, socketcan:vcan0, "
                         "remote:ws://127.0.0.1:PORT/ …)")
    try:
        route.attach(CanThrusterOutput.from_channel(channel, vehicle.thrusters, node_id=node_id))
    except (CanLinkError, ValueError) as exc:
        raise ValueError(f"--can {channel}: {exc}") from None


@dataclass
class Live:
    """What :func:`build_live` made: pass ``route``, ``safety``, ``operator`` to the Runner; send through ``link``."""

    route: object
    safety: SafetyMonitor
    operator: OperatorGate
    link: object
    watchdog: StallWatchdog | None

    def start_watchdog(self, runner, console=None) -> None:
        if self.watchdog is None:
            return
        wd = self.watchdog
        wd.progress = lambda: runner.log.n
        wd.neutral = lambda: self.route.neutral(0.0)  # no loop state read: the time only matters in lockstep
        wd.console = console
        wd.start()

    def stop_watchdog(self) -> None:
        if self.watchdog is not None:
            self.watchdog.stop()


def build_live(args, vehicle, link, open_can: bool = True) -> Live:
    """Route, safety monitor, operator gate, signing and watchdog from the parsed ``run`` arguments.

    ``open_can``: open the CAN bus of ``--output can`` (replay does not).
    Raises ValueError on inconsistent options, :class:`auv.wire.signing.SigningError` on a bad key.
    """
    if args.dry_run and args.lockstep:
        raise ValueError("--dry-run cannot be lockstep (the plant waits for our commands)")
    route = make_route(args.output, vehicle, args.vehicle_system_id, args.vehicle_component_id, args.system_id,
                       args.thrust_scale)
    if args.lockstep and not route.lockstep:
        raise ValueError(f"--output {args.output} has no lockstep protocol")
    if route.name == "can" and open_can:
        open_can_output(route, vehicle, getattr(args, "can", None), getattr(args, "can_node_id", 10))
    if args.dry_run:
        route = DryRun(route)
    if args.signing_key:
        enable_on_link(link, load_key(args.signing_key), link_id=1, allow_unsigned=args.allow_unsigned)
    safety = SafetyMonitor(SafetyConfig(heartbeat_timeout_s=args.heartbeat_timeout,
                                        max_tracking_error_m=args.max_tracking_error,
                                        command_sysids=tuple(args.command_sysid or (255,))))
    operator = OperatorGate(args.system_id, args.component_id, safety.cfg.command_sysids)
    locked = LockedLink(link)
    wd = None
    if args.watchdog_timeout is not None and not args.lockstep:
        wd = StallWatchdog(progress=lambda: 0, neutral=lambda: [], send=locked.send, timeout_s=args.watchdog_timeout)
    return Live(route=route, safety=safety, operator=operator, link=locked, watchdog=wd)
