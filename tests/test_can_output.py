"""The autopilot's CAN output (in-process virtual bus, simulated time) and the channel-string parser."""
import dataclasses
import errno
import itertools
import socket

import can
import numpy as np
import pytest

from auv.wire import dronecan_esc as dc
from auv.config import load_vehicle
from autopilot.io.can_output import CanThrusterOutput
from auv.wire.can_transport import (
    CanChannelError,
    CanLinkError,
    CanOpenError,
    ChannelSpec,
    open_bus,
    parse_channel,
)
from mixers.curves import get_curve

_names = itertools.count()


def channel() -> str:
    return f"virtual:test-can-output-{next(_names)}"


def thrusters(esc_indices=None):
    ts = load_vehicle("bluerov").thrusters
    if esc_indices is None:
        return ts
    return tuple(dataclasses.replace(t, esc_index=e) for t, e in zip(ts, esc_indices))


def curve_of(t):
    return get_curve(t.curve, max_forward_N=t.max_forward_N, max_reverse_N=t.max_reverse_N)


class Peer:
    """The other end of a virtual bus: collects decoded transfers, can inject frames."""

    def __init__(self, ch):
        self.bus = open_bus(ch)
        self.rx = dc.Reassembler([dc.RAW_COMMAND_DTID, dc.NODE_STATUS_DTID, dc.ESC_STATUS_DTID])

    def transfers(self, now_s=0.0):
        out = []
        while (m := self.bus.recv(0.0)) is not None:
            t = self.rx.push(m, now_s)
            if t is not None:
                out.append(t)
        return out

    def send(self, frames):
        for f in frames:
            self.bus.send(f)

    def close(self):
        self.bus.shutdown()


@pytest.fixture
def link():
    ch = channel()
    out = CanThrusterOutput.from_channel(ch, thrusters())
    peer = Peer(ch)
    yield out, peer
    out.close()
    peer.close()


def test_thrust_goes_to_each_thrusters_esc_index():
    """Permuted indices with a gap: cmd[esc_index] carries that thruster's raw value; unused entries are 0."""
    indices = [6, 4, 0, 1, 2, 3]
    ch = channel()
    ts = thrusters(indices)
    out = CanThrusterOutput(open_bus(ch), ts)
    peer = Peer(ch)
    try:
        thrust = np.array([20.0, -15.0, 5.0, 0.0, -39.9, 51.4])
        raw = out.send(thrust, 0.0)
        (cmd,) = [t.payload.cmd for t in peer.transfers() if t.data_type_id == dc.RAW_COMMAND_DTID]
        assert len(cmd) == 7 and cmd[5] == 0
        for t, f in zip(ts, thrust):
            assert cmd[t.esc_index] == curve_of(t).thrust_to_dronecan_raw(f)
        assert list(cmd) == raw.tolist() == out.last_raw.tolist()
        # Sign convention: positive thrust (along the thruster's axis) → positive raw (forward rotation).
        assert cmd[6] > 0 and cmd[4] < 0 and cmd[1] == 0
    finally:
        out.close()
        peer.close()


def test_neutral_sends_zeros_and_non_finite_thrust_stops_that_thruster(link):
    out, peer = link
    assert out.neutral(0.0)
    out.send(np.array([np.nan, 10.0, np.inf, -10.0, 0.0, 5.0]), 0.01)
    cmds = [t.payload.cmd for t in peer.transfers() if t.data_type_id == dc.RAW_COMMAND_DTID]
    assert cmds[0] == (0,) * 6
    assert cmds[1][0] == 0 and cmds[1][2] == 0 and cmds[1][1] > 0 > cmds[1][3]
    assert out.stats.nonfinite == 1 and out.stats.neutral_tx == 1 and out.stats.commands_tx == 2
    with pytest.raises(ValueError, match="shape"):
        out.send(np.zeros(5), 0.02)


def test_node_status_once_a_second_on_an_absolute_schedule(link):
    out, peer = link
    for k in range(351):  # 100 Hz for 3.5 s of simulated time
        out.send(np.zeros(6), 0.01 * k)
    statuses = [t for t in peer.transfers() if t.data_type_id == dc.NODE_STATUS_DTID]
    assert [s.payload.uptime_s for s in statuses] == [0, 1, 2, 3]
    assert all(s.source_node_id == 10 and s.payload.health == dc.HEALTH_OK for s in statuses)
    assert len({s.transfer_id for s in statuses}) == 4
    out.send(np.zeros(6), 60.0)  # a long gap: one status, not a burst of 56
    out.send(np.zeros(6), 60.5)
    assert len([t for t in peer.transfers() if t.data_type_id == dc.NODE_STATUS_DTID]) == 1
    out.close()  # announces that it goes offline
    (offline,) = [t.payload for t in peer.transfers() if t.data_type_id == dc.NODE_STATUS_DTID]
    assert offline.mode == dc.MODE_OFFLINE and offline.uptime_s == 60


