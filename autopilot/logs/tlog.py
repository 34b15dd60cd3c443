"""MAVLink telemetry logs (``.tlog``): the standard framing, written append-only, read robustly.

Format (as MAVProxy and QGroundControl write it, and as pymavlink's
``mavutil.mavlink_connection(path)`` and ``mavlogdump.py`` read it): a sequence of
records, each an 8-byte big-endian unsigned timestamp in microseconds since the
Unix epoch followed by one raw MAVLink packet (v1 ``0xFE`` or v2 ``0xFD``, as it
went over the wire, CRC and signature included). There is no file header and no
record length: the length comes from the packet's own header. Both directions
are interleaved in time order; direction is told by the sender's system and
component ids.

Timestamps of the autopilot's own logs: ``t_us = epoch_offset_us + loop_clock_ns // 1000``,
where the loop clock is quantised to whole microseconds
(:class:`autopilot.loop.clock.StampingClock`), so that replay recovers the loop-clock
time of every record exactly (``epoch_offset_us`` is in the run's ``config.json``).

:class:`TlogWriter` buffers records and writes them with one ``write`` per
:meth:`~TlogWriter.flush`; a killed process leaves a file that ends at a record
boundary or inside the last record. :func:`read_tlog` tolerates that (a
truncated tail is counted and dropped) and resynchronises after garbage much as
pymavlink does: it scans byte by byte for a MAVLink start byte after a timestamp
within three days of the last good one, or of the record that follows (so a
single corrupt timestamp cannot hide the rest of the file).

Long runs: :meth:`TlogWriter.seal` closes the file as the next numbered segment
and starts a new one (:mod:`autopilot.logs.segments`: ``mavlink.tlog`` holds the
newest records, ``mavlink.000001.tlog.xz`` … the older ones, compressed); a
finished run that was sealed at least once has them all in one
``mavlink.tlog.xz`` (concatenated xz streams: ``xz -dk mavlink.tlog.xz`` gives the
plain tlog). :func:`read_tlog_all` reads whichever of these a run directory holds,
:func:`read_tlog` one file (plain, or ``.xz``).

:func:`packet_header` reads the header of one raw packet (sender, sequence
number, message id, payload) without decoding it: pymavlink reads the header only
inside ``MAVLink.decode``, which also checks the CRC and unpacks the payload.
Replay compares our own recorded commands by their payload bytes
(:mod:`autopilot.replay.compare`) and keeps them undecoded until a difference
needs explaining; everything that needs a header field of a raw packet reads it here.
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, NamedTuple

from auv.wire.mavlink import mavlink2, new_codec
from autopilot.logs.segments import next_segment_number, read_segment, segment_name, segment_paths

__all__ = ["TlogRecord", "TlogStats", "TlogWriter", "read_tlog", "read_tlog_all", "tlog_files", "iter_records",
           "decode_record", "MAX_TS_JUMP_US", "PacketHeader", "packet_header", "whole_xz_path"]

_TS = struct.Struct(">Q")
MAGIC_V1 = mavlink2.PROTOCOL_MARKER_V1  # 0xFE
MAGIC_V2 = mavlink2.PROTOCOL_MARKER_V2  # 0xFD
_HEADER_V1 = struct.Struct("<6B")  # magic, len, seq, sysid, compid, msgid (pymavlink's mav10_unpacker)
_HEADER_V2 = struct.Struct("<7BHB")  # magic, len, incompat, compat, seq, sysid, compid, msgid 0..15, 16..23
MAX_TS_JUMP_US = 3 * 24 * 3600 * 1_000_000
"""A timestamp further than this from the previous good one means the reader lost the framing (as pymavlink)."""


@dataclass(frozen=True)
class TlogRecord:
    """One record: ``t_us`` (µs since the Unix epoch), ``data`` (one raw MAVLink packet), file ``offset``."""

    t_us: int
    data: bytes
    offset: int


@dataclass
class TlogStats:
    """What the reader met besides whole records.

    Attributes
    ----------
    records : records framed (whether or not their packet decodes).
    resyncs : times the framing was lost and found again.
    bytes_skipped : bytes dropped while resynchronising.
    truncated_tail_bytes : bytes of an incomplete last record (a killed writer), dropped.
    """

    records: int = 0
    resyncs: int = 0
    bytes_skipped: int = 0
    truncated_tail_bytes: int = 0

    def as_dict(self) -> dict:
        return dict(vars(self))


class PacketHeader(NamedTuple):
    """The header of one raw MAVLink packet, the fields pymavlink's ``MAVLink.decode`` reads.

    Attributes
    ----------
    magic : start byte, :data:`MAGIC_V1` (0xFE) or :data:`MAGIC_V2` (0xFD).
    length : payload length, bytes (MAVLink 2 trims the payload's trailing zero bytes).
    incompat_flags : MAVLink 2 incompatibility flags (``MAVLINK_IFLAG_SIGNED``: a signature follows); 0 in MAVLink 1.
    seq : sequence number (0..255, per sender).
    src_system, src_component : the sender's ids.
    msgid : message id (24 bits in MAVLink 2, 8 in MAVLink 1).
    """

    magic: int
    length: int
    incompat_flags: int
    seq: int
    src_system: int
    src_component: int
    msgid: int

    @property
    def version(self) -> int:
        """MAVLink version of the packet: 1 or 2."""
        return 1 if self.magic == MAGIC_V1 else 2

    @property
    def header_len(self) -> int:
        """Bytes before the payload: 6 (MAVLink 1) or 10 (MAVLink 2)."""
        return mavlink2.HEADER_LEN_V1 if self.magic == MAGIC_V1 else mavlink2.HEADER_LEN_V2

    def payload(self, packet: bytes) -> bytes:
        """The payload bytes of ``packet`` (the packet this header was read from), as on the wire."""
        return bytes(packet[self.header_len: self.header_len + self.length])


def packet_header(packet: bytes) -> PacketHeader:
    """The header of the raw MAVLink packet ``packet`` (v1 or v2); nothing else is checked (no CRC).

    Raises
    ------
    ValueError
        ``packet`` does not start with a MAVLink start byte, or is shorter than its header.
    """
    magic = packet[0] if packet else None
    if magic not in (MAGIC_V1, MAGIC_V2):
        raise ValueError(f"not a MAVLink packet (starts with {bytes(packet[:1]).hex() or 'nothing'})")
    layout = _HEADER_V1 if magic == MAGIC_V1 else _HEADER_V2
    if len(packet) < layout.size:
        raise ValueError(f"{len(packet)} bytes: shorter than a MAVLink header ({layout.size} bytes)")
    if magic == MAGIC_V1:
        _, n, seq, system, component, msgid = _HEADER_V1.unpack_from(packet)
        return PacketHeader(magic, n, 0, seq, system, component, msgid)
    _, n, incompat, _, seq, system, component, lo, hi = _HEADER_V2.unpack_from(packet)
    return PacketHeader(magic, n, incompat, seq, system, component, lo | hi << 16)


def _packet_len(buf, p: int, n: int) -> int | None:
    """Length of the MAVLink packet starting at ``buf[p]`` (0 if not a start byte; None if cut off).

    Reads only the bytes that fix the length (start byte, payload length, MAVLink 2's signed flag), so that a
    record cut inside its header is told from one that is not a record.
    """
    if p >= n:
        return None
    magic = buf[p]
    if magic == MAGIC_V1:
        if p + 2 > n:
            return None
        return mavlink2.HEADER_LEN_V1 + buf[p + 1] + 2
    if magic == MAGIC_V2:
        if p + 3 > n:
            return None
        signature = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if buf[p + 2] & mavlink2.MAVLINK_IFLAG_SIGNED else 0
        return mavlink2.HEADER_LEN_V2 + buf[p + 1] + 2 + signature
    return 0


def _confirmed(data, p: int, size: int, t: int, n: int) -> bool:
    """The record at ``p`` is followed by the end of the file or by another record within three days of it."""
    q = p + 8 + size
    if q == n:
        return True
    if q + 9 > n:
        return False
    (t2,) = _TS.unpack_from(data, q)
    return bool(_packet_len(data, q + 8, n)) and abs(t2 - t) <= MAX_TS_JUMP_US


def iter_records(data: bytes, stats: TlogStats | None = None) -> Iterator[TlogRecord]:
    """Records of a tlog held in memory (see the module docstring for the recovery rules)."""
    st = stats if stats is not None else TlogStats()
    n = len(data)
    p = 0
    last_t: int | None = None
    lost_at: int | None = None
    while p + 8 < n:
        (t,) = _TS.unpack_from(data, p)
        size = _packet_len(data, p + 8, n)
        if size is None:  # the file ends inside this record's header
            break
        # a timestamp far from the previous one is believed when the next record confirms it (the
        # previous one was the corrupt one); otherwise the framing is lost: scan on byte by byte
        plausible = size > 0 and (last_t is None or abs(t - last_t) <= MAX_TS_JUMP_US
                                  or (p + 8 + size <= n and _confirmed(data, p, size, t, n)))
        if not plausible:
            if lost_at is None:
                lost_at = p
            p += 1
            continue
        if p + 8 + size > n:
            break
        if lost_at is not None:
            st.resyncs += 1
            st.bytes_skipped += p - lost_at
            lost_at = None
        st.records += 1
        last_t = t
        yield TlogRecord(t, bytes(data[p + 8: p + 8 + size]), p)
        p += 8 + size
    if lost_at is not None:
        st.resyncs += 1
        st.bytes_skipped += p - lost_at
    st.truncated_tail_bytes += n - p


def read_tlog(path: str | Path) -> tuple[list[TlogRecord], TlogStats]:
    """All records of the file at ``path`` (plain, or xz-compressed if it ends in ``.xz``) and what was dropped
    (never raises on content)."""
    p = Path(path)
    data = read_segment(p) if p.suffix == ".xz" else p.read_bytes()
    st = TlogStats()
    return list(iter_records(data, st)), st


def whole_xz_path(live: str | Path) -> Path:
    """``mavlink.tlog`` → ``mavlink.tlog.xz``: where a finished, sealed run keeps its whole tlog."""
    live = Path(live)
    return live.with_name(live.name + ".xz")


def tlog_files(live: str | Path) -> list[Path]:
    """The files that hold a run's tlog, in order: ``mavlink.tlog.xz`` alone if it exists (a finished run),
    else the sealed segments and the live file (:func:`autopilot.logs.segments.segment_paths`)."""
    whole = whole_xz_path(live)
    return [whole] if whole.is_file() else segment_paths(live)


def read_tlog_all(live: str | Path) -> tuple[list[TlogRecord], TlogStats]:
    """Every record of a run's tlog (see :func:`tlog_files`), as :func:`read_tlog` reads one file.

    Segments are sealed at record boundaries, so their bytes are read as one stream
    (offsets are into that stream).
    """
    data = b"".join(read_segment(p) for p in tlog_files(live))
    st = TlogStats()
    return list(iter_records(data, st)), st


_DECODER = new_codec(0, 0)


def decode_record(rec: TlogRecord | bytes):
    """The MAVLink message of a record, or None if it does not decode (bad CRC, bad length, unknown id).

    Decoding is per packet (``MAVLink.decode`` on the exact bytes), so a bad packet
    cannot disturb the next one.
    """
    data = rec.data if isinstance(rec, TlogRecord) else rec
    try:
        m = _DECODER.decode(bytearray(data))
    except Exception:  # MAVError, struct.error, ValueError from a corrupt field: a packet that does not decode
        return None
    if m is None or m.get_type().startswith("UNKNOWN"):
        return None
    return m


class TlogWriter:
    """Append-only tlog writer; records are buffered and written by :meth:`flush` in one ``write``.

    Parameters
    ----------
    path : file to create (an existing file is appended to).
    epoch_offset_us : added to every ``stamp_ns // 1000`` to give µs since the Unix epoch.
    """

    def __init__(self, path: str | Path, epoch_offset_us: int = 0):
        self.path = Path(path)
        self.epoch_offset_us = int(epoch_offset_us)
        self.records = 0
        self.bytes_written = 0
        self.file_bytes = self.path.stat().st_size if self.path.is_file() else 0  #: bytes in the live file
        self.segments = 0  #: files sealed so far (:meth:`seal`)
        self._buf = bytearray()
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def write(self, stamp_ns: int, packet: bytes) -> None:
        """Queue one packet received or sent at loop-clock time ``stamp_ns``."""
        self.write_us(self.epoch_offset_us + stamp_ns // 1000, packet)

    def write_us(self, t_us: int, packet: bytes) -> None:
        """Queue one packet with an absolute timestamp (µs since the epoch)."""
        self._buf += _TS.pack(t_us)
        self._buf += packet
        self.records += 1

    @property
    def pending_bytes(self) -> int:
        return len(self._buf)

    def flush(self) -> None:
        """Write what is queued (one ``write`` call: a kill leaves whole records, or a cut last one)."""
        if self._buf and self._fd is not None:
            view = memoryview(self._buf)
            while view:
                view = view[os.write(self._fd, view):]
            self.bytes_written += len(self._buf)
            self.file_bytes += len(self._buf)
            self._buf = bytearray()

    def seal(self) -> Path:
        """Flush, rename the file to its next segment (``mavlink.000001.tlog``, …) and go on in a new, empty file
        at :attr:`path`; the sealed segment's path (whole records only: nothing is cut)."""
        self.flush()
        os.close(self._fd)
        self.segments += 1
        sealed = segment_name(self.path, next_segment_number(self.path))
        os.replace(self.path, sealed)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self.file_bytes = 0
        return sealed

    def close(self) -> None:
        if self._fd is not None:
            self.flush()
            os.close(self._fd)
            self._fd = None
