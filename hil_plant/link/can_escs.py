"""The plant's emulated DroneCAN ESCs: one node per thruster, RawCommand in, esc.Status out.

One :class:`EmulatedEscBank` stands for all the vehicle's ESCs (six on the 2 + 4
layout). Each ESC is its own node (default id ``20 + esc_index``) and behaves
like an AP_Periph ESC in reversible mode:

* it obeys ``cmd[esc_index]`` of every valid ``uavcan.equipment.esc.RawCommand``
  from the autopilot (default node 10): ``u = cmd / 8191`` in [-1, 1], 0 = stop
  (:func:`mixers.curves.dronecan_raw_to_normalised`), which is what
  :meth:`hil_plant.physics.thrusters.ThrusterBank.set_normalised` takes;
* it stops (u = 0) when no valid command has arrived for ``timeout_s`` = 200 ms of
  plant time (``now_s − last command >= timeout_s``), and counts the event in its
  ``error_count``;
* it publishes ``esc.Status`` every ``status_period_s`` (default 50 ms, 20 Hz) and
  ``uavcan.protocol.NodeStatus`` every second, from its own node id.

The status comes from a simple thruster model: the operating point follows the
command with the thruster's first-order lag (``time_constant_s`` from the vehicle
file, as :class:`~hil_plant.physics.thrusters.ThrusterBank` does for thrust), and rpm,
current and voltage are interpolated from the Blue Robotics T200 table at that
point's PWM (``1500 + 400 u`` µs, :func:`mixers.curves.normalised_to_pwm_us`; the
thruster's table, :func:`mixers.curves.table_path`, the ``linear`` curve of the
paper's vehicle using the 16 V table as a stand-in). rpm is negative in reverse (the table lists magnitudes);
temperature is the water's (``temperature_K``); ``power_rating_pct`` is the
current as a percentage of the table's maximum.

What is refused (counted in :attr:`EmulatedEscBank.stats`, never raised):
malformed frames and CRC/signature mismatches (:mod:`auv.wire.dronecan_esc`
reasons), RawCommands from other node ids (``unknown_node``), frames that claim
one of our own node ids (``node_id_conflict``), and a RawCommand whose length is
not exactly ``max(esc_index) + 1`` (``bad_command_length``): the autopilot and the
plant then disagree on the ESC map, and timing out to zero is safer than driving
some thrusters with another vehicle's commands (an AP_Periph ESC would obey any
command long enough to contain its index).

Time is passed in (``now_s``, plant time, s); nothing here reads a clock.

Use in the plant loop (the plant process builds the bus with python-can, e.g.
``can.Bus(interface="socketcan", channel="vcan0")`` or, on the loopback hub,
``can.Bus(interface="remote", channel="ws://127.0.0.1:PORT/")``)::

    escs = EmulatedEscBank(vehicle.thrusters, bus)
    ...
    thrusters.set_normalised(escs.step(now_s))     # every plant step

Without a bus (tests, lockstep), feed frames with :meth:`EmulatedEscBank.receive`,
get the command with :meth:`EmulatedEscBank.update` and the frames to publish with
:meth:`EmulatedEscBank.due_frames`; :meth:`EmulatedEscBank.step` is exactly those
three around the bus. A bus that fails (``can.CanError``/``OSError``) is counted
in ``bus_errors`` and the ESCs carry on: without commands they stop after 200 ms.
Note: a raw ``can_remote`` bus raises ``WebsocketClosed`` (not a ``can.CanError``)
when the hub goes away; ``auv.wire.can_transport.LoopbackBus`` maps it.
"""
from __future__ import annotations

import csv
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Collection, Sequence

import can
import numpy as np

from auv.wire.dronecan_esc import (
    DEFAULT_AUTOPILOT_NODE_ID,
    DEFAULT_ESC_NODE_ID_BASE,
    ESC_STATUS_DTID,
    HEALTH_OK,
    MODE_OPERATIONAL,
    NODE_STATUS_DTID,
    RAW_COMMAND_DTID,
    EscStatus,
    NodeStatus,
    RawCommand,
    Reassembler,
    TransferIdCounter,
    count_drop,
    encode_esc_status,
    encode_node_status,
    parse_can_id,
)
from mixers.curves import TABLE_CURVE_NAMES, dronecan_raw_to_normalised, normalised_to_pwm_us, table_path
from mixers.geometry import Thruster

