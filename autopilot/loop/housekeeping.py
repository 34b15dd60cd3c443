"""What the loop sends besides commands: our HEARTBEAT at 1 Hz, TIMESYNC requests (live), and stream requests
while an input is missing or, flying, while one coasts through a gap.

Stream requests: SET_MESSAGE_INTERVAL for each stream the loop needs at the loop rate, repeated every
``request_retry_s`` until the inputs arrive; from the second attempt on, if the vehicle refused one or did not
acknowledge all, REQUEST_DATA_STREAM too (older ArduPilot, and firmwares that only know that one). Time (ns,
on the clock the runner passes) comes in; messages go out through ``link.send``.

Flying (ACTIVE), a stream that goes quiet for longer than its staleness limit without the spread (a coast,
:meth:`autopilot.loop.hold.SampleHold.coasting`) is asked for again at once, then at most every
:data:`COAST_REQUEST_S` (:meth:`Housekeeping.on_coast`). Someone else on the link may have changed the rates:
MAVProxy sends REQUEST_DATA_STREAM(ALL, 4 Hz) to the vehicle every 15 s unless started with ``--streamrate -1``,
and the vehicle (ArduSub, the HIL plant) drops the loop's 100 Hz streams to 4 Hz. Measured through MAVProxy
1.8.75 (bluerov-helix, 60 s): waiting for FAILSAFE to ask again gave a FAILSAFE every 15 s; riding the 4 Hz
stream on a staleness limit widened by its gaps, without asking, flew 0.2–0.7 m off the path.
"""
from __future__ import annotations

from auv.wire import mavlink as codec
from auv.wire.mavlink import MSG_ID, mavlink2
from autopilot.loop.clock import NS_PER_S
from autopilot.loop.settings import DATA_STREAMS, STREAMS
from autopilot.loop.state import Mode

__all__ = ["Housekeeping", "SYSTEM_STATUS", "COAST_REQUEST_S"]

COAST_REQUEST_S = 0.5
"""The least time (s) between two stream requests made while coasting."""

SYSTEM_STATUS = {Mode.WAIT_SENSORS: mavlink2.MAV_STATE_STANDBY, Mode.ACTIVE: mavlink2.MAV_STATE_ACTIVE,
                 Mode.FAILSAFE: mavlink2.MAV_STATE_CRITICAL}
"""Our HEARTBEAT's ``system_status`` per loop mode."""


class Housekeeping:
    """HEARTBEAT, TIMESYNC and stream requests (see the module docstring). ``heartbeat(mode)`` builds our
    HEARTBEAT (default: an onboard controller with the mode's system status; the ground-station component
    replaces it with one that announces the guidance mode)."""

    def __init__(self, link, cfg, timing, counters):
        self.link, self.cfg, self.timing, self.counters = link, cfg, timing, counters
        self.heartbeat = lambda mode: codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, SYSTEM_STATUS[mode])
        self.interval_ack: list[int] = []  # results of our SET_MESSAGE_INTERVAL requests
        self._next_hb_ns: int | None = None
        self._next_ts_ns: int | None = None
        self._next_req_ns: int | None = None
        self._req_attempts = 0
        self._next_coast_req_ns: int | None = None

    def on_interval_ack(self, result: int) -> None:
        self.interval_ack.append(result)
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            self.counters["interval_refused"] += 1

    def on_coast(self, now_ns: int) -> bool:
        """A required input is coasting (ACTIVE): ask for the streams again, at most every :data:`COAST_REQUEST_S`
        (``now_ns`` on the cycle's clock). Whether a request went out."""
        if self._next_coast_req_ns is not None and now_ns < self._next_coast_req_ns:
            return False
        self._next_coast_req_ns = now_ns + round(COAST_REQUEST_S * NS_PER_S)
        self._request_streams()
        self.counters["coast_requests"] += 1
        return True

    def _request_streams(self) -> None:
        cfg = self.cfg
        interval_us = 1e6 / cfg.rate_hz
        for name in STREAMS:
            self.link.send(codec.set_message_interval(cfg.vehicle_system, cfg.vehicle_component, MSG_ID[name],
                                                      interval_us))

    def __call__(self, now_ns: int, mode: Mode, vehicle_seen: bool) -> None:
        cfg = self.cfg
        if not cfg.lockstep and vehicle_seen and (self._next_ts_ns is None or now_ns >= self._next_ts_ns):
            self._next_ts_ns = now_ns + round(cfg.timesync_interval_s * NS_PER_S)
            self.link.send(codec.timesync_request(self.timing.sync.request(now_ns)))
        if self._next_hb_ns is None or now_ns >= self._next_hb_ns:
            self._next_hb_ns = now_ns + NS_PER_S
            self.link.send(self.heartbeat(mode))
        if not vehicle_seen or mode is Mode.ACTIVE:
            return
        if self._next_req_ns is not None and now_ns < self._next_req_ns:
            return
        self._next_req_ns = now_ns + round(cfg.request_retry_s * NS_PER_S)
        vs, vc = cfg.vehicle_system, cfg.vehicle_component
        self._request_streams()
        self.counters["interval_requests"] += 1
        refused = any(r != mavlink2.MAV_RESULT_ACCEPTED for r in self.interval_ack)
        if self._req_attempts >= 1 and (refused or len(self.interval_ack) < len(STREAMS)):
            for sid in DATA_STREAMS:
                self.link.send(codec.request_data_stream(vs, vc, sid, round(cfg.rate_hz), True))
            self.counters["data_stream_requests"] += 1
        self._req_attempts += 1
