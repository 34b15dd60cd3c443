"""``can``: thrusters on DroneCAN ESCs (``esc.RawCommand``), sensors still over MAVLink.

Message: one ``uavcan.equipment.esc.RawCommand`` per loop cycle on the CAN bus
(:class:`autopilot.io.can_output.CanThrusterOutput`), ``cmd[esc_index]`` =
``rint(8191 u)`` for each thruster (reversible, 0 = stop; ``esc_index`` from the
vehicle file, indices no thruster uses are 0), from node ``--can-node-id`` (10),
with our NodeStatus at 1 Hz. Neutral: every entry 0. The ESCs' ``esc.Status``
(rpm, voltage, current, temperature, error count) is read every cycle and logged
(cycle-log fields ``esc_*``, every frame in ``can.blf``).

Nothing thruster-related goes over MAVLink: the route never arms the flight
controller (the ESCs obey RawCommand directly; arming the flight controller would
let it drive its own outputs). In lockstep against the HIL plant a sync token
follows each command (:func:`auv.wire.mavlink.encode_lockstep_sync`); it
carries the number of RawCommands issued so far, so that the plant steps on the
command of this frame and not on one still in flight on the bus.

Faults: the bus or transport failing (interface down, hub gone, adapter unplugged)
makes :meth:`CanRoute.missing` report ``CAN link``, which puts the loop in
FAILSAFE (and back to ACTIVE once the link is reopened, if the loop recovers).
While down the route tries to reopen the bus every ``reconnect_s`` of loop time.
The ESCs themselves stop a thruster 200 ms after its last command (AP_Periph's
ESC timeout): that bounds a stalled loop or a dead link, so the stall watchdog's
neutral is a second fence here, not the only one.

Vehicle side: the ESCs' node ids (default ``20 + esc_index``) and ESC indices as
in the vehicle file; the flight controller must not drive the same ESCs (on
ArduSub: ``CAN_D1_UC_ESC_BM = 0`` for these indices, or the ESCs on a bus the
flight controller does not run DroneCAN on).
"""
from __future__ import annotations

import threading
from typing import Sequence

import numpy as np

from auv.wire.can_transport import CanLinkError
from autopilot.routes.base import INFO, OK, UNSAFE, CheckContext, Finding, Route

__all__ = ["CanRoute", "ESC_ROW_FIELDS", "ESC_TIMEOUT_S"]

ESC_TIMEOUT_S = 0.2  #: DroneCAN ESCs (AP_Periph) stop a thruster this long after its last RawCommand
ESC_ROW_FIELDS = ("rpm", "voltage_V", "current_A", "temperature_K", "error_count", "age_s")
"""ESC telemetry in the cycle log: field ``esc_<name>`` per thruster (NaN until received)."""


