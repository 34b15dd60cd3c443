"""Command-line options of the output routes and the safety layer, and their wiring for ``autopilot run``.

``autopilot run`` gains: ``--output ROUTE``, ``--dry-run``, ``--thrust-scale``,
``--heartbeat-timeout``, ``--max-tracking-error``, ``--watchdog-timeout``,
``--command-sysid``, ``--signing-key``, ``--allow-unsigned``, ``--can``, ``--can-node-id``, and the
failsafes (:mod:`autopilot.safety.config` gives each default and its source): ``--battery-min-v``,
``--battery-min-pct``, ``--battery-debounce``, ``--leak-failsafe``, ``--ekf-failsafe``,
``--ekf-max-variance``, ``--takeover-failsafe``, ``--fence``, ``--min-depth``, ``--max-depth``.
:func:`build_live` turns them into the objects the :class:`~autopilot.loop.runner.Runner` takes.
Options a recorded run did not have (replay of an older run directory) take their defaults.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from autopilot.routes.registry import ROUTE_NAMES, DryRun, make_route
from autopilot.safety.config import SafetyConfig
from autopilot.safety.monitor import SafetyMonitor
from autopilot.safety.operator import OperatorGate
from autopilot.safety.watchdog import LockedLink, StallWatchdog
from auv.wire.signing import enable_on_link, load_key

__all__ = ["add_output_argument", "add_run_arguments", "add_failsafe_arguments", "add_signing_arguments",
           "add_can_arguments", "build_live", "safety_config", "open_can_output", "Live"]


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


def _number_or_off(text: str) -> float | str:
    """A finite number, or ``"off"`` (kept as the string: "not given" is None, and means the vehicle file's)."""
    if text.lower() in ("off", "none"):
        return "off"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text}: expected a number (m) or 'off'") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text}: must be finite (or 'off')")
    return v


def _percent_or_off(text: str) -> float | None:
    if text.lower() in ("off", "none", "0"):
        return None
    v = float(text)
    if not 0 < v <= 100:
        raise argparse.ArgumentTypeError(f"{text}: must be in (0, 100] % (or 'off')")
    return v


def _seconds(text: str) -> float:
    v = float(text)
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"{text}: must be >= 0 s")
    return v


def _on_off(text: str) -> bool:
    t = text.lower()
    if t in ("on", "yes", "true", "1"):
        return True
    if t in ("off", "no", "false", "0"):
        return False
    raise argparse.ArgumentTypeError(f"{text}: expected 'on' or 'off'")


def _fence(text: str) -> tuple | None:
    """``off``; ``H`` (± H m north and east of the engage point, depth unbounded); ``N,E,D`` (each a number or
    ``off``)."""
    if text.lower() in ("off", "none"):
        return None
    parts = [x.strip() for x in text.split(",")]
    if len(parts) not in (1, 3):
        raise argparse.ArgumentTypeError(f"{text}: expected H, N,E,D or 'off'")
    vals = []
    for x in parts:
        if x.lower() in ("off", "none"):
            vals.append(None)
            continue
        try:
            v = float(x)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text}: {x!r} is not a number (m) or 'off'") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{text}: half-widths must be > 0 m")
        vals.append(v)
    return (vals[0], vals[0], None) if len(vals) == 1 else tuple(vals)


