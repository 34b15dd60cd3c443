"""DroneCAN ESC codec: the autopilot's RawCommand frames, checked bit by bit and with dronecan's own decoder.

The CAN id, tail bytes and CRC are checked against an independent formulation
written here from the DroneCAN v0 specification (not from the code under test):
CRC-16-CCITT (poly 0x1021, init 0xFFFF) seeded with the data type signature, and
the DSDL bit packing (MSB-first stream, little-endian fields).
"""
import math

import can
import dronecan
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv.wire import dronecan_esc as dc
from auv.config import load_vehicle
from autopilot.io.can_output import CanThrusterOutput
from auv.wire.can_transport import open_bus
from mixers.curves import get_curve

# Data type signatures as published with the DSDL (libcanard's generated headers carry the same numbers).
RAW_COMMAND_SIGNATURE = 0x217F5C87D7EC951D
ESC_STATUS_SIGNATURE = 0xA9AF28AEA2FBB254
NODE_STATUS_SIGNATURE = 0x0F0868D0C1A7C6F1


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def base_crc(signature: int) -> int:
    return crc16_ccitt(signature.to_bytes(8, "little"))


def frames_for(can_id: int, payload: bytes, tid: int, signature: int) -> list[can.Message]:
    """Independent DroneCAN v0 framer (classic CAN): CRC prefix when multi-frame, tail bytes, toggle."""
    if len(payload) <= 7:
        return [can.Message(arbitration_id=can_id, data=payload + bytes([0xC0 | tid]), is_extended_id=True)]
    crc = crc16_ccitt(payload, base_crc(signature))
    body = bytes([crc & 0xFF, crc >> 8]) + payload
    chunks = [body[i:i + 7] for i in range(0, len(body), 7)]
    out = []
    for k, chunk in enumerate(chunks):
        tail = (0x80 if k == 0 else 0) | (0x40 if k == len(chunks) - 1 else 0) | (0x20 if k % 2 else 0) | tid
        out.append(can.Message(arbitration_id=can_id, data=chunk + bytes([tail]), is_extended_id=True))
    return out


def unpack_int14_tao(payload: bytes) -> list[int]:
    """Hand decoder of ``int14[<=20] cmd`` with tail-array optimisation."""
    bits = "".join(format(b, "08b") for b in payload)
    out = []
    while len(bits) >= 14:
        low, high = int(bits[0:8], 2), int(bits[8:14], 2)  # little-endian field: low byte first, then 6 high bits
        value = (high << 8) | low
        out.append(value - (1 << 14) if value & (1 << 13) else value)
        bits = bits[14:]
    return out


def message_id(priority: int, dtid: int, node: int) -> int:
    return (priority << 24) | (dtid << 8) | node


def dronecan_decode(frames):
    transfer = dronecan.transport.Transfer()
    transfer.from_frames([dronecan.transport.Frame(m.arbitration_id, bytes(m.data)) for m in frames])
    return transfer


def test_signatures_match_the_dsdl():
    assert dronecan.uavcan.equipment.esc.RawCommand.get_data_type_signature() == RAW_COMMAND_SIGNATURE
    assert dronecan.uavcan.equipment.esc.Status.get_data_type_signature() == ESC_STATUS_SIGNATURE
    assert dronecan.uavcan.protocol.NodeStatus.get_data_type_signature() == NODE_STATUS_SIGNATURE
    assert dronecan.uavcan.equipment.esc.RawCommand.base_crc == base_crc(RAW_COMMAND_SIGNATURE)


