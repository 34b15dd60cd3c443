"""``autopilot``: command-line entry (subcommands ``run``, ``demo``, ``check`` and ``replay``).

Every ``run`` and ``demo`` writes a run directory (tlog, per-cycle log, configuration;
layout in :mod:`autopilot.logs`) that ``replay`` re-runs bit for bit.

Examples
--------
    autopilot demo                                   # paper-helix through the thrusters, lockstep, 120 s
    autopilot demo --duration 20 --json
    autopilot demo --realtime --duration 10 --controller pid
    autopilot demo --output can --duration 20 --json      # thrusters over DroneCAN (loopback hub), sensors MAVLink
    autopilot run --connect udpin:127.0.0.1:14550 --scenario paper-helix --controller mlnn
    autopilot run --connect udpin:127.0.0.1:14550 --lockstep --duration 30 --log-dir runs/hil
    autopilot check --connect udpin:0.0.0.0:14550 --output ardusub-lua     # preflight (docs/first-dive.md)
    autopilot run --connect udpin:0.0.0.0:14550 --output ardusub-lua --thrust-scale 0.3 --dry-run
    autopilot replay runs/<run directory> --json     # same commands, bit for bit? (autopilot.replay.run)
    autopilot replay someone-elses.tlog              # open loop on a foreign log: what would it command?

Exit status: 0 done, 1 the run diverged (replay: the outputs differ; demo: also
when the plant's state diverged), 2 bad arguments/configuration, 3 the link or the
plant failed, 4 the run left the path: run and demo, its position error over the
last half (demo: the true one; run: the autopilot's ‖e1‖) above max(1 m, 10 × the
law's designed floor M ρ1/λ1; a --dry-run is not judged). The end-of-run table
says why ("LEFT THE PATH: …").
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import sys
from pathlib import Path

from auv.config.validate import ConfigError
from auv.config import builtin_scenarios

CONTROLLER_CHOICES = ("mlnn", "slnn-s", "slnn-l", "pid")
REFERENCES = ("hold", "station", "path-at-engage", "scenario")
TRACKING_DEFAULT = -1.0  # --max-tracking-error not given: autopilot.preflight.real_vehicle.NOT_GIVEN (not a string:
# argparse would pass a string default through the option's type)  # autopilot.pipeline.REFERENCES (not imported: --help stays fast)

EXIT_STATUS_HELP = __doc__[__doc__.index("Exit status:"):].strip()
"""The exit statuses (the module docstring's last paragraph), also at the end of ``run --help`` and ``demo --help``."""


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


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="autopilot", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="fly a vehicle (or the HIL plant) over MAVLink", epilog=EXIT_STATUS_HELP)
    _common(run)
    _delay_compensation(run)
    run.add_argument("--connect", required=True, metavar="URL",
                     help="pymavlink connection string: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, /dev/tty…[,BAUD]")
    run.add_argument("--lockstep", action="store_true", help="one cycle per plant frame (HIL plant only)")
    run.add_argument("--system-id", type=int, default=255, help="our MAVLink system id")
    run.add_argument("--component-id", type=int, default=191, help="our component id (191 = onboard computer)")
    run.add_argument("--vehicle-system-id", type=int, default=1, help="only messages from this system are used")
    run.add_argument("--vehicle-component-id", type=int, default=1)
    run.add_argument("--stale-periods", type=float, default=None, metavar="N",
                     help="fix every input's staleness limit at N loop periods (default: from each stream's "
                          "measured interval: stale 2.5 median intervals after its newest sample, at least "
                          "1.5 periods, at most 1 s; autopilot.loop.settings.STALENESS_RULE)")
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
    from autopilot.preflight.check import add_accept_argument
    add_accept_argument(run)
    run.add_argument("--skip-preflight", action="store_true",
                     help="start although the preflight (what autopilot check says) is NOT READY: a bench only")

    demo = sub.add_parser("demo", help="HIL plant child process + autopilot over UDP loopback", epilog=EXIT_STATUS_HELP)
    _common(demo)
    _delay_compensation(demo)
    demo.add_argument("--realtime", action="store_true", help="wall-clock pacing (default: lockstep)")
    demo.add_argument("--run-dir", default=None, help="default runs/<UTC timestamp>-<scenario>-<controller>/")
    _log_rate(demo)
    add_output_argument(demo)  # the plant runs the route's personality (lockstep unless --realtime)
    demo.add_argument("--can", default=None, metavar="CHANNEL",
                      help="with --output can: the CAN bus to use (default: a loopback hub started for the demo)")

    from autopilot.preflight.check import add_check_arguments
    check = sub.add_parser("check", help="preflight report on a vehicle for an output route")
    _common(check)
    add_check_arguments(check)

    from autopilot.replay.run import add_arguments as add_replay_arguments
    replay = sub.add_parser("replay", help="re-run a recorded run (or a foreign tlog) through the loop and compare")
    add_replay_arguments(replay)
    return ap


