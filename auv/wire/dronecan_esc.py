"""DroneCAN ESC messages ↔ python-can frames: pure encode/decode (no I/O, no clock).

Shared by the autopilot's CAN output (:mod:`autopilot.io.can_output`) and the
plant's emulated ESCs (:mod:`hil_plant.link.can_escs`), so both sides agree on every
id, scale and sign by construction. The payloads are packed and unpacked by the
``dronecan`` package; this module adds the checks a receiver needs on untrusted
frames (tail bytes, toggle, CRC, payload length) and time-aware reassembly with
the time passed in.

What goes on the wire (DroneCAN = UAVCAN v0 on classic CAN 2.0B, 29-bit ids)
--------------------------------------------------------------------------
CAN id of a message frame::

    bits 28..24  priority (0 = highest, 31 = lowest)
    bits 23..8   data type id (DTID)
    bit  7       service_not_message (0 for messages)
    bits 6..0    source node id (1..127; 0 = anonymous)

Tail byte (the last data byte of every frame)::

    bit 7 start of transfer | bit 6 end of transfer | bit 5 toggle | bits 4..0 transfer id

A payload of at most 7 bytes is a single frame (SOT = EOT = 1, toggle 0, no CRC).
A longer one is sent as frames of 7 payload bytes + tail (all but the last full,
8 bytes), the first two payload bytes being the transfer CRC (CRC-16-CCITT,
little-endian, seeded with the CRC of the data type's 64-bit signature); the
toggle bit starts at 0 and alternates. A wrong signature therefore shows up as a
CRC mismatch (a single-frame transfer carries no CRC and cannot be checked).

======================================  =====  ==============================================  ===============
type                                    DTID   payload                                         frames
======================================  =====  ==============================================  ===============
``uavcan.equipment.esc.RawCommand``     1030   ``int14[<=20] cmd``, tail-array optimised: the   6 cmd → 11 B → 2
                                               length is implied by the payload size,
                                               ``ceil(14 n / 8)`` bytes
``uavcan.equipment.esc.Status``         1034   error_count u32, voltage/current/temperature     14 B → 3
                                               f16 (V, A, K), rpm i18, power_rating_pct u7,
                                               esc_index u5
``uavcan.protocol.NodeStatus``          341    uptime_sec u32, health u2, mode u3, sub_mode     7 B → 1
                                               u3, vendor_specific_status_code u16
======================================  =====  ==============================================  ===============

RawCommand semantics (reversible ESCs, as the thruster curves in
:mod:`mixers.curves` define them): ``cmd[esc_index]`` in [-8191, 8191] (the DSDL
admits −8192), 0 = stop, positive = forward thrust; ``u = cmd / 8191``.

Priorities (libcanard's names): RawCommand :data:`PRIORITY_ESC_COMMAND` = 8
("high"; ESC commands must win arbitration), esc.Status and NodeStatus
:data:`PRIORITY_ESC_STATUS` / :data:`PRIORITY_NODE_STATUS` = 24 ("low").

Node ids (defaults shared by both sides): the autopilot is
:data:`DEFAULT_AUTOPILOT_NODE_ID` = 10; the ESC driving ``esc_index`` i is node
``DEFAULT_ESC_NODE_ID_BASE + i`` (20..25 for six thrusters).

Receiving
---------
:func:`parse_can_id` splits an arbitration id (cheap: call it first and drop
traffic you do not want before reassembly). :class:`Reassembler` turns frames
into :class:`Transfer` records; it raises :class:`FrameRejected` with a short
``reason`` (see :data:`REJECT_REASONS`) for anything malformed, so the caller can
count it and carry on. Both sides' receivers count alike: :meth:`Reassembler.receive`
hands every rejection and eviction to a callback instead of raising, and
:func:`count_drop` counts a reason as ignored (:data:`IGNORED_REASONS`) or as an error.
"""
from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Any, Callable, Sequence, Union

import can
import dronecan
from dronecan.dsdl.common import crc16_from_bytes
from dronecan.transport import Frame as _DcFrame
from dronecan.transport import Transfer as _DcTransfer
from dronecan.transport import TransferError as _DcTransferError