def test_autopilot_raw_command_frame_by_frame():
    """What CanThrusterOutput puts on the bus, checked field by field and by dronecan's decoder."""
    vehicle = load_vehicle("bluerov")
    out = CanThrusterOutput(open_bus("virtual:codec-frames"), vehicle.thrusters, node_id=10)
    sniffer = open_bus("virtual:codec-frames")
    try:
        # thrust in thruster order (= ESC order in this vehicle file)
        thrust = np.array([51.4, -39.9, 0.0, 10.0, -10.0, 25.0])
        expected = [0] * 6
        for t, f in zip(vehicle.thrusters, thrust):
            curve = get_curve(t.curve, max_forward_N=t.max_forward_N, max_reverse_N=t.max_reverse_N)
            expected[t.esc_index] = curve.thrust_to_dronecan_raw(f)
        # near full scale both ways (the vehicle's limits sit just inside the T200's capability), and stop;
        # positive thrust (along the thruster's axis) is a positive command: forward rotation
        assert expected[0] > 8000 and expected[1] < -8000 and expected[2] == 0 and expected[3] > 0 > expected[4]
        for k in range(40):  # past a transfer-id wrap (32)
            raw = out.send(thrust, now_s=0.01 * k)
            assert raw.tolist() == expected
            frames = []
            while (m := sniffer.recv(0.0)) is not None:
                frames.append(m)
            commands = [m for m in frames if dc.parse_can_id(m.arbitration_id).data_type_id == dc.RAW_COMMAND_DTID]
            assert len(commands) == 2, "six int14 = 11 bytes + 2 CRC bytes: two frames"
            tid = k % 32
            for m in commands:
                assert m.is_extended_id and not m.is_remote_frame and not m.is_fd
                # priority 8 (bits 28..24), DTID 1030 (bits 23..8), message (bit 7 = 0), source node 10
                assert m.arbitration_id == message_id(8, 1030, 10)
                assert (m.arbitration_id >> 24) & 0x1F == 8
                assert (m.arbitration_id >> 8) & 0xFFFF == 1030
                assert not m.arbitration_id & 0x80 and m.arbitration_id & 0x7F == 10
            first, last = bytes(commands[0].data), bytes(commands[1].data)
            assert len(first) == 8 and len(last) == 7
            assert first[-1] == 0x80 | tid  # SOT, not EOT, toggle 0
            assert last[-1] == 0x40 | 0x20 | tid  # EOT, toggle 1
            body = first[:-1] + last[:-1]
            payload = body[2:]
            assert len(payload) == 11
            assert body[0] | (body[1] << 8) == crc16_ccitt(payload, base_crc(RAW_COMMAND_SIGNATURE))
            assert unpack_int14_tao(payload) == expected
            decoded = dronecan_decode(commands)
            assert list(decoded.payload.cmd) == expected
            assert decoded.source_node_id == 10 and decoded.transfer_priority == 8
            assert decoded.data_type_id == 1030 and decoded.transfer_id == tid
    finally:
        out.close()
        sniffer.shutdown()


def test_node_status_frame():
    (m,) = dc.encode_node_status(dc.NodeStatus(uptime_s=77, health=dc.HEALTH_WARNING, mode=dc.MODE_OPERATIONAL,
                                               vendor_specific_status_code=0xBEEF),
                                 source_node_id=10, transfer_id=5)
    assert m.arbitration_id == message_id(24, 341, 10)
    assert len(m.data) == 8 and m.data[-1] == 0xC0 | 5  # single frame: SOT | EOT, toggle 0, no CRC
    decoded = dronecan_decode([m]).payload
    assert (decoded.uptime_sec, decoded.health, decoded.mode, decoded.vendor_specific_status_code) == (77, 1, 0, 0xBEEF)


def test_esc_status_round_trip():
    status = dc.EscStatus(esc_index=3, error_count=12, voltage_V=15.8, current_A=4.25, temperature_K=288.15,
                          rpm=-2750, power_rating_pct=17)
    frames = dc.encode_esc_status(status, source_node_id=23, transfer_id=31)
    assert len(frames) == 3  # 14 bytes + 2 CRC = 16 → 7 + 7 + 2
    assert [f.data[-1] >> 5 for f in frames] == [0b100, 0b001, 0b010]  # SOT|EOT|toggle: toggle 0, 1, 0
    ours = _push_all(dc.Reassembler([dc.ESC_STATUS_DTID]), frames)
    theirs = dronecan_decode(frames).payload
    assert ours.source_node_id == 23 and ours.transfer_id == 31 and ours.n_frames == 3
    s = ours.payload
    assert (s.esc_index, s.error_count, s.rpm, s.power_rating_pct) == (3, 12, -2750, 17)
    # float16: 11 significant bits
    assert s.voltage_V == pytest.approx(15.8, abs=0.01) and s.current_A == pytest.approx(4.25, abs=1e-3)
    assert s.temperature_K == pytest.approx(288.15, abs=0.13)
    assert (theirs.rpm, theirs.esc_index, theirs.error_count) == (-2750, 3, 12)
    nan = dc.EscStatus(esc_index=0)  # unknown floats are NaN on the wire
    assert math.isnan(_push_all(dc.Reassembler([dc.ESC_STATUS_DTID]),
                                dc.encode_esc_status(nan, source_node_id=20, transfer_id=0)).payload.voltage_V)


def _push_all(reassembler, frames, now_s=0.0):
    result = None
    for f in frames:
        result = reassembler.push(f, now_s)
    return result


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(dc.RAW_MIN, dc.RAW_MAX), min_size=0, max_size=20), st.integers(0, 31),
       st.integers(1, 127))
