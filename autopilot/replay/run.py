"""``autopilot replay``: re-run a recorded run through the real loop and compare every command.

Two kinds of input:

**A run directory of this autopilot** (``autopilot run`` or ``demo``; also the
path of its ``mavlink.tlog``). The loop is rebuilt from ``config.json`` and the
copied ``scenario.toml`` / ``vehicle.toml`` (same controller, gains, seeds,
route, runner settings) and the real :class:`~autopilot.loop.runner.Runner` is
run over a :class:`~autopilot.replay.link.ReplayLink` on a simulated clock:

* lockstep runs — the inbound messages are fed in their recorded order; the
  frame markers set the loop clock as live; the watchdog clock (frame timeouts,
  heartbeats) follows the recorded arrival times;
* realtime runs — every inbound message is delivered at the loop-clock time the
  live loop stamped it with (the tlog holds it to the µs, as the live clock was
  quantised to µs), and the cycles run at their recorded times
  (:class:`ReplayScheduler`, from the per-cycle log's ``all_t_clock_ns`` and
  ``all_deadline_ns``: every cycle has them, also when only every k-th has a row)
  instead of on a fresh deadline grid. The shutdown's one clock
  reading is put at the recorded time of its commands. Wall-clock safety timeouts
  (vehicle heartbeat) are replayed on the loop clock: equal to the µs, not to the ns.

Every outbound command (all messages but heartbeats, status texts and stream
requests, whose timing follows the wall clock in lockstep) is compared with the
recorded one, payload byte for payload byte (so float32 bits); with
``--tolerance X`` numeric fields may differ by up to ``X`` in their wire units
(and the per-cycle fields by ``X`` in their SI units).
The per-cycle rows (float64: thrust, wrench, errors …) are compared too when the
recording has them: every row it logged (by default every cycle of the first 20 s,
then one in 50 at 100 Hz: :class:`autopilot.logs.cycle_log.LogRate`), at its cycle.
A recording cut short by a kill is compared as far as it
goes (``truncated`` in the result).

**A foreign tlog** (someone else's vehicle, e.g. ArduSub or ArduCopter). The
loop runs open-loop (realtime mode, simulated clock, 1/1 only, reference from
the first ACTIVE cycle) on the vehicle's messages at their log times and writes
what it would have commanded; :func:`autopilot.logs.audit.audit_inputs` reports
missing, partial, slow and all-zero inputs and undecodable packets, and all-zero
sensors are left out. It never raises on the log's content (an ArduPilot DataFlash
``.BIN`` is recognised and reported, not replayed).

Result (``--json``): ``cycles, compared, identical, max_abs_diff, first_divergence``
(None or ``{cycle, field, recorded, replayed}``) plus details. Output files, with
``--out DIR`` (default ``runs/<stamp>-replay-<name>/``; ``--no-out`` for none):
``mavlink.tlog`` (the inbound messages and the replayed loop's outbound),
``autopilot.npz`` (the replayed per-cycle log), ``replay.json`` (the result).

Modules: :mod:`autopilot.replay.compare` (what a command is; command and row
comparison), :mod:`autopilot.replay.scheduler` (the realtime schedule),
:mod:`autopilot.replay.recording` (loading a run directory),
:mod:`autopilot.replay.output` (the result and output files),
:mod:`autopilot.replay.foreign` (foreign tlogs); this module: the replay of a run
directory (:func:`replay_run`), :func:`replay` and the command line.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np

from autopilot.logs.recorder import SUMMARY_NAME
from autopilot.logs.tlog import packet_header
from autopilot.replay.link import Pacer, ReplayClock, ReplayLink, SentMessage
from autopilot.replay.compare import (
    ROW_FIELDS_SKIPPED,
    Command,
    compare_commands,
    compare_rows,
    is_command,
)
from autopilot.replay.foreign import replay_foreign
from autopilot.replay.output import (
    ReplayResult,
    _copy_inbound,
    _finish_out,
    _out_writer,
    _sim_span,
    default_out_dir,
)
from autopilot.replay.recording import _load_recording, _route_for, is_run_dir
from autopilot.replay.scheduler import ReplayScheduler

__all__ = ["ReplayScheduler", "ReplayResult", "replay", "replay_run", "replay_foreign", "is_run_dir",
           "add_arguments", "main", "is_command", "ROW_FIELDS_SKIPPED"]



def _recorded_decision_cycles(rd: Path) -> list[int] | None:
    """The cycles at which the recorded run applied its timing decisions (its summary.json), None if unknown."""
    try:
        s = json.loads((rd / SUMMARY_NAME).read_text())
    except (OSError, ValueError):
        return None
    timing = s.get("timing") or s.get("runner", {}).get("timing") or {}
    d = timing.get("decisions")
    return None if d is None else [int(x["cycle"]) for x in d]

def replay_run(run_dir: str | Path, tolerance: float = 0.0, speed: float | None = None,
               out_dir: str | Path | None = None) -> ReplayResult:
    """Replay a run directory of this autopilot (see the module docstring)."""
    from autopilot.loop.runner import Runner

    wall0 = time.perf_counter()
    rd = Path(run_dir)
    rec = _load_recording(rd)
    config, complete, rcfg, veh = rec.config, rec.complete, rec.runner_config, rec.vehicle
    inbound, recorded, rec_cycles, offset_us = rec.inbound, rec.recorded, rec.cycles, rec.epoch_offset_us
    ours = (rcfg.system_id, rcfg.component_id)
    pipe = rec.pipeline()
    out = Path(out_dir) if out_dir is not None else None
    writer = _out_writer(out, offset_us)
    pacer = Pacer(speed) if speed else None
    t0 = inbound[0][0] if inbound else 0
    if not rcfg.lockstep and len(rec_cycles.get("all_t_clock_ns", ())):
        t0 = min(t0, int(rec_cycles["all_t_clock_ns"][0])) if inbound else int(rec_cycles["all_t_clock_ns"][0])
    replayed: list[Command] = []

    def on_send(s: SentMessage) -> None:
        if writer is not None:
            writer.write(s.stamp_ns, s.packet)
        if is_command(s.msg):
            h = packet_header(s.packet)
            replayed.append(Command(h.msgid, h.payload(s.packet), s.packet, s.stamp_ns, s.cycle, s.msg))

    if rcfg.lockstep:
        loop_clock = ReplayClock(0, pace=pacer)
        watchdog = ReplayClock(t0)
        link = ReplayLink(inbound, watchdog, *ours, on_send=on_send)
    else:
        loop_clock = ReplayClock(t0, pace=pacer)
        watchdog = loop_clock
        link = ReplayLink(inbound, loop_clock, *ours, on_send=on_send)
    extra = _route_for(config, veh, link, pipe, rd)
    replayed_gcs: list = []
    if (config.get("options") or {}).get("gcs"):  # the run had its own ground-station endpoint: compared apart
        from autopilot.replay.recording import GCS_NOT_COMPARED

        def send_gcs(msg) -> bool:
            from auv.wire.mavlink import pack

            buf = bytes(pack(link.mav, msg))
            h = packet_header(buf)
            if h.msgid not in GCS_NOT_COMPARED:
                replayed_gcs.append((h.msgid, bytes(h.payload(buf))))
            return True

        link.send_gcs = send_gcs
    init = config.get("initial_thrust_N")
    runner = Runner(link, pipe, veh, rcfg, clock=loop_clock, watchdog=watchdog, console=None,
                    initial_thrust_N=None if init is None else np.array(init, float), **extra)
    link.cycle_of = lambda: runner.log.n - 1
    if not rcfg.lockstep:  # live, a timing decision applies when its answer is ready: at the recorded cycles
        cycles_applied = _recorded_decision_cycles(rd)
        if cycles_applied is not None:
            runner.timing.replay_apply_cycles = deque(cycles_applied)
    if writer is not None:
        _copy_inbound(writer, link)
    sched_box: list = []
    truncated = False

    def shutdown_ns() -> int | None:
        """The recorded time of the first command after the cycles' (the shutdown's), if there is one."""
        k = len(replayed)
        return recorded[k].stamp_ns if k < len(recorded) else None

    if rcfg.lockstep:
        stop_when = lambda: link.exhausted  # noqa: E731
    else:
        need = ("all_t_clock_ns", "all_deadline_ns", "all_overrun")
        if not all(k in rec_cycles for k in need) or len(rec_cycles["all_t_clock_ns"]) == 0:
            raise ValueError(f"{rd}: a realtime run needs its per-cycle log with {', '.join(need)} to replay")
        t_cyc = rec_cycles["all_t_clock_ns"]
        last_in = inbound[-1][0] if inbound else 0
        keep = len(t_cyc) if complete else int(np.searchsorted(t_cyc, last_in, side="right"))
        truncated = keep < len(t_cyc)

        def make_scheduler(clock, period_ns, stats):
            s = ReplayScheduler(clock, period_ns, stats, t_clock_ns=t_cyc[:keep],
                                deadline_ns=rec_cycles["all_deadline_ns"][:keep],
                                overrun=rec_cycles["all_overrun"][:keep],
                                link=link, end_ns=lambda: shutdown_ns() if complete else None)
            sched_box.append(s)
            return s

        runner.make_scheduler = make_scheduler
        stop_when = lambda: bool(sched_box) and sched_box[0].exhausted  # noqa: E731
    live_shutdown = runner.shutdown
    before_shutdown: list[int] = []

    def shutdown() -> None:
        before_shutdown.append(len(replayed))
        t = shutdown_ns()
        if not rcfg.lockstep and t is not None:  # the shutdown reads the clock once: when its commands went
            loop_clock.jump_to_ns(t)
        live_shutdown()

    runner.shutdown = shutdown
    loop0 = time.perf_counter()
    runner.run(stop_when=stop_when)
    loop_wall = time.perf_counter() - loop0
    wall = time.perf_counter() - wall0
    if not complete and before_shutdown:
        # a killed run recorded no shutdown: what the replay sends at its end is not compared with
        # the commands the live loop went on sending after the recording's last flush
        replayed = replayed[: before_shutdown[0]]
    cmp = compare_commands(recorded, replayed, tolerance, complete=complete and not truncated)
    rows = compare_rows(rec_cycles, runner.log.arrays(), tolerance) if rec_cycles else \
        {"rows_compared": 0, "rows_identical": 0, "first_row_divergence": None}
    sim_s = _sim_span(runner)
    gcs_cmp = {}
    if rec.recorded_gcs or replayed_gcs:
        n = min(len(rec.recorded_gcs), len(replayed_gcs))
        first = next((i for i in range(n) if rec.recorded_gcs[i] != replayed_gcs[i]), None)
        gcs_cmp = {"gcs_out_recorded": len(rec.recorded_gcs), "gcs_out_replayed": len(replayed_gcs),
                   "gcs_out_identical": n if first is None else first,
                   "gcs_out_first_divergence": None if first is None else {
                       "index": first, "recorded_msgid": rec.recorded_gcs[first][0],
                       "replayed_msgid": replayed_gcs[first][0]}}
    result = {
        "source": "run", "path": str(rd), "mode": "lockstep" if rcfg.lockstep else "realtime",
        "cycles": runner.log.n, "recorded_cycles": len(rec_cycles.get("all_t_clock_ns", ())),
        "recorded_rows": len(rec_cycles.get("t_clock", ())),
        **cmp, **rows, "tolerance": tolerance, "complete": complete,
        "truncated": (not complete) or truncated, "undecodable": rec.undecodable,
        "tlog": rec.tlog_stats.as_dict(), "bad_timestamps": rec.bad_timestamps,
        "inbound": len(inbound), "inbound_left": link.remaining, "wall_s": wall, "sim_s": sim_s,
        "speed_x": sim_s / wall if wall > 0 else None, "loop_wall_s": loop_wall,
        "loop_speed_x": sim_s / loop_wall if loop_wall > 0 else None, "out_dir": str(out) if out else None,
        **gcs_cmp,
    }
    _finish_out(out, writer, runner, result, config)
    return ReplayResult(result, runner, out)


def replay(path: str | Path, **kw) -> ReplayResult:
    """Replay ``path``: a run directory of this autopilot (or its tlog), else a foreign tlog."""
    rd = is_run_dir(path)
    if rd is not None:
        return replay_run(rd, **{k: v for k, v in kw.items() if k in ("tolerance", "speed", "out_dir")})
    return replay_foreign(path, **{k: v for k, v in kw.items() if k not in ("tolerance",)})


# ------------------------------------------------------------------ command line


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``replay`` subcommand's options."""
    p.add_argument("path", help="a run directory (or its mavlink.tlog), or a foreign .tlog")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--tolerance", type=float, default=0.0, metavar="X",
                   help="numeric fields may differ by X (command fields in wire units, per-cycle fields in SI "
                        "units; default 0: bit-identical)")
    p.add_argument("--speed", type=float, default=None, metavar="X", help="pace at X times real time (default: "
                                                                          "as fast as possible)")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory (default runs/<stamp>-replay-NAME)")
    p.add_argument("--no-out", action="store_true", help="write no output files")
    g = p.add_argument_group("foreign logs")
    g.add_argument("--scenario", default="paper-helix", help="scenario whose controller settings to use")
    g.add_argument("--controller", default="mlnn", choices=("mlnn", "slnn-s", "slnn-l", "pid"))
    g.add_argument("--vehicle", default=None, help="vehicle model (default: the scenario's)")
    g.add_argument("--rate", type=float, default=None, metavar="HZ", help="loop rate (default: the scenario's)")
    g.add_argument("--system-id", type=int, default=1, help="the vehicle's system id (default 1)")
    g.add_argument("--component-id", type=int, default=1, help="the vehicle's component id (default 1)")