def _status_frames(node, esc_index, tid=0, rpm=1000):
    return dc.encode_esc_status(dc.EscStatus(esc_index=esc_index, error_count=2, voltage_V=16.0, current_A=3.0,
                                             temperature_K=290.0, rpm=rpm, power_rating_pct=12),
                                source_node_id=node, transfer_id=tid)


def test_poll_keeps_the_newest_status_per_esc_index(link):
    out, peer = link
    peer.send(_status_frames(23, 3, tid=0, rpm=100))
    peer.send(_status_frames(23, 3, tid=1, rpm=-200))
    peer.send(_status_frames(20, 0, rpm=50))
    peer.send(dc.encode_node_status(dc.NodeStatus(uptime_s=9), source_node_id=21, transfer_id=0))
    new = out.poll(1.5)
    assert [s.rpm for s in new] == [100, -200, 50]
    assert out.esc[3].status.rpm == -200 and out.esc[3].node_id == 23 and out.esc[3].rx_s == 1.5
    assert out.esc_nodes[21].status.uptime_s == 9
    arrays = out.esc_arrays(2.0)
    assert arrays["rpm"][3] == -200 and arrays["voltage_V"][0] == 16.0 and np.isnan(arrays["rpm"][1])
    assert arrays["age_s"][3] == pytest.approx(0.5)
    assert out.stats.esc_status_rx == 3 and out.stats.node_status_rx == 1 and out.stats.errors == 0


def test_bad_input_is_ignored_and_counted(link):
    out, peer = link
    a, b, c = _status_frames(22, 2)
    peer.send([can.Message(arbitration_id=0x7FF, data=b"\x01", is_extended_id=False)])  # not DroneCAN
    peer.send([can.Message(arbitration_id=(24 << 24) | (1034 << 8) | 22, data=b"", is_extended_id=True)])
    peer.send([b])  # orphan
    peer.send([a, can.Message(arbitration_id=a.arbitration_id, data=bytes(b.data[:-1]) + bytes([b.data[-1] ^ 0x20]),
                              is_extended_id=True)])  # toggle error
    peer.send(_status_frames(99, 2))  # a node that is not one of our ESCs
    peer.send(_status_frames(10, 2))  # somebody else using our node id
    peer.send(_status_frames(24, 17))  # an ESC index we do not command
    peer.send(dc.encode_raw_command([1, 2], source_node_id=40, transfer_id=0))  # another autopilot's command
    corrupted = can.Message(arbitration_id=a.arbitration_id, data=bytes([a.data[0] ^ 0xFF]) + bytes(a.data[1:]),
                            is_extended_id=True)
    peer.send([corrupted, b, c])  # CRC mismatch
    assert out.poll(0.0) == []
    assert out.esc == {}
    d = out.stats.drops
    assert d["not_extended"] == 1 and d["empty"] == 1 and d["orphan"] == 1 and d["toggle"] == 1
    assert d["unknown_node"] == 3 and d["node_id_conflict"] == 3 and d["unknown_esc_index"] == 1
    assert d["unknown_type"] == 1 and d["crc"] == 1  # a 2-entry RawCommand is one frame
    assert out.stats.ignored == d["not_extended"] + d["unknown_node"] + d["unknown_type"]
    assert out.stats.errors == sum(d.values()) - out.stats.ignored
    peer.send(_status_frames(22, 2))  # and good data still gets through
    assert len(out.poll(0.1)) == 1


def test_bus_lost_raises_typed_error_until_reconnected(link):
    out, peer = link
    out.send(np.zeros(6), 0.0)
    out.bus.shutdown()  # the bus disappears under the adapter
    with pytest.raises(CanLinkError, match="send failed"):
        out.send(np.ones(6), 0.01)
    assert not out.link_up and "send failed" in out.link_error
    with pytest.raises(CanLinkError, match="reconnect"):
        out.poll(0.02)
    assert out.neutral(0.03) is False  # never raises: the ESCs time out by themselves
    out.reconnect()
    assert out.link_up and out.stats.reconnects == 1 and out.stats.link_errors == 1
    peer.transfers()
    out.send(np.full(6, 5.0), 0.04)
    (cmd,) = [t.payload.cmd for t in peer.transfers() if t.data_type_id == dc.RAW_COMMAND_DTID]
    assert all(v > 0 for v in cmd)


def test_reconnect_needs_a_way_to_reopen():
    out = CanThrusterOutput(open_bus(channel()), thrusters())
    out.bus.shutdown()
    with pytest.raises(CanLinkError):
        out.send(np.zeros(6), 0.0)
    with pytest.raises(CanLinkError, match="no reopen"):
        out.reconnect()
    out.close()
    with pytest.raises(CanLinkError, match="closed"):
        out.send(np.zeros(6), 0.0)