__all__ = [
    "CodecError", "FrameRejected", "REJECT_REASONS", "IGNORED_REASONS", "count_drop",
    "RAW_COMMAND_DTID", "ESC_STATUS_DTID", "NODE_STATUS_DTID",
    "RAW_COMMAND_MAX_LEN", "RAW_MIN", "RAW_MAX",
    "PRIORITY_ESC_COMMAND", "PRIORITY_ESC_STATUS", "PRIORITY_NODE_STATUS",
    "DEFAULT_AUTOPILOT_NODE_ID", "DEFAULT_ESC_NODE_ID_BASE",
    "HEALTH_OK", "HEALTH_WARNING", "HEALTH_ERROR", "HEALTH_CRITICAL",
    "MODE_OPERATIONAL", "MODE_INITIALIZATION", "MODE_MAINTENANCE", "MODE_OFFLINE",
    "CanId", "RawCommand", "EscStatus", "NodeStatus", "Transfer",
    "parse_can_id", "encode_raw_command", "encode_esc_status", "encode_node_status",
    "raw_command_payload_len", "TransferIdCounter", "Reassembler",
]

RAW_COMMAND_DTID = 1030  #: uavcan.equipment.esc.RawCommand
ESC_STATUS_DTID = 1034  #: uavcan.equipment.esc.Status
NODE_STATUS_DTID = 341  #: uavcan.protocol.NodeStatus

RAW_COMMAND_MAX_LEN = 20  #: int14[<=20]
RAW_MIN, RAW_MAX = -8192, 8191  #: int14 range (the project commands ±8191)

PRIORITY_ESC_COMMAND = 8  #: libcanard CANARD_TRANSFER_PRIORITY_HIGH
PRIORITY_ESC_STATUS = 24  #: libcanard CANARD_TRANSFER_PRIORITY_LOW
PRIORITY_NODE_STATUS = 24  #: libcanard CANARD_TRANSFER_PRIORITY_LOW

DEFAULT_AUTOPILOT_NODE_ID = 10  #: node id of the autopilot's CAN output
DEFAULT_ESC_NODE_ID_BASE = 20  #: ESC of esc_index i is node 20 + i

HEALTH_OK, HEALTH_WARNING, HEALTH_ERROR, HEALTH_CRITICAL = 0, 1, 2, 3  #: NodeStatus.health
MODE_OPERATIONAL, MODE_INITIALIZATION, MODE_MAINTENANCE, MODE_OFFLINE = 0, 1, 2, 7  #: NodeStatus.mode

#: Reasons :class:`FrameRejected` gives (what a counter may be keyed by).
REJECT_REASONS: tuple[str, ...] = (
    "not_extended",   # 11-bit id, remote or error frame, or CAN FD: not DroneCAN v0 classic
    "empty",          # no data byte, so no tail byte
    "anonymous",      # source node id 0 (anonymous transfers are not used here)
    "service",        # a service request/response (no services are implemented here)
    "unknown_type",   # a data type this reassembler was not asked to decode
    "orphan",         # a frame of a transfer whose first frame was not seen
    "restarted",      # a new start of transfer while the previous one was unfinished
    "toggle",         # toggle bit out of sequence, or a short frame inside a transfer
    "too_long",       # more frames than any accepted type can need
    "stale",          # an unfinished transfer that timed out (evicted)
    "crc",            # transfer CRC mismatch: corrupted, or a wrong data type signature
    "bad_length",     # payload size impossible for the data type
    "bad_payload",    # the payload did not unpack
)

#: Drop reasons a receiver counts as "ignored" (well-formed traffic not for it: other frame kinds, types or
#: nodes) rather than as errors (malformed or refused); ``unknown_node`` is a receiver's own node-id filter's.
IGNORED_REASONS = frozenset({"not_extended", "service", "anonymous", "unknown_type", "unknown_node"})

_TYPES = {
    RAW_COMMAND_DTID: dronecan.uavcan.equipment.esc.RawCommand,
    ESC_STATUS_DTID: dronecan.uavcan.equipment.esc.Status,
    NODE_STATUS_DTID: dronecan.uavcan.protocol.NodeStatus,
}
_ESC_STATUS_LEN = 14  # bytes: 110 bits padded
_NODE_STATUS_LEN = 7  # bytes: 56 bits
_FRAME_PAYLOAD = 7  # classic CAN: 8 data bytes, the last one is the tail