def test_raw_command_round_trip_any_length(cmd, tid, node):
    frames = dc.encode_raw_command(cmd, source_node_id=node, transfer_id=tid)
    assert len(b"".join(bytes(f.data[:-1]) for f in frames)) == dc.raw_command_payload_len(len(cmd)) + (
        2 if len(frames) > 1 else 0)
    transfer = _push_all(dc.Reassembler([dc.RAW_COMMAND_DTID]), frames)
    assert transfer.payload.cmd == tuple(cmd) and transfer.source_node_id == node and transfer.transfer_id == tid
    assert list(dronecan_decode(frames).payload.cmd) == cmd
    # the independent framer produces the same bytes
    payload = b"".join(bytes(f.data[:-1]) for f in frames)
    payload = payload[2:] if len(frames) > 1 else payload
    assert [bytes(f.data) for f in frames_for(frames[0].arbitration_id, payload, tid, RAW_COMMAND_SIGNATURE)] == \
        [bytes(f.data) for f in frames]


@pytest.mark.parametrize("kwargs, match", [
    (dict(cmd=[8192]), r"cmd\[0\] must be in"),
    (dict(cmd=[-8193]), r"cmd\[0\] must be in"),
    (dict(cmd=[1.0]), "must be an integer"),
    (dict(cmd=[True]), "must be an integer"),
    (dict(cmd=[0] * 21), "at most 20"),
    (dict(cmd=[0], source_node_id=0), "source_node_id"),
    (dict(cmd=[0], source_node_id=128), "source_node_id"),
    (dict(cmd=[0], transfer_id=32), "transfer_id"),
])
def test_encode_rejects_bad_values(kwargs, match):
    args = dict(source_node_id=10, transfer_id=0) | kwargs
    with pytest.raises(dc.CodecError, match=match):
        dc.encode_raw_command(args.pop("cmd"), **args)


def test_encode_accepts_numpy_integers():
    frames = dc.encode_raw_command(np.array([1, -2, 3], dtype=np.int32), source_node_id=10, transfer_id=0)
    assert _push_all(dc.Reassembler([dc.RAW_COMMAND_DTID]), frames).payload.cmd == (1, -2, 3)


def test_parse_can_id():
    assert dc.parse_can_id(message_id(8, 1030, 10)) == dc.CanId(8, 1030, 10, False)
    service = (4 << 24) | (1 << 16) | (1 << 15) | (25 << 8) | 0x80 | 10  # GetNodeInfo request 10 → 25
    assert dc.parse_can_id(service) == dc.CanId(4, 1, 10, True, 25)
    assert dc.parse_can_id((31 << 24) | (0x1234 << 10) | (1 << 8)) == dc.CanId(31, 1, 0, False)  # anonymous


# ------------------------------------------------------------------------------------------------ bad input

RAW_ID = message_id(8, 1030, 10)


def _reject(frames, reason, accept=(dc.RAW_COMMAND_DTID,)):
    r = dc.Reassembler(list(accept))
    with pytest.raises(dc.FrameRejected) as info:
        for f in frames:
            r.push(f, 0.0)
    assert info.value.reason == reason
    return r


def _good():
    return dc.encode_raw_command([100, -200, 300, -400, 500, -600], source_node_id=10, transfer_id=7)


def test_malformed_frames_are_rejected_with_a_reason():
    a, b = _good()
    _reject([can.Message(arbitration_id=RAW_ID, data=b"", is_extended_id=True)], "empty")
    _reject([can.Message(arbitration_id=0x123, data=b"\xc0", is_extended_id=False)], "not_extended")
    _reject([can.Message(arbitration_id=RAW_ID, is_extended_id=True, is_remote_frame=True)], "not_extended")
    _reject([b], "orphan")  # the second frame without the first
    flipped = can.Message(arbitration_id=RAW_ID, data=bytes(b.data[:-1]) + bytes([b.data[-1] ^ 0x20]),
                          is_extended_id=True)
    _reject([a, flipped], "toggle")
    corrupted = can.Message(arbitration_id=RAW_ID, data=bytes([a.data[0], a.data[1], a.data[2] ^ 0x01])
                            + bytes(a.data[3:]), is_extended_id=True)
    _reject([corrupted, b], "crc")
    short_first = can.Message(arbitration_id=RAW_ID, data=bytes(a.data[:5]) + bytes([a.data[-1]]),
                              is_extended_id=True)
    _reject([short_first], "toggle")
    _reject(dc.encode_node_status(dc.NodeStatus(), source_node_id=10, transfer_id=0), "unknown_type")
    service = (4 << 24) | (1 << 16) | (1 << 15) | (25 << 8) | 0x80 | 10
    _reject([can.Message(arbitration_id=service, data=b"\xc0", is_extended_id=True)], "service")
    anonymous = (31 << 24) | (0x1234 << 10) | (2 << 8)
    _reject([can.Message(arbitration_id=anonymous, data=b"\x00\xc0", is_extended_id=True)], "anonymous",
            accept=(dc.NODE_STATUS_DTID,))


