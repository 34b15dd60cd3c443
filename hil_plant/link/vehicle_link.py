"""The plant's MAVLink side: it looks like a vehicle (system 1, component 1 by default).

* Transport: UDP. ``udpout:HOST:PORT`` (the default, as ArduSub sends to a
  listening GCS/companion; the socket is bound to 127.0.0.1 when HOST is
  loopback) or ``udpin:HOST:PORT`` (listen; reply to whoever spoke last).
* Streams: each sensor message has an interval (s, None = off); a message is
  due at frame ``k`` when ``k % round(interval / frame_dt) == 0`` (streams
  faster than the frame rate run at the frame rate). MAV_CMD_SET_MESSAGE_INTERVAL
  (−1 off, 0 default, else µs) and REQUEST_DATA_STREAM (ArduSub's groups) change them.
* Commands: MAV_CMD_COMPONENT_ARM_DISARM and MAV_CMD_SET_MESSAGE_INTERVAL are
  answered with COMMAND_ACK; HIL_ACTUATOR_CONTROLS are decoded and returned to
  the server with the arming state at the moment they arrived.
* Faults (default off): each non-marker message is dropped with probability
  ``dropout`` (own RNG, so the noise sequence is unchanged); in realtime every
  datagram is held back ``latency_s`` of wall time.
* :class:`EscInput`: what the ESCs see: zero while disarmed, zero when the command
  is not armed, zero after ``timeout_s`` of plant time without a command.
* :class:`VehicleEvents` (default: none): what trips the autopilot's failsafes, on plant time, in
  the messages a real vehicle sends: a battery that sags (SYS_STATUS and BATTERY_STATUS), ArduSub's
  "Leak Detected" STATUSTEXT, an EKF that loses its position (EKF_STATUS_REPORT), the pilot's
  disarm.
"""
from __future__ import annotations

import errno
import select
import socket
import sys
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from auv.wire import mavlink as codec
from auv.wire.mavlink import FRAME_MARKER, MSG_NAME, SENSOR_MESSAGES, mavlink2

__all__ = ["VehicleLink", "EscInput", "VehicleEvents", "DEFAULT_STREAM_HZ", "DATA_STREAM_GROUPS", "LinkSetupError"]

DEFAULT_STREAM_HZ = {"ATTITUDE": 10.0, "ATTITUDE_QUATERNION": None, "LOCAL_POSITION_NED": None,
                     "HIGHRES_IMU": None, "RAW_IMU": 10.0, "SCALED_PRESSURE": 10.0, "SYS_STATUS": 1.0}
"""Default stream rates (Hz); None = every frame (the control rate). The quaternion carries the
attitude at the frame rate; the Euler ATTITUDE (redundant, and a 25 µs decode) runs at 10 Hz."""

DATA_STREAM_GROUPS = {
    mavlink2.MAV_DATA_STREAM_RAW_SENSORS: ("RAW_IMU", "SCALED_PRESSURE", "HIGHRES_IMU"),
    mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS",),
    mavlink2.MAV_DATA_STREAM_POSITION: ("LOCAL_POSITION_NED",),
    mavlink2.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE", "ATTITUDE_QUATERNION"),
}
DATA_STREAM_GROUPS[mavlink2.MAV_DATA_STREAM_ALL] = tuple(SENSOR_MESSAGES)


class LinkSetupError(ValueError):
    """Bad URL or the socket cannot be opened."""


@dataclass
class EscInput:
    """Latest thruster command, with the ESC timeout in plant time (s)."""

    n: int
    channels: tuple
    timeout_s: float = 0.2
    _u: np.ndarray | None = None
    _armed: bool = False
    _t_s: float = -np.inf

    def put(self, cmd: codec.ActuatorCommand, vehicle_armed: bool, plant_t_s: float) -> None:
        self._u = codec.normalised_by_channel(cmd.controls, self.channels)
        self._armed = vehicle_armed and cmd.armed
        self._t_s = plant_t_s

    def target(self, plant_t_s: float, vehicle_armed: bool) -> np.ndarray | None:
        """Normalised command to apply now, or None (stop)."""
        if not vehicle_armed or not self._armed or self._u is None or plant_t_s - self._t_s > self.timeout_s:
            return None
        return self._u

    def answer(self, cmd: codec.ActuatorCommand, vehicle_armed: bool, plant_t_s: float) -> np.ndarray | None:
        """Lockstep: the command for this frame from its answer (None: stop; a sync token carries none)."""
        if cmd.sync or not (vehicle_armed and cmd.armed):
            return None
        return codec.normalised_by_channel(cmd.controls, self.channels)