class CodecError(ValueError):
    """A value cannot be encoded (out of range, wrong type, bad node id)."""


class FrameRejected(ValueError):
    """A received frame (or the transfer it completes) is malformed; ``reason`` is one of :data:`REJECT_REASONS`."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


# ---------------------------------------------------------------------------------------------- records

@dataclass(frozen=True)
class CanId:
    """Fields of a DroneCAN v0 29-bit CAN id (message frames; for service frames ``data_type_id`` is the service id)."""

    priority: int
    data_type_id: int
    source_node_id: int
    service: bool
    dest_node_id: int | None = None  # service frames only


@dataclass(frozen=True)
class RawCommand:
    """``uavcan.equipment.esc.RawCommand``: ``cmd[i]`` for ESC index i, int in [-8192, 8191], 0 = stop."""

    cmd: tuple[int, ...]


@dataclass(frozen=True)
class EscStatus:
    """``uavcan.equipment.esc.Status`` of one ESC (unknown float fields are NaN on the wire).

    Attributes
    ----------
    esc_index : int
        0..31, the index into ``RawCommand.cmd`` this ESC obeys.
    error_count : int
        uint32, ESC-defined (the emulated ESCs count command timeouts).
    voltage_V, current_A : float
        Supply voltage (V) and current (A; negative when regenerating); float16 on the wire.
    temperature_K : float
        Kelvin (float16 on the wire: about 0.1–0.25 K resolution near 300 K).
    rpm : int
        int18, signed: negative when spinning in reverse.
    power_rating_pct : int
        0..127, percent of maximum power.
    """

    esc_index: int
    error_count: int = 0
    voltage_V: float = math.nan
    current_A: float = math.nan
    temperature_K: float = math.nan
    rpm: int = 0
    power_rating_pct: int = 0


@dataclass(frozen=True)
class NodeStatus:
    """``uavcan.protocol.NodeStatus`` (every node publishes it at 1 Hz; offline after 3 s without)."""

    uptime_s: int = 0
    health: int = HEALTH_OK
    mode: int = MODE_OPERATIONAL
    sub_mode: int = 0
    vendor_specific_status_code: int = 0


Payload = Union[RawCommand, EscStatus, NodeStatus]


@dataclass(frozen=True)
class Transfer:
    """One received, checked and decoded transfer."""

    data_type_id: int
    source_node_id: int
    priority: int
    transfer_id: int
    payload: Payload
    n_frames: int


# ---------------------------------------------------------------------------------------------- ids

def parse_can_id(arbitration_id: int) -> CanId:
    """Split a 29-bit DroneCAN v0 CAN id (see the module docstring for the layout)."""
    priority = (arbitration_id >> 24) & 0x1F
    source = arbitration_id & 0x7F
    if arbitration_id & 0x80:
        return CanId(priority, (arbitration_id >> 16) & 0xFF, source, True, (arbitration_id >> 8) & 0x7F)
    if source == 0:  # anonymous: only the low 2 bits of the DTID are on the wire
        return CanId(priority, (arbitration_id >> 8) & 0x3, 0, False)
    return CanId(priority, (arbitration_id >> 8) & 0xFFFF, source, False)


def _check_int(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool):
        raise CodecError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    try:
        v = operator.index(value)  # ints and numpy integers; floats are refused, not rounded
    except TypeError:
        raise CodecError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}") from None
    if not lo <= v <= hi:
        raise CodecError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


def _frames(payload: Any, source_node_id: int, transfer_id: int, priority: int) -> list[can.Message]:
    node = _check_int("source_node_id", source_node_id, 1, 127)
    tid = _check_int("transfer_id", transfer_id, 0, 31)
    prio = _check_int("priority", priority, 0, 31)
    transfer = _DcTransfer(transfer_id=tid, source_node_id=node, payload=payload, transfer_priority=prio)
    return [can.Message(arbitration_id=f.message_id, data=bytes(f.bytes), is_extended_id=True)
            for f in transfer.to_frames()]


# ---------------------------------------------------------------------------------------------- encode

def raw_command_payload_len(n: int) -> int:
    """Payload bytes of a RawCommand with ``n`` entries (14 bits each, tail-array optimised)."""
    return (14 * n + 7) // 8


def encode_raw_command(cmd: Sequence[int], *, source_node_id: int, transfer_id: int,
                       priority: int = PRIORITY_ESC_COMMAND) -> list[can.Message]:
    """RawCommand frames for ``cmd`` (ints in ESC-index order).

    Parameters
    ----------
    cmd : sequence of int, length 0..20
        ``cmd[i]`` for ESC index i, in [-8192, 8191] (0 = stop). Integers only:
        the rounding from newtons is the curve's (:mod:`mixers.curves`).
    source_node_id : int
        1..127.
    transfer_id : int
        0..31 (see :class:`TransferIdCounter`).
    priority : int
        0..31.

    Returns
    -------
    list of can.Message
        Extended-id frames in send order (2 for six entries).

    Raises
    ------
    CodecError
        A value out of range or not an integer, too many entries, bad node id.
    """
    if len(cmd) > RAW_COMMAND_MAX_LEN:
        raise CodecError(f"RawCommand carries at most {RAW_COMMAND_MAX_LEN} entries, got {len(cmd)}")
    values = [_check_int(f"cmd[{i}]", v, RAW_MIN, RAW_MAX) for i, v in enumerate(cmd)]
    return _frames(dronecan.uavcan.equipment.esc.RawCommand(cmd=values), source_node_id, transfer_id, priority)


def _finite_or_nan(name: str, value: float) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise CodecError(f"{name} must be a number, got {value!r}") from None


def encode_esc_status(status: EscStatus, *, source_node_id: int, transfer_id: int,
                      priority: int = PRIORITY_ESC_STATUS) -> list[can.Message]:
    """esc.Status frames (3). Values beyond float16 range become ±inf on the wire; rpm is clamped to int18."""
    msg = dronecan.uavcan.equipment.esc.Status(
        error_count=_check_int("error_count", status.error_count, 0, 2**32 - 1),
        voltage=_finite_or_nan("voltage_V", status.voltage_V),
        current=_finite_or_nan("current_A", status.current_A),
        temperature=_finite_or_nan("temperature_K", status.temperature_K),
        rpm=max(-(2**17), min(2**17 - 1, _check_int("rpm", status.rpm, -(2**31), 2**31 - 1))),
        power_rating_pct=_check_int("power_rating_pct", status.power_rating_pct, 0, 127),
        esc_index=_check_int("esc_index", status.esc_index, 0, 31),
    )
    return _frames(msg, source_node_id, transfer_id, priority)


def encode_node_status(status: NodeStatus, *, source_node_id: int, transfer_id: int,
                       priority: int = PRIORITY_NODE_STATUS) -> list[can.Message]:
    """NodeStatus frame (1)."""
    msg = dronecan.uavcan.protocol.NodeStatus(
        uptime_sec=_check_int("uptime_s", status.uptime_s, 0, 2**32 - 1),
        health=_check_int("health", status.health, 0, 3),
        mode=_check_int("mode", status.mode, 0, 7),
        sub_mode=_check_int("sub_mode", status.sub_mode, 0, 7),
        vendor_specific_status_code=_check_int("vendor_specific_status_code",
                                               status.vendor_specific_status_code, 0, 0xFFFF),
    )
    return _frames(msg, source_node_id, transfer_id, priority)


class TransferIdCounter:
    """Transfer ids per data type: 0, 1, …, 31, 0, … (one counter per publishing node)."""

    def __init__(self) -> None:
        self._next: dict[int, int] = {}

    def next(self, data_type_id: int) -> int:
        tid = self._next.get(data_type_id, 0)
        self._next[data_type_id] = (tid + 1) & 0x1F
        return tid


# ---------------------------------------------------------------------------------------------- decode

def count_drop(stats: Any, reason: str) -> None:
    """Count one dropped frame or transfer in a receiver's ``stats``: ``drops[reason]`` (a Counter), and
    ``ignored`` for :data:`IGNORED_REASONS`, else ``errors``."""
    stats.drops[reason] += 1
    if reason in IGNORED_REASONS:
        stats.ignored += 1
    else:
        stats.errors += 1


def _payload_of(data_type_id: int, value: Any) -> Payload:
    if data_type_id == RAW_COMMAND_DTID:
        return RawCommand(tuple(int(v) for v in value.cmd))
    if data_type_id == ESC_STATUS_DTID:
        return EscStatus(esc_index=int(value.esc_index), error_count=int(value.error_count),
                         voltage_V=float(value.voltage), current_A=float(value.current),
                         temperature_K=float(value.temperature), rpm=int(value.rpm),
                         power_rating_pct=int(value.power_rating_pct))
    return NodeStatus(uptime_s=int(value.uptime_sec), health=int(value.health), mode=int(value.mode),
                      sub_mode=int(value.sub_mode), vendor_specific_status_code=int(value.vendor_specific_status_code))


def _check_length(data_type_id: int, n_bytes: int) -> None:
    if data_type_id == RAW_COMMAND_DTID:
        n = (8 * n_bytes) // 14
        if n > RAW_COMMAND_MAX_LEN or raw_command_payload_len(n) != n_bytes:
            raise FrameRejected("bad_length", f"{n_bytes} B is not a RawCommand of 0..{RAW_COMMAND_MAX_LEN} entries")
    else:
        expected = _ESC_STATUS_LEN if data_type_id == ESC_STATUS_DTID else _NODE_STATUS_LEN
        if n_bytes != expected:
            raise FrameRejected("bad_length", f"{n_bytes} B, expected {expected} B for DTID {data_type_id}")


@dataclass
class _Pending:
    frames: list
    started_s: float
    data_type_id: int


class Reassembler:
    """Frames → checked, decoded transfers of the accepted data types (time passed in).

    Parameters
    ----------
    accept : collection of int
        DTIDs to decode, a subset of (1030, 1034, 341).
    timeout_s : float
        An unfinished multi-frame transfer older than this (s, by the ``now_s`` of
        its first frame) is dropped with reason ``stale`` (DroneCAN's transfer timeout is 2 s).
    max_pending : int
        At most this many unfinished transfers are kept (the oldest goes first), so
        garbage cannot grow memory.

    Notes
    -----
    Frames are keyed by (CAN id, transfer id), as DroneCAN does: a transfer is
    assembled from frames of one source, one type and one priority. Duplicate
    transfers (redundant interfaces) are not suppressed.
    """

    MAX_FRAMES = 8  #: a 20-entry RawCommand is 6 frames, esc.Status 3

    def __init__(self, accept: Sequence[int], *, timeout_s: float = 1.0, max_pending: int = 32):
        unknown = set(accept) - set(_TYPES)
        if unknown:
            raise ValueError(f"cannot decode DTIDs {sorted(unknown)}; known: {sorted(_TYPES)}")
        self.accept = frozenset(accept)
        self.timeout_s = float(timeout_s)
        self.max_pending = int(max_pending)
        self._pending: dict[tuple[int, int], _Pending] = {}
        #: Unfinished transfers dropped without a frame to blame ("stale", "restarted"), oldest first;
        #: the caller counts and clears it.
        self.evicted: list[str] = []

    def reset(self) -> None:
        """Forget unfinished transfers (after a reconnect)."""
        self._pending.clear()

    @property
    def pending(self) -> int:
        """Unfinished transfers held."""
        return len(self._pending)

    def _evict_stale(self, now_s: float) -> None:
        for key in [k for k, p in self._pending.items() if now_s - p.started_s > self.timeout_s]:
            del self._pending[key]
            self.evicted.append("stale")

    def push(self, msg: can.Message, now_s: float) -> Transfer | None:
        """Consume one frame received at ``now_s`` (s).

        Returns
        -------
        Transfer or None
            The transfer this frame completes, else None (more frames to come).

        Raises
        ------
        FrameRejected
            The frame, or the transfer it completes, is malformed; the frame is
            dropped (and the unfinished transfer with it, where there is one).
        """
        if self._pending:
            self._evict_stale(now_s)
        if not msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            raise FrameRejected("not_extended")
        data = bytes(msg.data)
        if not data:
            raise FrameRejected("empty")
        cid = parse_can_id(msg.arbitration_id)
        if cid.service:
            raise FrameRejected("service", f"service {cid.data_type_id} from node {cid.source_node_id}")
        if cid.source_node_id == 0:
            raise FrameRejected("anonymous")
        if cid.data_type_id not in self.accept:
            raise FrameRejected("unknown_type", f"DTID {cid.data_type_id}")
        tail = data[-1]
        sot, eot, toggle, tid = bool(tail & 0x80), bool(tail & 0x40), bool(tail & 0x20), tail & 0x1F
        key = (msg.arbitration_id, tid)
        if sot and eot:
            if toggle:
                raise FrameRejected("toggle", "single-frame transfer with toggle set")
            if self._pending.pop(key, None) is not None:
                self.evicted.append("restarted")
            return self._decode(cid, tid, [msg])
        if sot:
            if self._pending.pop(key, None) is not None:
                self.evicted.append("restarted")
            if toggle or len(data) != 8:
                raise FrameRejected("toggle", "first frame of a multi-frame transfer must be full, toggle 0")
            if len(self._pending) >= self.max_pending:
                oldest = min(self._pending, key=lambda k: self._pending[k].started_s)
                del self._pending[oldest]
                self.evicted.append("stale")
            self._pending[key] = _Pending([msg], now_s, cid.data_type_id)
            return None
        pending = self._pending.get(key)
        if pending is None:
            raise FrameRejected("orphan", f"DTID {cid.data_type_id} from node {cid.source_node_id}, tid {tid}")
        expected_toggle = len(pending.frames) % 2 == 1
        if toggle != expected_toggle or (not eot and len(data) != 8):
            del self._pending[key]
            raise FrameRejected("toggle", f"frame {len(pending.frames)} of tid {tid}")
        pending.frames.append(msg)
        if len(pending.frames) > self.MAX_FRAMES:
            del self._pending[key]
            raise FrameRejected("too_long", f"more than {self.MAX_FRAMES} frames")
        if not eot:
            return None
        del self._pending[key]
        return self._decode(cid, tid, pending.frames)

    def receive(self, msg: can.Message, now_s: float, drop: Callable[[str], None]) -> Transfer | None:
        """:meth:`push` for a receiver that counts what it drops rather than stop at it.

        Returns
        -------
        Transfer or None
            The transfer this frame completes, else None: more frames to come, or the frame was
            rejected. The rejection's reason and every unfinished transfer evicted meanwhile
            (:attr:`evicted`, then cleared) go to ``drop(reason)``.
        """
        try:
            return self.push(msg, now_s)
        except FrameRejected as exc:
            drop(exc.reason)
            return None
        finally:
            for reason in self.evicted:
                drop(reason)
            self.evicted.clear()

    def _decode(self, cid: CanId, tid: int, frames: list[can.Message]) -> Transfer:
        dtype = _TYPES[cid.data_type_id]
        body = b"".join(bytes(m.data)[:-1] for m in frames)
        if len(frames) > 1:
            crc_rx = body[0] | (body[1] << 8)
            body = body[2:]
            if crc16_from_bytes(body, initial=dtype.base_crc) != crc_rx:
                raise FrameRejected("crc", f"DTID {cid.data_type_id} from node {cid.source_node_id}")
        _check_length(cid.data_type_id, len(body))
        # The checked frames go through dronecan's own decoder (which re-checks tail bytes and CRC).
        dc_frames = [_DcFrame(m.arbitration_id, bytes(m.data)) for m in frames]
        decoded = _DcTransfer()
        try:
            decoded.from_frames(dc_frames)
            payload = _payload_of(cid.data_type_id, decoded.payload)
        except (_DcTransferError, ValueError, IndexError, TypeError) as exc:
            raise FrameRejected("bad_payload", str(exc)) from None
        return Transfer(cid.data_type_id, cid.source_node_id, cid.priority, tid, payload, len(frames))
