"""Autopilot CAN output ↔ emulated ESCs in another OS process, over the loopback hub (no vcan needed).

Three processes: this one (the autopilot's :class:`CanThrusterOutput`), the hub
(``python -m auv.wire.can_hub``) and a plant child running
:class:`EmulatedEscBank` on a plain ``can.Bus(interface="remote")``, as the plant
process can build it without importing ``autopilot.io``. Only 127.0.0.1 is used;
every child is ended in a ``finally``. Wall-clock waits here are bounded.
"""
import json
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from auv.config import load_vehicle
from auv.wire.can_hub import HubProcess
from autopilot.io.can_output import CanThrusterOutput
from auv.wire.can_transport import CanLinkError, open_bus

pytestmark = pytest.mark.can

N_COMMANDS = 300
ROOT = str(Path(__file__).resolve().parents[1])

PLANT_CHILD = r"""
import json, sys, time
import can
from auv.config import load_vehicle
from hil_plant.link.can_escs import EmulatedEscBank

url, n_expected = sys.argv[1], int(sys.argv[2])
bus = can.Bus(interface="remote", channel=url)
bank = EmulatedEscBank(load_vehicle("bluerov").thrusters, bus)
received = []
print("ready", flush=True)
t0 = time.monotonic()
try:
    while True:
        now = time.monotonic() - t0
        if now > 25.0 or (len(received) >= n_expected and now - bank.last_command_s > 0.15 and now > 1.1):
            break
        before = bank.stats.commands_rx
        msg = bus.recv(0.002)
        while msg is not None:
            bank.receive(msg, now)
            if bank.stats.commands_rx != before:
                received.append(list(bank.last_command))
                before = bank.stats.commands_rx
            msg = bus.recv(0.0)
        bank.update(now)
        for frame in bank.due_frames(now):
            bus.send(frame)
finally:
    print(json.dumps({"commands": received, "stats": bank.stats.as_dict()}), flush=True)
    bus.shutdown()
"""


def _readline(proc, timeout_s):
    readable, _, _ = select.select([proc.stdout], [], [], timeout_s)
    assert readable, f"child did not answer within {timeout_s} s"
    return proc.stdout.readline()


def _end(proc):
    if proc is not None and proc.poll() is None:
        proc.kill()
    if proc is not None:
        proc.wait(5)


def test_commands_and_status_round_trip_between_processes():
    thrusters = load_vehicle("bluerov").thrusters
    hub = plant = out = None
    try:
        hub = HubProcess()
        plant = subprocess.Popen([sys.executable, "-c", PLANT_CHILD, hub.url, str(N_COMMANDS)],
                                 stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True, cwd=ROOT)
        assert _readline(plant, 20.0).strip() == "ready"
        out = CanThrusterOutput.from_channel(hub.channel, thrusters)
        rng = np.random.default_rng(5)
        sent = []
        t0 = time.monotonic()
        for k in range(N_COMMANDS):
            # random thrust within the limits; the last 100 commands hold one value (steady telemetry)
            thrust = rng.uniform(-39.9, 51.4, 6) if k < N_COMMANDS - 100 else np.array([40, -30, 20, -10, 5, -5.0])
            sent.append(out.send(thrust, time.monotonic() - t0).tolist())
            out.poll(time.monotonic() - t0)
            time.sleep(0.004)  # ~250 Hz for ~1.2 s: past the ESC nodes' second NodeStatus (1 Hz)
        deadline = time.monotonic() + 10.0
        while plant.poll() is None and time.monotonic() < deadline:
            out.poll(time.monotonic() - t0)
            time.sleep(0.005)
        report = json.loads(_readline(plant, 10.0))
        assert plant.wait(5) == 0
    finally:
        if out is not None:
            out.close()
        _end(plant)
        if hub is not None:
            hub.stop()
    assert report["commands"] == sent  # every command, in order, every value intact
    assert report["stats"]["errors"] == 0 and report["stats"]["commands_rx"] == N_COMMANDS
    # Joining a running bus can cut into a status transfer: at most its last 2 frames per ESC are orphans.
    assert set(out.stats.drops) <= {"orphan"} and out.stats.drops["orphan"] <= 2 * 6
    assert out.stats.commands_tx == N_COMMANDS
    assert sorted(out.esc) == [0, 1, 2, 3, 4, 5]
    assert {e: out.esc[e].node_id for e in out.esc} == {e: 20 + e for e in range(6)}
    assert sorted(out.esc_nodes) == [20, 21, 22, 23, 24, 25]
    held = sent[-1]
    for e in range(6):  # the telemetry follows the held command's direction
        assert np.sign(out.esc[e].status.rpm) == np.sign(held[e])
        assert out.esc[e].status.voltage_V == 16.0
    assert out.stats.esc_status_rx >= 6 * 10  # >= 1 s of 20 Hz status from each of six ESCs


def test_hub_loss_raises_then_reconnect_recovers():
    thrusters = load_vehicle("bluerov").thrusters
    hub = hub2 = out = peer = None
    try:
        hub = HubProcess()
        out = CanThrusterOutput.from_channel(hub.channel, thrusters)
        out.send(np.zeros(6), 0.0)
        hub.kill()  # the transport disappears mid-run
        with pytest.raises(CanLinkError):
            for k in range(1, 200):  # the first write after the peer died may still be buffered
                out.send(np.ones(6), 0.01 * k)
                out.poll(0.01 * k)
                time.sleep(0.005)
        assert not out.link_up and out.neutral(2.0) is False
        with pytest.raises(CanLinkError):
            out.reconnect()  # nobody listening yet: still down, and says so
        hub2 = HubProcess(port=hub.port)
        out.reconnect()
        peer = open_bus(hub2.channel)
        out.send(np.full(6, 10.0), 3.0)
        got = []
        deadline = time.monotonic() + 5.0
        while len(got) < 2 and time.monotonic() < deadline:
            m = peer.recv(0.1)
            if m is not None and (m.arbitration_id >> 8) & 0xFFFF == 1030:
                got.append(m)
        assert len(got) == 2 and out.stats.reconnects == 1
    finally:
        if out is not None:
            out.close()
        if peer is not None:
            peer.shutdown()
        for h in (hub, hub2):
            if h is not None:
                h.stop()