class CanRoute(Route):
    """DroneCAN esc.RawCommand on a CAN bus (sensors over MAVLink)."""

    name = "can"
    arms = False
    personality = "px4-hil"  # the plant's MAVLink side; its ESCs run on the bus (hil-plant --can)
    firmware = "can"
    max_thrusters = 20

    def __init__(self, thrusters: Sequence, target_system: int = 1, target_component: int = 1,
                 system_id: int = 255, thrust_scale: float = 1.0, output=None, reconnect_s: float = 1.0):
        super().__init__(thrusters, target_system, target_component, system_id, thrust_scale)
        self.esc_indices = np.array([int(t.esc_index) for t in thrusters])
        self.output = output  #: :class:`~autopilot.io.can_output.CanThrusterOutput`, or None (replay: no bus)
        self.reconnect_s = float(reconnect_s)
        self.commands_issued = 0  #: RawCommands the loop asked for (sent or not): the sync token's count
        self.transmit = True  #: False in a dry run: nothing goes on the bus
        self.last_error: str | None = None
        self._next_reconnect_s: float | None = None
        self._now_s = 0.0
        self._lock = threading.Lock()  # the stall watchdog may send neutral from its thread

    def attach(self, output) -> None:
        """Use ``output`` (a :class:`~autopilot.io.can_output.CanThrusterOutput`) for the bus."""
        self.output = output

    def log_frames(self, can_log) -> None:
        """Record every frame sent and received with ``can_log()`` (:meth:`RunRecorder.can_log`, opened on first
        use), stamped with the loop clock."""
        if self.output is not None:
            self.output.frame_log = lambda msg, now_s: can_log().log(msg, stamp_ns=round(now_s * 1e9))

    def suppress(self) -> None:
        """Dry run: encode and count, put nothing on the bus (telemetry is still read)."""
        self.transmit = False

    def sync_count(self) -> int:
        return self.commands_issued

    def encode(self, u: np.ndarray, armed: bool, t_s: float, lockstep: bool) -> list:
        self.commands_issued += 1
        out = self.output
        if out is None or not self.transmit:
            return []
        with self._lock:
            if not out.link_up:
                return []
            try:
                if armed:
                    out.send_normalised(u, self._now_s)
                else:
                    out.neutral(self._now_s)
            except CanLinkError as exc:
                self.last_error = str(exc)
        return []

    # ------------------------------------------------------------ loop hooks

    def service(self, now_s: float) -> None:
        self._now_s = now_s
        out = self.output
        if out is None:
            return
        with self._lock:
            if out.link_up:
                try:
                    out.poll(now_s)
                except CanLinkError as exc:
                    self.last_error = str(exc)
                return
            due = self._next_reconnect_s
            if due is not None and now_s < due:
                return
            self._next_reconnect_s = now_s + self.reconnect_s
            try:
                out.reconnect()
                self.last_error = None
                self._next_reconnect_s = None
            except CanLinkError as exc:
                self.last_error = str(exc)

    def missing(self) -> list[str]:
        out = self.output
        if out is None or out.link_up:
            return []
        return [f"CAN link ({out.link_error})"]

    def fill_row(self, row: dict, now_s: float) -> None:
        if self.output is None:
            return
        arrays = self.output.esc_arrays(now_s)
        for k in ESC_ROW_FIELDS:
            row["esc_" + k][:] = arrays[k]

    def summary(self) -> dict | None:
        s = {"commands_issued": self.commands_issued, "last_error": self.last_error}
        if self.output is not None:
            st = self.output.stats
            s.update(frames_tx=st.frames_tx, frames_rx=st.frames_rx, esc_status_rx=st.esc_status_rx,
                     errors=st.errors, **{k: v for k, v in st.as_dict().items()
                                          if k not in ("frames_tx", "frames_rx", "esc_status_rx", "errors")})
        return {"can": s}

    def close(self) -> None:
        if self.output is not None:
            with self._lock:
                self.output.close()

    # ------------------------------------------------------------ vehicle side

    def params_to_read(self) -> list[str]:
        return ["CAN_D1_UC_ESC_BM"]

    def check_params(self, params: dict, ctx: CheckContext) -> list[Finding]:
        out = [Finding(INFO, "CAN bus", "the ESCs are checked with --can CHANNEL (listens to their esc.Status, "
                                        "sends nothing); without it only the MAVLink side is checked")]
        bm = params.get("CAN_D1_UC_ESC_BM")
        if bm is not None and int(bm) & int(sum(1 << int(e) for e in self.esc_indices)):
            out.append(Finding(UNSAFE, "CAN_D1_UC_ESC_BM",
                               f"= {int(bm)}: the flight controller also sends ESC commands to our ESC indices"))
        elif bm is not None:
            out.append(Finding(OK, "CAN_D1_UC_ESC_BM", f"{int(bm)}: the flight controller leaves our ESCs alone"))
        return out

    def vehicle_timeout_s(self, params: dict) -> float | None:
        return ESC_TIMEOUT_S
