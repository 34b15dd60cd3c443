"""``autopilot run``: fly a vehicle (or the HIL plant) over MAVLink.

The steps, each a function below: open the link and the run directory (:func:`_open`); wait for the vehicle's
HEARTBEAT and decide the safe defaults from who answers (:func:`_decide`, :mod:`autopilot.preflight.real_vehicle`);
on a real vehicle, the preflight gate (:func:`_preflight`); fly (:func:`_fly`); the summary and the exit status
(:func:`_summarise`). Every early exit closes what was opened and says why; nothing is commanded before the gate.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass

from autopilot.cli.common import exit_status, install_signals, stderr, timing_options
from autopilot.cli.parser import TRACKING_DEFAULT


@dataclass
class _Session:
    """What a run has opened so far (closed by :meth:`close`, whatever step failed)."""

    args: argparse.Namespace
    sc: object
    veh: object
    rate: float
    raw: object = None  # the vehicle link (not recorded: the wait and the preflight use it)
    link: object = None  # the recorded link the loop uses
    recorder: object = None
    live: object = None  # route, safety, operator, watchdog (autopilot.routes.options.build_live)
    stop: dict | None = None
    requested_ids: tuple = (None, None)  # --system-id, --component-id as given (None: auto)
    output_given: str | None = None  # --output and --max-tracking-error as given (the decision reads them)
    tracking_given: float | None = None

    def close(self, route: bool = False) -> None:
        if route and self.live is not None:
            self.live.route.close()
        if self.link is not None:
            self.link.close()
        if self.recorder is not None:
            self.recorder.close_streams()

    def refuse(self, stage: str, reasons: list[str], route: bool = False, **extra) -> None:
        """Close everything, and leave in the run directory why nothing was commanded (``refused.json``: the
        stage, the reasons, ``extra``) beside the tlog of what was heard, so that the directory explains itself."""
        self.close(route=route)
        if self.recorder is None:
            return
        from autopilot.logs.recorder import write_json_atomic

        write_json_atomic(self.recorder.dir / "refused.json", {"refused": True, "stage": stage, "reasons": reasons,
                                                                **extra})
        stderr(f"run directory: {self.recorder.dir} (refused.json says why; the tlog holds what was heard)")

    def config(self, ref_origin, duration_clock):
        from autopilot.loop.settings import RunnerConfig

        a = self.args
        return RunnerConfig(rate_hz=self.rate, lockstep=a.lockstep, system_id=a.system_id,
                            component_id=a.component_id, vehicle_system=a.vehicle_system_id,
                            vehicle_component=a.vehicle_component_id, stale_periods=a.stale_periods,
                            recover=not a.no_recover, arm=not a.no_arm, duration_s=a.duration,
                            frame_timeout_s=a.frame_timeout, exit_on_peer_loss=a.exit_on_peer_loss,
                            ref_origin=ref_origin, duration_clock=duration_clock,
                            allow_unstable_gains=a.allow_unstable_gains)

    def pipeline(self, reference, cfg):
        from autopilot.loop.timing import initial_timing
        from autopilot.pipeline import ControlPipeline

        a = self.args
        return ControlPipeline(self.veh, self.sc, a.controller, 1.0 / self.rate, actuators="thrusters",
                               thrust_scale=a.thrust_scale, check_gains=True, reference=reference,
                               engine=getattr(a, "engine", "reference"), **initial_timing(cfg, self.sc))


def run_main(ap, args) -> int:
    from auv.config import load_scenario, load_vehicle
    from autopilot.loop.settings import RunnerConfig

    sc = timing_options(load_scenario(args.scenario), args)
    veh = load_vehicle(args.vehicle or sc.vehicle)
    rate = float(args.rate or sc.rate_hz)
    try:
        RunnerConfig(rate_hz=rate, ref_origin=args.ref_origin or "vehicle")  # bad values: exit 2 before any I/O
    except ValueError as exc:
        ap.error(str(exc))
    s = _Session(args, sc, veh, rate)
    rc = _open(ap, s)
    if rc is not None:
        return rc
    # Built before the wait with the simulation's defaults (the HIL plant starts streaming at once);
    # rebuilt in _decide if the vehicle turns out to need others.
    try:
        cfg = s.config(args.ref_origin or "vehicle", "reference")
    except ValueError as exc:
        s.close()
        ap.error(str(exc))
    pipe = s.pipeline(args.reference or "scenario", cfg)
    rc = _check_files(s, pipe)
    if rc is not None:
        return rc
    if not args.quiet:
        stderr(f"{'lockstep' if args.lockstep else 'realtime'} {rate:g} Hz on {args.connect}, "
               f"scenario {sc.name}, controller {args.controller}, output {s.live.route.name}, "
               f"thrust scale {args.thrust_scale:g}")
    s.stop = {"now": False}
    install_signals(lambda: s.stop.update(now=True))
    decided = _decide(s, cfg, pipe)
    if isinstance(decided, int):
        return decided
    hello, early, cfg, pipe = decided
    if not (hello.simulated or args.dry_run or args.skip_preflight):
        rc = _preflight(s, early)
        if rc is not None:
            return rc
    return _fly(s, cfg, pipe, early, simulated=hello.simulated)


def _check_files(s: _Session, pipe) -> int | None:
    """``--mission``, ``--params``, ``--home`` read and checked before anything waits or is commanded (the
    component is made again for the run's final pipeline in :func:`_fly`); exit status 2 with the file's errors."""
    from autopilot.gcs.build import GcsSetupError, build_component

    args = s.args
    if not (args.mission or args.params or args.home):
        return None
    try:
        build_component(args, s.veh, pipe, s.live.safety, None, (args.system_id, args.component_id), apply=False)
    except (GcsSetupError, OSError) as exc:
        stderr(f"error: {exc}")
        stderr("refused: nothing was commanded")
        s.refuse("files", [str(exc)], route=True)
        return 2
    return None


def _open(ap, s: _Session) -> int | None:
    """The vehicle link, the run directory and the output route; an exit status if one cannot be opened."""
    from autopilot.io.mavlink_link import LinkError, MavlinkLink
    from autopilot.logs.run_dir import record_cli_run
    from autopilot.loop.clock import StampingClock
    from autopilot.routes.options import build_live
    from auv.wire.signing import SigningError

    from autopilot.gcs.identity import our_identity

    args = s.args
    try:  # our ids (docs/ground-station.md): the vehicle's system and 191 unless the route needs the GCS's
        ident = our_identity(args.output or "hil", args.vehicle_system_id, None, None,
                             (args.system_id, args.component_id), args.vehicle_component_id)
    except ValueError as exc:
        ap.error(str(exc))
    s.requested_ids = (args.system_id, args.component_id)
    args.system_id, args.component_id = ident.ids  # what config.json records (replay)
    try:
        s.raw = MavlinkLink(args.connect, args.system_id, args.component_id, peer_system=args.vehicle_system_id)
        gcs = None
        if args.gcs:
            from autopilot.io.gcs_link import GcsLink

            gcs = GcsLink(args.gcs, args.system_id, args.component_id)
    except LinkError as exc:
        if s.raw is not None:
            s.raw.close()
        stderr(f"error: {exc}")
        return 2
    s.recorder = record_cli_run(args, StampingClock())  # the run directory (tlog, cycle log, config.json): autopilot.logs
    if gcs is not None:
        from autopilot.io.dual_link import DualLink

        s.link = s.recorder.wrap(DualLink(s.raw, gcs), gcs=True)  # its traffic into gcs.tlog
    else:
        s.link = s.recorder.wrap(s.raw)
    s.output_given, s.tracking_given = args.output, args.max_tracking_error
    args.output = s.output_given or "hil"
    args.max_tracking_error = None if s.tracking_given == TRACKING_DEFAULT else s.tracking_given  # decided later
    try:
        s.live = build_live(args, s.veh, s.link)
    except (ValueError, SigningError) as exc:
        s.link.close()
        ap.error(str(exc))
    return None


def _decide(s: _Session, cfg, pipe):
    """Wait for the vehicle and decide the safe defaults from who answers: ``(hello, early, cfg, pipe)`` or an exit status.

    Lockstep (the HIL plant): what the wait read, the plant's first frame among it, goes to the loop first,
    through the recorder (replay feeds the same). Realtime: read on the raw link and dropped (the loop starts on
    fresh samples; the tlog holds what the loop read)."""
    from autopilot.io.vehicle_hello import wait_for_vehicle
    from autopilot.preflight.real_vehicle import decide

    args, sc = s.args, s.sc
    hello, early = wait_for_vehicle(s.live.link if args.lockstep else s.raw, args.vehicle_system_id,
                                    args.vehicle_component_id, args.vehicle_timeout,
                                    None if args.quiet else stderr, lambda: s.stop["now"])
    if hello is None:
        s.close()
        if s.stop["now"]:
            return 0
        stderr(f"error: no HEARTBEAT from system {args.vehicle_system_id} on {args.connect} "
               f"within {args.vehicle_timeout:g} s")
        return 3
    asked = argparse.Namespace(**{**vars(args), "output": s.output_given, "max_tracking_error": s.tracking_given})
    decision = decide(hello, asked, sc.vehicle)  # on the options as given
    args.max_tracking_error = decision.max_tracking_error_m  # what config.json records (replay)
    if decision.errors:
        for e in decision.errors:
            stderr(f"error: {e}")
        stderr("refused: nothing was commanded (autopilot.preflight.real_vehicle)")
        s.refuse("defaults", list(decision.errors), vehicle=hello.describe())
        return 2
    if not args.quiet:
        stderr(f"vehicle: {hello.describe()}; {'simulation' if decision.simulated else 'REAL VEHICLE'}, "
               f"reference {decision.reference}, reference time from "
               f"{'the vehicle clock' if decision.ref_origin == 'vehicle' else 'the first ACTIVE cycle'}"
               + (f", max tracking error {decision.max_tracking_error_m:g} m" if decision.max_tracking_error_m
                  else ""))
        for note in decision.notes:
            stderr(f"note: {note}")
    args.reference, args.ref_origin = decision.reference, decision.ref_origin
    s.live.safety.cfg.max_tracking_error_m = decision.max_tracking_error_m
    cfg = s.config(decision.ref_origin, decision.duration_clock)
    if decision.reference != pipe.reference:
        pipe = s.pipeline(decision.reference, cfg)
    return hello, early, cfg, pipe


def _preflight(s: _Session, heard: list) -> int | None:
    """What ``autopilot check`` would say, on the raw link (its traffic stays out of the tlog): the vehicle file
    against the vehicle (frame, outputs, PWM ranges, flight mode), what the outputs do when we stop."""
    from autopilot.preflight.gate import preflight_gate

    args = s.args
    ready = preflight_gate(s.raw, s.live.route, f"vehicle file {args.vehicle or s.sc.vehicle}",
                           accept_non_neutral_stop=args.accept_non_neutral_stop, system_id=args.system_id,
                           component_id=args.component_id, requested=s.requested_ids,
                           thruster_names=[t.name for t in s.veh.thrusters], timeout_s=None,
                           stop=lambda: s.stop["now"], heard=heard)
    if not ready.ready:
        stderr(ready.text())
        if args.json:
            print(json.dumps({"preflight": {"ready": False, "reasons": ready.reasons,
                                            "report": ready.report.as_dict()}}, default=str))
        stderr("refused: preflight NOT READY, nothing was commanded (--skip-preflight on a bench only)")
        s.refuse("preflight", list(ready.reasons), route=True, report=ready.report.as_dict())
        return 2
    if not args.quiet:
        stderr(f"preflight: READY ({ready.elapsed_s:.1f} s)")
    return None


def _fly(s: _Session, cfg, pipe, early, simulated: bool = False) -> int:
    """Fly. A simulated vehicle (the HIL plant's heartbeat) starts from the scenario's initial state, its thrusters
    included: with ``[initial] thrusters = "trim"`` the plant holds the hover trim until the loop flies it, and the
    loop's lag model and predictor must start from that thrust, in real time as in lockstep (measured: started from
    0 N against the plant's -120 N per heave thruster, paper-helix's first period was a kick it did not recover
    from; offline, 2.3 m after 20 s against 0.080 m). A real vehicle's thrusters are at neutral when we engage."""
    from autopilot.io.mavlink_link import LinkError
    from autopilot.logs.run_dir import write_cli_config
    from autopilot.loop.runner import Runner
    from autopilot.loop.thrust import initial_thrust_of

    args, live, recorder = s.args, s.live, s.recorder
    try:
        gcs = _component(s, pipe)
    except ValueError as exc:
        stderr(f"error: {exc}")
        s.close(route=True)
        return 2
    if hasattr(live.route, "log_frames"):  # --output can: every CAN frame into the run's can.blf
        live.route.log_frames(recorder.can_log)
    cfg.arm = cfg.arm and live.route.arms and not args.dry_run
    init = initial_thrust_of(s.sc, s.veh) if (args.lockstep or simulated) else None
    write_cli_config(recorder, args, s.sc, s.veh, cfg, init)
    runner = Runner(live.link, pipe, s.veh, cfg, console=None if args.quiet else stderr, initial_thrust_N=init,
                    route=live.route, safety=live.safety, operator=live.operator, gcs=gcs,
                    **recorder.runner_clocks())
    recorder.attach(runner)
    if args.lockstep:
        runner.preload(early)
    install_signals(runner.request_stop)
    if s.stop["now"]:
        runner.request_stop()
    live.start_watchdog(runner, None if args.quiet else stderr)
    try:
        runner.run()
    except LinkError as exc:
        stderr(f"error: {exc}")
        return 3
    finally:
        live.stop_watchdog()
        s.close()
    if args.save_params and gcs.store is not None:
        from autopilot.params.files import save

        save(gcs.store, args.save_params, header=f"autopilot run {recorder.dir}")
        if not args.quiet:
            stderr(f"parameters saved to {args.save_params}")
    return _summarise(s, runner, pipe)


def _component(s: _Session, pipe):
    """Our ground-station component (:mod:`autopilot.gcs`); the mission and parameter files are copied into the
    run directory first, and the options point at the copies, so that replay loads the same."""
    import shutil
    from pathlib import Path

    from autopilot.gcs.build import build_component
    from autopilot.io.gcs_link import installed_version

    args = s.args
    for key, name in (("mission", "mission.waypoints"), ("params", "params.parm")):
        src = getattr(args, key)
        if src:
            if not Path(src).is_file():
                raise ValueError(f"--{key} {src}: no such file")
            dst = s.recorder.dir / name
            shutil.copyfile(src, dst)
            setattr(args, key, str(dst))
    comp = build_component(args, s.veh, pipe, s.live.safety, s.live.operator, (args.system_id, args.component_id),
                           via_gcs_link=bool(args.gcs), run_dir=s.recorder.dir, version=installed_version())
    if not args.quiet:
        n = len(comp.missions.items) if comp.missions is not None else 0
        stderr(f"ground station: component {args.system_id}/{args.component_id}"
               + (f" on {args.gcs} and the vehicle's link" if args.gcs else " on the vehicle's link")
               + f", commands from system {', '.join(map(str, sorted(comp.allowed)))}"
               + (f", mission of {n} items" + (" (AUTO at engage)" if args.auto else "") if n else ""))
    return comp


def _summarise(s: _Session, runner, pipe) -> int:
    """The run's summary (summary.json, ``--json`` or the table on stderr) and its exit status."""
    from autopilot.logs.cycle_log import load_times
    from autopilot.report import format_run_table, law_floor_m, run_tracking, run_tracking_long

    args, live, recorder = s.args, s.live, s.recorder
    out = runner.summary()
    out["output"] = {"route": live.route.name, "dry_run": args.dry_run, "thrust_scale": args.thrust_scale,
                     "suppressed_messages": getattr(live.route, "suppressed", 0),
                     "watchdog_fired": live.watchdog.fired if live.watchdog else 0}
    out["run_dir"] = str(recorder.dir)
    out["scenario"], out["controller"] = s.sc.name, args.controller
    judge = dict(rate_hz=s.rate, floor_m=law_floor_m(pipe.law), diverged_at_s=runner.diverged_at_s,
                 not_judged="dry run: nothing commanded the thrusters" if args.dry_run else None)
    if runner.log.complete:  # how it flew, from its own estimates
        out.update(run_tracking(runner.log.records(), **judge))
    else:  # a long run: every row went through the recorder's statistics, every cycle's times are on disk
        out.update(run_tracking_long(recorder.stats.figures(), load_times(recorder.dir), **judge))
    recorder.finish({"scenario": s.sc.name, "controller": args.controller, "runner": out}, out)
    if args.json:
        print(json.dumps(out, default=str))
    elif not args.quiet:
        lp = out["loop"]
        age = out.get("input_age_us")
        stderr(f"stopped in {out['mode']} after {out['cycles']} cycles; messages in {out['messages_in']}, "
               f"out {out['messages_out']}; overruns {lp['overruns']}, jitter p99 {lp['jitter_p99_us']:.0f} µs"
               + (f"; sensor age at use p50 {age['p50'] / 1e3:.1f} ms, p99 {age['p99'] / 1e3:.1f} ms" if age else ""))
        streams = [f"{k} every {v['interval_ms']:.1f} ms, stale after {max(v['limit_ms'].values()):.0f} ms"
                   for k, v in out.get("streams", {}).items() if v["interval_ms"] is not None]
        if streams:
            stderr("inputs: " + "; ".join(streams))
        print(format_run_table(out))
    return exit_status(out, said=not (args.json or args.quiet))
