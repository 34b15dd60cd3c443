"""``autopilot replay`` of a foreign tlog (someone else's vehicle): the loop open-loop on its messages.

:func:`replay_foreign` runs the loop (realtime mode, simulated clock, 1/1 only,
reference from the first ACTIVE cycle) on the vehicle's messages at their log
times and writes what it would have commanded;
:func:`autopilot.logs.audit.audit_inputs` reports missing, partial, slow and
all-zero inputs and undecodable packets, and all-zero sensors are left out. It
never raises on the log's content (an ArduPilot DataFlash ``.BIN`` is recognised
and reported, not replayed). The result and output files:
:mod:`autopilot.replay.run`.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from auv.config import load_scenario, load_vehicle
from autopilot.replay.link import Pacer, ReplayClock, ReplayLink, SentMessage
from autopilot.logs.audit import audit_inputs
from autopilot.logs.tlog import MAX_TS_JUMP_US, decode_record, read_tlog
from autopilot.loop.clock import NS_PER_S
from autopilot.pipeline import ControlPipeline
from autopilot.replay.compare import is_command
from autopilot.replay.output import ReplayResult, _copy_inbound, _finish_out, _out_writer, _sim_span

__all__ = ["replay_foreign"]


def _decoded(path: Path):
    recs, st = read_tlog(path)
    return [(r, decode_record(r)) for r in recs], st


def replay_foreign(path: str | Path, scenario: str = "paper-helix", controller: str = "mlnn",
                   vehicle: str | None = None, rate_hz: float | None = None, speed: float | None = None,
                   out_dir: str | Path | None = None, system: int = 1, component: int = 1,
                   stale_periods: float = 1.5) -> ReplayResult:
    """Run the loop open-loop on someone else's tlog (see :mod:`autopilot.replay.run`)."""
    from autopilot.loop.settings import GROUPS, REQUIRED, RunnerConfig
    from autopilot.loop.runner import Runner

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
