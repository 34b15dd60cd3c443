#!/usr/bin/env python3
"""Benchmarks of the DroneCAN thruster output (about 6 s, bounded to 20 s).

* Latency from the autopilot's send of a RawCommand (``CanThrusterOutput.send``
  called: curves, encoding, two frames written) to the plant's receipt (the
  emulated ESCs obey it: frames relayed by the loopback hub, read, reassembled,
  CRC-checked, decoded), over the loopback transport
  (``python -m auv.wire.can_hub``), for 600 commands at 200 Hz. Both ends
  stamp with CLOCK_MONOTONIC (system-wide on Linux). The plant child blocks in
  ``recv``, so this is the transport's latency; a plant that polls the bus once
  per step adds up to one step. The child also publishes the six ESCs' status at
  20 Hz, as in a run.
* CPU cost, median over many calls: encoding one RawCommand (six entries →
  frames), the whole ``send`` path on a null bus (newtons → raw → frames),
  decoding one RawCommand (two frames → values), encoding one esc.Status.

Examples
--------
    python tools/bench_can.py
    python tools/bench_can.py --json
"""
from __future__ import annotations

import json
import select
import subprocess
import sys
import time

import can
import numpy as np

from _bench import ROOT, machine, machine_line  # first: this checkout on sys.path (tools/_bench.py)
from auv.wire import dronecan_esc as dc
from auv.config import load_vehicle
from auv.wire.can_hub import HubProcess
from autopilot.io.can_output import CanThrusterOutput

N_COMMANDS = 600
PERIOD_S = 0.005  # 200 Hz
N_CPU = 5000
WALL_LIMIT_S = 20.0

RECEIVER = r"""
import json, sys, time
import can
from auv.config import load_vehicle
from hil_plant.link.can_escs import EmulatedEscBank

url, n, limit_s = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
bus = can.Bus(interface="remote", channel=url)
bank = EmulatedEscBank(load_vehicle("bluerov").thrusters, bus)
rx_ns, cmds = [], []
print("ready", flush=True)
t0 = time.monotonic_ns()
try:
    while len(rx_ns) < n and time.monotonic_ns() - t0 < limit_s * 1e9:
        msg = bus.recv(0.002)
        now_ns = time.monotonic_ns()
        if msg is not None:
            before = bank.stats.commands_rx
            bank.receive(msg, (now_ns - t0) / 1e9)
            if bank.stats.commands_rx != before:
                rx_ns.append(now_ns)
                cmds.append(list(bank.last_command))
        now = (time.monotonic_ns() - t0) / 1e9
        bank.update(now)
        for frame in bank.due_frames(now):
            bus.send(frame)
finally:
    print(json.dumps({"rx_ns": rx_ns, "cmds": cmds, "errors": bank.stats.errors}), flush=True)
    bus.shutdown()
"""


class _NullBus(can.BusABC):
    def __init__(self):
        super().__init__(channel="null")

    def send(self, msg, timeout=None):
        pass

    def _recv_internal(self, timeout):
        return None, False


def _median_us(fn, n: int) -> float:
    t = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        t[i] = time.perf_counter_ns() - t0
    return float(np.median(t) / 1e3)


def cpu_costs(n: int = N_CPU) -> dict:
    thrusters = load_vehicle("bluerov").thrusters
    cmd = [8191, -8191, 4096, -4096, 0, 123]
    out = CanThrusterOutput(_NullBus(), thrusters)
    thrust = np.array([30.0, -20.0, 12.5, -3.0, 0.0, 45.0])
    frames = dc.encode_raw_command(cmd, source_node_id=10, transfer_id=0)
    rx = dc.Reassembler([dc.RAW_COMMAND_DTID])
    status = dc.EscStatus(esc_index=3, error_count=0, voltage_V=16.0, current_A=5.2, temperature_K=288.15,
                          rpm=2400, power_rating_pct=21)

    def decode(i):
        rx.push(frames[0], 0.0)
        rx.push(frames[1], 0.0)

    res = {
        "encode_raw_command_median_us": _median_us(
            lambda i: dc.encode_raw_command(cmd, source_node_id=10, transfer_id=i & 31), n),
        "send_path_median_us": _median_us(lambda i: out.send(thrust, i * PERIOD_S), n),
        "decode_raw_command_median_us": _median_us(decode, n),
        "encode_esc_status_median_us": _median_us(
            lambda i: dc.encode_esc_status(status, source_node_id=23, transfer_id=i & 31), n),
    }
    out.close()
    return res


