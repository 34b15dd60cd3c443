"""The tlog: standard framing that pymavlink reads as it is, a reader that survives damage, exact stamps."""
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from auv.wire import mavlink as codec
from auv.wire.mavlink import new_codec, pack
from autopilot.io.mavlink_link import FakeLink
from autopilot.logs.recorder import RecordingLink
from autopilot.loop.clock import StampingClock
from autopilot.logs.tlog import TlogWriter, decode_record, iter_records, read_tlog
from autopilot.loop.clock import SimulatedClock
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "golden" / "lockstep-mlnn-helix" / "mavlink.tlog"
T0_US = 1_700_000_000_000_000  # 2023-11-14, µs since the epoch


def _packets(n: int = 20) -> list[bytes]:
    mav = new_codec(1, 1)
    out = []
    for k in range(n):
        f = codec.SensorFrame(0.01 * k, np.array([1.0, 2.0, 3.0 + k]), np.eye(3), np.zeros(3), np.array([0.1, 0, 0]),
                              3.0)
        out += [pack(mav, m) for m in codec.sensor_messages(f, ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
                                                                "HIGHRES_IMU"))]
    return out


def _write(path: Path, packets: list[bytes], step_us: int = 1000) -> None:
    w = TlogWriter(path, epoch_offset_us=T0_US)
    for i, p in enumerate(packets):
        w.write(i * step_us * 1000, p)
    w.close()


def test_framing_is_big_endian_microseconds_then_the_raw_packet(tmp_path):
    p = _packets(1)[0]
    w = TlogWriter(tmp_path / "a.tlog", epoch_offset_us=T0_US)
    w.write(2_500_000, p)  # loop clock 2.5 ms → T0 + 2500 µs
    w.close()
    data = (tmp_path / "a.tlog").read_bytes()
    assert data[:8] == struct.pack(">Q", T0_US + 2500) and data[8:] == p


def test_round_trip_and_pymavlink_reads_the_same_messages(tmp_path):
    packets = _packets()
    path = tmp_path / "a.tlog"
    _write(path, packets)
    recs, st = read_tlog(path)
    assert [r.data for r in recs] == packets and st.truncated_tail_bytes == 0 and st.resyncs == 0
    assert [r.t_us for r in recs] == [T0_US + 1000 * i for i in range(len(packets))]
    conn = mavutil.mavlink_connection(str(path))
    theirs = []
    while (m := conn.recv_match()) is not None:
        theirs.append(m)
    assert [m.get_msgbuf() for m in theirs] == packets
    assert [round(m._timestamp * 1e6) for m in theirs] == [r.t_us for r in recs]


def test_the_autopilots_own_tlog_reads_back_with_pymavlink_and_mavlogdump():
    """A tlog written by ``autopilot demo`` (golden fixture): pymavlink sees every record, same types and bytes."""
    recs, st = read_tlog(GOLDEN)
    assert st.truncated_tail_bytes == 0 and len(recs) > 500
    ours = [decode_record(r) for r in recs]
    assert all(m is not None for m in ours)
    conn = mavutil.mavlink_connection(str(GOLDEN))
    theirs = []
    while (m := conn.recv_match()) is not None:
        theirs.append(m)
    assert [m.get_type() for m in theirs] == [m.get_type() for m in ours]
    assert [bytes(m.get_msgbuf()) for m in theirs] == [r.data for r in recs]
    assert {m.get_type() for m in theirs} >= {"HIL_ACTUATOR_CONTROLS", "HIGHRES_IMU", "LOCAL_POSITION_NED",
                                               "ATTITUDE_QUATERNION", "HEARTBEAT"}
    r = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "HIL_ACTUATOR_CONTROLS",
                        str(GOLDEN)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    n_cmd = sum(m.get_type() == "HIL_ACTUATOR_CONTROLS" for m in ours)
    assert r.stdout.count("HIL_ACTUATOR_CONTROLS {") == n_cmd


