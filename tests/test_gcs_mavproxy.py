"""MAVProxy (from the package index) as the ground station of ``autopilot run --gcs``, the HIL plant in lockstep.

The test starts MAVProxy on our ``--gcs`` endpoint aimed at our component (``--target-system 1
--target-component 191``), types what a user would, and ends it:

* ``wp load FILE``: a QGC WPL 110 file in the global frames (home, and one waypoint 10 m north and 4 m west of
  home, 0.5 m deep), the run started with the same ``--home``;
* ``param set GUID_SPEED 0.4`` (MAVProxy fetches our 45 parameters by itself once it hears our HEARTBEAT);
* ``long DO_SET_MODE 1 3``: AUTO. MAVProxy's ``mode`` command cannot be used: it does not know our modes (it
  lists ArduPlane's for a component with ``MAV_AUTOPILOT_INVALID``, and would send ArduPlane's numbers).

A pymavlink station on the same endpoint (tests/test_gcs_harness.py; a udpin endpoint answers every client)
watches what we send: the mode in our HEARTBEAT, the PARAM_VALUE of the set, MISSION_ITEM_REACHED; the plant's
truth says where the vehicle was then. Oracle of the global → local conversion: ArduPilot's flat earth
(``LOCATION_SCALING_FACTOR`` 0.011131884502145034 m per 1e-7 degree of latitude, times cos(latitude) for
longitude), written out here, not the code under test's.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time

import pytest

from auv.wire.mavlink import mavlink2 as M
from tests.procs import end_processes
from tests.test_gcs_harness import AUTO, Flight, closest, distance, frame_at

pytest.importorskip("MAVProxy")

HOME = (47.397742, 8.545594, 488.0)
SCALE = 0.011131884502145034 * 1e7  # m per degree of latitude (ArduPilot's LOCATION_SCALING_FACTOR × 1e7)
WP = (HOME[0] + 10.0 / SCALE, HOME[1] - 4.0 / (SCALE * math.cos(math.radians(HOME[0]))), -0.5)
WPL = (f"QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t{HOME[0]:.7f}\t{HOME[1]:.7f}\t{HOME[2]}\t1\n"
       f"1\t0\t3\t16\t0\t0.5\t0\tnan\t{WP[0]:.7f}\t{WP[1]:.7f}\t{WP[2]}\t1\n")
WP_NED = (10.0, -4.0, 0.5)  # GLOBAL_RELATIVE_ALT: 0.5 m below home
REACH_ALLOW_M = 0.06 + 0.01 + 0.02
"""The waypoint's radius (0.5 m) may be exceeded by 3 σ of bluerov-helix's position noise (0.06 m) and the
report's lag (0.01 m), as in tests/test_gcs_flight.py, and by the 7-decimal latitude/longitude of the file
and MAVProxy's int() truncation (1e-7° ≈ 1.1 cm each). Measured: 0.518 and 0.490 m at the report, closest
approach 0.26 and 0.24 m (two runs)."""


class MavProxy:
    """MAVProxy with stdin for commands and its console lines collected by a thread."""

    def __init__(self, port: int, cwd):
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{port}",
             f"--state-basedir={cwd / 'mavproxy'}", "--default-modules=wp,param,cmdlong", "--nowait",
             "--source-system=255", "--source-component=230", "--target-system=1", "--target-component=191"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd,
            env=dict(os.environ, MAVLINK20="1"))
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def type(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def said(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def close(self) -> None:
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        end_processes(self.proc)


def _until(station, cond, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        station.pump(0.02)
        if cond():
            return
    raise AssertionError(f"not within {timeout_s} s: {what}")


def test_mavproxy_loads_a_mission_sets_a_parameter_and_switches_to_auto(tmp_path):
    """Measured: 7–9 s of wall time (MAVProxy's start, about 2 s, while the lockstep run goes on at 3–5× real
    time); the waypoint reached at 11–12 s of plant time; the autopilot is then stopped (SIGINT)."""
    (tmp_path / "survey.waypoints").write_text(WPL)
    f = Flight(tmp_path, "bluerov-helix", 60.0, ap_args=("--home", ",".join(map(str, HOME))))
    mp = MavProxy(f.gcs_port, tmp_path)
    try:
        st = f.station
        st.connect()
        _until(st, lambda: mp.said("Detected vehicle 1:191"), 20.0, "MAVProxy hears our component")
        mp.type(f"wp load {tmp_path / 'survey.waypoints'}")
        _until(st, lambda: mp.said("Got MISSION_ACK: TYPE_MISSION: ACCEPTED"), 10.0, "the upload accepted")
        _until(st, lambda: mp.said("Received 45 parameters"), 10.0, "MAVProxy fetched our parameters")
        mp.type("param set GUID_SPEED 0.4")
        _until(st, lambda: any(m.param_id == "GUID_SPEED" and abs(m.param_value - 0.4) < 1e-6
                               for _, m in st.of("PARAM_VALUE")), 10.0, "GUID_SPEED = 0.4")
        mp.type("long DO_SET_MODE 1 3")
        _until(st, lambda: mp.said("Got COMMAND_ACK: DO_SET_MODE: ACCEPTED"), 10.0, "AUTO accepted")
        _until(st, lambda: any(m.custom_mode == AUTO for _, m in st.of("HEARTBEAT")
                               if m.get_srcComponent() == 191), 10.0, "our HEARTBEAT says AUTO")
        _until(st, lambda: st.of("MISSION_ITEM_REACHED"), 30.0, "MISSION_ITEM_REACHED")
        downloaded = st.download()
    finally:
        mp.close()
        rc = f.finish(stop=True)
    assert rc == 0, f.stderr()[-2000:]
    assert mp.said("Loaded 2 waypoints") and mp.said("Sent all 2 waypoints")
    # what MAVProxy uploaded is what the file says: x/y as int(deg × 1e7), within one unit of the file
    assert [m.command for m in downloaded] == [16, 16] and downloaded[1].frame == 3
    assert abs(downloaded[1].x - WP[0] * 1e7) <= 1 and abs(downloaded[1].y - WP[1] * 1e7) <= 1
    truth, _ = f.truth()
    (t_ns, reached), = st.of("MISSION_ITEM_REACHED")
    assert reached.seq == 1
    k = frame_at(truth, t_ns)
    assert distance(truth, k, WP_NED) <= 0.5 + REACH_ALLOW_M, distance(truth, k, WP_NED)
    assert closest(truth, WP_NED)[1] <= 0.5