@dataclass
class VehicleEvents:
    """Failsafe triggers on plant time ``t`` (s); None = never. See :meth:`step`.

    Attributes
    ----------
    battery_v : (V0, rate): the pack voltage is ``V0 − rate·t`` (V, V/s); SYS_STATUS carries it and
        BATTERY_STATUS (id 0) is sent once a second. None: SYS_STATUS as before (16 V), no BATTERY_STATUS.
    battery_pct : (P0, rate): the remaining capacity ``P0 − rate·t`` (%, %/s), in the same messages.
    leak_at_s : from then on, ArduSub's STATUSTEXT "Leak Detected" (MAV_SEVERITY_CRITICAL), every 20 s
        as ArduSub repeats it (ArduSub/failsafe.cpp ``failsafe_leak_check``).
    ekf_bad : (start, end): EKF_STATUS_REPORT is sent once a second (with any ekf_bad), good flags
        (:data:`auv.wire.mavlink.EKF_FLAGS_GOOD`) outside [start, end), constant-position mode inside
        (end None: to the end of the run).
    disarm_at_s : the pilot disarms the vehicle (once).
    mode_at : (S, MODE): the pilot switches the flight mode (HEARTBEAT custom_mode) to MODE at S (once; the
        ArduSub and PX4 personalities report it).
    """

    battery_v: tuple[float, float] | None = None
    battery_pct: tuple[float, float] | None = None
    leak_at_s: float | None = None
    ekf_bad: tuple[float, float | None] | None = None
    disarm_at_s: float | None = None
    mode_at: tuple[float, int] | None = None
    _next_1hz_s: float = 0.0
    _mode_switched: bool = False
    _next_leak_s: float | None = None
    _disarmed: bool = False

    @property
    def any(self) -> bool:
        return any(v is not None for v in (self.battery_v, self.battery_pct, self.leak_at_s, self.ekf_bad,
                                           self.disarm_at_s, self.mode_at))

    def mode_change(self, t: float) -> int | None:
        """The flight mode the pilot switches to at ``t`` (once), else None."""
        if self.mode_at is None or self._mode_switched or t < self.mode_at[0]:
            return None
        self._mode_switched = True
        return int(self.mode_at[1])

    def voltage_v(self, t: float) -> float | None:
        return None if self.battery_v is None else max(0.0, self.battery_v[0] - self.battery_v[1] * t)

    def remaining_pct(self, t: float) -> float | None:
        return None if self.battery_pct is None else max(0.0, self.battery_pct[0] - self.battery_pct[1] * t)

    def ekf_bad_at(self, t: float) -> bool:
        if self.ekf_bad is None:
            return False
        start, end = self.ekf_bad
        return t >= start and (end is None or t < end)

    def _battery(self, t: float) -> tuple[float, float | None]:
        v = self.voltage_v(t)
        return (16.0 if v is None else v), self.remaining_pct(t)  # 16 V: the codec's fixed SYS_STATUS

    def step(self, t: float) -> tuple[list, bool]:
        """At plant time ``t`` (each frame): ``(messages to send, disarm now)``."""
        msgs = []
        if t >= self._next_1hz_s:
            self._next_1hz_s = t + 1.0
            if self.battery_v is not None or self.battery_pct is not None:
                msgs.append(codec.battery_status(*self._battery(t)))
            if self.ekf_bad is not None:
                msgs.append(codec.ekf_status_report(codec.EKF_FLAGS_NO_POSITION if self.ekf_bad_at(t)
                                                    else codec.EKF_FLAGS_GOOD))
        if self.leak_at_s is not None and t >= self.leak_at_s:
            if self._next_leak_s is None or t >= self._next_leak_s:
                self._next_leak_s = t + 20.0
                msgs.append(codec.statustext(mavlink2.MAV_SEVERITY_CRITICAL, "Leak Detected"))
        disarm = False
        if self.disarm_at_s is not None and not self._disarmed and t >= self.disarm_at_s:
            self._disarmed = disarm = True
        return msgs, disarm

    def sys_status(self, t: float):
        """SYS_STATUS with the battery at ``t`` (None: no battery emulated, the codec's fixed one)."""
        if self.battery_v is None and self.battery_pct is None:
            return None
        return codec.sys_status_battery(*self._battery(t))


