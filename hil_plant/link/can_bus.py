"""The plant's thrusters driven from a CAN bus (``hil-plant --can CHANNEL``).

:class:`CanEscInput` puts the emulated ESC nodes (:class:`hil_plant.link.can_escs.EmulatedEscBank`)
on a python-can bus opened from a channel string (:mod:`auv.wire.can_transport`:
``socketcan:vcan0``, ``remote:ws://127.0.0.1:PORT/`` …) and takes the place of the
MAVLink ESC input (:class:`hil_plant.link.vehicle_link.EscInput`) in the server: the
thrusters follow the RawCommands on the bus only, whatever arrives over MAVLink.
CAN ESCs know nothing of the flight controller's arming, so neither does this.

Realtime: every plant sub-step drains the bus, applies the 200 ms command timeout
and publishes esc.Status (20 Hz) and NodeStatus (1 Hz) when due
(:meth:`CanEscInput.target`), on the ESCs' own clock (monotonic, from their
"power-up"): they keep publishing while the plant holds its start at t = 0 (until
the first non-zero command: ``None``, as for the MAVLink routes).

Lockstep: the autopilot answers frame ``k`` with its RawCommand on the bus and then
a sync token over MAVLink that carries how many RawCommands it has issued
(:func:`auv.wire.mavlink.encode_lockstep_sync`). The token may overtake the
CAN frames (different transports), so :meth:`CanEscInput.answer` waits until the
bank has obeyed that many commands (at most ``sync_timeout_s`` of wall time) and
then steps on the newest one: the plant uses the command of frame ``k``, never a
stale one. If the counts drift apart (a command lost while the autopilot's link was
down, a malformed transfer) the wait times out once, is counted
(``can_sync_timeouts``) and the counts are re-based.
"""
from __future__ import annotations

import time
from typing import Sequence

import can
import numpy as np

from auv.wire.mavlink import SYNC_COUNT_MODULUS
from auv.wire.can_transport import CanLinkError, open_bus
from hil_plant.link.can_escs import EmulatedEscBank

__all__ = ["CanEscInput", "CanSetupError"]


class CanSetupError(RuntimeError):
    """The CAN channel could not be opened (the message names the channel and the cause)."""


class CanEscInput:
    """The ESCs on the bus as the server's ESC input (see the module docstring).

    Parameters
    ----------
    thrusters : the plant's thrusters (``esc_index`` from the vehicle file).
    channel : CAN channel string, or an open ``can.BusABC`` (tests).
    timeout_s : ESC command timeout, s of plant time.
    sync_timeout_s : lockstep: the most wall time to wait for a frame's RawCommand.
    """

    def __init__(self, thrusters: Sequence, channel, timeout_s: float = 0.2, sync_timeout_s: float = 0.5,
                 log=None, clock=time.monotonic):
        self.log = log or (lambda s: None)
        self.clock = clock  # realtime: the ESCs' clock
        self._t0 = clock()
        if isinstance(channel, can.BusABC):
            self.bus = channel
        else:
            try:
                self.bus = open_bus(channel)
            except (CanLinkError, ValueError) as exc:
                raise CanSetupError(f"--can {channel}: {exc}") from None
        self.channel = str(channel)
        self.bank = EmulatedEscBank(thrusters, self.bus, timeout_s=timeout_s)
        self.sync_timeout_s = float(sync_timeout_s)
        self.started = False
        self._offset = 0  # token count − commands obeyed, once re-based
        self.counters = {"can_sync_timeouts": 0, "can_sync_wait_max_ms": 0.0}

    # ------------------------------------------------------------ realtime (the server's EscInput interface)

    def put(self, cmd, vehicle_armed: bool, plant_t_s: float) -> None:
        """HIL_ACTUATOR_CONTROLS: not what drives CAN ESCs (ignored)."""

    def target(self, plant_t_s: float, vehicle_armed: bool) -> np.ndarray | None:
        u = self.bank.step(self.clock() - self._t0)  # the ESCs' clock, not plant time (frozen while holding)
        if not self.started:
            if not np.any(self.bank.raw != 0):
                return None
            self.started = True
        return u

    # ------------------------------------------------------------ lockstep

    def answer(self, cmd, vehicle_armed: bool, plant_t_s: float) -> np.ndarray:
        """The command for the frame ``cmd`` answers (a sync token): wait for its RawCommand, step the ESCs."""
        if cmd.sync:
            self._await(cmd.sync_count, plant_t_s)
        return self.bank.step(plant_t_s)

    def _behind(self, count: int) -> int:
        """How many commands the bank still has to obey to reach ``count`` (0 once reached or passed)."""
        want = (count - self._offset) % SYNC_COUNT_MODULUS
        d = (want - self.bank.stats.commands_rx) % SYNC_COUNT_MODULUS
        return 0 if d > SYNC_COUNT_MODULUS // 2 else d

    def _await(self, count: int, plant_t_s: float) -> None:
        if not self._behind(count):
            return
        t0 = time.monotonic()
        deadline = t0 + self.sync_timeout_s
        while self._behind(count):
            left = deadline - time.monotonic()
            if left <= 0:
                self._offset = (count - self.bank.stats.commands_rx) % SYNC_COUNT_MODULUS
                self.counters["can_sync_timeouts"] += 1
                if self.counters["can_sync_timeouts"] in (1, 10, 100):
                    self.log(f"CAN: the frame's RawCommand did not arrive within {self.sync_timeout_s:g} s "
                             f"({self.counters['can_sync_timeouts']} times): stepping on the last command")
                break
            try:
                msg = self.bus.recv(min(left, 0.05))
            except (can.CanError, OSError, ValueError) as exc:
                self.bank.stats.bus_errors += 1
                self.bank.last_bus_error = str(exc)
                time.sleep(min(left, 0.05))
                continue
            if msg is not None:
                self.bank.receive(msg, plant_t_s)
        waited_ms = 1e3 * (time.monotonic() - t0)
        self.counters["can_sync_wait_max_ms"] = max(self.counters["can_sync_wait_max_ms"], round(waited_ms, 3))

    # ------------------------------------------------------------ end

    def stats(self) -> dict:
        return {**self.counters, **{f"esc_{k}": v for k, v in self.bank.stats.as_dict().items()}}

    def close(self) -> None:
        try:
            self.bus.shutdown()
        except (can.CanError, OSError, ValueError):
            pass
