"""What the loop sends besides commands: our HEARTBEAT at 1 Hz, TIMESYNC requests (live), and stream requests
while an input is missing.

Stream requests: SET_MESSAGE_INTERVAL for each stream the loop needs at the loop rate, repeated every
``request_retry_s`` until the inputs arrive; from the second attempt on, if the vehicle refused one or did not
acknowledge all, REQUEST_DATA_STREAM too (older ArduPilot, and firmwares that only know that one). Time (ns,
on the clock the runner passes) comes in; messages go out through ``link.send``.
"""
from __future__ import annotations

from auv.wire import mavlink as codec
from auv.wire.mavlink import MSG_ID, mavlink2
from autopilot.loop.clock import NS_PER_S
from autopilot.loop.settings import DATA_STREAMS, STREAMS
from autopilot.loop.state import Mode

__all__ = ["Housekeeping", "SYSTEM_STATUS"]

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

    def on_interval_ack(self, result: int) -> None:
        self.interval_ack.append(result)
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            self.counters["interval_refused"] += 1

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
        interval_us = 1e6 / cfg.rate_hz
        for name in STREAMS:
            self.link.send(codec.set_message_interval(vs, vc, MSG_ID[name], interval_us))
        self.counters["interval_requests"] += 1
        refused = any(r != mavlink2.MAV_RESULT_ACCEPTED for r in self.interval_ack)
        if self._req_attempts >= 1 and (refused or len(self.interval_ack) < len(STREAMS)):
            for sid in DATA_STREAMS:
                self.link.send(codec.request_data_stream(vs, vc, sid, round(cfg.rate_hz), True))
            self.counters["data_stream_requests"] += 1
        self._req_attempts += 1
