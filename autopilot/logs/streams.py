"""Stream health: how often each message kind comes from a sender, its gaps, a sensor stuck at zero, lost packets.

One judgement for the two readers of a vehicle's streams: ``autopilot check``
(:mod:`autopilot.preflight.check`: live, over listening windows) and the audit of a
foreign log (:mod:`autopilot.logs.audit`: over the whole log). Pure: decoded
messages and their times (s) in, numbers out.

A :class:`StreamMonitor` takes the messages of the senders its caller chooses (check:
every component of the vehicle's system; the audit: the vehicle's system and
component) and keeps, per message kind, the arrival times and whether every reading
of the kind's sensor fields (:data:`SENSOR_FIELDS`) was exactly zero, and per sender
the sequence numbers missing. Two rates, for two questions:

* :meth:`StreamMonitor.rates`: the messages that arrived in a window ``[t0_s, t1_s]``
  (both ends included) over its length: what a listening window delivered (check:
  is the stream at the loop rate now?);
* :attr:`KindStats.rate_hz`: one over the median interval between consecutive
  arrivals: the stream's own rate, which a few long gaps in a long log do not lower
  (the audit: what staleness limit does this input need?).

Two gaps: :attr:`KindStats.max_gap_s`, the longest interval between consecutive
arrivals of one kind; :func:`silences`, the spans of a whole link with no packet at
all, measured from the latest time seen (a record whose time goes backwards neither
opens nor closes one).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

__all__ = ["SENSOR_FIELDS", "KindStats", "StreamMonitor", "kind_stats", "sensor_all_zero", "sequence_lost",
           "silences"]

SENSOR_FIELDS = {
    "ATTITUDE": ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
    "ATTITUDE_QUATERNION": ("q1", "q2", "q3", "q4"),
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
    "HIGHRES_IMU": ("xgyro", "ygyro", "zgyro"),
    "RAW_IMU": ("xgyro", "ygyro", "zgyro"),
    "SCALED_IMU": ("xgyro", "ygyro", "zgyro"),
    "SCALED_IMU2": ("xgyro", "ygyro", "zgyro"),
    "SCALED_IMU3": ("xgyro", "ygyro", "zgyro"),
    "SCALED_PRESSURE": ("press_abs",),
}
"""The fields that must not all be zero for a message kind to count as a live sensor (e.g. ArduSub's SCALED_IMU2
gyro reads zero throughout on a vehicle without a second IMU)."""

SEQ_MODULUS = 256  #: MAVLink sequence numbers count 0..255 per sender, then wrap


def sensor_all_zero(msg, kind: str | None = None) -> bool:
    """True when every one of ``msg``'s :data:`SENSOR_FIELDS` is exactly zero (False for a kind without any)."""
    names = SENSOR_FIELDS.get(kind if kind is not None else msg.get_type())
    return names is not None and all(getattr(msg, n, 0) == 0 for n in names)


def sequence_lost(previous_seq: int, seq: int) -> int:
    """Sequence numbers missing between two consecutive packets of one sender (0 when ``seq`` follows on)."""
    return (seq - previous_seq - 1) % SEQ_MODULUS


def silences(times_s: Iterable[float], longer_than_s: float) -> list[tuple[float, float]]:
    """``(from_s, to_s)`` of every span longer than ``longer_than_s`` with no time in ``times_s`` (in arrival order).

    A span is measured from the latest time seen so far, so that a time that goes backwards (a corrupt
    timestamp, two interleaved clocks) neither opens nor closes one.
    """
    out = []
    latest = None
    for t in times_s:
        if latest is not None and t - latest > longer_than_s:
            out.append((latest, t))
        latest = t if latest is None else max(latest, t)
    return out


@dataclass
class KindStats:
    """One message kind from one sender: count, span, median interval, longest interval, all-zero sensor.

    Attributes
    ----------
    kind : the MAVLink message name.
    count : messages.
    first_s, last_s : time of the first and of the last (s; NaN without any).
    median_dt_s, max_gap_s : median and longest interval between consecutive arrivals (s; NaN below two).
    all_zero : every reading of the kind's :data:`SENSOR_FIELDS` was exactly zero.
    """

    kind: str
    count: int = 0
    first_s: float = math.nan
    last_s: float = math.nan
    median_dt_s: float = math.nan
    max_gap_s: float = math.nan
    all_zero: bool = False

    @property
    def rate_hz(self) -> float:
        """One over the median interval (Hz; NaN below two messages)."""
        return 1.0 / self.median_dt_s if self.median_dt_s > 0 else math.nan

    def as_dict(self) -> dict:
        d = dict(vars(self))
        d["rate_hz"] = self.rate_hz
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def kind_stats(kind: str, times_s: list[float], all_zero: bool) -> KindStats:
    """:class:`KindStats` of arrival times ``times_s`` (in arrival order); ``all_zero`` as the monitor judged it."""
    t = np.asarray(times_s, float)
    s = KindStats(kind, count=int(t.size))
    if t.size:
        s.first_s, s.last_s = float(t[0]), float(t[-1])
        s.all_zero = bool(all_zero)
    if t.size >= 2:
        d = np.diff(t)
        s.median_dt_s = float(np.median(d))
        s.max_gap_s = float(d.max())
    return s


class StreamMonitor:
    """The streams of the senders it is given (see the module docstring).

    Attributes
    ----------
    times : message kind → arrival times (s), in arrival order; kinds in order of first arrival.
    zero : message kind → every reading of its :data:`SENSOR_FIELDS` so far was exactly zero.
    lost : (system, component) → sequence numbers missing from that sender so far.
    """

    def __init__(self):
        self.times: dict[str, list[float]] = {}
        self.zero: dict[str, bool] = {}
        self.lost: dict[tuple[int, int], int] = {}
        self._last_seq: dict[tuple[int, int], int] = {}

    def take(self, t_s: float, msg) -> None:
        """Count the decoded message ``msg`` that arrived at ``t_s``."""
        kind = msg.get_type()
        self.times.setdefault(kind, []).append(t_s)
        self.zero[kind] = self.zero.get(kind, True) and sensor_all_zero(msg, kind)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        last = self._last_seq.get(src)
        if last is not None:
            self.lost[src] = self.lost.get(src, 0) + sequence_lost(last, seq)
        self._last_seq[src] = seq

    def rates(self, t0_s: float, t1_s: float, exclude: Iterable[str] = ()) -> dict[str, float]:
        """Kind → messages that arrived in ``[t0_s, t1_s]`` per second of it (Hz), for the kinds with at least one
        there and not in ``exclude``."""
        span = max(t1_s - t0_s, 1e-6)
        skip = set(exclude)
        out = {}
        for kind, ts in self.times.items():
            n = sum(t0_s <= x <= t1_s for x in ts)
            if n and kind not in skip:
                out[kind] = n / span
        return out

    def stats(self, kind: str, t0_s: float = 0.0) -> KindStats:
        """:class:`KindStats` of ``kind``, times counted from ``t0_s``."""
        return kind_stats(kind, [x - t0_s for x in self.times.get(kind, ())], self.zero.get(kind, False))
