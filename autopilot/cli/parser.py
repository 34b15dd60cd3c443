"""The ``autopilot`` command line: its parser and the checks argparse cannot make (the help is the package's docstring)."""
from __future__ import annotations

import argparse

from auv.config import builtin_scenarios

CONTROLLER_CHOICES = ("mlnn", "slnn-s", "slnn-l", "pid")
REFERENCES = ("hold", "station", "path-at-engage", "scenario")
TRACKING_DEFAULT = -1.0  # --max-tracking-error not given: autopilot.preflight.real_vehicle.NOT_GIVEN (not a string:
# argparse would pass a string default through the option's type)  # autopilot.pipeline.REFERENCES (not imported: --help stays fast)


def _doc() -> str:
    import autopilot.cli as pkg
    return pkg.__doc__


def exit_status_help() -> str:
    """The exit statuses (the package docstring's last paragraph), also at the end of ``run --help`` and ``demo --help``."""
    d = _doc()
    return d[d.index("Exit status:"):].strip()


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper-helix",
                   help=f"built-in ({', '.join(builtin_scenarios())}) or path to a scenario TOML")
    p.add_argument("--controller", default="mlnn", choices=CONTROLLER_CHOICES)
    p.add_argument("--vehicle", default=None, help="vehicle name or TOML path (default: the scenario's)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="control rate (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="run under SCHED_FIFO priority N (1-99; needs CAP_SYS_NICE; the demo's plant inherits it)")


def _engine(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", default="reference", choices=("reference", "fast"),
                   help="the controller's code: 'reference' (the readable classes, the default) or 'fast' (the law, "
                        "filter and allocation compiled with numba: the same commands to ~1e-12 relative, ~10x less "
                        "CPU a period; the first run compiles for about a minute, later runs load the cache)")


def _delay_arg(text: str) -> float | None:
    if text == "auto":
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or seconds, got {text!r}") from None
    if not 0.0 <= v <= 2.0:
        raise argparse.ArgumentTypeError(f"{v:g} s is outside 0–2 s")
    return v


def _log_rate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--log-rate", default=None, metavar="full|HZ",
                   help="rows of the per-cycle log (and, demo, of the plant's truth log) after the first 20 s: "
                        "'full' for every cycle, or rows per second (default 2; autopilot.logs.cycle_log.LogRate). "
                        "The tlog always holds every message, so replay rebuilds every row")


def _delay_compensation(p: argparse.ArgumentParser) -> None:
    p.add_argument("--delay-compensation", type=_delay_arg, default=argparse.SUPPRESS, metavar="auto|S",
                   help="predict the state over the loop delay: 'auto' (the default of the built-in scenarios) "
                        "measures it (TIMESYNC, sensor timestamps, the vehicle's output reports); S fixes it "
                        "(s; 0 = off). Overrides the scenario's [controller] delay_compensation_s")
    p.add_argument("--gain-schedule", choices=("auto", "off"), default=None,
                   help="auto: keep λ2, λ3 within what the measured loop delay allows (a gain margin of 2); "
                        "off: the configured gains as they are (default: the scenario's, auto)")


def _ground_station(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mission", default=None, metavar="FILE",
                   help="a mission (QGC WPL 110: MAVProxy's wp save, QGroundControl's .waypoints export) to load "
                        "(demo: and fly, AUTO from the engage; then HOLD at its last point)")
    p.add_argument("--home", default=None, metavar="LAT,LON[,ALT]",
                   help="the home position for global-frame mission items and repositions (degrees, m above mean "
                        "sea level; default: none, global frames are refused)")