def _pct_us(a: np.ndarray) -> dict:
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(a.max())}


def _readline(proc, timeout_s: float) -> str:
    readable, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not readable:
        raise RuntimeError(f"receiver did not answer within {timeout_s} s")
    return proc.stdout.readline()


def latency(n: int = N_COMMANDS, period_s: float = PERIOD_S, limit_s: float = 12.0) -> dict:
    thrusters = load_vehicle("bluerov").thrusters
    rng = np.random.default_rng(1)
    hub = receiver = out = None
    try:
        hub = HubProcess()
        receiver = subprocess.Popen([sys.executable, "-c", RECEIVER, hub.url, str(n), str(limit_s)],
                                    stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True,
                                    cwd=str(ROOT))
        if _readline(receiver, 15.0).strip() != "ready":
            raise RuntimeError("receiver did not start")
        out = CanThrusterOutput.from_channel(hub.channel, thrusters)
        time.sleep(0.2)  # let the receiver settle into its loop
        tx_ns, sent = [], []
        t0 = time.monotonic_ns()
        deadline = t0
        for k in range(n):
            deadline += int(period_s * 1e9)
            thrust = rng.uniform(-39.9, 51.4, 6)
            tx_ns.append(time.monotonic_ns())
            sent.append(out.send(thrust, (tx_ns[-1] - t0) / 1e9).tolist())
            out.poll((time.monotonic_ns() - t0) / 1e9)
            pause = (deadline - time.monotonic_ns()) / 1e9
            if pause > 0:
                time.sleep(pause)
        report = json.loads(_readline(receiver, limit_s + 5.0))
        receiver.wait(5)
    finally:
        if out is not None:
            out.close()
        if receiver is not None and receiver.poll() is None:
            receiver.kill()
            receiver.wait(5)
        if hub is not None:
            hub.stop()
    rx = np.array(report["rx_ns"], dtype=np.int64)
    intact = report["cmds"] == sent[:len(report["cmds"])]
    lat_us = (rx - np.array(tx_ns[:rx.size], dtype=np.int64)) / 1e3
    return {"commands_sent": n, "commands_received": int(rx.size), "values_intact": bool(intact),
            "receiver_errors": report["errors"], "rate_hz": 1.0 / period_s,
            "latency_us": _pct_us(lat_us) if rx.size else None,
            "esc_status_rx": out.stats.esc_status_rx}


def run(json_out: bool) -> dict:
    """Run the benchmarks; print a report (``json_out``: one JSON object) and return the results."""
    wall0 = time.monotonic()
    res: dict = {**machine(), "transport": "remote (loopback hub)"}
    res.update(cpu_costs())
    res["loopback"] = latency(limit_s=max(2.0, WALL_LIMIT_S - (time.monotonic() - wall0) - 4.0))
    res["wall_s"] = time.monotonic() - wall0
    if json_out:
        print(json.dumps(res))
        return res
    lb = res["loopback"]
    print(machine_line(res))
    print("| benchmark | measured |\n|---|---|")
    print(f"| encode one RawCommand (6 entries → 2 frames), median | {res['encode_raw_command_median_us']:.1f} µs |")
    print(f"| send path on a null bus (N → raw → frames), median | {res['send_path_median_us']:.1f} µs |")
    print(f"| decode one RawCommand (2 frames → values), median | {res['decode_raw_command_median_us']:.1f} µs |")
    print(f"| encode one esc.Status, median | {res['encode_esc_status_median_us']:.1f} µs |")
    if lb["latency_us"] is not None:
        lat = lb["latency_us"]
        print(f"| send → plant receipt over the loopback hub, p50 / p99 / max "
              f"({lb['commands_received']}/{lb['commands_sent']} commands at {lb['rate_hz']:.0f} Hz, values intact: "
              f"{lb['values_intact']}) | {lat['p50']:.0f} / {lat['p99']:.0f} / {lat['max']:.0f} µs |")
    print(f"wall time {res['wall_s']:.1f} s")
    return res


if __name__ == "__main__":
    run("--json" in sys.argv[1:])
