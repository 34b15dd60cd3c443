"""The loop with thrusters on CAN (``--output can``): the route in the runner, the plant's ESCs, the demo.

In-process tests use python-can's ``virtual`` bus and simulated clocks; the demo
tests run the three processes (autopilot, plant, loopback hub) on 127.0.0.1 and
end every child in ``finally`` (the Demo class does).
"""
import itertools

import can
import numpy as np
import pytest

from auv.wire import dronecan_esc as dc
from auv.wire import mavlink as codec
from autopilot.io.can_output import CanThrusterOutput
from auv.wire.can_transport import open_bus
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.loop.state import Mode
from autopilot.pipeline import ControlPipeline
from autopilot.routes.registry import DryRun, make_route
from hil_plant.link.can_bus import CanEscInput
from hil_plant.link.can_escs import EmulatedEscBank
from tests.test_autopilot_bad_input import PERIOD_NS, RATE, SC, VEH, feed
from autopilot.io.mavlink_link import FakeLink
from autopilot.loop.clock import SimulatedClock

_names = itertools.count()


def channel() -> str:
    return f"virtual:test-can-loop-{next(_names)}"


class FlakyBus(can.BusABC):
    """A virtual bus whose interface can go down (``net["down"]``: every send/recv raises, as on a dead one)."""

    def __init__(self, ch, net):
        self.inner = open_bus(ch)
        self.net = net
        super().__init__(channel=ch)

    def send(self, msg, timeout=None):
        if self.net["down"]:
            raise can.CanOperationError("interface down")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        if self.net["down"]:
            raise can.CanOperationError("interface down")
        return self.inner.recv(timeout), False

    def shutdown(self):
        super().shutdown()
        self.inner.shutdown()


def can_runner(ch, route=None, lockstep=False, **cfg):
    clock = SimulatedClock()
    link = FakeLink(clock=clock)
    pipe = ControlPipeline(VEH, SC, "pid", 1.0 / RATE, actuators="thrusters")
    net = {"down": False, "opened": 0}

    def reopen():
        if net["down"]:
            raise can.CanOperationError(f"{ch}: no such device")
        net["opened"] += 1
        return FlakyBus(ch, net)

    route = route or make_route("can", VEH)
    inner = route.route if isinstance(route, DryRun) else route
    inner.attach(CanThrusterOutput(reopen(), VEH.thrusters, reopen=reopen))
    runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE, arm=False, lockstep=lockstep, **cfg), clock=clock,
                    watchdog=clock, route=route)
    return runner, link, clock, inner, net


def cycles(runner, link, clock, n, inject=True, bank=None):
    for _ in range(n):
        if inject:
            feed(link, clock.now_ns() / 1e9)
        runner.cycle()
        if bank is not None:
            bank.step(clock.now_ns() / 1e9)
        clock.advance_ns(PERIOD_NS)


def test_one_raw_command_per_cycle_with_the_logged_commands_and_nothing_on_mavlink():
    ch = channel()
    peer = open_bus(ch)
    rx = dc.Reassembler([dc.RAW_COMMAND_DTID, dc.NODE_STATUS_DTID])
    runner, link, clock, route, _ = can_runner(ch)
    cycles(runner, link, clock, 30)
    assert runner.mode is Mode.ACTIVE
    cmds, status = [], []
    while (m := peer.recv(0.0)) is not None:
        t = rx.push(m, 0.0)
        if t is not None:
            (cmds if isinstance(t.payload, dc.RawCommand) else status).append(t)
    assert len(cmds) == 30 and len(status) == 1  # NodeStatus at 1 Hz: the first at once
    assert all(t.source_node_id == 10 for t in cmds + status)
    controls = runner.log.arrays()["controls"]
    esc = [t.esc_index for t in VEH.thrusters]
    for t, u in zip(cmds, controls):
        expected = np.zeros(max(esc) + 1, int)
        expected[esc] = np.rint(8191 * u)
        assert list(t.payload.cmd) == expected.tolist()
    assert any(any(t.payload.cmd) for t in cmds)  # the loop flew (not only neutral)
    assert not link.sent_of("HIL_ACTUATOR_CONTROLS")  # realtime: nothing thruster-related on MAVLink
    assert not [m for m in link.sent_of("COMMAND_LONG") if m.command == codec.mavlink2.MAV_CMD_COMPONENT_ARM_DISARM]
    runner.shutdown()
    neutral = [rx.push(m, 0.0) for m in iter(lambda: peer.recv(0.0), None)]
    last = [t for t in neutral if t is not None and isinstance(t.payload, dc.RawCommand)]
    assert last and not any(last[-1].payload.cmd)  # neutral before exit
    assert not route.output.link_up  # and the bus closed
    peer.shutdown()