__all__ = ["EmulatedEscBank", "EscBankStats", "EscTable", "esc_table_for"]

#: The measured table standing in for a curve that has none (``linear``).
_STAND_IN_TABLE = "t200_16v"


@dataclass(frozen=True)
class EscTable:
    """A measured ESC/thruster table: rpm (magnitude), current (A) and supply voltage (V) vs PWM (µs)."""

    pwm_us: np.ndarray
    rpm: np.ndarray
    current_A: np.ndarray
    voltage_V: np.ndarray

    @classmethod
    def from_csv(cls, path: Path) -> EscTable:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
        col = {k: np.array([float(r[k]) for r in rows]) for k in ("pwm_us", "rpm", "current_a", "voltage_v")}
        return cls(col["pwm_us"], col["rpm"], col["current_a"], col["voltage_v"])

    @property
    def max_current_A(self) -> float:
        return float(self.current_A.max())

    def at(self, u: float) -> tuple[float, float, float]:
        """(rpm signed, current A, voltage V) at normalised command ``u`` in [-1, 1]."""
        pwm = normalised_to_pwm_us(min(1.0, max(-1.0, u)))
        rpm = float(np.interp(pwm, self.pwm_us, self.rpm))
        return (math.copysign(rpm, u) if rpm else 0.0, float(np.interp(pwm, self.pwm_us, self.current_A)),
                float(np.interp(pwm, self.pwm_us, self.voltage_V)))


_table_cache: dict[str, EscTable] = {}


def esc_table_for(curve: str) -> EscTable:
    """The T200 table for a thruster curve name (16 V for ``linear``: a stand-in)."""
    name = curve if curve in TABLE_CURVE_NAMES else _STAND_IN_TABLE
    if name not in _table_cache:
        _table_cache[name] = EscTable.from_csv(table_path(name))
    return _table_cache[name]


@dataclass
class EscBankStats:
    frames_rx: int = 0
    frames_tx: int = 0
    commands_rx: int = 0  # valid RawCommands obeyed
    timeouts: int = 0  # ESC-level command timeouts (sum over ESCs)
    errors: int = 0  # malformed or refused frames/transfers (see drops)
    ignored: int = 0  # traffic not for the ESCs (other types, other nodes)
    bus_errors: int = 0  # send/receive failures of the bus (step only)
    drops: Counter = field(default_factory=Counter)

    def as_dict(self) -> dict:
        d = {k: v for k, v in vars(self).items() if k != "drops"}
        d.update({f"drop_{k}": v for k, v in sorted(self.drops.items())})
        return d