def _id_arg(text: str) -> int | None:  # imported when parsing only (--help stays fast)
    from autopilot.gcs.identity import id_arg

    return id_arg(text)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="autopilot", description=_doc(),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="fly a vehicle (or the HIL plant) over MAVLink", epilog=exit_status_help())
    _common(run)
    _engine(run)
    _delay_compensation(run)
    run.add_argument("--connect", required=True, metavar="URL",
                     help="pymavlink connection string: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, /dev/tty…[,BAUD]")
    run.add_argument("--lockstep", action="store_true", help="one cycle per plant frame (HIL plant only)")
    run.add_argument("--system-id", type=_id_arg, default=None, metavar="auto|N",
                     help="our MAVLink system id (default auto: the vehicle's, or for --output ardusub-rc the ground "
                          "station's, 255; docs/ground-station.md)")
    run.add_argument("--component-id", type=_id_arg, default=None, metavar="auto|N",
                     help="our component id (default auto: 191, MAV_COMP_ID_ONBOARD_COMPUTER)")
    run.add_argument("--vehicle-system-id", type=int, default=1, help="only messages from this system are used")
    run.add_argument("--vehicle-component-id", type=int, default=1)
    run.add_argument("--stale-periods", type=float, default=None, metavar="N",
                     help="fix every input's staleness limit at N loop periods (default: from each stream's "
                          "measured interval: stale 2.5 median intervals after its newest sample, at least "
                          "1.5 periods, at most 1 s, plus the longest gap the stream has shown in the last "
                          "minute, up to 250 ms; autopilot.loop.settings.STALENESS_RULE)")
    run.add_argument("--no-recover", action="store_true", help="stay in FAILSAFE once entered")
    run.add_argument("--no-arm", action="store_true", help="never send an arm command")
    run.add_argument("--frame-timeout", type=float, default=1.0, metavar="S", help="lockstep: FAILSAFE after this")
    run.add_argument("--exit-on-peer-loss", action="store_true", help="lockstep: stop after a frame timeout")
    run.add_argument("--ref-origin", choices=("vehicle", "start"), default=None,
                     help="reference time: the vehicle's clock (default on a simulation) or since the first "
                          "ACTIVE cycle (always on a real vehicle)")
    run.add_argument("--reference", choices=REFERENCES, default=None,
                     help="what the law tracks: hold = a slow circle (1 m, 0.2 m/s) through the pose the loop "
                          "finds when it engages (default on a real vehicle: an underactuated vehicle held at a point "
                          "spins in place); station = that point; path-at-engage = the scenario's path moved to start "
                          "there; scenario = the scenario's path about the local origin (default on a simulation, "
                          "refused on a real vehicle)")
    run.add_argument("--vehicle-is-simulated", action="store_true",
                     help="treat a vehicle without the HIL flag as a simulation (ArduSub SITL, the plant's ardusub "
                          "personality): the HIL plant's defaults apply. Never on a real vehicle")
    run.add_argument("--vehicle-timeout", type=float, default=None, metavar="S",
                     help="give up (exit 3) if the vehicle's HEARTBEAT has not come after S seconds (default: wait)")
    run.add_argument("--log-dir", "--run-dir", dest="log_dir", default=None,
                     help="run directory (default runs/<UTC timestamp>-<scenario>-<controller>-run/; "
                          "layout in autopilot.logs)")
    _log_rate(run)
    run.add_argument("--quiet", action="store_true", help="no console messages")
    run.add_argument("--allow-unstable-gains", action="store_true",
                     help="with --gain-schedule off: fly gains the stability analysis calls unstable at the "
                          "measured loop delay (default: FAILSAFE, naming the gain to lower and to what)")
    from autopilot.routes.options import add_output_argument, add_run_arguments
    add_run_arguments(run)
    run.set_defaults(output=None)  # on a real vehicle it must be given (autopilot.preflight.real_vehicle)
    for action in run._actions:
        if action.dest == "output":
            action.help = ("output route: how thruster commands reach the vehicle (required on a real vehicle, "
                           "where hil is refused; default hil on a simulation; docs/first-dive.md)")
    for action in run._actions:
        if action.dest == "max_tracking_error":  # not given: decided by the vehicle (real: 2 m; simulation: off)
            action.default = TRACKING_DEFAULT
            action.help = ("latched FAILSAFE when |position - commanded reference| exceeds M (default 2 m on a real "
                           "vehicle, where 'off' is refused; off on a simulation, whose law one is studying)")
    _ground_station(run)
    run.add_argument("--gcs", default=None, metavar="URL",
                     help="a MAVLink endpoint of our own for ground stations, e.g. udpin:0.0.0.0:14560 (default: none; "
                          "a ground station then reaches us through the vehicle's link or router)")
    run.add_argument("--auto", action="store_true", help="with --mission: fly it (AUTO) as soon as the loop engages "
                                                         "(default: HOLD until a ground station asks for AUTO)")
    run.add_argument("--params", default=None, metavar="FILE",
                     help="load these parameters before the first cycle (MAVProxy's NAME VALUE lines or "
                          "QGroundControl's parameter file; docs/parameters.md); all or nothing")
    run.add_argument("--save-params", default=None, metavar="FILE",
                     help="at the end, write the parameters in use to FILE (MAVProxy's format)")
    from autopilot.preflight.check import add_accept_argument
    add_accept_argument(run)
    run.add_argument("--skip-preflight", action="store_true",
                     help="start although the preflight (what autopilot check says) is NOT READY: a bench only")

    demo = sub.add_parser("demo", help="HIL plant child process + autopilot over UDP loopback", epilog=exit_status_help())
    _common(demo)
    _engine(demo)
    _delay_compensation(demo)
    demo.add_argument("--realtime", action="store_true", help="wall-clock pacing (default: lockstep)")
    demo.add_argument("--run-dir", default=None, help="default runs/<UTC timestamp>-<scenario>-<controller>/")
    _log_rate(demo)
    add_output_argument(demo)  # the plant runs the route's personality (lockstep unless --realtime)
    _ground_station(demo)
    demo.add_argument("--can", default=None, metavar="CHANNEL",
                      help="with --output can: the CAN bus to use (default: a loopback hub started for the demo)")

    from autopilot.preflight.check import add_check_arguments
    check = sub.add_parser("check", help="preflight report on a vehicle for an output route")
    _common(check)
    add_check_arguments(check)

    from autopilot.campaign.cli import DESCRIPTION as CAMPAIGN_DESCRIPTION, EPILOG as CAMPAIGN_EPILOG
    from autopilot.campaign.cli import add_arguments as add_campaign_arguments
    campaign = sub.add_parser("campaign", help="many offline runs over axes of a scenario (grid or Monte-Carlo), "
                                               "a report", description=CAMPAIGN_DESCRIPTION, epilog=CAMPAIGN_EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_campaign_arguments(campaign)

    from autopilot.cli.tune import DESCRIPTION as TUNE_DESCRIPTION, EPILOG as TUNE_EPILOG
    from autopilot.cli.tune import add_arguments as add_tune_arguments
    tune = sub.add_parser("tune", help="gains for a vehicle: a model-based design, then a seeded search over a campaign",
                          description=TUNE_DESCRIPTION, epilog=TUNE_EPILOG,
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    add_tune_arguments(tune)

    from autopilot.replay.run import add_arguments as add_replay_arguments
    replay = sub.add_parser("replay", help="re-run a recorded run (or a foreign tlog) through the loop and compare")
    add_replay_arguments(replay)
    return ap


def check_args(ap: argparse.ArgumentParser, args) -> None:
    if args.rate is not None and not 1.0 <= args.rate <= 10000.0:
        ap.error("--rate must be between 1 and 10000 Hz")
    if args.duration is not None and not args.duration > 0:
        ap.error("--duration must be > 0")
    if args.rt_priority is not None and not 1 <= args.rt_priority <= 99:
        ap.error("--rt-priority must be between 1 and 99")
    lr = getattr(args, "log_rate", None)
    if lr is not None:
        from autopilot.logs.cycle_log import LogRate
        try:
            LogRate.parse(lr)
        except ValueError as exc:
            ap.error(f"--log-rate: {exc}")
