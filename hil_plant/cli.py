"""``hil-plant``: the HIL plant as a MAVLink vehicle (see :mod:`hil_plant.server`).

Examples
--------
    hil-plant --scenario paper-helix --url udpout:127.0.0.1:14550 --mode lockstep --run-dir runs/x
    hil-plant --mode realtime --stream ATTITUDE=50 --latency-ms 20 --dropout 0.05
    hil-plant --can remote:ws://127.0.0.1:54701/     # thrusters from DroneCAN ESC commands on that bus
    hil-plant --battery-v 16.0:0.05 --leak-at 30 --ekf-bad-at 10:15 --disarm-at 60   # trip the failsafes

Exit status: 0 done or stopped, 2 bad arguments or configuration, 3 the plant
state diverged, 4 the autopilot went silent (``--on-peer-loss exit``).
"""
from __future__ import annotations

import argparse
import signal
import sys

from auv.config.validate import ConfigError
from auv.config import builtin_scenarios
from hil_plant.firmware import personalities
from hil_plant.server import PlantConfig, PlantServer
from hil_plant.link.vehicle_link import DEFAULT_STREAM_HZ, LinkSetupError, VehicleEvents


def _stream(text: str) -> tuple[str, float]:
    name, sep, hz = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=HZ")
    name = name.strip().upper()
    if name not in DEFAULT_STREAM_HZ:
        raise argparse.ArgumentTypeError(f"{name!r}: unknown stream (known: {', '.join(DEFAULT_STREAM_HZ)})")
    try:
        return name, float(hz)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: rate {hz!r} is not a number") from None