def test_truncated_tail_is_dropped_and_counted(tmp_path):
    packets = _packets(5)
    path = tmp_path / "a.tlog"
    _write(path, packets)
    data = path.read_bytes()
    for cut in (1, 7, 8 + 3, len(packets[-1]) + 8 - 1):
        recs, st = read_tlog_bytes(data[:-cut])
        assert [r.data for r in recs] == packets[:-1]
        assert st.truncated_tail_bytes == len(packets[-1]) + 8 - cut


def read_tlog_bytes(data: bytes):
    from autopilot.logs.tlog import TlogStats

    st = TlogStats()
    return list(iter_records(data, st)), st


def test_garbage_in_the_middle_is_skipped_and_the_framing_found_again(tmp_path):
    packets = _packets(4)
    path = tmp_path / "a.tlog"
    _write(path, packets)
    data = path.read_bytes()
    k = 8 + len(packets[0])
    bad = data[:k] + b"\x00\x11\x22garbage!" + data[k:]
    recs, st = read_tlog_bytes(bad)
    assert [r.data for r in recs] == packets and st.resyncs == 1 and st.bytes_skipped == 11


def test_a_corrupt_packet_is_framed_but_does_not_decode(tmp_path):
    packets = _packets(3)
    broken = bytearray(packets[1])
    broken[-1] ^= 0xFF  # CRC
    recs, _ = read_tlog_bytes(b"".join(struct.pack(">Q", T0_US + i) + p
                                       for i, p in enumerate([packets[0], bytes(broken), packets[2]])))
    assert len(recs) == 3
    assert [decode_record(r) is None for r in recs] == [False, True, False]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4000), st.binary(min_size=1, max_size=40)), max_size=6))
def test_damage_never_raises(edits):
    """Overwrite random spans of a good tlog with random bytes: the reader and decoder never raise."""
    packets = _packets(6)
    data = bytearray(b"".join(struct.pack(">Q", T0_US + 1000 * i) + p for i, p in enumerate(packets)))
    for pos, junk in edits:
        pos %= len(data)
        data[pos:pos + len(junk)] = junk
    recs, st = read_tlog_bytes(bytes(data))
    for r in recs:
        decode_record(r)
    assert st.records == len(recs) <= len(data) // 9 + 1


