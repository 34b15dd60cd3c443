"""The autopilot's thruster output on CAN: DroneCAN ``esc.RawCommand`` out, ``esc.Status`` in.

Per control cycle the loop calls, with its own clock's time ``now_s``:

* ``send(thrust_N, now_s)`` in ACTIVE: per-thruster thrust (N, thruster order of
  the vehicle file) → each thruster's curve → DroneCAN raw in [-8191, 8191]
  (0 = stop; :mod:`mixers.curves`) → one RawCommand with ``cmd[esc_index]`` from
  the vehicle file (indices no thruster uses are 0);
* ``neutral(now_s)`` in any other mode (FAILSAFE, waiting) and before exit: the
  same message with every entry 0. It never raises: it returns whether the
  command went out (if it cannot, the ESCs stop by themselves 200 ms later);
* ``poll(now_s)``: reads what has arrived (non-blocking), keeps the newest
  ``esc.Status`` per ESC index (:attr:`CanThrusterOutput.esc`,
  :meth:`CanThrusterOutput.esc_arrays` for the log) and the ESC nodes' NodeStatus.

``send`` and ``neutral`` also publish our ``uavcan.protocol.NodeStatus`` every
``node_status_period_s`` (1 s) on an absolute schedule of ``now_s``, and
``close()`` announces MODE_OFFLINE. No clock is read here.

Faults
------
* The bus or transport fails (interface down, hub gone, device unplugged):
  ``send``/``poll`` raise :class:`~auv.wire.can_transport.CanLinkError`, and
  keep raising it until :meth:`CanThrusterOutput.reconnect` succeeds. The loop
  turns it into FAILSAFE. A full transmit queue (``ENOBUFS``) is transient: the
  transfer is dropped and counted (``send_dropped``) unless it happens
  ``max_consecutive_drops`` times in a row (bus-off, or no ESC acknowledging),
  which is a link error too.
* Malformed frames, CRC/signature mismatches, bad lengths, frames from node ids
  that are not our ESCs, statuses for ESC indices we do not command: ignored and
  counted in :attr:`CanThrusterOutput.stats` (``drops`` by reason), never raised.
"""
from __future__ import annotations

import errno
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Collection, Sequence

import can
import numpy as np
from numpy.typing import ArrayLike

from auv.wire.dronecan_esc import (
    DEFAULT_AUTOPILOT_NODE_ID,
    DEFAULT_ESC_NODE_ID_BASE,
    ESC_STATUS_DTID,
    HEALTH_OK,
    MODE_OFFLINE,
    MODE_OPERATIONAL,
    NODE_STATUS_DTID,
    PRIORITY_ESC_COMMAND,
    RAW_COMMAND_DTID,
    EscStatus,
    NodeStatus,
    Reassembler,
    TransferIdCounter,
    count_drop,
    encode_node_status,
    encode_raw_command,
    parse_can_id,
)
from auv.wire.can_transport import CanLinkError, open_bus
from mixers.curves import curve_groups, normalised_to_dronecan_raw
from mixers.geometry import Thruster

__all__ = ["DEFAULT_ESC_NODES", "CanOutputStats", "CanThrusterOutput", "EscTelemetry", "NodeTelemetry"]

#: ``esc_node_ids`` default: the ESC of esc_index i is node 20 + i (codec.DEFAULT_ESC_NODE_ID_BASE).
DEFAULT_ESC_NODES = "default"

@dataclass
class CanOutputStats:
    """Counters (monotonic over the adapter's life, across reconnects)."""

    frames_tx: int = 0
    frames_rx: int = 0
    commands_tx: int = 0  # RawCommand transfers sent (zero commands included)
    neutral_tx: int = 0  # of which all-zero (neutral)
    node_status_tx: int = 0
    esc_status_rx: int = 0
    node_status_rx: int = 0  # NodeStatus from our ESC nodes
    errors: int = 0  # malformed frames/transfers received (see drops)
    ignored: int = 0  # well-formed traffic not for us (other types, other nodes)
    send_dropped: int = 0  # transfers lost to a full transmit queue (transient)
    nonfinite: int = 0  # send() calls whose thrust had a NaN/inf entry (sent as 0 for that thruster)
    link_errors: int = 0
    reconnects: int = 0
    drops: Counter = field(default_factory=Counter)  # reason → frames dropped

    def as_dict(self) -> dict:
        d = {k: v for k, v in vars(self).items() if k != "drops"}
        d.update({f"drop_{k}": v for k, v in sorted(self.drops.items())})
        return d