def _pair(text: str, what: str, second_optional: bool = False) -> tuple[float, float | None]:
    a, sep, b = text.partition(":")
    try:
        first = float(a)
        second = float(b) if sep else (None if second_optional else 0.0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected {what}") from None
    if first < 0 or (second is not None and second < 0):
        raise argparse.ArgumentTypeError(f"{text!r}: {what}, each >= 0")
    return first, second


def _battery(text: str) -> tuple[float, float]:
    return _pair(text, "START[:RATE] (start value, its drop per second of plant time)")


def _window(text: str) -> tuple[float, float | None]:
    start, end = _pair(text, "START[:END] (s of plant time)", second_optional=True)
    if end is not None and not end > start:
        raise argparse.ArgumentTypeError(f"{text!r}: END must be after START")
    return start, end


def _time(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected seconds of plant time") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be >= 0 s")
    return v


def _param(text: str) -> tuple[str, float | None]:
    try:
        return personalities.parse_param(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _mode_at(text: str) -> tuple[float, int]:
    what = "S:MODE (seconds of plant time, custom_mode), e.g. 15:2"
    t, mode = _pair(text, what, second_optional=True)
    if mode is None or mode != int(mode):
        raise argparse.ArgumentTypeError(f"{text!r}: expected {what}")
    return t, int(mode)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hil-plant", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-helix", help=f"built-in ({', '.join(builtin_scenarios())}) or TOML path")
    ap.add_argument("--vehicle", default=None, help="vehicle name or TOML path (default: the scenario's)")
    ap.add_argument("--url", default="udpout:127.0.0.1:14550", help="udpout:HOST:PORT (default) or udpin:HOST:PORT")
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--duration", type=float, default=None, metavar="S", help="plant time to run (default: scenario's)")
    ap.add_argument("--rate", type=float, default=None, metavar="HZ", help="frame (control) rate (default: scenario's)")
    ap.add_argument("--run-dir", default=None, help="write truth.npz here")
    ap.add_argument("--system-id", type=int, default=1)
    ap.add_argument("--component-id", type=int, default=1)
    ap.add_argument("--substep-hz", type=float, default=1000.0, help="realtime integration rate")
    ap.add_argument("--sensor-rate", type=_stream, action="append", default=[], metavar="NAME=HZ",
                    help="the most often NAME can come, whatever is requested (a DVL's LOCAL_POSITION_NED=5, an "
                         "ArduSub ATTITUDE=50); repeatable")
    ap.add_argument("--stream", type=_stream, action="append", default=[], metavar="NAME=HZ",
                    help="stream rate (0 = off); repeatable")
    ap.add_argument("--latency-ms", type=float, default=0.0, help="sensor latency (default 0)")
    ap.add_argument("--command-delay-ms", type=float, default=None,
                    help="thruster commands act this much later (default: the scenario's [plant] command_delay_s)")
    ap.add_argument("--dropout", type=float, default=0.0, help="probability of dropping each sensor message")
    ap.add_argument("--esc-timeout", type=float, default=0.2, metavar="S", help="thrusters stop without commands")
    ap.add_argument("--resend", type=float, default=0.1, metavar="S", help="lockstep: resend an unanswered frame")
    ap.add_argument("--peer-timeout", type=float, default=5.0, metavar="S", help="lockstep: autopilot silent")
    ap.add_argument("--on-peer-loss", choices=("wait", "exit"), default="wait")
    ap.add_argument("--depth-at-origin", type=float, default=50.0, metavar="M",
                    help="depth of the NED origin below the surface (for SCALED_PRESSURE)")
    ap.add_argument("--exit-with-parent", action="store_true", help="stop when the parent process exits")
    ap.add_argument("--personality", choices=personalities.PERSONALITIES, default="px4-hil",
                    help="firmware to emulate: px4-hil (HIL_ACTUATOR_CONTROLS), ardusub, px4 (hil_plant.firmware.personalities)")
    ap.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                    help="set a personality parameter (VALUE 'none' removes it); repeatable")
    ap.add_argument("--flight-mode", type=int, default=None, metavar="N",
                    help="the HEARTBEAT custom mode of --personality ardusub or px4 at boot (default: ArduSub 19 "
                         "MANUAL, PX4 65536 main mode MANUAL; hil_plant.firmware.personalities)")
    ap.add_argument("--signing-key", default=None, metavar="FILE", help="MAVLink 2 signing key (32 bytes or 64 hex)")
    ap.add_argument("--signing-allow-unsigned", action="store_true", help="with --signing-key: accept unsigned too")
    ap.add_argument("--can", default=None, metavar="CHANNEL",
                    help="drive the thrusters from DroneCAN RawCommands on this bus (six emulated ESC nodes; "
                         "socketcan:vcan0, remote:ws://127.0.0.1:PORT/, …; hil_plant.link.can_bus)")
    g = ap.add_argument_group("failsafe triggers", "what trips the autopilot's failsafes, in the messages a real "
                              "vehicle sends (hil_plant.link.vehicle_link.VehicleEvents); times are plant time")
    g.add_argument("--battery-v", type=_battery, default=None, metavar="V0[:RATE]",
                   help="pack voltage V0 - RATE*t (V, V/s) in SYS_STATUS and a 1 Hz BATTERY_STATUS (default: "
                        "SYS_STATUS at 16 V, no BATTERY_STATUS)")
    g.add_argument("--battery-pct", type=_battery, default=None, metavar="P0[:RATE]",
                   help="remaining capacity P0 - RATE*t (%%, %%/s) in the same messages (default unknown, -1)")
    g.add_argument("--leak-at", type=_time, default=None, metavar="S",
                   help="from S on, ArduSub's 'Leak Detected' STATUSTEXT (CRITICAL), every 20 s")
    g.add_argument("--ekf-bad-at", type=_window, default=None, metavar="S[:END]",
                   help="a 1 Hz EKF_STATUS_REPORT, its position lost (constant-position mode) from S to END "
                        "(default: to the end)")
    g.add_argument("--disarm-at", type=_time, default=None, metavar="S",
                   help="the pilot disarms the vehicle at S (it stays disarmed unless commanded to arm)")
    g.add_argument("--mode-change-at", type=_mode_at, default=None, metavar="S:MODE",
                   help="the pilot switches the flight mode (HEARTBEAT custom_mode) to MODE at S, e.g. 15:2 "
                        "(ArduSub ALT_HOLD); the ardusub and px4 personalities report it")
    ap.add_argument("--no-wait-arm", action="store_true",
                    help="realtime: start the clock at once (default: hold at t = 0 until armed and commanded)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        cfg = PlantConfig(
            scenario=args.scenario, vehicle=args.vehicle, url=args.url, mode=args.mode, duration_s=args.duration,
            rate_hz=args.rate, run_dir=args.run_dir, system_id=args.system_id, component_id=args.component_id,
            substep_hz=args.substep_hz, stream_hz=dict(args.stream), latency_s=args.latency_ms / 1e3,
            command_delay_s=None if args.command_delay_ms is None else args.command_delay_ms / 1e3,
            dropout=args.dropout, esc_timeout_s=args.esc_timeout, resend_s=args.resend,
            peer_timeout_s=args.peer_timeout, on_peer_loss=args.on_peer_loss,
            depth_at_origin_m=args.depth_at_origin, exit_with_parent=args.exit_with_parent,
            wait_for_arm=not args.no_wait_arm, personality=args.personality, params=dict(args.param),
            signing_key=args.signing_key, signing_allow_unsigned=args.signing_allow_unsigned, can=args.can,
            events=VehicleEvents(battery_v=args.battery_v, battery_pct=args.battery_pct, leak_at_s=args.leak_at,
                                 ekf_bad=args.ekf_bad_at, disarm_at_s=args.disarm_at,
                                 mode_at=args.mode_change_at))
        server = PlantServer(cfg)
        bad = [n for n, _ in args.sensor_rate if n not in server.link.intervals]
        if bad:
            raise ConfigError(f"--sensor-rate {bad[0]}: unknown stream (known: {', '.join(server.link.intervals)})")
        server.link.sensor_hz.update({n: hz for n, hz in args.sensor_rate if hz and hz > 0})
        if args.flight_mode is not None:
            if args.personality == "px4-hil":
                raise ConfigError("--flight-mode: personality px4-hil has no flight mode (use ardusub or px4)")
            server.link.custom_mode = int(args.flight_mode)
    except (ConfigError, LinkSetupError) as exc:
        print(f"hil-plant: error: {exc}", file=sys.stderr)
        return 2

    def _stop(signum, frame):
        server.request_stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    return server.run()


if __name__ == "__main__":
    sys.exit(main())