def test_recording_link_stamps_with_the_loops_last_clock_reading(tmp_path):
    """Realtime: a message is recorded with the reading the loop took just before ``read`` (its sample stamp)."""
    sim = SimulatedClock(5_000_000_123)  # ns; the stamping clock quantises to µs
    clock = StampingClock(sim)
    inner = FakeLink()
    w = TlogWriter(tmp_path / "a.tlog", epoch_offset_us=T0_US)
    link = RecordingLink(inner, w, lambda: clock.last_ns, lambda: None)
    inner.inject(_packets(1)[0])
    now = clock.now_ns()
    sim.advance_ns(777_000)  # time passes inside read: the stamp is still the reading before it
    msgs = link.read()
    link.send(codec.heartbeat(18, 3))
    w.close()
    recs, _ = read_tlog(tmp_path / "a.tlog")
    assert now == 5_000_000_000 and len(msgs) == 1 and len(recs) == 2
    assert [r.t_us for r in recs] == [T0_US + now // 1000] * 2
    assert recs[0].data == bytes(msgs[0].get_msgbuf())
    assert decode_record(recs[1]).get_type() == "HEARTBEAT"


def test_one_corrupt_timestamp_does_not_hide_the_rest():
    """A record whose timestamp is garbage is lost (as with pymavlink); the records after it confirm each
    other and are read, also when the corrupt one is the first of the file."""
    packets = _packets(2)[:5]
    stamps = [T0_US, T0_US + 1, 2**64 - 5, T0_US + 3, T0_US + 4]
    recs, st = read_tlog_bytes(b"".join(struct.pack(">Q", t) + p for t, p in zip(stamps, packets)))
    assert [r.data for r in recs] == packets[:2] + packets[3:] and st.resyncs == 1
    first_bad = [2**63, T0_US + 1, T0_US + 2, T0_US + 3, T0_US + 4]
    recs, _ = read_tlog_bytes(b"".join(struct.pack(">Q", t) + p for t, p in zip(first_bad, packets)))
    assert [r.data for r in recs] == packets


# ----------------------------------------------------------------- packet headers


def _signed_codec(system: int, component: int):
    mav = new_codec(system, component)
    mav.signing.secret_key = bytes(range(32))
    mav.signing.link_id = 3
    mav.signing.timestamp = 1
    mav.signing.sign_outgoing = True
    return mav


def _packets_v1_v2_signed() -> list[bytes]:
    """Real packets of three framings, senders and sequence numbers varied, message ids above 255 included."""
    from pymavlink.dialects.v10 import ardupilotmega as mavlink1

    out = []
    v2 = new_codec(7, 42)
    v2.seq = 250  # wraps to 0 within the loop
    signed = _signed_codec(1, 1)
    v1 = mavlink1.MAVLink(None, srcSystem=255, srcComponent=190)
    v1.seq = 17
    for k in range(8):
        out.append(pack(v2, codec.heartbeat(18, 3)))
        out.append(pack(v2, codec.mavlink2.MAVLink_button_change_message(10 * k, 5 * k, k)))  # id 257
        out.append(pack(signed, codec.mavlink2.MAVLink_attitude_message(10 * k, 0.1, -0.2, 0.3 * k, 0, 0, 0)))
        out.append(bytes(mavlink1.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(v1)))
        v1.seq = (v1.seq + 1) % 256  # as MAVLink.send does after pack
    return out


def test_packet_header_reads_what_pymavlinks_decoder_reads():
    """Oracle: pymavlink's own header (``MAVLink.decode``), and the payload as the frame layout fixes it from the
    packet's end (header | payload | CRC 2 | signature 13 when signed)."""
    from autopilot.logs.tlog import packet_header

    packets = _packets_v1_v2_signed()
    seen = set()
    for p in packets:
        h = packet_header(p)
        m = new_codec(0, 0).decode(bytearray(p))
        ref = m.get_header()
        assert (h.src_system, h.src_component, h.seq, h.msgid, h.length, h.incompat_flags) == (
            ref.srcSystem, ref.srcComponent, ref.seq, ref.msgId, ref.mlen, ref.incompat_flags)
        assert h.version == (1 if p[0] == 0xFE else 2)
        signature = 13 if h.incompat_flags & 1 else 0
        assert h.payload(p) == p[len(p) - 2 - signature - h.length: len(p) - 2 - signature]
        seen.add((h.version, bool(signature), h.msgid > 255))
    assert seen == {(2, False, False), (2, False, True), (2, True, False), (1, False, False)}
    v2_unsigned = [p for i, p in enumerate(packets) if i % 4 < 2]  # the first sender's, in the order sent
    assert [packet_header(p).seq for p in v2_unsigned] == [(250 + j) % 256 for j in range(16)]
    assert [packet_header(p).seq for p in packets[3::4]] == list(range(17, 25))  # the v1 sender


def test_packet_header_of_a_24_bit_message_id_and_errors():
    """pymavlink packs the header (msgid 0x123456 splits into 16 + 8 bits); what is not a packet raises."""
    import pytest

    from autopilot.logs.tlog import packet_header

    hdr = codec.mavlink2.MAVLink_header(0x123456, incompat_flags=0, mlen=3, seq=9, srcSystem=200, srcComponent=17)
    p = hdr.pack() + b"abc" + b"\0\0"
    h = packet_header(p)
    assert (h.msgid, h.seq, h.src_system, h.src_component, h.length) == (0x123456, 9, 200, 17, 3)
    assert h.payload(p) == b"abc"
    for bad in (b"", b"\x00" * 20, b"\xfd\x03\x00\x00", b"\xfe\x01"):
        with pytest.raises(ValueError):
            packet_header(bad)
