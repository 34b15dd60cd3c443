"""MAVProxy (from the package index) as the ground station of a MissionServer: ``wp load`` of a WPL file, ``wp save``
(a download), a local-frame file in both of MAVProxy's item encodings. The test starts MAVProxy, speaks to it over
loopback UDP as the vehicle's component (1, 191), and ends it.

The server runs on the test's monotonic clock (real time: MAVProxy is a real process); each phase waits for its
outcome with a deadline, not a sleep.
"""
import os
import select
import socket
import subprocess
import sys
import time
from dataclasses import replace

import pytest

from auv.wire.mavlink import Parser, heartbeat, mavlink2 as M
from autopilot.mission.convert import Home
from autopilot.mission.protocol import MissionServer
from autopilot.mission.wpl import load_wpl, parse_wpl
from tests.procs import end_processes

pytest.importorskip("MAVProxy")

GLOBAL_WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.000000\t1
1\t0\t2\t178\t1\t0.5\t-1\t0\t0\t0\t0\t1
2\t0\t3\t16\t0\t1.5\t0\tnan\t47.398100\t8.545600\t-5.000000\t1
3\t0\t3\t16\t10\t1.5\t0\t90\t47.398133\t8.546217\t-7.500000\t1
4\t0\t3\t19\t30\t0\t-4\t0\t47.397742\t8.546200\t-7.500000\t1
"""
LOCAL_WPL = """QGC WPL 110
0\t1\t1\t16\t0\t0\t0\t0\t0\t0\t0\t1
1\t0\t1\t16\t0\t1\t0\tnan\t12.25\t-7.5\t3\t1
2\t0\t1\t16\t5\t1\t0\tnan\t20.5\t4\t6\t1
"""


class Vehicle:
    """The vehicle's end of the link: a UDP socket answering MAVProxy with the server's replies and a heartbeat."""

    def __init__(self, server):
        self.server = server
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=191)
        self.parser = Parser()
        self.addr = None
        self.t0 = time.monotonic()
        self.last_hb = -10.0
        self.acks = []

    def run_until(self, done, timeout_s):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            now = time.monotonic() - self.t0
            out = []
            if select.select([self.sock], [], [], 0.02)[0]:
                data, self.addr = self.sock.recvfrom(65535)
                for msg in self.parser.feed(data):
                    out += self.server.handle(msg, now)
            out += self.server.tick(now)
            if self.addr is not None and now - self.last_hb >= 1.0:
                out.append(heartbeat(M.MAV_TYPE_SUBMARINE, M.MAV_STATE_ACTIVE))
                self.last_hb = now
            for msg in out:
                if msg.get_type() == "MISSION_ACK":
                    self.acks.append(msg.type)
                if self.addr is not None:
                    self.sock.sendto(msg.pack(self.mav), self.addr)
            if done():
                return True
        return False


@pytest.fixture
def mavproxy(tmp_path):
    server = MissionServer(1, 191, home=Home(47.397742, 8.545594, 488.0))
    vehicle = Vehicle(server)
    proc = subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{vehicle.port}",
         f"--state-basedir={tmp_path / 'state'}", "--default-modules=wp", "--nowait",
         "--source-system=255", "--source-component=190", "--target-system=1", "--target-component=191"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
        env=dict(os.environ, MAVLINK20="1"))

    def command(line):
        proc.stdin.write(line + "\n")
        proc.stdin.flush()

    try:
        assert vehicle.run_until(lambda: vehicle.addr is not None, 10.0), "MAVProxy sent nothing in 10 s"
        yield server, vehicle, command
    finally:
        proc.stdin.close()
        end_processes(proc)
        vehicle.sock.close()


def _close(a, b, xy_units):
    """Same items but for x/y within ``xy_units`` (MAVProxy's int() truncation, its %f file precision)."""
    return len(a) == len(b) and all(
        replace(p, x=q.x, y=q.y) == q and abs(p.x - q.x) <= xy_units and abs(p.y - q.y) <= xy_units
        for p, q in zip(a, b))


def test_mavproxy_uploads_downloads_and_its_local_frame_quirk(mavproxy, tmp_path):
    server, vehicle, command = mavproxy
    (tmp_path / "survey.txt").write_text(GLOBAL_WPL)
    (tmp_path / "local.txt").write_text(LOCAL_WPL)

    # wp load: MAVProxy reads the file with mavwp and sends MISSION_ITEM_INT, x/y = int(deg × 1e7) (truncated:
    # within 1 unit, 1.1 cm, of our rounding)
    command(f"wp load {tmp_path / 'survey.txt'}")
    assert vehicle.run_until(lambda: server.version == 1, 10.0), vehicle.acks
    assert vehicle.acks == [M.MAV_MISSION_ACCEPTED]
    assert _close(server.items, parse_wpl(GLOBAL_WPL), xy_units=1)
    assert [leg.seq for leg in server.legs] == [1, 2, 3, 4]
    assert server.legs[1].pos_ned_m[2] == pytest.approx(5.0)  # z = −5 relative to home: 5 m deep

    # wp save: MAVProxy downloads (REQUEST_LIST, REQUEST_INT each) and writes %f: 1e-6° = 10 units
    out = tmp_path / "saved.txt"
    command(f"wp save {out}")
    assert vehicle.run_until(lambda: out.exists() and out.read_text().count("\n") == 6, 10.0)
    assert _close(load_wpl(out), server.items, xy_units=5)

    # a local-frame file as MISSION_ITEM_INT: MAVProxy scales x/y by 1e7, 12.25 m arrives as 12.25 km: refused,
    # and the mission uploaded before is kept
    command(f"wp load {tmp_path / 'local.txt'}")
    assert vehicle.run_until(lambda: len(vehicle.acks) == 2, 10.0)
    assert vehicle.acks[1] == M.MAV_MISSION_INVALID_PARAM5_X and server.version == 1

    # with float MISSION_ITEMs the local file arrives exactly
    command("set wp_use_mission_int 0")
    command(f"wp load {tmp_path / 'local.txt'}")
    assert vehicle.run_until(lambda: server.version == 2, 10.0), vehicle.acks
    assert server.items == tuple(parse_wpl(LOCAL_WPL))
    assert [leg.pos_ned_m for leg in server.legs] == [(12.25, -7.5, 3.0), (20.5, 4.0, 6.0)]
