"""``autopilot run --dry-run``: the loop runs and logs, and nothing that moves a thruster is on the wire."""
import json
import os
import select
import socket
import subprocess
import tempfile
import sys
import time
from pathlib import Path

import pytest

from autopilot.routes.ardusub_lua import LUA_COMMAND

from auv.wire import mavlink as codec
from auv.wire.mavlink import Parser, new_codec, pack
from tests.test_autopilot_bad_input import frame_msgs
from tests.test_routes_encoding import actuator_messages
from tests.procs import free_udp_port as _free_port

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def fly_fake_vehicle(*args, seconds=6.0):
    """Run ``autopilot run ARGS`` against a vehicle played by this test; (everything it sent, its JSON, stderr)."""
    port = _free_port()
    p = subprocess.Popen([sys.executable, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{port}",
                          "--controller", "pid", "--duration", "2.0", "--json", "--ref-origin", "start",
                          "--log-dir", tempfile.mkdtemp(prefix="autopilot-dry-run-"), *args], env=ENV, cwd=ROOT,
                         stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    mav, parser, got = new_codec(1, 1), Parser(), []
    try:
        t0 = time.monotonic()
        k = 0
        while p.poll() is None and time.monotonic() - t0 < seconds:
            if k % 10 == 0:
                sock.sendto(pack(mav, codec.vehicle_heartbeat(False)), ("127.0.0.1", port))
            for m in frame_msgs(k * 0.01):
                sock.sendto(pack(mav, m), ("127.0.0.1", port))
            k += 1
            deadline = t0 + k * 0.01
            while (left := deadline - time.monotonic()) > 0:
                if select.select([sock], [], [], left)[0]:
                    got += parser.feed(sock.recv(65535))
        out, err = p.communicate(timeout=10)
        while select.select([sock], [], [], 0.05)[0]:
            got += parser.feed(sock.recv(65535))
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        sock.close()
    return got, json.loads(out), err


@pytest.mark.realtime
@pytest.mark.parametrize("route", ["ardusub-lua", "hil"])
def test_dry_run_sends_nothing_on_the_wire(route):
    got, summary, err = fly_fake_vehicle("--output", route, "--dry-run")
    kinds = {m.get_type() for m in got}
    assert "STATUSTEXT" in kinds and "COMMAND_LONG" in kinds  # it was there: mode changes, stream requests
    assert not actuator_messages(got), [m.get_type() for m in actuator_messages(got)][:5]
    assert any("ACTIVE" in text for _, text in summary["events"])  # it flew (in its head)
    assert summary["cycles"] > 50 and summary["output"]["dry_run"]
    assert summary["output"]["suppressed_messages"] > 50
    assert summary["counters"].get("arm_requests", 0) == 0


@pytest.mark.realtime
def test_without_dry_run_the_same_run_commands_the_thrusters():
    got, summary, err = fly_fake_vehicle("--output", "ardusub-lua")
    cmds = [m for m in actuator_messages(got) if m.get_type() == "COMMAND_LONG" and m.command == LUA_COMMAND]
    assert len(cmds) > 50  # the control (the dry-run test's counterpart)