class EmulatedEscBank:
    """All the vehicle's ESCs as DroneCAN nodes (see the module docstring).

    Parameters
    ----------
    thrusters : sequence of Thruster
        The plant's thrusters; the order of every per-thruster array here.
    bus : can.BusABC or None
        Needed only by :meth:`step`.
    node_ids : sequence of int, optional
        Node id of each thruster's ESC; default ``20 + esc_index``.
    command_node_ids : collection of int or None
        Nodes whose RawCommand is obeyed (default: the autopilot's, 10); None = any.
    timeout_s : float
        Command timeout, s of plant time (AP_Periph: 200 ms).
    status_period_s, node_status_period_s : float
        esc.Status period (≤ 0.1 s for ≥ 10 Hz) and NodeStatus period, s.
    temperature_K : float
        Reported ESC temperature (the water's), K.

    Attributes
    ----------
    raw : numpy.ndarray, int, shape (n,)
        The command each ESC holds (0 before the first command and after a timeout).
    normalised : numpy.ndarray, shape (n,)
        ``raw / 8191`` clipped to [-1, 1], as of the last :meth:`update`.
    timed_out : numpy.ndarray, bool, shape (n,)
    last_command : tuple of int or None
        The last RawCommand obeyed (all entries, ESC-index order).
    """

    def __init__(self, thrusters: Sequence[Thruster], bus: can.BusABC | None = None, *,
                 node_ids: Sequence[int] | None = None,
                 command_node_ids: Collection[int] | None = (DEFAULT_AUTOPILOT_NODE_ID,),
                 timeout_s: float = 0.2, status_period_s: float = 0.05, node_status_period_s: float = 1.0,
                 temperature_K: float = 288.15):
        self.thrusters = tuple(thrusters)
        n = len(self.thrusters)
        if n == 0:
            raise ValueError("EmulatedEscBank needs at least one thruster")
        self.esc_index = [int(t.esc_index) for t in self.thrusters]
        if len(set(self.esc_index)) != n:
            raise ValueError(f"duplicate esc_index in {self.esc_index}")
        self.n_cmd = max(self.esc_index) + 1  #: the RawCommand length the ESCs accept
        self.node_ids = [DEFAULT_ESC_NODE_ID_BASE + e for e in self.esc_index] if node_ids is None \
            else [int(x) for x in node_ids]
        if len(self.node_ids) != n or len(set(self.node_ids)) != n or not all(1 <= x <= 127 for x in self.node_ids):
            raise ValueError(f"node_ids must be {n} distinct ids in 1..127, got {self.node_ids}")
        self.command_node_ids = None if command_node_ids is None else frozenset(int(x) for x in command_node_ids)
        if not 0.0 < status_period_s <= 0.1:
            raise ValueError(f"status_period_s must be in (0, 0.1] (esc.Status at >= 10 Hz), got {status_period_s}")
        self.bus = bus
        self.timeout_s = float(timeout_s)
        self.status_period_s = float(status_period_s)
        self.node_status_period_s = float(node_status_period_s)
        self.temperature_K = float(temperature_K)
        self.tables = [esc_table_for(t.curve) for t in self.thrusters]
        self.tau_s = np.array([t.time_constant_s for t in self.thrusters])
        self.stats = EscBankStats()
        self.raw = np.zeros(n, dtype=np.int64)
        self.normalised = np.zeros(n)
        self.timed_out = np.ones(n, dtype=bool)  # no command yet: stopped
        self.error_count = np.zeros(n, dtype=np.int64)
        self.operating_u = np.zeros(n)  # lagged operating point of each thruster (telemetry model)
        self.last_command: tuple[int, ...] | None = None
        self.last_command_s: float | None = None
        self._last_cmd_s = np.full(n, -math.inf)
        self._rx = Reassembler([RAW_COMMAND_DTID])
        self._tids = [TransferIdCounter() for _ in range(n)]
        self._own = frozenset(self.node_ids)
        self._t0_s: float | None = None
        self._last_update_s: float | None = None
        self._next_status_s: float | None = None
        self._next_node_status_s: float | None = None
        self.last_bus_error: str | None = None

    # ------------------------------------------------------------------------------------------ input

    def _drop(self, reason: str) -> None:
        count_drop(self.stats, reason)

    def receive(self, msg: can.Message, now_s: float) -> None:
        """Consume one frame received at plant time ``now_s`` (s). Never raises on bad input."""
        self.stats.frames_rx += 1
        if msg.is_extended_id and not (msg.is_remote_frame or msg.is_error_frame):
            cid = parse_can_id(msg.arbitration_id)
            if not cid.service and cid.source_node_id in self._own:
                self._drop("node_id_conflict")
                return
            if not cid.service and cid.data_type_id != RAW_COMMAND_DTID:
                self._drop("unknown_type")  # NodeStatus of the autopilot and other traffic
                return
            if (not cid.service and cid.source_node_id != 0 and self.command_node_ids is not None
                    and cid.source_node_id not in self.command_node_ids):
                self._drop("unknown_node")
                return
        transfer = self._rx.receive(msg, now_s, self._drop)
        if transfer is None:
            return
        cmd = transfer.payload.cmd if isinstance(transfer.payload, RawCommand) else ()
        if len(cmd) != self.n_cmd:
            self._drop("bad_command_length")
            return
        self.raw[:] = [cmd[e] for e in self.esc_index]
        self._last_cmd_s[:] = now_s
        self.last_command = cmd
        self.last_command_s = now_s
        self.stats.commands_rx += 1

    # ------------------------------------------------------------------------------------------ model

    def update(self, now_s: float) -> np.ndarray:
        """Apply the command timeout at ``now_s`` and advance the telemetry lag.

        Returns
        -------
        numpy.ndarray, shape (n,)
            Normalised command per thruster (thruster order) for ``ThrusterBank.set_normalised``.
        """
        if self._t0_s is None:
            self._t0_s = now_s
        stale = (now_s - self._last_cmd_s) >= self.timeout_s - 1e-9  # tolerance: float sums of plant steps
        newly = stale & ~self.timed_out
        if newly.any():
            self.error_count[newly] += 1
            self.stats.timeouts += int(newly.sum())
        self.timed_out = stale
        self.raw[stale] = 0
        self.normalised = dronecan_raw_to_normalised(self.raw)
        dt = 0.0 if self._last_update_s is None else max(0.0, now_s - self._last_update_s)
        self._last_update_s = now_s
        with np.errstate(divide="ignore"):
            a = np.where(self.tau_s > 0.0, 1.0 - np.exp(-dt / np.where(self.tau_s > 0, self.tau_s, 1.0)), 1.0)
        self.operating_u += a * (self.normalised - self.operating_u)
        return self.normalised.copy()

    def status(self, i: int) -> EscStatus:
        """esc.Status of thruster ``i``'s ESC from the model, now."""
        rpm, current, voltage = self.tables[i].at(float(self.operating_u[i]))
        pct = int(round(100.0 * current / self.tables[i].max_current_A)) if self.tables[i].max_current_A > 0 else 0
        return EscStatus(esc_index=self.esc_index[i], error_count=int(self.error_count[i]), voltage_V=voltage,
                         current_A=current, temperature_K=self.temperature_K, rpm=int(round(rpm)),
                         power_rating_pct=min(127, max(0, pct)))

    @staticmethod
    def _due(next_s: float | None, now_s: float, period_s: float) -> tuple[bool, float]:
        """Absolute schedule: due at the first call, then every period; after a gap, restart from now."""
        if next_s is None or now_s - next_s >= period_s:
            return True, now_s + period_s
        if now_s >= next_s - 1e-9:  # tolerance: plant times are sums of float steps
            return True, next_s + period_s
        return False, next_s

    def due_frames(self, now_s: float) -> list[can.Message]:
        """Frames to publish at ``now_s``: every ESC's esc.Status and NodeStatus when due (call after update)."""
        frames: list[can.Message] = []
        due, self._next_status_s = self._due(self._next_status_s, now_s, self.status_period_s)
        if due:
            for i, node in enumerate(self.node_ids):
                frames += encode_esc_status(self.status(i), source_node_id=node,
                                            transfer_id=self._tids[i].next(ESC_STATUS_DTID))
        due, self._next_node_status_s = self._due(self._next_node_status_s, now_s, self.node_status_period_s)
        if due:
            uptime = max(0, int(math.floor(now_s - (self._t0_s if self._t0_s is not None else now_s))))
            for i, node in enumerate(self.node_ids):
                frames += encode_node_status(NodeStatus(uptime_s=uptime, health=HEALTH_OK, mode=MODE_OPERATIONAL),
                                             source_node_id=node, transfer_id=self._tids[i].next(NODE_STATUS_DTID))
        return frames

    # ------------------------------------------------------------------------------------------ bus

    def step(self, now_s: float, max_frames: int = 1000) -> np.ndarray:
        """Drain the bus (non-blocking), :meth:`update`, send :meth:`due_frames`; return the normalised command."""
        if self.bus is None:
            raise RuntimeError("EmulatedEscBank.step needs a bus; use receive/update/due_frames without one")
        for _ in range(max_frames):
            try:
                msg = self.bus.recv(0.0)
            except (can.CanError, OSError, ValueError) as exc:
                self._bus_error(exc)
                break
            if msg is None:
                break
            self.receive(msg, now_s)
        u = self.update(now_s)
        for msg in self.due_frames(now_s):
            try:
                self.bus.send(msg)
            except (can.CanError, OSError, ValueError) as exc:
                self._bus_error(exc)
                break
            self.stats.frames_tx += 1
        return u

    def _bus_error(self, exc: BaseException) -> None:
        self.stats.bus_errors += 1
        self.last_bus_error = str(exc)