def test_lockstep_answer_is_the_raw_command_then_a_sync_token_with_the_count():
    ch = channel()
    peer = open_bus(ch)
    runner, link, clock, route, _ = can_runner(ch, lockstep=False)
    runner.cfg.lockstep = True  # drive cycles directly: the answer format is what is tested
    for k in range(5):
        runner._frame_t = k / RATE
        feed(link, k / RATE)
        runner.cycle()
        clock.advance_ns(PERIOD_NS)
    tokens = [codec.decode_actuator_controls(m) for m in link.sent_of("HIL_ACTUATOR_CONTROLS")]
    assert [t.sync for t in tokens] == [True] * 5 and [t.sync_count for t in tokens] == [1, 2, 3, 4, 5]
    assert all(not t.armed and not t.controls.any() for t in tokens)  # a plant that does not know it stops
    n_cmd = sum(1 for m in iter(lambda: peer.recv(0.0), None) if dc.parse_can_id(m.arbitration_id).data_type_id
                == dc.RAW_COMMAND_DTID)
    assert n_cmd >= 5  # one frame or more per transfer
    runner.shutdown()
    peer.shutdown()


@pytest.mark.parametrize("recover", [True, False])
def test_bus_lost_mid_run_failsafe_says_so_and_recovers_if_configured(recover):
    ch = channel()
    escs = EmulatedEscBank(VEH.thrusters, open_bus(ch))
    runner, link, clock, route, net = can_runner(ch, recover=recover, recover_cycles=3)
    cycles(runner, link, clock, 20, bank=escs)
    assert runner.mode is Mode.ACTIVE and escs.raw.any()
    net["down"] = True  # the interface goes down (and cannot be reopened while it is)
    cycles(runner, link, clock, 1, bank=escs)
    assert runner.mode is Mode.FAILSAFE  # in the cycle that found the bus dead
    assert "CAN link" in runner.events[-1][1] and "interface down" in runner.events[-1][1]
    texts = [m.text for m in link.sent_of("STATUSTEXT")]
    assert any("FAILSAFE" in t and "CAN link" in t for t in texts)  # the operator is told
    cycles(runner, link, clock, 25, bank=escs)  # 250 ms without a command reaching the ESCs
    assert not escs.raw.any() and escs.timed_out.all()  # the ESCs stop on their own after 200 ms
    assert route.output.stats.link_errors >= 1 and not route.output.link_up
    net["down"] = False  # the interface is back
    cycles(runner, link, clock, 100, bank=escs)  # reopen attempts every 1 s of loop time
    assert route.output.link_up and route.output.stats.reconnects == 1
    cycles(runner, link, clock, 10, bank=escs)
    assert runner.mode is (Mode.ACTIVE if recover else Mode.FAILSAFE)
    if recover:
        assert escs.raw.any()  # commands flow again
    else:
        assert not escs.raw.any() and not escs.timed_out.any()  # neutral (zeros) arrives again
    runner.shutdown()
    escs.bus.shutdown()