def _summary_text(r: dict) -> str:
    lines = [f"replay of {r['path']} ({r['mode']}): {r['cycles']} cycles, {r['wall_s']:.2f} s wall"
             + (f", {r['speed_x']:.0f}x real time" if r.get("speed_x") else "")]
    if r["source"] == "run":
        lines.append(f"commands compared {r['compared']}, identical {r['identical']}, max |diff| {r['max_abs_diff']}"
                     + (" (recording truncated)" if r["truncated"] else ""))
        lines.append(f"rows compared {r['rows_compared']}, identical {r['rows_identical']}")
        if r.get("gcs_out_recorded") is not None:
            lines.append(f"to the ground station (--gcs): recorded {r['gcs_out_recorded']}, replayed "
                         f"{r['gcs_out_replayed']}, identical {r['gcs_out_identical']}")
        if r["compared"] == 0 and r["rows_compared"]:
            lines.append("(no MAVLink command was recorded: a dry run, or a realtime --output can run, whose commands "
                         "went on the CAN bus; the rows' controls above are what was commanded)")
        if r["first_divergence"] is not None:
            lines.append(f"first divergence: {r['first_divergence']}")
        elif r["first_row_divergence"] is not None:
            lines.append(f"first row divergence: {r['first_row_divergence']}")
    else:
        lines.append(f"packets {r['packets']} ({r['undecodable']} did not decode), from the vehicle "
                     f"{r['from_vehicle']}, others {r['from_others']}; commands written {r['commands']}")
        lines += [f"- {f['text']}" for f in r["findings"]]
    if r.get("out_dir"):
        lines.append(f"output: {r['out_dir']}")
    return "\n".join(lines)