def test_wrong_data_type_signature_is_a_crc_error():
    """A sender compiled against another DSDL revision of the type: same DTID, other signature."""
    payload = b"".join(bytes(f.data[:-1]) for f in _good())[2:]
    frames = frames_for(RAW_ID, payload, 7, ESC_STATUS_SIGNATURE)
    _reject(frames, "crc")
    assert _push_all(dc.Reassembler([dc.RAW_COMMAND_DTID]),
                     frames_for(RAW_ID, payload, 7, RAW_COMMAND_SIGNATURE)).payload.cmd[:2] == (100, -200)


@pytest.mark.parametrize("n_bytes", [1, 3, 5, 8, 10, 12, 36, 37, 40])
def test_raw_command_of_impossible_size_is_rejected(n_bytes):
    """Sizes no 0..20-entry RawCommand has (37 B would be 21 entries: too many for int14[<=20])."""
    _reject(frames_for(RAW_ID, bytes(n_bytes), 3, RAW_COMMAND_SIGNATURE), "bad_length")


def test_fixed_size_types_of_wrong_size_are_rejected():
    status_id = message_id(24, dc.ESC_STATUS_DTID, 20)
    _reject(frames_for(status_id, bytes(13), 0, ESC_STATUS_SIGNATURE), "bad_length", accept=(dc.ESC_STATUS_DTID,))
    _reject(frames_for(status_id, bytes(15), 0, ESC_STATUS_SIGNATURE), "bad_length", accept=(dc.ESC_STATUS_DTID,))
    node_id = message_id(24, dc.NODE_STATUS_DTID, 20)
    _reject(frames_for(node_id, bytes(6), 0, NODE_STATUS_SIGNATURE), "bad_length", accept=(dc.NODE_STATUS_DTID,))


def test_stale_and_restarted_transfers_are_evicted_by_passed_in_time():
    a, b = _good()
    r = dc.Reassembler([dc.RAW_COMMAND_DTID], timeout_s=1.0)
    assert r.push(a, 0.0) is None and r.pending == 1
    with pytest.raises(dc.FrameRejected) as info:
        r.push(b, 1.5)  # its first frame was evicted as stale
    assert info.value.reason == "orphan" and r.evicted == ["stale"]
    r.evicted.clear()
    assert r.push(a, 2.0) is None
    assert r.push(a, 2.0) is None and r.evicted == ["restarted"]  # a new start replaces the unfinished one
    assert r.push(b, 2.0).payload.cmd == (100, -200, 300, -400, 500, -600)


def test_receive_counts_rejections_and_evictions_instead_of_raising():
    """Reassembler.receive + count_drop: how both sides' receivers (the CAN output, the plant's ESCs) count."""
    from collections import Counter
    from types import SimpleNamespace

    a, b = _good()
    r = dc.Reassembler([dc.RAW_COMMAND_DTID], timeout_s=1.0)
    stats = SimpleNamespace(drops=Counter(), ignored=0, errors=0)
    drop = lambda reason: dc.count_drop(stats, reason)  # noqa: E731
    assert r.receive(a, 0.0, drop) is None and not stats.drops
    assert r.receive(b, 1.5, drop) is None  # its first frame was evicted as stale: b is an orphan
    assert stats.drops == Counter(stale=1, orphan=1) and stats.errors == 2 and r.evicted == []
    assert r.receive(can.Message(arbitration_id=1, data=b"\x00", is_extended_id=False), 2.0, drop) is None
    assert stats.drops["not_extended"] == 1 and stats.ignored == 1 and stats.errors == 2
    assert r.receive(a, 2.0, drop) is None
    assert r.receive(b, 2.0, drop).payload.cmd == (100, -200, 300, -400, 500, -600)


def test_pending_transfers_are_bounded():
    r = dc.Reassembler([dc.RAW_COMMAND_DTID], max_pending=4)
    for tid in range(10):
        r.push(dc.encode_raw_command([1] * 6, source_node_id=10, transfer_id=tid)[0], 0.0)
    assert r.pending == 4 and r.evicted.count("stale") == 6


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**29 - 1), st.binary(min_size=0, max_size=8), st.booleans()),
                min_size=1, max_size=30))
def test_garbage_only_raises_frame_rejected(frames):
    r = dc.Reassembler([dc.RAW_COMMAND_DTID, dc.ESC_STATUS_DTID, dc.NODE_STATUS_DTID])
    for k, (can_id, data, extended) in enumerate(frames):
        msg = can.Message(arbitration_id=can_id if extended else can_id & 0x7FF, data=data, is_extended_id=extended)
        try:
            r.push(msg, 0.01 * k)
        except dc.FrameRejected as exc:
            assert exc.reason in dc.REJECT_REASONS
