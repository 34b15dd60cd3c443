"""``autopilot check --output can --can CHANNEL``: listen to the CAN bus and report on the ESCs.

Passive: nothing is sent (no RawCommand, not even our NodeStatus) for ``--listen``
seconds. Reported per thruster of the vehicle file: whether its ESC (``esc_index``)
publishes ``esc.Status``, from which node, at what rate, with its voltage, rpm and
error count. Findings:

* ERROR: an ESC index with no ``esc.Status`` (not powered, another ESC index
  configured, telemetry off, wrong bit rate): the loop would fly without knowing it.
* UNSAFE: another node sends ``esc.RawCommand`` (the flight controller, or a second
  autopilot, drives ESCs on this bus: our commands would fight its commands); an ESC
  that turns while nobody commands it.
* WARN: malformed frames on the bus; a status rate under 10 Hz.
"""
from __future__ import annotations

import time
from collections import Counter, defaultdict
from typing import Callable

from auv.wire.dronecan_esc import RAW_COMMAND_DTID, parse_can_id
from auv.wire.can_transport import CanLinkError
from autopilot.routes.base import ERROR, OK, UNSAFE, WARN, Finding

__all__ = ["check_can_bus"]

SPINNING_RPM = 100  #: an uncommanded ESC reporting more than this is turning


def check_can_bus(output, listen_s: float = 2.0, clock: Callable[[], float] = time.monotonic,
                  sleep: Callable[[float], None] = time.sleep) -> tuple[dict, list[Finding]]:
    """Listen on ``output``'s bus (a :class:`~autopilot.io.can_output.CanThrusterOutput`) for ``listen_s``.

    Returns ``(report, findings)``: ``report`` has ``escs`` (per thruster: esc_index, node, status_hz,
    voltage_V, rpm, error_count or None when silent), ``raw_command_sources`` (node id → transfers seen),
    ``errors`` (malformed frames) and ``listen_s``.
    """
    raw_sources: Counter = Counter()
    counts: defaultdict = defaultdict(int)

    def frame_log(msg, now_s):
        if msg.is_extended_id and not (msg.is_remote_frame or msg.is_error_frame):
            cid = parse_can_id(msg.arbitration_id)
            last_frame = bool(msg.data) and bool(msg.data[-1] & 0x40)  # DroneCAN tail byte: end of transfer
            if not cid.service and cid.data_type_id == RAW_COMMAND_DTID and last_frame:
                raw_sources[cid.source_node_id] += 1

    output.frame_log = frame_log
    findings: list[Finding] = []
    t0 = clock()
    try:
        while clock() - t0 < listen_s:
            for st in output.poll(clock() - t0):
                counts[st.esc_index] += 1
            sleep(0.005)
    except CanLinkError as exc:
        findings.append(Finding(ERROR, "CAN bus", str(exc)))
    finally:
        output.frame_log = None
    span = max(clock() - t0, 1e-9)
    escs = []
    for t in output.thrusters:
        tel = output.esc.get(t.esc_index)
        row = {"thruster": t.name, "esc_index": t.esc_index, "node": None, "status_hz": 0.0, "voltage_V": None,
               "rpm": None, "error_count": None}
        if tel is None:
            findings.append(Finding(ERROR, f"ESC {t.esc_index} ({t.name})",
                                    f"no esc.Status in {listen_s:g} s: not powered, another ESC index set, telemetry "
                                    "off, or another bit rate"))
        else:
            s = tel.status
            row.update(node=tel.node_id, status_hz=counts[t.esc_index] / span, voltage_V=s.voltage_V, rpm=s.rpm,
                       error_count=s.error_count)
            text = (f"node {tel.node_id}, {row['status_hz']:.0f} Hz, {s.voltage_V:.1f} V, {s.rpm} rpm, "
                    f"error count {s.error_count}")
            if abs(s.rpm) > SPINNING_RPM and not raw_sources:
                findings.append(Finding(UNSAFE, f"ESC {t.esc_index} ({t.name})", f"turning with no command on the bus: {text}"))
            elif row["status_hz"] < 10.0:
                findings.append(Finding(WARN, f"ESC {t.esc_index} ({t.name})", f"esc.Status under 10 Hz: {text}"))
            else:
                findings.append(Finding(OK, f"ESC {t.esc_index} ({t.name})", text))
        escs.append(row)
    for node, n in sorted(raw_sources.items()):
        findings.append(Finding(UNSAFE, "esc.RawCommand", f"node {node} sends ESC commands ({n} in {span:.1f} s): "
                                                          "another controller drives ESCs on this bus"))
    if output.stats.errors:
        findings.append(Finding(WARN, "CAN frames", f"{output.stats.errors} malformed frames or transfers "
                                                    f"({dict(output.stats.drops)})"))
    report = {"listen_s": round(span, 3), "escs": escs, "raw_command_sources": dict(raw_sources),
              "errors": output.stats.errors}
    return report, findings
