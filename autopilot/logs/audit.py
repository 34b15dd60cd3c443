"""What a MAVLink log offers the loop: per input, which messages, how often, with what gaps; dead sensors.

Used on foreign logs (someone else's vehicle) before replaying them open-loop
(:mod:`autopilot.replay.run`). Pure: decoded messages and their log times in, an
:class:`InputAudit` out. The input groups are the runner's
(:data:`autopilot.loop.settings.GROUPS`: attitude, position, rates, depth). Rates,
gaps, all-zero sensors and lost sequence numbers are judged by
:mod:`autopilot.logs.streams` (as ``autopilot check`` judges a live vehicle's
streams); what they mean for a replay is decided here.

Findings (``code``, human ``text``):

``missing_input``   a required group has no message at all from the vehicle (e.g. no LOCAL_POSITION_NED)
``dead_sensor``     a message kind whose sensor fields are all exactly zero (e.g. ArduSub's SCALED_IMU2
                    gyro): it is left out of the replay (a zero body rate would be believed)
``partial_input``   the group's best message covers a part of the log only, or stops for long gaps
``slow_input``      the best message comes slower than the loop rate (the staleness limit is raised)
``undecodable``     packets that do not decode (bad CRC or length, unknown message id)
``log_gap``         no packet at all for a long time
``sequence_gaps``   missing MAVLink sequence numbers from the vehicle (lost packets)
``reboot``          the vehicle's boot time goes backwards
``mavlink1``        MAVLink 1 packets among MAVLink 2
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.logs.streams import SENSOR_FIELDS, StreamMonitor, silences
from autopilot.logs.tlog import packet_header

__all__ = ["InputAudit", "audit_inputs"]

LOG_GAP_S = 2.0  #: a silence this long in the whole log is a finding
PARTIAL_GAP_PERIODS = 10.0  #: a gap this many median intervals long makes an input partial
PARTIAL_COVERAGE = 0.9  #: fraction of the log span an input must cover


@dataclass
class InputAudit:
    """The audit of one log (see the module docstring); ``kinds``: message kind →
    :class:`autopilot.logs.streams.KindStats` of the vehicle's inputs."""

    span_s: float
    packets: int
    undecodable: int
    by_source: dict
    kinds: dict
    groups: dict
    dead: list
    findings: list = field(default_factory=list)
    staleness_s: dict = field(default_factory=dict)

    def codes(self) -> set[str]:
        return {f["code"] for f in self.findings}

    def as_dict(self) -> dict:
        return {"span_s": self.span_s, "packets": self.packets, "undecodable": self.undecodable,
                "by_source": self.by_source, "kinds": {k: v.as_dict() for k, v in self.kinds.items()},
                "groups": self.groups, "dead_sensors": self.dead, "staleness_s": self.staleness_s,
                "findings": self.findings}