class FlakyBus(can.BusABC):
    """A bus whose send/recv fail as configured."""

    def __init__(self, send_error=None, recv_error=None):
        super().__init__(channel="flaky")
        self.send_error, self.recv_error, self.sent = send_error, recv_error, []

    def send(self, msg, timeout=None):
        if self.send_error is not None:
            raise self.send_error
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        if self.recv_error is not None:
            raise self.recv_error
        return None, False


def test_full_transmit_queue_is_transient_until_it_persists():
    bus = FlakyBus(send_error=can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS))
    out = CanThrusterOutput(bus, thrusters(), max_consecutive_drops=3)
    out.send(np.zeros(6), 0.0)  # RawCommand dropped, NodeStatus dropped: 2 in a row
    assert out.stats.send_dropped == 2 and out.link_up
    with pytest.raises(CanLinkError, match="transmit queue full"):
        out.send(np.zeros(6), 0.01)
    bus.shutdown()


def test_receive_failure_is_a_link_error():
    bus = FlakyBus(recv_error=OSError(errno.ENETDOWN, "Network is down"))
    out = CanThrusterOutput(bus, thrusters())
    with pytest.raises(CanLinkError, match="receive failed"):
        out.poll(0.0)
    assert out.stats.link_errors == 1
    bus.shutdown()


# ------------------------------------------------------------------------------------------- channel strings

@pytest.mark.parametrize("text, spec", [
    ("socketcan:can0", ChannelSpec("socketcan", "can0")),
    ("socketcan:vcan0", ChannelSpec("socketcan", "vcan0")),
    ("slcan:/dev/ttyACM0@1000000", ChannelSpec("slcan", "/dev/ttyACM0", 1000000)),
    ("slcan:/dev/ttyACM0@500000", ChannelSpec("slcan", "/dev/ttyACM0", 500000)),
    ("slcan:/dev/ttyUSB1", ChannelSpec("slcan", "/dev/ttyUSB1", 1000000)),
    ("virtual:sim", ChannelSpec("virtual", "sim")),
    ("remote:ws://127.0.0.1:54701/", ChannelSpec("remote", "ws://127.0.0.1:54701/")),
    ("remote:ws://127.0.0.1:54701", ChannelSpec("remote", "ws://127.0.0.1:54701/")),
    ("remote:127.0.0.1:54701", ChannelSpec("remote", "ws://127.0.0.1:54701/")),
    ("remote:localhost:1234", ChannelSpec("remote", "ws://127.0.0.1:1234/")),
    ("remote:127.5.6.7:1234", ChannelSpec("remote", "ws://127.5.6.7:1234/")),
])
def test_channel_strings(text, spec):
    assert parse_channel(text) == spec


@pytest.mark.parametrize("text, match", [
    ("vcan0", "expected TRANSPORT:CHANNEL"),
    ("pcan:PCAN_USBBUS1", "unknown transport 'pcan'"),
    ("socketcan:", "missing channel"),
    ("socketcan:a_very_long_interface_name", "interface name"),
    ("slcan:/dev/ttyACM0@123", "bit rate '123'"),
    ("slcan:@1000000", "missing serial device"),
    ("remote:ws://10.0.0.1:5000/", "not a loopback"),
    ("remote:ws://192.168.1.2:5000/", "not a loopback"),
    ("remote:ws://example.com:5000/", "not a loopback"),
    ("remote:ws://[::1]:5000/", "not a loopback"),
    ("remote:ws://127.0.0.1/", "port"),
    ("remote:ws://127.0.0.1:70000/", "(?i)port"),
    ("remote:wss://127.0.0.1:5000/", "plain ws://"),
    ("remote:ws://127.0.0.1:5000/path", "no path"),
])
def test_bad_channel_strings_name_the_problem(text, match):
    with pytest.raises(CanChannelError, match=match):
        parse_channel(text)


def test_open_bus_errors_are_typed():
    with socket.socket() as s:  # a free loopback port with nobody listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(CanOpenError, match="cannot connect to the CAN hub"):
        open_bus(f"remote:ws://127.0.0.1:{port}/")
    with pytest.raises(CanOpenError):
        open_bus("socketcan:nosuchcan9")  # no such interface (or no SocketCAN at all)
    with pytest.raises(CanChannelError):
        open_bus("remote:ws://10.1.2.3:1/")  # refused before any connection is attempted
    assert issubclass(CanOpenError, CanLinkError) and issubclass(CanLinkError, can.CanError)


@pytest.mark.parametrize("host", ["0.0.0.0", "10.0.0.1", "192.168.0.10", "::"])
def test_hub_refuses_to_listen_beyond_loopback(host):
    from auv.wire.can_hub import make_server

    with pytest.raises(ValueError, match="loopback only"):
        make_server(0, host)  # refused before any socket is bound


def test_hub_binds_loopback():
    from auv.wire.can_hub import make_server

    server = make_server(0, "127.0.0.1")
    try:
        assert server.server_address[0] == "127.0.0.1"
    finally:
        server.server_close()