@dataclass(frozen=True)
class EscTelemetry:
    """The newest esc.Status of one ESC index, who sent it and when (``rx_s`` on the caller's clock)."""

    status: EscStatus
    node_id: int
    rx_s: float


@dataclass(frozen=True)
class NodeTelemetry:
    """The newest NodeStatus of one ESC node."""

    status: NodeStatus
    rx_s: float


def _transient(exc: BaseException) -> bool:
    """A full transmit queue: socketcan's ENOBUFS/EAGAIN, or python-can's own 'Transmit buffer full'."""
    code = getattr(exc, "error_code", None)
    return code in (errno.ENOBUFS, errno.EAGAIN) or "buffer full" in str(exc).lower()


class CanThrusterOutput:
    """Thruster commands as DroneCAN RawCommand on a python-can bus.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (:func:`auv.wire.can_transport.open_bus`); the adapter owns
        it from now on (``close`` shuts it down).
    thrusters : sequence of Thruster
        The vehicle's thrusters (``vehicle.thrusters``): their order is the order of
        ``thrust_N``; ``esc_index``, ``curve`` and limits are used.
    node_id : int
        Our node id, 1..127 (default 10).
    esc_node_ids : collection of int, None, or ``"default"``
        Node ids whose esc.Status/NodeStatus are accepted; ``"default"``:
        ``20 + esc_index`` for each thruster; None accepts any node.
    reopen : callable returning a bus, optional
        How :meth:`reconnect` gets a new bus (:meth:`from_channel` sets it).
    node_status_period_s : float
        NodeStatus period, s (DroneCAN: at most 1 s).
    max_consecutive_drops : int
        Consecutive transient send failures tolerated before a :class:`CanLinkError`.
    """

    def __init__(self, bus: can.BusABC, thrusters: Sequence[Thruster], *,
                 node_id: int = DEFAULT_AUTOPILOT_NODE_ID,
                 esc_node_ids: Collection[int] | None | str = DEFAULT_ESC_NODES,
                 reopen: Callable[[], can.BusABC] | None = None,
                 node_status_period_s: float = 1.0,
                 priority: int = PRIORITY_ESC_COMMAND,
                 max_consecutive_drops: int = 50):
        if not thrusters:
            raise ValueError("CanThrusterOutput needs at least one thruster")
        if not 1 <= int(node_id) <= 127:
            raise ValueError(f"node_id must be in 1..127, got {node_id}")
        self.bus = bus
        self.thrusters = tuple(thrusters)
        self.node_id = int(node_id)
        self.esc_indices = np.array([t.esc_index for t in self.thrusters])
        if len(set(self.esc_indices.tolist())) != len(self.thrusters):
            raise ValueError(f"duplicate esc_index in {self.esc_indices.tolist()}")
        self._esc_set = frozenset(self.esc_indices.tolist())
        self.n_esc = int(self.esc_indices.max()) + 1  #: RawCommand length
        if self.n_esc > 20:
            raise ValueError(f"esc_index {self.n_esc - 1} beyond RawCommand's 20 entries")
        if isinstance(esc_node_ids, str):
            if esc_node_ids != DEFAULT_ESC_NODES:
                raise ValueError(f"esc_node_ids: expected node ids, None or {DEFAULT_ESC_NODES!r}, "
                                 f"got {esc_node_ids!r}")
            esc_node_ids = [DEFAULT_ESC_NODE_ID_BASE + int(e) for e in self.esc_indices]
        self.esc_node_ids = None if esc_node_ids is None else frozenset(int(n) for n in esc_node_ids)
        self.priority = int(priority)
        self.node_status_period_s = float(node_status_period_s)
        self.max_consecutive_drops = int(max_consecutive_drops)
        self.health = HEALTH_OK  #: reported in our NodeStatus; the loop may set it (codec.HEALTH_*)
        self.stats = CanOutputStats()
        self.esc: dict[int, EscTelemetry] = {}  #: esc_index → newest status
        self.esc_nodes: dict[int, NodeTelemetry] = {}  #: node id → newest NodeStatus
        self.last_raw = np.zeros(self.n_esc, dtype=np.int32)  #: the last RawCommand sent (ESC order)
        self._reopen = reopen
        # Thrusters sharing a curve and limits: (curve, their positions in thruster order, their ESC indices).
        self._groups = [(g.curve, g.index, self.esc_indices[g.index]) for g in curve_groups(self.thrusters)]
        self._tids = TransferIdCounter()
        self._rx = Reassembler([ESC_STATUS_DTID, NODE_STATUS_DTID])
        self._t0_s: float | None = None
        self._last_now_s = 0.0
        self._next_node_status_s: float | None = None
        self._drops_in_row = 0
        self._down: str | None = None
        self._closed = False
        #: called as ``frame_log(msg, now_s)`` for every frame sent and received (the run's can.blf), or None
        self.frame_log: Callable[[can.Message, float], None] | None = None

    @classmethod
    def from_channel(cls, channel: str, thrusters: Sequence[Thruster], **kwargs) -> CanThrusterOutput:
        """Open ``channel`` (see :mod:`auv.wire.can_transport`) and reopen it the same way on reconnect.

        Raises
        ------
        CanChannelError, CanOpenError
        """
        return cls(open_bus(channel), thrusters, reopen=lambda: open_bus(channel), **kwargs)

    # ------------------------------------------------------------------------------------------ state

    @property
    def link_up(self) -> bool:
        return self._down is None and not self._closed

    @property
    def link_error(self) -> str | None:
        """Why the link is down (None while up)."""
        return "closed" if self._closed else self._down

    def raw_of(self, thrust_N: ArrayLike) -> np.ndarray:
        """Thrust (N, shape (n_thrusters,)) → RawCommand entries (int32, shape (n_esc,), ESC order).

        Non-finite thrust maps to 0 (stop) through the curves.
        """
        thrust = np.asarray(thrust_N, dtype=float)
        if thrust.shape != (len(self.thrusters),):
            raise ValueError(f"thrust_N must have shape ({len(self.thrusters)},), got {thrust.shape}")
        raw = np.zeros(self.n_esc, dtype=np.int32)
        for curve, idx, esc in self._groups:
            raw[esc] = curve.thrust_to_dronecan_raw(thrust[idx])
        return raw

    # ------------------------------------------------------------------------------------------ output

    def send(self, thrust_N: ArrayLike, now_s: float) -> np.ndarray:
        """Send one RawCommand for this thrust (N, thruster order) at time ``now_s`` (s).

        Returns
        -------
        numpy.ndarray, int32, shape (n_esc,)
            The entries sent (ESC order), also kept as :attr:`last_raw`.

        Raises
        ------
        CanLinkError
            The bus failed now or earlier (call :meth:`reconnect`).
        ValueError
            ``thrust_N`` has the wrong shape.
        """
        thrust = np.asarray(thrust_N, dtype=float)
        raw = self.raw_of(thrust)
        if not np.all(np.isfinite(thrust)):
            self.stats.nonfinite += 1
        self._command(raw, now_s)
        return raw

    def send_normalised(self, u: ArrayLike, now_s: float) -> np.ndarray:
        """Send one RawCommand for normalised commands ``u`` (thruster order, [-1, 1]; the loop's wire
        units, already through each thruster's curve): ``raw = rint(8191 u)``, non-finite → 0
        (:func:`mixers.curves.normalised_to_dronecan_raw`).

        Same result as :meth:`send` with the thrust that ``u`` stands for. Raises as :meth:`send`.
        """
        a = np.asarray(u, dtype=float)
        if a.shape != (len(self.thrusters),):
            raise ValueError(f"u must have shape ({len(self.thrusters)},), got {a.shape}")
        if not np.isfinite(a).all():
            self.stats.nonfinite += 1
        raw = np.zeros(self.n_esc, dtype=np.int32)
        raw[self.esc_indices] = normalised_to_dronecan_raw(a)
        self._command(raw, now_s)
        return raw

    def neutral(self, now_s: float) -> bool:
        """Send an all-zero RawCommand (every ESC stops). Never raises; False if it could not go out."""
        try:
            sent = self._command(np.zeros(self.n_esc, dtype=np.int32), now_s)
        except CanLinkError:
            return False
        self.stats.neutral_tx += sent
        return sent

    def _command(self, raw: np.ndarray, now_s: float) -> bool:
        self._check_up()
        self._last_now_s = now_s
        frames = encode_raw_command(raw.tolist(), source_node_id=self.node_id,
                                    transfer_id=self._tids.next(RAW_COMMAND_DTID), priority=self.priority)
        sent = self._transmit(frames)
        if sent:
            self.stats.commands_tx += 1
            self.last_raw = raw.copy()
        self._node_status_if_due(now_s)
        return sent

    def _node_status_if_due(self, now_s: float) -> None:
        self._last_now_s = now_s
        if self._t0_s is None:
            self._t0_s = now_s
        due = self._next_node_status_s
        if due is not None and now_s < due:
            return
        # Absolute schedule; after a gap longer than a period, restart from now (no burst).
        self._next_node_status_s = now_s + self.node_status_period_s if due is None or now_s - due >= \
            self.node_status_period_s else due + self.node_status_period_s
        uptime = max(0, int(math.floor(now_s - self._t0_s)))
        frames = encode_node_status(NodeStatus(uptime_s=uptime, health=self.health, mode=MODE_OPERATIONAL),
                                    source_node_id=self.node_id, transfer_id=self._tids.next(NODE_STATUS_DTID))
        if self._transmit(frames):
            self.stats.node_status_tx += 1

    def _transmit(self, frames: list[can.Message]) -> bool:
        for msg in frames:
            try:
                self.bus.send(msg)
            except (can.CanError, OSError, ValueError) as exc:
                if isinstance(exc, can.CanOperationError) and _transient(exc):
                    self.stats.send_dropped += 1
                    self._drops_in_row += 1
                    if self._drops_in_row >= self.max_consecutive_drops:
                        raise self._link_failed(f"transmit queue full for {self._drops_in_row} transfers in a row "
                                                "(bus-off, or no node acknowledging)", exc) from exc
                    return False
                raise self._link_failed(f"send failed: {exc}", exc) from exc
            self.stats.frames_tx += 1
            if self.frame_log is not None:
                self.frame_log(msg, self._last_now_s)
        self._drops_in_row = 0
        return True

    # ------------------------------------------------------------------------------------------ input

    def poll(self, now_s: float, max_frames: int = 512) -> list[EscStatus]:
        """Read up to ``max_frames`` waiting frames (non-blocking), received at ``now_s`` (s).

        Returns
        -------
        list of EscStatus
            The statuses completed by this call, in arrival order (also stored in :attr:`esc`).

        Raises
        ------
        CanLinkError
            The bus failed now or earlier.
        """
        self._check_up()
        out: list[EscStatus] = []
        for _ in range(max_frames):
            try:
                msg = self.bus.recv(0.0)
            except (can.CanError, OSError, ValueError) as exc:
                raise self._link_failed(f"receive failed: {exc}", exc) from exc
            if msg is None:
                break
            if self.frame_log is not None:
                self.frame_log(msg, now_s)
            self._handle(msg, now_s, out)
        return out

    def _drop(self, reason: str) -> None:
        count_drop(self.stats, reason)

    def _handle(self, msg: can.Message, now_s: float, out: list[EscStatus]) -> None:
        self.stats.frames_rx += 1
        if msg.is_extended_id and not (msg.is_remote_frame or msg.is_error_frame):
            cid = parse_can_id(msg.arbitration_id)
            if not cid.service and cid.data_type_id not in (ESC_STATUS_DTID, NODE_STATUS_DTID):
                self._drop("unknown_type")  # cheap pre-filter: other traffic never reaches the reassembler
                return
            if cid.source_node_id == self.node_id and not cid.service:
                self._drop("node_id_conflict")  # another node uses our id
                return
            if (self.esc_node_ids is not None and cid.source_node_id not in self.esc_node_ids
                    and not cid.service and cid.source_node_id != 0):
                self._drop("unknown_node")
                return
        transfer = self._rx.receive(msg, now_s, self._drop)
        if transfer is None:
            return
        payload = transfer.payload
        if isinstance(payload, EscStatus):
            if payload.esc_index not in self._esc_set:
                self._drop("unknown_esc_index")
                return
            self.esc[payload.esc_index] = EscTelemetry(payload, transfer.source_node_id, now_s)
            self.stats.esc_status_rx += 1
            out.append(payload)
        else:
            self.esc_nodes[transfer.source_node_id] = NodeTelemetry(payload, now_s)
            self.stats.node_status_rx += 1

    def esc_arrays(self, now_s: float) -> dict[str, np.ndarray]:
        """The newest ESC telemetry in thruster order, for a log row (NaN where none received yet).

        Returns
        -------
        dict of str → numpy.ndarray, each shape (n_thrusters,)
            ``rpm``, ``voltage_V``, ``current_A``, ``temperature_K``, ``error_count``,
            ``power_rating_pct``, ``age_s`` (now_s minus reception time).
        """
        keys = ("rpm", "voltage_V", "current_A", "temperature_K", "error_count", "power_rating_pct", "age_s")
        out = {k: np.full(len(self.thrusters), np.nan) for k in keys}
        for j, e in enumerate(self.esc_indices.tolist()):
            tel = self.esc.get(e)
            if tel is None:
                continue
            s = tel.status
            for k in keys[:-1]:
                out[k][j] = getattr(s, k)
            out["age_s"][j] = now_s - tel.rx_s
        return out

    # ------------------------------------------------------------------------------------------ link

    def _check_up(self) -> None:
        if self._closed:
            raise CanLinkError("CAN output is closed")
        if self._down is not None:
            raise CanLinkError(f"CAN link down ({self._down}); call reconnect()")

    def _link_failed(self, why: str, exc: BaseException) -> CanLinkError:
        self._down = why
        self.stats.link_errors += 1
        return CanLinkError(f"CAN link lost: {why}")

    def reconnect(self) -> None:
        """Drop the old bus and open a new one with ``reopen``.

        Raises
        ------
        CanLinkError
            No ``reopen`` was given, or opening failed (the link stays down; try again later).
        """
        if self._closed:
            raise CanLinkError("CAN output is closed")
        if self._reopen is None:
            raise CanLinkError("cannot reconnect: no reopen callable (use CanThrusterOutput.from_channel)")
        self._shutdown_bus()
        try:
            bus = self._reopen()
        except CanLinkError as exc:
            self._down = f"reconnect failed: {exc}"
            raise
        except (can.CanError, OSError, ValueError) as exc:
            self._down = f"reconnect failed: {exc}"
            raise CanLinkError(self._down) from exc
        self.bus = bus
        self._down = None
        self._drops_in_row = 0
        self._rx.reset()
        self.stats.reconnects += 1

    def _shutdown_bus(self) -> None:
        try:
            self.bus.shutdown()
        except (can.CanError, OSError, ValueError):
            pass

    def close(self) -> None:
        """Announce MODE_OFFLINE (best effort) and shut the bus down; idempotent.

        Send :meth:`neutral` first if the thrusters may be running.
        """
        if self._closed:
            return
        if self._down is None and self._t0_s is not None:
            uptime = max(0, int(math.floor(self._last_now_s - self._t0_s)))
            frames = encode_node_status(NodeStatus(uptime_s=uptime, health=self.health, mode=MODE_OFFLINE),
                                        source_node_id=self.node_id, transfer_id=self._tids.next(NODE_STATUS_DTID))
            try:
                self._transmit(frames)
            except CanLinkError:
                pass
        self._shutdown_bus()
        self._closed = True