def _stderr(text: str) -> None:
    print(f"autopilot: {text}", file=sys.stderr, flush=True)


def _install_signals(stop) -> None:
    def handler(signum, frame):
        stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _check(ap: argparse.ArgumentParser, args) -> None:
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


def set_rt_priority(priority: int) -> bool:
    """SCHED_FIFO at ``priority`` for this process (children inherit it); False (and a warning) if refused.

    A loaded machine delays an ordinary process's wake-ups by milliseconds; a
    real-time policy keeps the loop's jitter in the tens of µs (tools/bench_loop.py).
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (OSError, AttributeError) as exc:
        _stderr(f"warning: cannot set SCHED_FIFO priority {priority}: {exc}; running at normal priority")
        return False


class _Progress:
    """A progress bar on stderr when it is a terminal, else a line every 10 %."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled, self.tty, self.last = label, enabled, sys.stderr.isatty(), -1

    def __call__(self, t: float, dur: float) -> None:
        if not self.enabled or not dur:
            return
        frac = min(1.0, max(0.0, t / dur))
        if self.tty:
            n = int(frac * 30)
            sys.stderr.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {t:7.1f}/{dur:.0f} s")
            sys.stderr.flush()
        elif int(frac * 10) > self.last:
            self.last = int(frac * 10)
            _stderr(f"{self.label} {t:.1f}/{dur:.0f} s")

    def done(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\r" + " " * 80 + "\r")


def _demo(ap, args) -> int:
    from autopilot.sim.demo import Demo, DemoError, DemoOptions
    from autopilot.io.mavlink_link import LinkError
    from autopilot.report import format_table

    opts = DemoOptions(scenario=args.scenario, controller=args.controller, vehicle=args.vehicle,
                       duration_s=args.duration or 120.0, realtime=args.realtime, rate_hz=args.rate,
                       run_dir=args.run_dir, output=args.output, can=args.can,
                       delay_compensation_s=getattr(args, "delay_compensation", "scenario"),
                       gain_schedule=args.gain_schedule, log_rate=args.log_rate)
    prog = _Progress(f"{Path(args.scenario).stem}/{args.controller}", True)
    demo = Demo(opts, console=_stderr, progress=prog)
    _install_signals(demo.request_stop)
    try:
        s = demo.run()
    except (DemoError, LinkError, OSError) as exc:
        prog.done()
        _stderr(f"error: {exc}")
        return 3
    prog.done()
    if args.json:
        print(json.dumps(s))
    else:
        print(format_table(s))
    return _exit_status(s, said=not args.json)


def _exit_status(s: dict, said: bool) -> int:
    """The exit status of a run or demo from its summary (:func:`autopilot.report.exit_status`); one that
    left the path says so on stderr when the table (``said``) was not printed (``--json``, ``--quiet``)."""
    from autopilot.report import exit_status, path_line

    rc = exit_status(s)
    if rc and not said:
        _stderr(path_line(s))
    return rc


def _timing_options(sc, args):
    """The scenario with ``--delay-compensation`` and ``--gain-schedule`` applied."""
    if hasattr(args, "delay_compensation"):
        sc = sc.with_delay_compensation(args.delay_compensation)
    if getattr(args, "gain_schedule", None):
        sc = dataclasses.replace(sc, gain_schedule=args.gain_schedule)
    return sc


def _run(ap, args) -> int:
    from auv.config import load_scenario, load_vehicle
    from autopilot.io.mavlink_link import LinkError, MavlinkLink
    from autopilot.io.vehicle_hello import wait_for_vehicle
    from autopilot.loop.runner import Runner
    from autopilot.loop.settings import RunnerConfig
    from autopilot.loop.thrust import initial_thrust_of
    from autopilot.loop.timing import initial_timing
    from autopilot.pipeline import ControlPipeline
    from autopilot.preflight.real_vehicle import decide

    sc = _timing_options(load_scenario(args.scenario), args)
    veh = load_vehicle(args.vehicle or sc.vehicle)
    rate = float(args.rate or sc.rate_hz)
    try:
        RunnerConfig(rate_hz=rate, ref_origin=args.ref_origin or "vehicle")  # bad values: exit 2 before any I/O
    except ValueError as exc:
        ap.error(str(exc))
    try:
        raw = MavlinkLink(args.connect, args.system_id, args.component_id, peer_system=args.vehicle_system_id)
    except LinkError as exc:
        _stderr(f"error: {exc}")
        return 2
    from autopilot.logs.run_dir import record_cli_run, write_cli_config
    from autopilot.loop.clock import StampingClock
    recorder = record_cli_run(args, StampingClock())  # the run directory (tlog, cycle log, config.json): autopilot.logs
    link = recorder.wrap(raw)
    from autopilot.routes.options import build_live
    from auv.wire.signing import SigningError
    output_given, tracking_given = args.output, args.max_tracking_error
    args.output = output_given or "hil"
    args.max_tracking_error = None if tracking_given == TRACKING_DEFAULT else tracking_given  # decided below
    try:
        live = build_live(args, veh, link)
    except (ValueError, SigningError) as exc:
        link.close()
        ap.error(str(exc))
    def make_config(ref_origin, duration_clock):
        return RunnerConfig(rate_hz=rate, lockstep=args.lockstep, system_id=args.system_id,
                            component_id=args.component_id, vehicle_system=args.vehicle_system_id,
                            vehicle_component=args.vehicle_component_id, stale_periods=args.stale_periods,
                            recover=not args.no_recover, arm=not args.no_arm, duration_s=args.duration,
                            frame_timeout_s=args.frame_timeout, exit_on_peer_loss=args.exit_on_peer_loss,
                            ref_origin=ref_origin, duration_clock=duration_clock,
                            allow_unstable_gains=args.allow_unstable_gains)

    def make_pipeline(reference, cfg):
        return ControlPipeline(veh, sc, args.controller, 1.0 / rate, actuators="thrusters",
                               thrust_scale=args.thrust_scale, check_gains=True, reference=reference,
                               **initial_timing(cfg, sc))

    # Built before the wait with the simulation's defaults (the HIL plant starts streaming at once);
    # rebuilt below if the vehicle turns out to need others.
    try:
        cfg = make_config(args.ref_origin or "vehicle", "reference")
    except ValueError as exc:
        link.close()
        ap.error(str(exc))
    pipe = make_pipeline(args.reference or "scenario", cfg)
    if not args.quiet:
        _stderr(f"{'lockstep' if args.lockstep else 'realtime'} {rate:g} Hz on {args.connect}, "
                f"scenario {sc.name}, controller {args.controller}, output {live.route.name}, "
                f"thrust scale {args.thrust_scale:g}")
    stop = {"now": False}
    _install_signals(lambda: stop.update(now=True))
    # Who answers decides the safe defaults (autopilot.preflight.real_vehicle). Lockstep (the HIL plant): what the
    # wait read, the plant's first frame among it, goes to the loop first, through the recorder (replay feeds the
    # same). Realtime: read on the raw link and dropped (the loop starts on fresh samples; the tlog holds what
    # the loop read).
    hello, early = wait_for_vehicle(live.link if args.lockstep else raw, args.vehicle_system_id,
                                    args.vehicle_component_id, args.vehicle_timeout,
                                    None if args.quiet else _stderr, lambda: stop["now"])
    if hello is None:
        link.close()
        recorder.close_streams()
        if stop["now"]:
            return 0
        _stderr(f"error: no HEARTBEAT from system {args.vehicle_system_id} on {args.connect} "
                f"within {args.vehicle_timeout:g} s")
        return 3
    asked = argparse.Namespace(**{**vars(args), "output": output_given, "max_tracking_error": tracking_given})
    decision = decide(hello, asked, sc.vehicle)  # on the options as given
    args.max_tracking_error = decision.max_tracking_error_m  # what config.json records (replay)
    if decision.errors:
        link.close()
        recorder.close_streams()
        for e in decision.errors:
            _stderr(f"error: {e}")
        _stderr("refused: nothing was commanded (autopilot.preflight.real_vehicle)")
        return 2
    if not args.quiet:
        _stderr(f"vehicle: {hello.describe()}; {'simulation' if decision.simulated else 'REAL VEHICLE'}, "
                f"reference {decision.reference}, reference time from "
                f"{'the vehicle clock' if decision.ref_origin == 'vehicle' else 'the first ACTIVE cycle'}"
                + (f", max tracking error {decision.max_tracking_error_m:g} m" if decision.max_tracking_error_m
                   else ""))
        for note in decision.notes:
            _stderr(f"note: {note}")
    args.reference, args.ref_origin = decision.reference, decision.ref_origin
    live.safety.cfg.max_tracking_error_m = decision.max_tracking_error_m
    cfg = make_config(decision.ref_origin, decision.duration_clock)
    if decision.reference != pipe.reference:
        pipe = make_pipeline(decision.reference, cfg)
    if not (hello.simulated or args.dry_run or args.skip_preflight):
        # What `autopilot check` would say, on the raw link (its traffic stays out of the tlog): the vehicle file
        # against the vehicle (frame, outputs, PWM ranges, flight mode), what the outputs do when we stop.
        from autopilot.preflight.gate import preflight_gate
        ready = preflight_gate(raw, live.route, f"vehicle file {args.vehicle or sc.vehicle}",
                               accept_non_neutral_stop=args.accept_non_neutral_stop, system_id=args.system_id,
                               thruster_names=[t.name for t in veh.thrusters], timeout_s=None,
                               stop=lambda: stop["now"])
        if not ready.ready:
            _stderr(ready.text())
            if args.json:
                print(json.dumps({"preflight": {"ready": False, "reasons": ready.reasons,
                                                "report": ready.report.as_dict()}}, default=str))
            live.route.close()
            link.close()
            recorder.close_streams()
            _stderr("refused: preflight NOT READY, nothing was commanded (--skip-preflight on a bench only)")
            return 2
        if not args.quiet:
            _stderr(f"preflight: READY ({ready.elapsed_s:.1f} s)")
    if hasattr(live.route, "log_frames"):  # --output can: every CAN frame into the run's can.blf
        live.route.log_frames(recorder.can_log)
    cfg.arm = cfg.arm and live.route.arms and not args.dry_run
    init = initial_thrust_of(sc, veh) if args.lockstep else None
    write_cli_config(recorder, args, sc, veh, cfg, init)
    runner = Runner(live.link, pipe, veh, cfg, console=None if args.quiet else _stderr, initial_thrust_N=init,
                    route=live.route, safety=live.safety, operator=live.operator, **recorder.runner_clocks())
    recorder.attach(runner)
    if args.lockstep:
        runner.preload(early)
    _install_signals(runner.request_stop)
    if stop["now"]:
        runner.request_stop()
    live.start_watchdog(runner, None if args.quiet else _stderr)
    try:
        runner.run()
    except LinkError as exc:
        _stderr(f"error: {exc}")
        return 3
    finally:
        live.stop_watchdog()
        link.close()
        recorder.close_streams()
    from autopilot.logs.cycle_log import load_times
    from autopilot.report import format_run_table, law_floor_m, run_tracking, run_tracking_long
    s = runner.summary()
    s["output"] = {"route": live.route.name, "dry_run": args.dry_run, "thrust_scale": args.thrust_scale,
                   "suppressed_messages": getattr(live.route, "suppressed", 0),
                   "watchdog_fired": live.watchdog.fired if live.watchdog else 0}
    s["run_dir"] = str(recorder.dir)
    s["scenario"], s["controller"] = sc.name, args.controller
    judge = dict(rate_hz=rate, floor_m=law_floor_m(pipe.law), diverged_at_s=runner.diverged_at_s,
                 not_judged="dry run: nothing commanded the thrusters" if args.dry_run else None)
    if runner.log.complete:  # how it flew, from its own estimates
        s.update(run_tracking(runner.log.records(), **judge))
    else:  # a long run: every row went through the recorder's statistics, every cycle's times are on disk
        s.update(run_tracking_long(recorder.stats.figures(), load_times(recorder.dir), **judge))
    recorder.finish({"scenario": sc.name, "controller": args.controller, "runner": s}, s)
    if args.json:
        print(json.dumps(s, default=str))
    elif not args.quiet:
        lp = s["loop"]
        age = s.get("input_age_us")
        _stderr(f"stopped in {s['mode']} after {s['cycles']} cycles; messages in {s['messages_in']}, "
                f"out {s['messages_out']}; overruns {lp['overruns']}, jitter p99 {lp['jitter_p99_us']:.0f} µs"
                + (f"; sensor age at use p50 {age['p50'] / 1e3:.1f} ms, p99 {age['p99'] / 1e3:.1f} ms" if age else ""))
        print(format_run_table(s))
    return _exit_status(s, said=not (args.json or args.quiet))


def main(argv: list[str] | None = None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    if args.command == "replay":  # its own options (autopilot.replay.run)
        from autopilot.replay.run import main as replay_main
        try:
            return replay_main(args)
        except ConfigError as exc:
            _stderr(f"error: {exc}")
            return 2
    _check(ap, args)
    if args.rt_priority is not None:
        set_rt_priority(args.rt_priority)
    try:
        if args.command == "check":
            from autopilot.preflight.check import main as check_main
            return check_main(args, _stderr)
        return _demo(ap, args) if args.command == "demo" else _run(ap, args)
    except ConfigError as exc:
        _stderr(f"error: {exc}")
        return 2


if __name__ == "__main__":
    sys.exit(main())