def test_esc_telemetry_in_the_cycle_log_and_summary():
    ch = channel()
    escs = EmulatedEscBank(VEH.thrusters, open_bus(ch))
    runner, link, clock, route, _ = can_runner(ch)
    cycles(runner, link, clock, 30, bank=escs)
    a = runner.log.arrays()
    assert np.isnan(a["esc_rpm"][0]).all()  # none received before the first status
    assert np.isfinite(a["esc_rpm"][-1]).all() and (a["esc_voltage_V"][-1] > 10).all()
    assert (a["esc_age_s"][-1] <= 0.06).all()  # esc.Status at 20 Hz
    s = runner.summary()["can"]
    assert s["esc_status_rx"] >= 6 * 5 and s["errors"] == 0 and s["frames_tx"] >= 30 and s["commands_issued"] == 30
    runner.shutdown()
    escs.bus.shutdown()


def test_dry_run_puts_nothing_on_the_bus():
    ch = channel()
    peer = open_bus(ch)
    runner, link, clock, route, _ = can_runner(ch, route=DryRun(make_route("can", VEH)))
    cycles(runner, link, clock, 20)
    runner.shutdown()
    assert runner.mode is Mode.ACTIVE and route.commands_issued >= 20
    assert peer.recv(0.0) is None
    peer.shutdown()


# ---------------------------------------------------------------- the plant's side


def _commands(bus, values, start_tid=0):
    for i, v in enumerate(values):
        for f in dc.encode_raw_command([v] * 6, source_node_id=10, transfer_id=(start_tid + i) % 32):
            bus.send(f)


def test_plant_steps_on_the_command_the_token_counts_and_rebases_after_a_loss():
    ch = channel()
    ap = open_bus(ch)
    esc = CanEscInput(VEH.thrusters, open_bus(ch), sync_timeout_s=0.05)
    _commands(ap, [100, 200, 300])
    u = esc.answer(codec.decode_actuator_controls(codec.encode_lockstep_sync(0.0, 3)), True, 0.0)
    assert u == pytest.approx([300 / 8191] * 6)  # the third command, not an earlier one
    assert esc.counters["can_sync_timeouts"] == 0
    _commands(ap, [400], start_tid=3)  # the autopilot issued 5 but one was lost
    u = esc.answer(codec.decode_actuator_controls(codec.encode_lockstep_sync(0.01, 5)), True, 0.01)
    assert esc.counters["can_sync_timeouts"] == 1 and u == pytest.approx([400 / 8191] * 6)
    _commands(ap, [500], start_tid=4)  # re-based: the next token is matched at once
    u = esc.answer(codec.decode_actuator_controls(codec.encode_lockstep_sync(0.02, 6)), True, 0.02)
    assert esc.counters["can_sync_timeouts"] == 1 and u == pytest.approx([500 / 8191] * 6)
    # a plain HIL_ACTUATOR_CONTROLS does not drive CAN ESCs: the bus does
    hil = codec.decode_actuator_controls(codec.encode_actuator_controls(0.03, [1.0] * 6, True, True))
    assert esc.answer(hil, True, 0.03) == pytest.approx([500 / 8191] * 6)
    esc.close()
    ap.shutdown()


# ---------------------------------------------------------------- the demo (three processes, loopback)


DEMO_S = 15.0


def _demo(tmp_path, output, **kw):
    from autopilot.sim.demo import Demo, DemoOptions
    lines = []
    d = Demo(DemoOptions(duration_s=DEMO_S, output=output, run_dir=str(tmp_path / output), **kw), console=lines.append)
    return d, lines


