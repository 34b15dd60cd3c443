"""What the preflight hears on the link: the vehicle's heartbeats, streams, version, parameters, status texts.

:class:`Listener` sorts the messages of one vehicle (system, component) and of the
other systems on the link; :class:`Pump` reads the link until a deadline or a
condition, sending our HEARTBEAT (an onboard controller in standby) once a second
and whatever a caller asks each turn (parameter reads, AUTOPILOT_VERSION). Used by
``autopilot check`` (:mod:`autopilot.preflight.check`) and the gate of ``autopilot
run`` (:mod:`autopilot.preflight.gate`). Nothing here moves the vehicle.
"""
from __future__ import annotations

import struct
from typing import Callable, Iterable

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from autopilot.logs.streams import StreamMonitor

__all__ = ["Listener", "Pump", "param_value", "REPLIES", "TYPES", "ParamAsker"]

REPLIES = ("PARAM_VALUE", "COMMAND_ACK", "AUTOPILOT_VERSION", "STATUSTEXT")
"""Messages the vehicle sends in answer to our requests (or once), not as streams: no rate is reported for them."""
TYPES = {mavlink2.MAV_TYPE_SUBMARINE: "submarine", mavlink2.MAV_TYPE_GCS: "ground station",
         mavlink2.MAV_TYPE_ONBOARD_CONTROLLER: "onboard controller"}
_INT_TYPES = {mavlink2.MAV_PARAM_TYPE_INT8, mavlink2.MAV_PARAM_TYPE_UINT8, mavlink2.MAV_PARAM_TYPE_INT16,
              mavlink2.MAV_PARAM_TYPE_UINT16, mavlink2.MAV_PARAM_TYPE_INT32, mavlink2.MAV_PARAM_TYPE_UINT32}


def param_value(value: float, ptype: int, bytewise: bool) -> float:
    """PARAM_VALUE's float as the parameter's value: PX4 (``bytewise``) puts an integer's bytes in the float."""
    if bytewise and ptype in _INT_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return float(value)


class Listener:
    """What the vehicle's system sends (its streams: :class:`~autopilot.logs.streams.StreamMonitor`, any
    component), its heartbeats, version, parameters and status texts, and the other systems on the link;
    ``components``: (sysid, compid) → HEARTBEAT ``type`` of every component heard, the vehicle's included (who shares
    our id: :mod:`autopilot.preflight.identity_check`)."""

    def __init__(self, vehicle_system: int, vehicle_component: int):
        self.vs, self.vc = vehicle_system, vehicle_component
        self.streams = StreamMonitor()
        self.heartbeats: list[float] = []
        self.hb = None
        self.others: dict[int, str] = {}
        self.version = None
        self.params: dict[str, tuple[float, int]] = {}
        self.statustext: list[str] = []
        self.components: dict[tuple[int, int], int] = {}

    def know_heartbeat(self, m) -> bool:
        """The vehicle's HEARTBEAT ``m`` heard before listening began (``run`` waited for it): taken as the one the
        gate waits for (not into the streams: its time is not ours to count rates with). False if ``m`` is not
        from the vehicle's system and component."""
        if m.get_type() != "HEARTBEAT" or (m.get_srcSystem(), m.get_srcComponent()) != (self.vs, self.vc):
            return False
        self.components[(self.vs, self.vc)] = int(m.type)
        self.hb = m
        return True

    def take(self, m, t: float) -> None:
        src = m.get_srcSystem()
        kind = m.get_type()
        if kind == "HEARTBEAT":
            self.components[(src, m.get_srcComponent())] = int(m.type)
        if src != self.vs:
            if kind == "HEARTBEAT":
                self.others[src] = TYPES.get(m.type, f"type {m.type}")
            return
        self.streams.take(t, m)
        if kind == "HEARTBEAT" and m.get_srcComponent() == self.vc:
            self.heartbeats.append(t)
            self.hb = m
        elif kind == "AUTOPILOT_VERSION":
            self.version = m
        elif kind == "PARAM_VALUE":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
            self.params[name.rstrip("\x00")] = (m.param_value, m.param_type)
        elif kind == "STATUSTEXT":
            self.statustext.append(m.text if isinstance(m.text, str) else m.text.decode(errors="replace"))

    def rates(self, t0: float, t1: float) -> dict[str, float]:
        """Stream → rate (Hz) in the window ``[t0, t1]`` (s), replies left out."""
        return self.streams.rates(t0, t1, exclude=REPLIES)

    @property
    def autopilot(self) -> int | None:
        return None if self.hb is None else int(self.hb.autopilot)

    def bytewise(self) -> bool:
        """Integer parameters come bytewise (PX4, or AUTOPILOT_VERSION says so)."""
        return self.autopilot == mavlink2.MAV_AUTOPILOT_PX4 or (
            self.version is not None
            and bool(self.version.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE))

    def decoded(self, names: Iterable[str]) -> dict[str, float]:
        """The answered parameters among ``names``, decoded (name → value)."""
        bw = self.bytewise()
        return {n: param_value(*self.params[n], bw) for n in names if n in self.params}


class Pump:
    """Reads ``link`` into a :class:`Listener` and sends our HEARTBEAT once a second (``clock``: s)."""

    def __init__(self, link, listener: Listener, clock: Callable[[], float]):
        self.link, self.L, self.clock = link, listener, clock
        self.next_hb = 0.0

    def __call__(self, until: float, each: Callable[[float], None] | None = None,
                 done: Callable[[], bool] | None = None) -> None:
        while True:
            now = self.clock()
            if now >= until or (done is not None and done()):
                return
            if now >= self.next_hb:
                self.next_hb = now + 1.0
                self.link.send(codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_STATE_STANDBY))
            if each is not None:
                each(now)
            if self.link.poll(min(0.05, until - now)):  # (until may be math.inf)
                t = self.clock()
                for m in self.link.read(2000):
                    self.L.take(m, t)


class ParamAsker:
    """Each turn of a :class:`Pump`: PARAM_REQUEST_READ for every name not answered yet, and AUTOPILOT_VERSION
    (MAV_CMD_REQUEST_MESSAGE) until it came, every ``every_s``; ``rounds`` counts the requests sent."""

    def __init__(self, link, listener: Listener, names: Iterable[str], every_s: float = 0.5):
        self.link, self.L, self.names, self.every_s = link, listener, list(dict.fromkeys(names)), every_s
        self.last = -1e9
        self.rounds = 0

    def missing(self) -> list[str]:
        return [n for n in self.names if n not in self.L.params]

    def __call__(self, now: float) -> None:
        if now - self.last < self.every_s:
            return
        self.last = now
        self.rounds += 1
        vs, vc = self.L.vs, self.L.vc
        if self.L.version is None:
            self.link.send(codec._command_long(vs, vc, mavlink2.MAV_CMD_REQUEST_MESSAGE,
                                               float(mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)))
        for n in self.missing():
            self.link.send(mavlink2.MAVLink_param_request_read_message(vs, vc, n.encode(), -1))