def add_failsafe_arguments(p: argparse.ArgumentParser) -> None:
    """The failsafes' options (defaults: :class:`~autopilot.safety.config.SafetyConfig`)."""
    d = SafetyConfig()
    p.add_argument("--battery-min-v", type=_positive_or_off, default=d.battery_min_v, metavar="V",
                   help=f"latched FAILSAFE when the vehicle's battery stays below V volts (default {d.battery_min_v:g}: "
                        "a 4S Li-ion pack at 3.3 V per cell; 3S: 9.9; 'off')")
    p.add_argument("--battery-min-pct", type=_percent_or_off, default=d.battery_min_pct, metavar="P",
                   help=f"the same below P %% remaining (default {d.battery_min_pct:g}; needs the vehicle's "
                        "BATT_CAPACITY set to the pack's; 'off')")
    p.add_argument("--battery-debounce", type=_seconds, default=d.battery_debounce_s, metavar="S",
                   help=f"how long the battery must stay low (default {d.battery_debounce_s:g} s, as ArduPilot's "
                        "BATT_LOW_TIMER: a sag under thrust is not a failsafe)")
    p.add_argument("--leak-failsafe", type=_on_off, default=d.leak, metavar="on|off",
                   help="latched FAILSAFE when the vehicle reports a leak (ArduSub's 'Leak Detected'; default on)")
    p.add_argument("--ekf-failsafe", type=_on_off, default=d.ekf, metavar="on|off",
                   help="FAILSAFE while the vehicle's EKF_STATUS_REPORT says its position or attitude is unusable "
                        "(default on)")
    p.add_argument("--ekf-max-variance", type=_positive_or_off, default=d.ekf_max_variance, metavar="X",
                   help=f"with --ekf-failsafe: also when a velocity or position variance stays >= X for "
                        f"{d.ekf_debounce_s:g} s (default {d.ekf_max_variance:g}, ArduSub's FS_EKF_THRESH; 'off')")
    p.add_argument("--takeover-failsafe", type=_on_off, default=d.takeover, metavar="on|off",
                   help="latched FAILSAFE when the vehicle is disarmed or changes mode after the loop engaged "
                        "(the pilot took over; default on)")
    p.add_argument("--fence", type=_fence, default=d.fence_half_m, metavar="H|N,E,D",
                   help="latched FAILSAFE outside a box about the engage point: H = +-H m north and east, or "
                        "N,E,D half-widths (each may be 'off'); default 100 (m, horizontal); 'off'")
    p.add_argument("--min-depth", type=_number_or_off, default=None, metavar="M",
                   help="latched FAILSAFE above this depth (m; default: the vehicle file's [envelope] min_depth_m; "
                        "'off')")
    p.add_argument("--max-depth", type=_number_or_off, default=None, metavar="M",
                   help="latched FAILSAFE below this depth (m; default: the vehicle file's [envelope] max_depth_m; "
                        "'off')")


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    add_output_argument(p)
    p.add_argument("--dry-run", action="store_true",
                   help="run and log everything, send no actuator message and no arm command")
    p.add_argument("--thrust-scale", type=_fraction, default=1.0, metavar="F",
                   help="fraction of each thruster's limits (first dives: 0.3); enforced by the mixer and the route")
    p.add_argument("--heartbeat-timeout", type=_positive_or_off, default=3.0, metavar="S",
                   help="FAILSAFE after this long without a vehicle HEARTBEAT (default 3; 'off')")
    p.add_argument("--max-tracking-error", type=_positive_or_off, default=SafetyConfig().max_tracking_error_m,
                   metavar="M", help="latched FAILSAFE when |position - commanded reference| exceeds this "
                                     "(default 2 m; 'off')")
    p.add_argument("--watchdog-timeout", type=_positive_or_off, default=0.1, metavar="S",
                   help="realtime: a thread sends neutral if the loop stalls this long (default 0.1; 'off')")
    p.add_argument("--command-sysid", type=int, action="append", default=None, metavar="ID",
                   help="system id whose commands to the autopilot are obeyed (repeatable; default 255)")
    add_failsafe_arguments(p)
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


def _depth_limit(given, vehicle, name: str) -> float | None:
    """``--min-depth`` / ``--max-depth``: 'off' → None; not given → the vehicle file's ``[envelope]`` entry."""
    if given == "off":
        return None
    if given is not None:
        return float(given)
    v = getattr(getattr(vehicle, "envelope", None), name, None)
    return None if v is None else float(v)


def safety_config(args, vehicle=None) -> SafetyConfig:
    """The :class:`SafetyConfig` of the parsed ``run`` arguments (a missing option: its default; the depth
    envelope from the vehicle file unless given). ValueError names the option."""
    d = SafetyConfig()
    get = lambda name, default: getattr(args, name, default)  # noqa: E731
    try:
        return SafetyConfig(
            heartbeat_timeout_s=get("heartbeat_timeout", d.heartbeat_timeout_s),
            max_tracking_error_m=get("max_tracking_error", d.max_tracking_error_m),
            command_sysids=tuple(get("command_sysid", None) or (255,)),
            battery_min_v=get("battery_min_v", d.battery_min_v),
            battery_min_pct=get("battery_min_pct", d.battery_min_pct),
            battery_debounce_s=get("battery_debounce", d.battery_debounce_s),
            leak=get("leak_failsafe", d.leak),
            ekf=get("ekf_failsafe", d.ekf),
            ekf_max_variance=get("ekf_max_variance", d.ekf_max_variance),
            takeover=get("takeover_failsafe", d.takeover),
            fence_half_m=get("fence", d.fence_half_m),
            min_depth_m=_depth_limit(get("min_depth", None), vehicle, "min_depth_m"),
            max_depth_m=_depth_limit(get("max_depth", None), vehicle, "max_depth_m"))
    except ValueError as exc:
        raise ValueError(f"failsafe options (--min-depth, --max-depth, or the vehicle file's [envelope]): {exc}") \
            from None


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
    safety = SafetyMonitor(safety_config(args, vehicle), getattr(args, "vehicle_component_id", None))
    operator = OperatorGate(args.system_id, args.component_id, safety.cfg.command_sysids)
    locked = LockedLink(link)
    wd = None
    if args.watchdog_timeout is not None and not args.lockstep:
        wd = StallWatchdog(progress=lambda: 0, neutral=lambda: [], send=locked.send, timeout_s=args.watchdog_timeout)
    return Live(route=route, safety=safety, operator=operator, link=locked, watchdog=wd)