@pytest.mark.can
def test_demo_output_can_tracks_within_5_percent_of_the_mavlink_demo(tmp_path):
    d_hil, _ = _demo(tmp_path, "hil")
    ref = d_hil.run()
    d_can, lines = _demo(tmp_path, "can")
    s = d_can.run()
    assert s["diverged_at_s"] is None and s["mode"] == "lockstep"
    for k in ("ub", "rmse"):
        for a, b in zip(s[k], ref[k]):
            assert abs(a - b) <= 0.05 * b, (k, s[k], ref[k])
    assert abs(s["max_pos_err_last_half_m"] - ref["max_pos_err_last_half_m"]) <= 0.05 * ref["max_pos_err_last_half_m"]
    c = s["can"]
    assert {"frames_tx", "frames_rx", "esc_status_rx", "errors"} <= set(c)
    assert c["errors"] == 0 and c["link_errors"] == 0
    n = int(round(DEMO_S * RATE))
    assert c["commands_tx"] >= n - 2 and c["esc_status_rx"] >= 6 * 20 * (DEMO_S - 1)
    assert c["plant"]["can_sync_timeouts"] == 0 and c["plant"]["esc_commands_rx"] >= n - 2
    assert not d_can.hub.alive()  # the demo's hub is ended
    # every frame in can.blf: the RawCommands out and the ESCs' statuses in
    with can.LogReader(str(tmp_path / "can" / "can.blf")) as r:
        ids = [dc.parse_can_id(m.arbitration_id).data_type_id for m in r]
    assert ids.count(dc.RAW_COMMAND_DTID) >= c["commands_tx"] and ids.count(dc.ESC_STATUS_DTID) >= c["esc_status_rx"]


@pytest.mark.can
def test_demo_output_can_hub_killed_failsafe_and_the_plant_stops_the_thrusters(tmp_path):
    from hil_plant.truth_log import load_truth

    d, lines = _demo(tmp_path, "can")
    state = {}

    def console(text):
        lines.append(text)
        if "FAILSAFE" in text:
            d.request_stop()

    def progress(t, dur):
        if t >= 3.0 and "killed_at" not in state:
            state["killed_at"] = t
            state["cycle"] = d.runner.log.n
            d.hub.kill()

    d.console, d.progress = console, progress
    d.run()
    fs = [text for _, text in d.runner.events if "FAILSAFE" in text]
    assert fs and "CAN link" in fs[0], lines
    a = d.runner.log.arrays()
    first_fs = int(np.argmax(a["mode"] == int(Mode.FAILSAFE)))
    assert first_fs - state["cycle"] <= 3  # within three periods of the kill
    assert (a["controls"][first_fs:] == 0).all()
    _, meta = load_truth(tmp_path / "can" / "truth.npz")
    c = meta["counters"]  # the plant's side: its bus is gone too, so it stepped without the frame's command
    assert c["can_sync_timeouts"] >= 1 or c["esc_bus_errors"] >= 1, c


# ---------------------------------------------------------------- autopilot run --output can (command line)


def _cli(*args, timeout=120):
    import os
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    return subprocess.run([sys.executable, "-m", "autopilot", *args], cwd=root, capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, PYTHONPATH=str(root)))


@pytest.mark.parametrize("args, says", [
    ((), "--output can needs --can CHANNEL"),
    (("--can", "remote:ws://10.1.2.3:5000/"), "127.0.0.0/8"),
    (("--can", "carrier-pigeon:1"), "--can carrier-pigeon:1"),
])
def test_run_output_can_bad_channel_exits_2_naming_the_option(tmp_path, args, says):
    r = _cli("run", "--connect", "udpin:127.0.0.1:0", "--output", "can", "--log-dir", str(tmp_path / "r"), *args)
    assert r.returncode == 2 and says in r.stderr, r.stderr