def audit_inputs(entries, *, groups: dict, required: tuple, vehicle: tuple[int, int] = (1, 1),
                 rate_hz: float = 100.0, stale_periods: float = 1.5) -> InputAudit:
    """Audit decoded log entries.

    Parameters
    ----------
    entries : iterable of ``(t_s, msg_or_None, packet)``: log time (s), the decoded message (None if the
        packet did not decode) and the raw packet bytes.
    groups, required : input groups (name → kinds, most preferred first) and the required ones.
    vehicle : (system, component) of the vehicle; everything else is counted by source only.
    rate_hz, stale_periods : the loop's rate and default staleness (for the staleness limits).
    """
    wanted = {k for kinds in groups.values() for k in kinds}
    streams = StreamMonitor()  # the vehicle's messages (rates, gaps, all-zero sensors, lost sequence numbers)
    arrivals: list[float] = []  # every packet's time, decoded or not (silences of the whole log)
    by_source: dict[str, int] = {}
    packets = undecodable = v1 = 0
    boot_prev: float | None = None
    reboots: list[float] = []
    for t, m, packet in entries:
        packets += 1
        arrivals.append(t)
        if m is None:
            undecodable += 1
            continue
        src = (m.get_srcSystem(), m.get_srcComponent())
        key = f"{src[0]}/{src[1]}"
        by_source[key] = by_source.get(key, 0) + 1
        if packet_header(packet).version == 1:
            v1 += 1
        if src != vehicle:
            continue
        streams.take(t, m)
        if m.get_type() == "ATTITUDE":
            boot = m.time_boot_ms * 1e-3
            if boot_prev is not None and boot < boot_prev - 1.0:
                reboots.append(t)
            boot_prev = boot
    t0 = arrivals[0] if arrivals else 0.0
    span = (max(arrivals) - t0) if arrivals else 0.0
    gaps = silences(arrivals, LOG_GAP_S)
    lost = streams.lost.get(vehicle, 0)
    kinds = {k: streams.stats(k, t0) for k in streams.times if k in wanted}
    dead = sorted(k for k, s in kinds.items() if s.all_zero)
    findings: list[dict] = []
    group_info: dict = {}
    staleness: dict = {}
    for g, members in groups.items():
        present = [k for k in members if k in kinds]
        usable = [k for k in present if k not in dead]
        best = usable[0] if usable else None
        info = {"present": present, "usable": usable, "best": best}
        if best is None:
            info["status"] = "missing"
            if g in required:
                what = " or ".join(members) if len(members) <= 2 else ", ".join(members)
                extra = f" (only all-zero {', '.join(present)})" if present else ""
                findings.append({"code": "missing_input", "input": g, "messages": list(members),
                                 "text": f"{g}: no {what} from {vehicle[0]}/{vehicle[1]}{extra}"})
        else:
            s = kinds[best]
            cover = (s.last_s - s.first_s) / span if span > 0 else 1.0
            partial = cover < PARTIAL_COVERAGE or (
                math.isfinite(s.max_gap_s) and s.max_gap_s > PARTIAL_GAP_PERIODS * s.median_dt_s)
            info["status"] = "partial" if partial else "ok"
            if partial and g in required:
                where = (f"only from {s.first_s:.1f} to {s.last_s:.1f} s of {span:.1f} s, "
                         if cover < PARTIAL_COVERAGE else "")
                findings.append({"code": "partial_input", "input": g, "message": best, "first_s": s.first_s,
                                 "last_s": s.last_s, "max_gap_s": s.max_gap_s,
                                 "text": f"{g}: {best} {where}gaps up to {s.max_gap_s:.1f} s "
                                         f"(every {s.median_dt_s:.2f} s otherwise)"})
            limit = stale_periods / rate_hz
            if math.isfinite(s.median_dt_s) and 2.5 * s.median_dt_s > limit:
                staleness[g] = min(5.0, 2.5 * s.median_dt_s)
                if g in required:
                    findings.append({"code": "slow_input", "input": g, "message": best,
                                     "text": f"{g}: {best} at {s.rate_hz:.1f} Hz (loop {rate_hz:g} Hz): "
                                             f"staleness limit raised to {staleness[g]:.2f} s"})
        group_info[g] = info
    for k in dead:
        findings.append({"code": "dead_sensor", "message": k,
                         "text": f"{k}: all {kinds[k].count} readings of {', '.join(SENSOR_FIELDS[k])} are zero; "
                                 "left out of the replay"})
    if undecodable:
        findings.append({"code": "undecodable", "count": undecodable,
                         "text": f"{undecodable} of {packets} packets do not decode (bad CRC or length, "
                                 "unknown message)"})
    for a, b in gaps:
        findings.append({"code": "log_gap", "from_s": a - t0, "to_s": b - t0,
                         "text": f"no packet for {b - a:.1f} s (at {a - t0:.1f} s)"})
    if lost:
        findings.append({"code": "sequence_gaps", "count": lost,
                         "text": f"{lost} sequence numbers missing from {vehicle[0]}/{vehicle[1]} (lost packets)"})
    for t in reboots:
        findings.append({"code": "reboot", "at_s": t - t0, "text": f"the vehicle rebooted at {t - t0:.1f} s"})
    if v1 and v1 < packets - undecodable:
        findings.append({"code": "mavlink1", "count": v1, "text": f"{v1} MAVLink 1 packets"})
    return InputAudit(span_s=span, packets=packets, undecodable=undecodable, by_source=by_source, kinds=kinds,
                      groups=group_info, dead=dead, findings=findings, staleness_s=staleness)