class VehicleLink:
    """Parameters
    ----------
    url : ``udpout:HOST:PORT`` or ``udpin:HOST:PORT``.
    frame_dt : sensor frame period (s) = the control period.
    stream_hz : overrides of :data:`DEFAULT_STREAM_HZ` (0 or negative = off).
    """

    def __init__(self, url: str, frame_dt: float, system_id: int = 1, component_id: int = 1,
                 stream_hz: dict | None = None, dropout: float = 0.0, latency_s: float = 0.0, seed: int = 0,
                 log=None):
        kind, _, rest = url.partition(":")
        host, _, port = rest.rpartition(":")
        if kind not in ("udpin", "udpout") or not host or not port.isdigit():
            raise LinkSetupError(f"{url!r}: expected udpout:HOST:PORT or udpin:HOST:PORT")
        self.kind = kind
        try:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setblocking(False)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            if kind == "udpin":
                self.sock.bind((host, int(port)))
                self.peer = None
            else:
                self.peer = (socket.gethostbyname(host), int(port))
                if host == "localhost" or host.startswith("127."):
                    self.sock.bind(("127.0.0.1", 0))
        except OSError as exc:
            raise LinkSetupError(f"{url!r}: {exc}") from None
        if not 0.0 <= dropout < 1.0:
            raise LinkSetupError(f"dropout {dropout} not in [0, 1)")
        self.frame_dt = frame_dt
        self.system_id, self.component_id = system_id, component_id
        self.mav = codec.new_codec(system_id, component_id)
        self.parser = codec.Parser(datagram=True)
        self.intervals: dict[str, float | None] = {}
        for name, hz in DEFAULT_STREAM_HZ.items():
            self._set_hz(name, hz)
        for name, hz in (stream_hz or {}).items():
            if name not in DEFAULT_STREAM_HZ:
                raise LinkSetupError(f"stream {name!r} unknown (known: {', '.join(DEFAULT_STREAM_HZ)})")
            self._set_hz(name, hz if hz and hz > 0 else -1)
        self._defaults = dict(self.intervals)
        self.dropout = dropout
        self.latency_ns = round(latency_s * 1e9)
        self._drop_rng = np.random.default_rng([seed, 0x5EED])
        self._delayed: deque = deque()
        self.armed = False
        self.events = VehicleEvents()  # failsafe triggers (the server sets them and steps them)
        self.clock_ns = None  # the vehicle's clock for TIMESYNC answers (set by the server), ns
        self.sensor_hz: dict[str, float] = {}  # --sensor-rate: a message never faster than its sensor (a DVL at 5 Hz)
        self.counters: dict[str, int] = {"messages_in": 0, "messages_out": 0, "dropped": 0, "bad_frames": 0}
        self.log = log or (lambda s: print(f"hil-plant: {s}", file=sys.stderr))

    # ---------------------------------------------------------------- streams

    def _set_hz(self, name: str, hz) -> None:
        if hz is None:
            self.intervals[name] = self.frame_dt
        elif hz < 0:
            self.intervals[name] = None
        else:
            self.intervals[name] = 1.0 / hz

    def due(self, k: int, lockstep: bool) -> list[str]:
        """Streams due at frame ``k`` (in lockstep the marker is always sent)."""
        out = []
        for name, iv in self.intervals.items():
            if iv is not None and name in self.sensor_hz:  # the sensor's own rate caps what is asked
                iv = max(iv, 1.0 / self.sensor_hz[name])
            if iv is not None and k % max(1, round(iv / self.frame_dt)) == 0:
                out.append(name)
        if lockstep and FRAME_MARKER not in out:
            out.append(FRAME_MARKER)
        return out

    def frame_datagrams(self, frame: codec.SensorFrame, k: int, lockstep: bool) -> list[bytes]:
        """Packed messages of frame ``k`` after dropouts, marker last.

        Realtime: one datagram per message (as a vehicle sends them). Lockstep: the
        whole frame in one datagram (several MAVLink packets back to back, which
        MAVLink over UDP allows), so the autopilot wakes once per frame.
        """
        bufs = []
        for msg in codec.sensor_messages(frame, self.due(k, lockstep)):
            if msg.get_type() == "SYS_STATUS":
                msg = self.events.sys_status(frame.time_s) or msg
            if self.dropout and not (lockstep and msg.get_type() == FRAME_MARKER) \
                    and self._drop_rng.random() < self.dropout:
                self.counters["dropped"] += 1
                continue
            bufs.append(codec.pack(self.mav, msg))
        return [b"".join(bufs)] if lockstep else bufs

    # ---------------------------------------------------------------- transport

    def send_bufs(self, bufs: list[bytes]) -> None:
        if self.latency_ns:
            release = time.monotonic_ns() + self.latency_ns
            self._delayed.extend((release, b) for b in bufs)
            return
        for b in bufs:
            self._sendto(b)

    def send(self, msg) -> None:
        self.send_bufs([codec.pack(self.mav, msg)])

    def send_now(self, msg) -> None:
        """Send at once, past the sensor-latency queue (``--latency-ms`` delays samples, not the link)."""
        self._sendto(codec.pack(self.mav, msg))

    def pack(self, msg) -> bytes:
        """``msg`` packed as the vehicle (our ids, the next sequence number), to be sent later by the caller."""
        return codec.pack(self.mav, msg)

    def answer_timesync(self, m) -> None:
        """Answer a TIMESYNC request (``tc1 = 0``) with the vehicle's clock (:attr:`clock_ns`), at once.

        No answer while the clock is not running (``clock_ns`` returns None: realtime, holding at t = 0)."""
        if m.tc1 != 0 or self.clock_ns is None:
            return
        t = self.clock_ns()
        if t is not None:
            self.send_now(codec.timesync_answer(t, m.ts1))
            self.counters["timesync_answers"] = self.counters.get("timesync_answers", 0) + 1

    def flush_delayed(self, now_ns: int) -> None:
        while self._delayed and self._delayed[0][0] <= now_ns:
            self._sendto(self._delayed.popleft()[1])

    def _sendto(self, buf: bytes) -> None:
        if self.peer is None:
            return
        try:
            self.sock.sendto(buf, self.peer)
            self.counters["messages_out"] += 1
        except OSError as exc:
            if exc.errno not in (errno.ECONNREFUSED, errno.ENOBUFS, errno.EAGAIN):
                raise

    def heartbeat(self) -> None:
        self.send(codec.vehicle_heartbeat(self.armed))

    def poll(self, timeout_s: float) -> bool:
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        return bool(r)

    def receive(self, max_datagrams: int = 1000) -> list[tuple[object, int]]:
        """Read the datagrams waiting; ``(message, rx_ns)`` for each decoded message (counters updated)."""
        got = []
        for _ in range(max_datagrams):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno == errno.ECONNREFUSED:
                    break
                raise
            rx_ns = time.monotonic_ns()
            msgs = self.parser.feed(data)
            if msgs and self.kind == "udpin":
                self.peer = addr
            for m in msgs:
                self.counters["messages_in"] += 1
                got.append((m, rx_ns))
        self.counters["bad_frames"] = self.parser.stats.bad_frames + self.parser.stats.truncated
        return got

    def service(self, max_datagrams: int = 1000) -> list[tuple[codec.ActuatorCommand, bool, int]]:
        """Read what is waiting, answer commands; returns ``(command, armed_then, rx_ns)`` per HIL_ACTUATOR_CONTROLS."""
        out = []
        for m, rx_ns in self.receive(max_datagrams):
            kind = m.get_type()
            if kind == "HIL_ACTUATOR_CONTROLS":
                out.append((codec.decode_actuator_controls(m), self.armed, rx_ns))
            elif kind == "COMMAND_LONG" and m.target_system in (0, self.system_id):
                self._command(m)
            elif kind == "REQUEST_DATA_STREAM" and m.target_system in (0, self.system_id):
                self._data_stream(m)
            elif kind == "TIMESYNC":
                self.answer_timesync(m)
        return out

    # ---------------------------------------------------------------- commands

    def _ack(self, m, result: int) -> None:
        self.send(codec.command_ack(m.command, result, m.get_srcSystem(), m.get_srcComponent()))

    def _command(self, m) -> None:
        if m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = m.param1 > 0.5
            if arm != self.armed:
                self.log("armed" if arm else "disarmed")
            self.armed = arm
            self._ack(m, mavlink2.MAV_RESULT_ACCEPTED)
            self.heartbeat()
        elif m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = MSG_NAME.get(int(m.param1))
            if name not in self.intervals:
                self._ack(m, mavlink2.MAV_RESULT_UNSUPPORTED)
                return
            us = m.param2
            if us < 0:
                self.intervals[name] = None
            elif us == 0:
                self.intervals[name] = self._defaults[name]
            else:
                self.intervals[name] = us * 1e-6
            self._ack(m, mavlink2.MAV_RESULT_ACCEPTED)
        else:
            self._ack(m, mavlink2.MAV_RESULT_UNSUPPORTED)

    def _data_stream(self, m) -> None:
        for name in DATA_STREAM_GROUPS.get(m.req_stream_id, ()):
            if name in self.intervals:
                self.intervals[name] = (1.0 / m.req_message_rate) if (m.start_stop and m.req_message_rate > 0) \
                    else (None if not m.start_stop else self._defaults[name])

    def close(self) -> None:
        self.sock.close()