@pytest.mark.can
def test_run_output_can_lockstep_against_the_plant_and_its_escs(tmp_path):
    import json
    import os
    import socket
    import subprocess
    import sys
    from pathlib import Path
    from auv.wire.can_hub import HubProcess
    root = Path(__file__).resolve().parents[1]
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with HubProcess() as hub:
        plant = subprocess.Popen([sys.executable, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{port}",
                                  "--mode", "lockstep", "--duration", "3", "--can", hub.channel,
                                  "--exit-with-parent", "--run-dir", str(tmp_path / "plant")],
                                 cwd=root, env=dict(os.environ, PYTHONPATH=str(root)), stdin=subprocess.DEVNULL,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            r = _cli("run", "--connect", f"udpin:127.0.0.1:{port}", "--lockstep", "--output", "can", "--can",
                     hub.channel, "--duration", "3", "--exit-on-peer-loss", "--json", "--log-dir",
                     str(tmp_path / "run"), "--quiet")
            plant_err = plant.communicate(timeout=30)[1]
        finally:
            if plant.poll() is None:
                plant.kill()
                plant.wait()
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["output"]["route"] == "can" and out["can"]["errors"] == 0 and out["can"]["esc_status_rx"] > 0
    assert out["can"]["commands_tx"] >= 299, out["can"]
    assert plant.returncode == 0 and "can_sync" not in plant_err, plant_err
    a = np.load(tmp_path / "run" / "autopilot.npz")
    assert (a["mode"][5:] == int(Mode.ACTIVE)).all(), (np.flatnonzero(a["mode"] != int(Mode.ACTIVE)), out["events"])
    assert np.isfinite(a["esc_rpm"][-1]).all(), a["esc_rpm"][-5:]
    assert (tmp_path / "run" / "can.blf").stat().st_size > 0


# ---------------------------------------------------------------- autopilot check --output can --can CHANNEL


class _FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        self.t += 0.01
        return self.t


def _check_on(ch, traffic, listen_s=0.2):
    from autopilot.preflight.can_bus import check_can_bus
    out = CanThrusterOutput(open_bus(ch), VEH.thrusters)
    traffic()  # what the bus carries while check listens (queued for it: the virtual bus delivers in order)
    try:
        return check_can_bus(out, listen_s, clock=_FakeClock(), sleep=lambda s: None)
    finally:
        out._shutdown_bus()


def _levels(findings):
    return {f.what: f.level for f in findings}


def test_check_can_reports_every_esc_and_sends_nothing():
    ch = channel()
    watcher = open_bus(ch)
    bank = EmulatedEscBank(VEH.thrusters, open_bus(ch))

    def traffic():
        for k in range(4):  # 4 statuses per ESC (20 Hz)
            bank.step(k * 0.05)
    rep, found = _check_on(ch, traffic)
    lv = _levels(found)
    assert all(lv[f"ESC {t.esc_index} ({t.name})"] == "ok" for t in VEH.thrusters), found
    assert [e["node"] for e in rep["escs"]] == [20 + t.esc_index for t in VEH.thrusters]
    assert all(e["status_hz"] >= 10 and e["voltage_V"] > 10 for e in rep["escs"])
    ours = [m for m in iter(lambda: watcher.recv(0.0), None) if dc.parse_can_id(m.arbitration_id).source_node_id == 10]
    assert not ours  # passive: not one frame from us
    bank.bus.shutdown()
    watcher.shutdown()


def test_check_can_finds_a_silent_esc_and_a_second_commander():
    ch = channel()
    bank = EmulatedEscBank(VEH.thrusters[1:], open_bus(ch))  # the first thruster's ESC is not there
    other = open_bus(ch)

    def traffic():
        for k in range(4):
            bank.step(k * 0.05)
            for f in dc.encode_raw_command([0] * 6, source_node_id=3, transfer_id=k):  # the flight controller
                other.send(f)
    rep, found = _check_on(ch, traffic)
    lv = _levels(found)
    t0 = VEH.thrusters[0]
    assert lv[f"ESC {t0.esc_index} ({t0.name})"] == "error"
    assert lv["esc.RawCommand"] == "unsafe" and rep["raw_command_sources"] == {3: 4}
    assert rep["escs"][0]["node"] is None
    bank.bus.shutdown()
    other.shutdown()


def test_demo_output_can_with_a_dead_bus_says_so_and_exits_3(tmp_path):
    r = _cli("demo", "--output", "can", "--can", "remote:ws://127.0.0.1:1/", "--duration", "1",
             "--run-dir", str(tmp_path / "d"))
    assert r.returncode == 3 and "cannot connect to the CAN hub" in r.stderr, r.stderr