def main(args) -> int:
    """Run ``autopilot replay`` with parsed ``args``; exit status 0 identical (or foreign done), 1 diverged,
    2 cannot read the input."""
    path = Path(args.path)
    if not path.exists():
        print(f"autopilot: error: {path}: no such file or directory", file=sys.stderr)
        return 2
    out = None if args.no_out else Path(args.out) if args.out else default_out_dir(path)
    try:
        if is_run_dir(path) is not None:
            res = replay_run(is_run_dir(path), tolerance=args.tolerance, speed=args.speed, out_dir=out)
        else:
            res = replay_foreign(path, scenario=args.scenario, controller=args.controller, vehicle=args.vehicle,
                                 rate_hz=args.rate, speed=args.speed, out_dir=out, system=args.system_id,
                                 component=args.component_id)
    except (ValueError, OSError, KeyError) as exc:
        print(f"autopilot: error: {exc}", file=sys.stderr)
        return 2
    r = res.result
    print(json.dumps(r) if args.json else _summary_text(r))
    if r["source"] == "run" and (r["first_divergence"] is not None or r["first_row_divergence"] is not None
                                 or r.get("gcs_out_first_divergence") is not None
                                 or r.get("gcs_out_recorded", 0) != r.get("gcs_out_replayed", 0)):
        return 1
    return 0
