"""The plant's emulated DroneCAN ESCs, on simulated plant time (no clock, no sleep)."""
import dataclasses
import itertools

import can
import numpy as np
import pytest

from auv.wire import dronecan_esc as dc
from auv.config import load_vehicle
from autopilot.io.can_output import CanThrusterOutput
from auv.wire.can_transport import open_bus
from hil_plant.link.can_escs import EmulatedEscBank, esc_table_for
from hil_plant.physics.thrusters import ThrusterBank
from mixers.curves import get_curve

DT = 0.01  # plant step, s
_names = itertools.count()


def thrusters(esc_indices=None):
    ts = load_vehicle("bluerov").thrusters
    if esc_indices is None:
        return ts
    return tuple(dataclasses.replace(t, esc_index=e) for t, e in zip(ts, esc_indices))


def command(cmd, tid=0, node=dc.DEFAULT_AUTOPILOT_NODE_ID):
    return dc.encode_raw_command(cmd, source_node_id=node, transfer_id=tid)


def feed(bank, frames, now_s):
    for f in frames:
        bank.receive(f, now_s)


def decode(frames):
    rx = dc.Reassembler([dc.ESC_STATUS_DTID, dc.NODE_STATUS_DTID])
    out = []
    for f in frames:
        t = rx.push(f, 0.0)
        if t is not None:
            out.append(t)
    return out


def test_each_esc_obeys_its_index():
    ts = thrusters([5, 3, 1, 0, 2, 4])
    bank = EmulatedEscBank(ts)
    cmd = [8191, -8191, 4096, 0, -100, 2000]
    feed(bank, command(cmd), 0.0)
    u = bank.update(0.0)
    assert u.tolist() == pytest.approx([cmd[t.esc_index] / 8191 for t in ts])
    assert bank.last_command == tuple(cmd) and bank.stats.commands_rx == 1
    assert bank.node_ids == [20 + t.esc_index for t in ts]


def test_thrust_survives_the_wire():
    """Autopilot thrust → raw → ESC → normalised → plant thrust, within the T200 curve's quantisation."""
    ts = thrusters()
    ch = f"virtual:test-escs-{next(_names)}"
    out = CanThrusterOutput(open_bus(ch), ts)
    bank = EmulatedEscBank(ts, open_bus(ch))
    plant = ThrusterBank(ts)
    try:
        thrust = np.array([30.0, -20.0, 12.5, -3.0, 0.0, 45.0])
        out.send(thrust, 0.0)
        plant.set_normalised(bank.step(0.0))
        # 1 raw step is 1/8191 of the 800 µs PWM span (~0.1 µs): far below 0.05 N on the T200 curve
        assert plant.target_N == pytest.approx(thrust, abs=0.05)
    finally:
        out.close()
        bank.bus.shutdown()


def test_command_timeout_is_200_ms_of_plant_time():
    bank = EmulatedEscBank(thrusters())
    feed(bank, command([1000] * 6), 1.0)
    assert bank.update(1.0) == pytest.approx(np.full(6, 1000 / 8191))
    assert bank.update(1.0 + 0.2 - 1e-6).any()  # just before: still running
    assert not bank.update(1.2).any()  # 200 ms without a command: stopped
    assert bank.timed_out.all() and bank.stats.timeouts == 6 and bank.error_count.tolist() == [1] * 6
    assert not bank.update(5.0).any() and bank.stats.timeouts == 6  # counted once per timeout
    feed(bank, command([-500] * 6, tid=1), 5.0)  # a new command restarts them
    assert bank.update(5.0) == pytest.approx(np.full(6, -500 / 8191))


def test_autopilot_stops_sending_and_the_escs_zero_after_200_ms():
    """The plant steps at 100 Hz; the autopilot sends until t = 1 s, then goes silent."""
    ts = thrusters()
    ch = f"virtual:test-escs-{next(_names)}"
    out = CanThrusterOutput(open_bus(ch), ts)
    bank = EmulatedEscBank(ts, open_bus(ch))
    plant = ThrusterBank(ts)
    try:
        last_sent = None
        stopped_at = None
        for k in range(200):
            t = k * DT
            if t <= 1.0 + 1e-9:
                out.send(np.full(6, 20.0), t)
                last_sent = t
            plant.set_normalised(bank.step(t))
            plant.step(DT)
            out.poll(t)
            if stopped_at is None and last_sent is not None and not plant.target_N.any():
                stopped_at = t
        assert stopped_at == pytest.approx(last_sent + 0.2)
        assert np.abs(plant.thrust_N).max() < 1.0  # and the lag has nearly brought the thrust to zero
        assert out.esc_arrays(2.0)["error_count"].tolist() == [1.0] * 6  # telemetry reports the timeout
    finally:
        out.close()
        bank.bus.shutdown()


def test_status_at_20_hz_and_node_status_at_1_hz_from_each_node():
    bank = EmulatedEscBank(thrusters())
    frames = []
    for k in range(200):  # 2 s
        t = k * DT
        if k % 2 == 0:
            feed(bank, command([3000, -3000, 0, 1000, -1000, 8191], tid=k % 32), t)
        bank.update(t)
        frames += bank.due_frames(t)
    transfers = decode(frames)
    status = [x for x in transfers if x.data_type_id == dc.ESC_STATUS_DTID]
    nodes = [x for x in transfers if x.data_type_id == dc.NODE_STATUS_DTID]
    for e in range(6):
        mine = [x for x in status if x.payload.esc_index == e]
        assert len(mine) == 40  # 20 Hz for 2 s (>= 10 Hz required)
        assert {x.source_node_id for x in mine} == {20 + e}
        assert [x.payload.uptime_s for x in nodes if x.source_node_id == 20 + e] == [0, 1]
    assert len({x.transfer_id for x in status if x.source_node_id == 20}) == 32  # counts through 0..31


