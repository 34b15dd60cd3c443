"""``autopilot replay``: re-run a recorded run through the real loop and compare every command.

Two kinds of input:

**A run directory of this autopilot** (``autopilot run`` or ``demo``; also the
path of its ``mavlink.tlog``). The loop is rebuilt from ``config.json`` and the
copied ``scenario.toml`` / ``vehicle.toml`` (same controller, gains, seeds,
route, runner settings) and the real :class:`~autopilot.loop.runner.Runner` is
run over a :class:`~autopilot.io.replay_link.ReplayLink` on a simulated clock:

* lockstep runs — the inbound messages are fed in their recorded order; the
  frame markers set the loop clock as live; the watchdog clock (frame timeouts,
  heartbeats) follows the recorded arrival times;
* realtime runs — every inbound message is delivered at the loop-clock time the
  live loop stamped it with (the tlog holds it to the µs, as the live clock was
  quantised to µs), and the cycles run at their recorded times
  (:class:`ReplayScheduler`, from the per-cycle log's ``t_clock_ns`` and
  ``deadline_ns``) instead of on a fresh deadline grid. The shutdown's one clock
  reading is put at the recorded time of its commands. Wall-clock safety timeouts
  (vehicle heartbeat) are replayed on the loop clock: equal to the µs, not to the ns.

Every outbound command (all messages but heartbeats, status texts and stream
requests, whose timing follows the wall clock in lockstep) is compared with the
recorded one, payload byte for payload byte (so float32 bits); with
``--tolerance X`` numeric fields may differ by up to ``X`` in their wire units
(and the per-cycle fields by ``X`` in their SI units).
The per-cycle rows (float64: thrust, wrench, errors …) are compared too when the
recording has them. A recording cut short by a kill is compared as far as it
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
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from autopilot.codec.mavlink import mavlink2
from autopilot.config import load_scenario, load_vehicle
from autopilot.io.replay_link import Pacer, ReplayClock, ReplayLink, SentMessage
from autopilot.logs.audit import audit_inputs
from autopilot.logs.cycle_log import ESC_FIELDS, load_cycles
from autopilot.logs.recorder import CONFIG_NAME, SUMMARY_NAME, TLOG_NAME, write_json_atomic
from autopilot.logs.tlog import MAX_TS_JUMP_US, TlogWriter, decode_record, read_tlog
from autopilot.loop.clock import NS_PER_S
from autopilot.loop.scheduler import Scheduler, Wake
from autopilot.pipeline import ControlPipeline

__all__ = ["ReplayScheduler", "ReplayResult", "replay", "replay_run", "replay_foreign", "is_run_dir",
           "add_arguments", "main", "is_command", "ROW_FIELDS_SKIPPED"]

HOUSEKEEPING = {"HEARTBEAT", "STATUSTEXT", "REQUEST_DATA_STREAM", "TIMESYNC", "SYSTEM_TIME", "PARAM_REQUEST_READ",
                "PARAM_REQUEST_LIST", "COMMAND_ACK"}
_HOUSEKEEPING_COMMANDS = {mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(mavlink2, "MAV_CMD_REQUEST_MESSAGE", 512)}
ROW_FIELDS_SKIPPED = ("jitter_us", "compute_us") + ESC_FIELDS
"""Per-cycle fields that measure the machine, not the loop, and the CAN ESCs' telemetry (an input replay
does not have: a CAN run replays without a bus): not compared."""


def is_command(msg) -> bool:
    """True for the outbound messages replay compares (see the module docstring)."""
    kind = msg.get_type()
    if kind in HOUSEKEEPING:
        return False
    if kind in ("COMMAND_LONG", "COMMAND_INT") and msg.command in _HOUSEKEEPING_COMMANDS:
        return False
    return True


_HOUSEKEEPING_IDS = {getattr(mavlink2, f"MAVLINK_MSG_ID_{k}") for k in HOUSEKEEPING}
_COMMAND_IDS = {mavlink2.MAVLINK_MSG_ID_COMMAND_LONG, mavlink2.MAVLINK_MSG_ID_COMMAND_INT}


def _is_command_packet(msgid: int, payload: bytes) -> bool:
    """:func:`is_command` from the raw packet (no decoding): ``command`` is at byte 28 of both COMMAND_*."""
    if msgid in _HOUSEKEEPING_IDS:
        return False
    if msgid in _COMMAND_IDS:
        cmd = int.from_bytes((payload + bytes(30))[28:30], "little")  # MAVLink 2 trims trailing zeros
        return cmd not in _HOUSEKEEPING_COMMANDS
    return True


def _source(packet: bytes) -> tuple[int, int]:
    return (packet[5], packet[6]) if packet[0] == 0xFD else (packet[3], packet[4])


# ------------------------------------------------------------------ the realtime schedule


class ReplayScheduler(Scheduler):
    """Wakes the realtime loop at the recorded cycle times (``t_clock_ns``), serving the recorded deadlines.

    Between cycles it calls ``idle(deadline)`` as the live scheduler did (not after
    a recorded overrun), with the link told when the next cycle starts, so the
    messages the live loop read while waiting are read again with their stamps.
    After the last recorded cycle :attr:`exhausted` is set (the loop then stops). If the live
    loop was stopped while waiting (Ctrl-C, the plant exiting), it went on reading until it
    noticed; those messages are delivered too, up to ``end_ns()`` (the recorded time of the
    shutdown's first command, or None), since the shutdown's command time depends on them.
    """

    def __init__(self, clock, period_ns: int, stats, *, t_clock_ns, deadline_ns, overrun, link: ReplayLink,
                 end_ns=lambda: None):
        super().__init__(clock, period_ns, stats)
        self._t = [int(v) for v in t_clock_ns]
        self._dl = [int(v) for v in deadline_ns]
        self._ov = [bool(v) for v in overrun]
        self._k = 0
        self.link = link
        self.exhausted = not self._t
        self._end_ns = end_ns

    def start(self) -> Wake:
        if self.exhausted:
            return Wake(self.clock.now_ns(), self.clock.now_ns(), False, 0)
        self._k = 0
        return self._wake()

    def _wake(self) -> Wake:
        k = self._k
        self.link.next_cycle_ns = self._t[k]
        self._next = self._dl[k] or self._t[k]
        w = Wake(self._next, self._t[k], self._ov[k], 0)
        self.clock.set_ns(self._t[k])
        self.stats.record(w)
        return w

    def shift(self, delta_ns: int) -> None:
        if delta_ns:
            self.stats.shifts += 1  # the recorded cycle times already carry the live shifts

    def wait_next(self, idle=None) -> Wake:
        self._k += 1
        k = self._k
        if k >= len(self._t):
            self.exhausted = True
            end = self._end_ns()
            self.link.next_cycle_ns = end
            if end is not None and idle is not None:
                idle(end + NS_PER_S)  # reads everything stamped before the shutdown (then the clock is put back)
            self.link.next_cycle_ns = None
            return Wake(self.clock.now_ns(), self.clock.now_ns(), False, 0)
        self.link.next_cycle_ns = self._t[k]
        if idle is not None and not self._ov[k]:
            idle(self._dl[k] or self._t[k])
        return self._wake()


# ------------------------------------------------------------------ comparison


@dataclasses.dataclass
class Command:
    """A command message: its MAVLink id and payload bytes (what is compared), and where it came from.

    ``msg`` is decoded from ``packet`` only when needed (a difference to explain).
    """

    msgid: int
    payload: bytes
    packet: bytes
    stamp_ns: int
    cycle: int | None = None
    _msg: object = None

    @property
    def msg(self):
        if self._msg is None:
            self._msg = decode_record(self.packet)
        return self._msg


def _payload(packet: bytes) -> tuple[int, bytes]:
    if packet[0] == 0xFD:
        n = packet[1]
        return packet[7] | (packet[8] << 8) | (packet[9] << 16), bytes(packet[10:10 + n])
    n = packet[1]
    return packet[5], bytes(packet[6:6 + n])


def _fields(msg) -> list[tuple[str, object]]:
    out = []
    for name in msg.get_fieldnames():
        v = getattr(msg, name)
        if isinstance(v, (list, tuple)):
            out.extend((f"{name}[{i}]", x) for i, x in enumerate(v))
        else:
            out.append((name, v))
    return out


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _diff_fields(rec, rep, tolerance: float) -> tuple[list[tuple[str, object, object]], float]:
    """Fields that differ beyond ``tolerance`` and the largest numeric difference."""
    if rec.get_type() != rep.get_type():
        return [("type", rec.get_type(), rep.get_type())], math.inf
    bad, worst = [], 0.0
    for (name, a), (_, b) in zip(_fields(rec), _fields(rep)):
        if _num(a) and _num(b):
            if a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)):
                continue
            d = abs(float(a) - float(b))
            worst = max(worst, d if math.isfinite(d) else math.inf)
            if not d <= tolerance:
                bad.append((name, a, b))
        elif a != b:
            bad.append((name, a, b))
    return bad, worst


def _jsonable(v):
    if isinstance(v, bytes):
        return v.decode("latin1")
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def compare_commands(recorded: list[Command], replayed: list[Command], tolerance: float = 0.0,
                     complete: bool = True) -> dict:
    """``compared, identical, max_abs_diff, first_divergence`` (see the module docstring).

    A recording that is not ``complete`` (killed) is compared as far as it goes; otherwise a
    difference in the number of commands is a divergence at the first unmatched one.
    """
    n = min(len(recorded), len(replayed))
    identical = 0
    worst = 0.0
    first = None
    for i in range(n):
        a, b = recorded[i], replayed[i]
        if a.msgid == b.msgid and a.payload == b.payload:
            identical += 1
            continue
        bad, d = _diff_fields(a.msg, b.msg, tolerance)
        worst = max(worst, d)
        if not bad:
            identical += 1
            continue
        if first is None:
            name, x, y = bad[0]
            first = {"cycle": b.cycle, "command": i, "field": f"{a.msg.get_type()}.{name}",
                     "recorded": _jsonable(x), "replayed": _jsonable(y)}
    if first is None and complete and len(recorded) != len(replayed):
        extra = replayed[n] if len(replayed) > n else None
        first = {"cycle": extra.cycle if extra is not None else None, "command": n, "field": "count",
                 "recorded": len(recorded), "replayed": len(replayed)}
    return {"compared": n, "identical": identical, "max_abs_diff": worst if math.isfinite(worst) else None,
            "first_divergence": first, "recorded_commands": len(recorded), "replayed_commands": len(replayed)}


def compare_rows(recorded: dict, replayed: dict, tolerance: float = 0.0) -> dict:
    """Per-cycle rows, field by field (NaN equals NaN); the first row and field that differ."""
    n = min(len(recorded.get("t_clock", ())), len(replayed.get("t_clock", ())))
    if n == 0:
        return {"rows_compared": 0, "rows_identical": 0, "first_row_divergence": None}
    bad_rows = np.zeros(n, bool)
    first = None
    for name, b in replayed.items():
        if name in ROW_FIELDS_SKIPPED or name not in recorded:
            continue
        a = np.asarray(recorded[name][:n], float)
        c = np.asarray(b[:n], float)
        if a.shape != c.shape:
            continue
        same = (a == c) | (np.isnan(a) & np.isnan(c)) | (np.abs(a - c) <= tolerance)
        if same.ndim > 1:
            same = same.all(axis=1)
        if same.all():
            continue
        bad_rows |= ~same
        k = int(np.argmin(same))
        if first is None or k < first["cycle"]:
            first = {"cycle": k, "field": name, "recorded": a[k].tolist(), "replayed": c[k].tolist()}
    return {"rows_compared": n, "rows_identical": int(n - bad_rows.sum()), "first_row_divergence": first}


# ------------------------------------------------------------------ loading


def is_run_dir(path: str | Path) -> Path | None:
    """The run directory ``path`` is (or whose tlog it is), or None for a foreign log."""
    p = Path(path)
    d = p if p.is_dir() else p.parent
    return d if (d / CONFIG_NAME).is_file() and (d / TLOG_NAME).is_file() else None


def _decoded(path: Path):
    recs, st = read_tlog(path)
    return [(r, decode_record(r)) for r in recs], st


@dataclasses.dataclass
class ReplayResult:
    """What :func:`replay` returns: the result dict (``as_dict``), the replayed runner and the output dir."""

    result: dict
    runner: object
    out_dir: Path | None

    def as_dict(self) -> dict:
        return self.result


def _known_fields(cls, d: dict) -> dict:
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in d.items() if k in names}


def _route_for(config: dict, vehicle, replay_link):
    """The recorded run's output route (and for ``run``: safety monitor, operator gate) for the replayed Runner."""
    route = (config.get("route") or {}).get("output")
    if route is None:
        return {}
    try:
        if config.get("command") == "run":
            from autopilot.routes.options import build_live

            ns = argparse.Namespace(**config.get("options", {}))
            ns.signing_key = None  # the recorded packets are replayed as they are; nothing is checked
            ns.watchdog_timeout = None  # no wall-clock thread in a replay
            live = build_live(ns, vehicle, replay_link, open_can=False)  # a CAN run replays without a bus
            return {"route": live.route, "safety": live.safety, "operator": live.operator}
        from autopilot.routes import demo_plan

        return {"route": demo_plan(route, vehicle).route}
    except ImportError:
        return {}


def _out_writer(out_dir: Path | None, epoch_offset_us: int):
    if out_dir is None:
        return None
    out_dir.mkdir(parents=True, exist_ok=True)
    return TlogWriter(out_dir / TLOG_NAME, epoch_offset_us)


def default_out_dir(path: str | Path, root: str | Path = "runs") -> Path:
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    p = Path(path)
    return Path(root) / f"{stamp}-replay-{(p if p.is_dir() else p.parent if p.name == TLOG_NAME else p).stem}"


# ------------------------------------------------------------------ own runs


@dataclasses.dataclass
class _Recording:
    """A run directory of this autopilot, loaded for replay."""

    path: Path
    config: dict
    complete: bool
    scenario: object
    vehicle: object
    runner_config: object
    epoch_offset_us: int
    inbound: list  # (loop-clock ns, message), in file order
    recorded: list  # Command, in file order
    cycles: dict  # the recorded per-cycle arrays ({} if none)
    tlog_stats: object
    undecodable: int = 0
    bad_timestamps: int = 0

    def pipeline(self) -> ControlPipeline:
        p = self.config["pipeline"]
        return ControlPipeline(self.vehicle, self.scenario, p["controller"], float(p["dt"]),
                               actuators=p.get("actuators", "thrusters"), thrust_scale=p.get("thrust_scale", 1.0),
                               lag_compensation=p.get("lag_compensation", True),
                               anti_windup=p.get("anti_windup", "compensate"))


def _load_recording(rd: Path) -> _Recording:
    from autopilot.loop.runner import RunnerConfig

    config = json.loads((rd / CONFIG_NAME).read_text())
    recording = config.get("recording", {})
    sc_file = rd / (recording.get("scenario_file") or "scenario.toml")
    veh_file = rd / (recording.get("vehicle_file") or "vehicle.toml")
    sc = load_scenario(str(sc_file) if sc_file.is_file() else config["scenario"]["source"])
    veh = load_vehicle(str(veh_file) if veh_file.is_file() else config["vehicle"]["source"])
    rcfg = RunnerConfig(**_known_fields(RunnerConfig, config["runner"]))
    offset_us = int(recording.get("tlog_epoch_offset_us", 0))
    ours = (rcfg.system_id, rcfg.component_id)
    records, tstats = read_tlog(rd / TLOG_NAME)
    rec = _Recording(rd, config, (rd / SUMMARY_NAME).is_file(), sc, veh, rcfg, offset_us, [], [], {}, tstats)
    for r in records:
        stamp = (r.t_us - offset_us) * 1000
        if not 0 <= stamp < 1 << 62:  # a corrupt timestamp (the loop clock is monotonic since boot)
            rec.bad_timestamps += 1
            continue
        if _source(r.data) == ours:  # ours: compared as bytes, decoded only to explain a difference
            mid, pay = _payload(r.data)
            if _is_command_packet(mid, pay):
                rec.recorded.append(Command(mid, pay, r.data, stamp))
            continue
        m = decode_record(r)
        if m is None:
            rec.undecodable += 1
        else:
            rec.inbound.append((stamp, m))
    try:
        rec.cycles, _ = load_cycles(rd)
    except (FileNotFoundError, ValueError, OSError):
        rec.cycles = {}
    return rec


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
    if not rcfg.lockstep and len(rec_cycles.get("t_clock_ns", ())):
        t0 = min(t0, int(rec_cycles["t_clock_ns"][0])) if inbound else int(rec_cycles["t_clock_ns"][0])
    replayed: list[Command] = []

    def on_send(s: SentMessage) -> None:
        if writer is not None:
            writer.write(s.stamp_ns, s.packet)
        if is_command(s.msg):
            mid, pay = _payload(s.packet)
            replayed.append(Command(mid, pay, s.packet, s.stamp_ns, s.cycle, s.msg))

    if rcfg.lockstep:
        loop_clock = ReplayClock(0, pace=pacer)
        watchdog = ReplayClock(t0)
        link = ReplayLink(inbound, watchdog, *ours, on_send=on_send)
    else:
        loop_clock = ReplayClock(t0, pace=pacer)
        watchdog = loop_clock
        link = ReplayLink(inbound, loop_clock, *ours, on_send=on_send)
    extra = _route_for(config, veh, link)
    init = config.get("initial_thrust_N")
    runner = Runner(link, pipe, veh, rcfg, clock=loop_clock, watchdog=watchdog, console=None,
                    initial_thrust_N=None if init is None else np.array(init, float), **extra)
    link.cycle_of = lambda: runner.log.n - 1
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
        need = ("t_clock_ns", "deadline_ns", "overrun")
        if not all(k in rec_cycles for k in need) or len(rec_cycles["t_clock_ns"]) == 0:
            raise ValueError(f"{rd}: a realtime run needs its per-cycle log with {', '.join(need)} to replay")
        t_cyc = rec_cycles["t_clock_ns"]
        last_in = inbound[-1][0] if inbound else 0
        keep = len(t_cyc) if complete else int(np.searchsorted(t_cyc, last_in, side="right"))
        truncated = keep < len(t_cyc)

        def make_scheduler(clock, period_ns, stats):
            s = ReplayScheduler(clock, period_ns, stats, t_clock_ns=t_cyc[:keep],
                                deadline_ns=rec_cycles["deadline_ns"][:keep], overrun=rec_cycles["overrun"][:keep],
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
    result = {
        "source": "run", "path": str(rd), "mode": "lockstep" if rcfg.lockstep else "realtime",
        "cycles": runner.log.n, "recorded_cycles": len(rec_cycles.get("t_clock", ())),
        **cmp, **rows, "tolerance": tolerance, "complete": complete,
        "truncated": (not complete) or truncated, "undecodable": rec.undecodable,
        "tlog": rec.tlog_stats.as_dict(), "bad_timestamps": rec.bad_timestamps,
        "inbound": len(inbound), "inbound_left": link.remaining, "wall_s": wall, "sim_s": sim_s,
        "speed_x": sim_s / wall if wall > 0 else None, "loop_wall_s": loop_wall,
        "loop_speed_x": sim_s / loop_wall if loop_wall > 0 else None, "out_dir": str(out) if out else None,
    }
    _finish_out(out, writer, runner, result, config)
    return ReplayResult(result, runner, out)


def _copy_inbound(writer: TlogWriter, link: ReplayLink) -> None:
    """Wrap ``link.read`` so that every inbound message delivered is also written to ``writer``."""
    read = link.read

    def recording_read(max_datagrams: int = 1000):
        msgs = read(max_datagrams)
        if msgs:
            s = link.clock.now_ns()
            for m in msgs:
                writer.write(s, bytes(m.get_msgbuf()))
        return msgs

    link.read = recording_read


def _sim_span(runner) -> float:
    t = runner.log.arrays()["t_clock_ns"] if runner.log.n else np.zeros(0)
    return float(t[-1] - t[0]) / NS_PER_S + runner.dt if t.size else 0.0


def _finish_out(out: Path | None, writer, runner, result: dict, config: dict | None) -> None:
    if out is None:
        return
    writer.close()
    runner.log.save(out / "autopilot.npz", {"replay_of": result["path"], "runner": runner.summary()})
    if config is not None:
        write_json_atomic(out / CONFIG_NAME, {**config, "replay_of": result["path"]})
    write_json_atomic(out / "replay.json", result)


# ------------------------------------------------------------------ foreign logs


def replay_foreign(path: str | Path, scenario: str = "paper-helix", controller: str = "mlnn",
                   vehicle: str | None = None, rate_hz: float | None = None, speed: float | None = None,
                   out_dir: str | Path | None = None, system: int = 1, component: int = 1,
                   stale_periods: float = 1.5) -> ReplayResult:
    """Run the loop open-loop on someone else's tlog (see the module docstring)."""
    from autopilot.loop.runner import GROUPS, REQUIRED, Runner, RunnerConfig

    wall0 = time.perf_counter()
    path = Path(path)
    sc = load_scenario(scenario)
    veh = load_vehicle(vehicle or sc.vehicle)
    rate = float(rate_hz or sc.rate_hz)
    entries, tstats = _decoded(path)
    # Log time → replay clock: relative to the median timestamp (a corrupt first record cannot throw the
    # clock decades away); records more than three days from it are dropped and counted.
    t_mid = int(np.median([r.t_us for r, _ in entries])) if entries else 0
    base_us = t_mid - MAX_TS_JUMP_US
    kept = [(r, m) for r, m in entries if abs(r.t_us - t_mid) <= MAX_TS_JUMP_US]
    bad_time = len(entries) - len(kept)
    entries = kept
    audit = audit_inputs(((r.t_us * 1e-6, m, r.data) for r, m in entries), groups=GROUPS, required=REQUIRED,
                         vehicle=(system, component), rate_hz=rate, stale_periods=stale_periods)
    dead = set(audit.dead)
    inbound, excluded, others = [], 0, 0
    for r, m in entries:
        if m is None:
            continue
        if (m.get_srcSystem(), m.get_srcComponent()) != (system, component):
            others += 1
            continue
        if m.get_type() in dead:
            excluded += 1
            continue
        inbound.append(((r.t_us - base_us) * 1000, m))
    rcfg = RunnerConfig(rate_hz=rate, lockstep=False, vehicle_system=system, vehicle_component=component,
                        stale_periods=stale_periods, staleness_s=dict(audit.staleness_s), ref_origin="start",
                        align_to_frames=False, recover=True)
    pipe = ControlPipeline(veh, sc, controller, 1.0 / rate, actuators="thrusters")
    out = Path(out_dir) if out_dir is not None else None
    writer = _out_writer(out, base_us)
    n_commands = 0

    def on_send(s: SentMessage) -> None:
        nonlocal n_commands
        if writer is not None:
            writer.write(s.stamp_ns, s.packet)
        n_commands += is_command(s.msg)

    origin_ns = inbound[0][0] if inbound else MAX_TS_JUMP_US * 1000
    t_origin = origin_ns / NS_PER_S
    clock = ReplayClock(origin_ns, pace=Pacer(speed) if speed else None)
    link = ReplayLink(inbound, clock, rcfg.system_id, rcfg.component_id, on_send=on_send)
    runner = Runner(link, pipe, veh, rcfg, clock=clock, watchdog=clock, console=None)
    link.cycle_of = lambda: runner.log.n - 1
    if writer is not None:
        _copy_inbound(writer, link)
    runner.run(stop_when=lambda: link.exhausted)
    wall = time.perf_counter() - wall0
    cyc = runner.log.arrays()
    modes = cyc["mode"]
    n = int(modes.size)
    findings = list(audit.findings)
    with open(path, "rb") as f:
        head = f.read(2)
    if head == b"\xa3\x95" or path.suffix.lower() == ".bin":  # DataFlash record header
        findings.insert(0, {"code": "not_a_tlog", "text": "an ArduPilot DataFlash log (.BIN), not a MAVLink tlog: "
                                                         "replay reads tlogs only"})
    loop = {"cycles": n, "active_fraction": float(np.mean(modes == 1)) if n else 0.0,
            "wait_fraction": float(np.mean(modes == 0)) if n else 0.0,
            "failsafe_fraction": float(np.mean(modes == 2)) if n else 0.0,
            "stepped_cycles": int(np.sum(cyc["stepped"])) if n else 0,
            "transitions": [{"t_s": t - t_origin, "text": text} for t, text in runner.events],
            "counters": dict(runner.counters)}
    if n and loop["active_fraction"] == 0.0:
        findings.append({"code": "never_active", "text": "the loop never went ACTIVE: it would have commanded "
                                                        "neutral throughout (" + _why_waiting(runner) + ")"})
    stale = [e for e in loop["transitions"] if e["text"].startswith("FAILSAFE")]
    if stale:
        findings.append({"code": "stale_input", "count": len(stale),
                         "text": f"FAILSAFE {'once' if len(stale) == 1 else f'{len(stale)} times'}: "
                                 + "; ".join(e["text"].removeprefix("FAILSAFE: ") for e in stale[:3])
                                 + ("; …" if len(stale) > 3 else "")})
    sim_s = _sim_span(runner)
    result = {
        "source": "foreign", "path": str(path), "mode": "open-loop", "cycles": n,
        "compared": 0, "identical": 0, "max_abs_diff": None, "first_divergence": None,
        "vehicle_ids": [system, component], "scenario": sc.name, "controller": controller, "rate_hz": rate,
        "packets": audit.packets, "undecodable": audit.undecodable, "tlog": tstats.as_dict(),
        "bad_timestamps": bad_time,
        "from_vehicle": len(inbound) + excluded, "from_others": others, "excluded": excluded,
        "missing_inputs": [f["input"] for f in findings if f["code"] == "missing_input"],
        "dead_sensors": audit.dead, "findings": findings, "inputs": audit.as_dict(), "loop": loop,
        "commands": n_commands, "wall_s": wall, "sim_s": sim_s,
        "speed_x": sim_s / wall if wall > 0 else None, "out_dir": str(out) if out else None,
    }
    _finish_out(out, writer, runner, result, None)
    return ReplayResult(result, runner, out)


def _why_waiting(runner) -> str:
    missing = runner.hold.missing(runner.clock.now_ns() / NS_PER_S)
    return "missing " + ", ".join(missing) if missing else "inputs never all fresh at once"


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
    if r["source"] == "run" and (r["first_divergence"] is not None or r["first_row_divergence"] is not None):
        return 1
    return 0
