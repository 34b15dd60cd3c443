"""A run directory of this autopilot, loaded for ``autopilot replay``.

:func:`is_run_dir` tells a run directory (or its tlog) from a foreign log;
:func:`_load_recording` reads ``config.json``, the copied ``scenario.toml`` /
``vehicle.toml``, the tlog (inbound messages decoded, our own commands kept as
bytes) and the per-cycle log into a :class:`_Recording`; :func:`_route_for`
rebuilds the run's output route (and for ``run`` its safety monitor and operator
gate) for the replayed Runner. The replay itself: :mod:`autopilot.replay.run`.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from auv.config import load_scenario, load_vehicle
from auv.wire.mavlink import mavlink2
from autopilot.logs.cycle_log import load_cycles
from autopilot.logs.recorder import CONFIG_NAME, GCS_TLOG_NAME, SUMMARY_NAME, TLOG_NAME
from autopilot.logs.tlog import decode_record, packet_header, read_tlog_all, whole_xz_path
from autopilot.loop.timing import initial_timing
from autopilot.pipeline import ControlPipeline
from autopilot.replay.compare import Command, _is_command_packet

__all__ = ["is_run_dir"]


def is_run_dir(path: str | Path) -> Path | None:
    """The run directory ``path`` is (or whose tlog it is), or None for a foreign log.

    A finished long run keeps its tlog as ``mavlink.tlog.xz`` only (:mod:`autopilot.logs.tlog`).
    """
    p = Path(path)
    d = p if p.is_dir() else p.parent
    has_tlog = (d / TLOG_NAME).is_file() or whole_xz_path(d / TLOG_NAME).is_file()
    return d if (d / CONFIG_NAME).is_file() and has_tlog else None


def _known_fields(cls, d: dict) -> dict:
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in d.items() if k in names}


def _route_for(config: dict, vehicle, replay_link, pipeline=None, run_dir: Path | None = None):
    """The recorded run's output route (and for ``run``: safety monitor, operator gate, and the ground-station
    component of a run that had one, made from the same options and files) for the replayed Runner."""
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
            out = {"route": live.route, "safety": live.safety, "operator": live.operator}
            if "gcs" in config.get("options", {}) and pipeline is not None:  # recorded since the component exists
                from autopilot.gcs.build import build_component

                out["gcs"] = build_component(ns, vehicle, pipeline, live.safety, live.operator,
                                             (ns.system_id, ns.component_id), via_gcs_link=bool(ns.gcs),
                                             run_dir=run_dir)  # AUTOPILOT_VERSION is not compared
            return out
        from autopilot.routes.registry import demo_plan

        out = {"route": demo_plan(route, vehicle).route}
        demo = config.get("options", {})
        if demo.get("mission") and pipeline is not None:  # demo --mission: the same component, the same file
            from autopilot.gcs.build import build_component

            out["gcs"] = build_component({"mission": demo["mission"], "home": demo.get("home"), "auto": True},
                                         vehicle, pipeline, None, None, (255, 191), run_dir=run_dir)
        return out
    except ImportError:
        return {}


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
    recorded_gcs: list = dataclasses.field(default_factory=list)  # (msgid, payload) we sent on --gcs

    def pipeline(self) -> ControlPipeline:
        p = self.config["pipeline"]
        sc = self.scenario
        if p.get("delay_compensation_s") is not None:  # a fixed horizon (recorded as None when measured)
            sc = sc.with_delay_compensation(float(p["delay_compensation_s"]))
        if p.get("gain_schedule") is not None:
            sc = dataclasses.replace(sc, gain_schedule=p["gain_schedule"])
        elif "delay_compensation_s" in p:  # a run recorded before the schedule existed flew the gains as they were
            sc = dataclasses.replace(sc, gain_schedule="off")
        return ControlPipeline(self.vehicle, sc, p["controller"], float(p["dt"]),
                               actuators=p.get("actuators", "thrusters"), thrust_scale=p.get("thrust_scale", 1.0),
                               lag_compensation=p.get("lag_compensation", True),
                               anti_windup=p.get("anti_windup", "compensate"),
                               check_gains="gain_schedule" in p, reference=p.get("reference", "scenario"),
                               engine=p.get("engine", "reference"), **initial_timing(self.runner_config, sc))


GCS_NOT_COMPARED = frozenset(getattr(mavlink2, f"MAVLINK_MSG_ID_{k}") for k in
                              ("HEARTBEAT", "STATUSTEXT", "AUTOPILOT_VERSION"))
"""Messages to the ground station that replay does not compare: the heartbeat and texts are paced by the
wall clock in lockstep, the version is the installed package's."""