def test_status_model_follows_the_t200_table():
    bank = EmulatedEscBank(thrusters())
    cmd = [8191, -8191, 0, 4096, -4096, 100]
    for k in range(150):  # 1.5 s: the 0.1 s lag has settled
        feed(bank, command(cmd, tid=k % 32), k * DT)
        bank.update(k * DT)
    table = esc_table_for("t200_16v")
    status = [bank.status(i) for i in range(6)]
    full = np.interp(1900.0, table.pwm_us, table.rpm)
    assert status[0].rpm == pytest.approx(full, abs=5) and status[0].rpm > 0
    assert status[1].rpm < 0  # reverse spins negative (DSDL sign convention)
    assert status[2].rpm == 0 and status[2].current_A == 0.0
    assert status[5].rpm == 0  # 100/8191 ≈ 1505 µs: inside the dead band
    assert status[3].rpm > 0 > status[4].rpm
    assert status[0].current_A == pytest.approx(np.interp(1900.0, table.pwm_us, table.current_A), rel=1e-3)
    assert status[0].voltage_V == 16.0
    assert status[0].power_rating_pct == round(100 * status[0].current_A / table.max_current_A)  # 98 %
    assert all(s.temperature_K == 288.15 for s in status)
    assert bank.operating_u[0] == pytest.approx(1.0, abs=1e-3)


def test_status_lags_the_command():
    bank = EmulatedEscBank(thrusters())
    feed(bank, command([8191] * 6), 0.0)
    bank.update(0.0)
    bank.update(0.1)  # one time constant
    assert bank.operating_u[0] == pytest.approx(1 - np.exp(-1.0), rel=1e-9)


def test_refused_commands_are_counted_and_leave_the_thrusters_alone():
    bank = EmulatedEscBank(thrusters())
    feed(bank, command([800] * 6, tid=0), 0.0)
    before = bank.update(0.0)
    feed(bank, command([100] * 7, tid=1), 0.05)  # too many entries
    feed(bank, command([100] * 5, tid=2), 0.06)  # too few
    feed(bank, command([100] * 6, tid=3, node=42), 0.07)  # not the autopilot
    feed(bank, command([100] * 6, tid=4, node=21), 0.08)  # a node claiming one of our ids
    good = command([100] * 6, tid=5)
    payload = b"".join(bytes(f.data[:-1]) for f in good)[2:]
    crc = 0x1234  # any CRC but the one seeded with RawCommand's signature
    body = bytes([crc & 0xFF, crc >> 8]) + payload
    wrong_sig = [can.Message(arbitration_id=good[0].arbitration_id, data=body[:7] + bytes([0x85]), is_extended_id=True),
                 can.Message(arbitration_id=good[0].arbitration_id, data=body[7:] + bytes([0x65]), is_extended_id=True)]
    feed(bank, wrong_sig, 0.09)
    feed(bank, [can.Message(arbitration_id=good[0].arbitration_id, data=b"", is_extended_id=True),
                can.Message(arbitration_id=0x123, data=b"\x00" * 8, is_extended_id=False),
                good[1]], 0.1)  # empty, 11-bit id, orphan second frame
    feed(bank, dc.encode_node_status(dc.NodeStatus(), source_node_id=10, transfer_id=0), 0.1)  # not a command
    assert bank.update(0.1) == pytest.approx(before)
    d = bank.stats.drops
    assert d["bad_command_length"] == 2 and d["unknown_node"] == 2 and d["node_id_conflict"] == 2  # frames
    assert d["crc"] == 1 and d["empty"] == 1 and d["not_extended"] == 1 and d["orphan"] == 1
    assert d["unknown_type"] == 1 and bank.stats.commands_rx == 1
    assert not bank.update(0.2).any()  # refused frames do not keep the ESCs alive


def test_bus_failure_is_counted_and_the_escs_time_out():
    ch = f"virtual:test-escs-{next(_names)}"
    bank = EmulatedEscBank(thrusters(), open_bus(ch))
    out = CanThrusterOutput(open_bus(ch), thrusters())
    try:
        out.send(np.full(6, 10.0), 0.0)
        assert bank.step(0.0).all()
        bank.bus.shutdown()  # the plant's bus goes away
        assert bank.step(0.1).all()
        assert bank.stats.bus_errors == 2 and bank.last_bus_error  # the receive and the status send
        assert not bank.step(0.2).any()
    finally:
        out.close()


def test_step_needs_a_bus_and_config_is_checked():
    with pytest.raises(RuntimeError, match="needs a bus"):
        EmulatedEscBank(thrusters()).step(0.0)
    with pytest.raises(ValueError, match=">= 10 Hz"):
        EmulatedEscBank(thrusters(), status_period_s=0.2)
    with pytest.raises(ValueError, match="distinct"):
        EmulatedEscBank(thrusters(), node_ids=[20, 20, 21, 22, 23, 24])


def test_paper_vehicle_uses_the_16v_table_as_a_stand_in():
    ts = load_vehicle("paper").thrusters
    bank = EmulatedEscBank(ts)
    assert all(t is esc_table_for("t200_16v") for t in bank.tables)
    feed(bank, command([get_curve("linear", max_forward_N=1.0, max_reverse_N=1.0).thrust_to_dronecan_raw(0.5)] * 6),
         0.0)
    assert bank.update(0.0) == pytest.approx(np.full(6, 4096 / 8191))
