"""What ``autopilot replay`` compares: which outbound messages are commands, and how commands and rows compare.

A command is every outbound message but heartbeats, status texts, stream and
parameter requests, time sync and acks (:data:`HOUSEKEEPING`) and the
COMMAND_LONG / COMMAND_INT that set message intervals or request a message
(:func:`is_command`; :func:`_is_command_packet` decides it from the raw packet).
Recorded and replayed :class:`Command` s are compared in order, payload byte for
payload byte, else field by field within a tolerance
(:func:`compare_commands`); the per-cycle rows field by field, NaN equal to NaN,
:data:`ROW_FIELDS_SKIPPED` left out (:func:`compare_rows`). The replay itself:
:mod:`autopilot.replay.run`.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from auv.wire.mavlink import mavlink2
from autopilot.logs.cycle_log import ESC_FIELDS
from autopilot.logs.tlog import decode_record

__all__ = ["HOUSEKEEPING", "ROW_FIELDS_SKIPPED", "is_command", "Command", "compare_commands", "compare_rows"]

HOUSEKEEPING = {"HEARTBEAT", "STATUSTEXT", "REQUEST_DATA_STREAM", "TIMESYNC", "SYSTEM_TIME", "PARAM_REQUEST_READ",
                "PARAM_REQUEST_LIST", "COMMAND_ACK"}
_HOUSEKEEPING_COMMANDS = {mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(mavlink2, "MAV_CMD_REQUEST_MESSAGE", 512)}
ROW_FIELDS_SKIPPED = ("jitter_us", "compute_us") + ESC_FIELDS
"""Per-cycle fields that measure the machine, not the loop, and the CAN ESCs' telemetry (an input replay
does not have: a CAN run replays without a bus): not compared."""


def is_command(msg) -> bool:
    """True for the outbound messages replay compares (see :mod:`autopilot.replay.run`)."""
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
    """``compared, identical, max_abs_diff, first_divergence`` (see :mod:`autopilot.replay.run`).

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
    """Per-cycle rows, field by field (NaN equals NaN); the first cycle and field that differ.

    ``recorded`` holds the rows the recording logged, each at its ``cycle``
    (:func:`autopilot.logs.cycle_log.load_cycles`; every cycle when it has no ``cycle``);
    ``replayed`` a row for every cycle (the replay's unbounded log). Each recorded row
    is compared with the replayed row of its cycle, as far as the replay went.
    """
    n_rec = len(recorded.get("t_clock", ()))
    n_rep = len(replayed.get("t_clock", ()))
    at = np.asarray(recorded["cycle"], np.int64) if "cycle" in recorded else np.arange(n_rec)
    sel = np.nonzero(at < n_rep)[0]
    n = int(sel.size)
    if n == 0:
        return {"rows_compared": 0, "rows_identical": 0, "first_row_divergence": None}
    cyc = at[sel]
    bad_rows = np.zeros(n, bool)
    first = None
    for name, b in replayed.items():
        if name in ROW_FIELDS_SKIPPED or name not in recorded:
            continue
        a = np.asarray(recorded[name], float)[sel]
        c = np.asarray(b, float)[cyc]
        if a.shape != c.shape:
            continue
        same = (a == c) | (np.isnan(a) & np.isnan(c)) | (np.abs(a - c) <= tolerance)
        if same.ndim > 1:
            same = same.all(axis=1)
        if same.all():
            continue
        bad_rows |= ~same
        k = int(np.argmin(same))
        if first is None or int(cyc[k]) < first["cycle"]:
            first = {"cycle": int(cyc[k]), "field": name, "recorded": a[k].tolist(), "replayed": c[k].tolist()}
    return {"rows_compared": n, "rows_identical": int(n - bad_rows.sum()), "first_row_divergence": first}