def _load_recording(rd: Path) -> _Recording:
    from autopilot.loop.settings import RunnerConfig

    config = json.loads((rd / CONFIG_NAME).read_text())
    recording = config.get("recording", {})
    sc_file = rd / (recording.get("scenario_file") or "scenario.toml")
    veh_file = rd / (recording.get("vehicle_file") or "vehicle.toml")
    sc = load_scenario(str(sc_file) if sc_file.is_file() else config["scenario"]["source"])
    veh = load_vehicle(str(veh_file) if veh_file.is_file() else config["vehicle"]["source"])
    runner = dict(config["runner"])
    if "stale_spread_max_s" not in runner:  # recorded before the limits allowed for the arrival spread
        runner.update(stale_spread_floor_s=0.0, stale_spread_max_s=0.0)
    rcfg = RunnerConfig(**_known_fields(RunnerConfig, runner))
    offset_us = int(recording.get("tlog_epoch_offset_us", 0))
    ours = (rcfg.system_id, rcfg.component_id)
    records, tstats = read_tlog_all(rd / TLOG_NAME)  # every segment (a long run), else the one file
    rec = _Recording(rd, config, (rd / SUMMARY_NAME).is_file(), sc, veh, rcfg, offset_us, [], [], {}, tstats)
    for r in records:
        stamp = (r.t_us - offset_us) * 1000
        if not 0 <= stamp < 1 << 62:  # a corrupt timestamp (the loop clock is monotonic since boot)
            rec.bad_timestamps += 1
            continue
        h = packet_header(r.data)
        if (h.src_system, h.src_component) == ours:  # ours: compared as bytes, decoded only to explain a difference
            pay = h.payload(r.data)
            if _is_command_packet(h.msgid, pay):
                rec.recorded.append(Command(h.msgid, pay, r.data, stamp))
            continue
        m = decode_record(r)
        if m is None:
            rec.undecodable += 1
        else:
            rec.inbound.append((stamp, m))
    gcs_tlog = rd / GCS_TLOG_NAME
    if gcs_tlog.is_file():  # the ground station's own endpoint (run --gcs): marked, merged in time order
        from autopilot.io.dual_link import mark_gcs

        extra = []
        for r in read_tlog_all(gcs_tlog)[0]:
            stamp = (r.t_us - offset_us) * 1000
            h = packet_header(r.data)
            if not 0 <= stamp < 1 << 62:
                continue
            if (h.src_system, h.src_component) == ours:  # what we told the ground station: compared by replay
                if h.msgid not in GCS_NOT_COMPARED:
                    rec.recorded_gcs.append((h.msgid, bytes(h.payload(r.data))))
                continue
            m = decode_record(r)
            if m is None:
                rec.undecodable += 1
                continue
            mark_gcs(m)
            extra.append((stamp, m))
        if extra:  # stable: at the same stamp the vehicle link's messages first, as the live read returned them
            rec.inbound = sorted(rec.inbound + extra, key=lambda sm: sm[0])
    try:
        rec.cycles, _ = load_cycles(rd)
    except (FileNotFoundError, ValueError, OSError):
        rec.cycles = {}
    return rec
