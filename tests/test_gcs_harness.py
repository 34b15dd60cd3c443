"""What the end-to-end ground-station tests share (no tests here): a scripted ground station, a flight of the HIL
plant and ``autopilot run --gcs`` as two processes, and the plant's ground truth read back.

* :class:`Station` is a ground station made of pymavlink's MAVLink 2 dialect (``auv.wire.mavlink.mavlink2``, the
  generated pymavlink module: its own packer and parser) on a UDP socket of its own, sending from (255, 190)
  (QGroundControl's ids) or any other system. Every message it hears is kept with ``time.monotonic_ns()`` at
  arrival: on Linux that is CLOCK_MONOTONIC, the clock of the plant's truth log ``sent_ns`` column, so an event the
  ground station saw is placed on the plant's frames without asking the autopilot when it happened (the oracle
  stays outside the code under test).
* :class:`Flight` starts the autopilot (``--gcs udpin`` on a free port) and then the plant (``udpout`` to the
  autopilot's free port), lockstep or real time, the plant's truth log at every frame (``HIL_TRUTH_LOG_RATE=full``),
  and ends both (``tests/procs.py``).
* :func:`frame_at` maps a ground-station arrival time to the last plant frame sent before it; :func:`saturated`
  says which frames had a thruster command at its limit (the plant's applied ``command``, normalised to ±1).

Units: NED m, s; times of the ground station are CLOCK_MONOTONIC ns.
"""
from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from auv.wire.mavlink import mavlink2 as M
from tests.procs import end_processes, free_udp_port

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
OURS_COMPONENT = 191
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
AUTO, GUIDED, HOLD = 3, 4, 16
POSITION_ONLY = 0b110111111000  # SET_POSITION_TARGET_LOCAL_NED: velocity, acceleration, yaw, yaw rate ignored
SAT_LEVEL = 1.0 - 1e-6
"""A normalised command at or beyond this is at its thruster's limit (the route clamps to ±1 exactly)."""


class Station:
    """A pymavlink ground station on loopback UDP (see the module docstring)."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, heartbeat_s: float = 0.5):
        self.addr = ("127.0.0.1", int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.sysid = sysid
        self.mav.robust_parsing = True
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        self.log: list[tuple[int, object]] = []  # (CLOCK_MONOTONIC ns at arrival, message)
        self.heartbeat_s = heartbeat_s
        self._next_hb = 0.0
        self.target: tuple[int, int] | None = None  # our autopilot component, from its HEARTBEAT
        self.sent: list[tuple[int, object]] = []

    def close(self) -> None:
        self.sock.close()

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)
        self.sent.append((time.monotonic_ns(), msg))

    def heartbeat(self) -> None:
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def pump(self, timeout_s: float = 0.02) -> list:
        """Read what arrived within ``timeout_s`` (and send our heartbeat when due); the new messages."""
        now = time.monotonic()
        if now >= self._next_hb:
            self.heartbeat()
            self._next_hb = now + self.heartbeat_s
        new = []
        end = now + timeout_s
        while True:
            left = end - time.monotonic()
            if not select.select([self.sock], [], [], max(0.0, left))[0]:
                break
            data = self.sock.recv(65535)
            t = time.monotonic_ns()
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                if (m.get_type() == "HEARTBEAT" and m.get_srcComponent() == OURS_COMPONENT
                        and self.target is None):
                    self.target = (m.get_srcSystem(), m.get_srcComponent())
                self.log.append((t, m))
                new.append(m)
            if left <= 0:
                break
        return new

    def drain(self) -> None:
        """Read (and keep in the log) what already arrived, so that a wait after a request sees only the replies
        that come after it (every client of a udpin endpoint hears every reply: other stations' too)."""
        while self.pump(0.0):
            pass

    def wait(self, pred, timeout_s: float, what: str = "a message"):
        """The first message arriving from now on for which ``pred(m)`` holds; AssertionError after ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for m in self.pump(0.02):
                if pred(m):
                    return m
        raise AssertionError(f"no {what} within {timeout_s} s")

    def wait_type(self, kind: str, timeout_s: float = 5.0, **fields):
        return self.wait(lambda m: m.get_type() == kind and all(getattr(m, k) == v for k, v in fields.items()),
                         timeout_s, f"{kind} {fields or ''}")

    def of(self, kind: str) -> list[tuple[int, object]]:
        return [(t, m) for t, m in self.log if m.get_type() == kind]

    def texts(self) -> list[str]:
        return [m.text for _, m in self.of("STATUSTEXT")]

    def connect(self, timeout_s: float = 20.0, active: bool = True) -> tuple[int, int]:
        """Wait for our component's HEARTBEAT (and, with ``active``, for MAV_STATE_ACTIVE); its (system, component)."""
        self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == OURS_COMPONENT
                  and (not active or m.system_status == M.MAV_STATE_ACTIVE), timeout_s,
                  "HEARTBEAT of component 191" + (" in ACTIVE" if active else ""))
        return self.target

    # ---------------------------------------------------------------- commands

    def command(self, cmd: int, *params: float, target=None):
        self.drain()
        ts, tc = target or self.target
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(ts, tc, cmd, 0, *p))

    def set_mode(self, custom_mode: int, timeout_s: float = 5.0, target=None):
        """MAV_CMD_DO_SET_MODE; the COMMAND_ACK."""
        self.command(M.MAV_CMD_DO_SET_MODE, CUSTOM, custom_mode, target=target)
        return self.wait_type("COMMAND_ACK", timeout_s, command=M.MAV_CMD_DO_SET_MODE, target_system=self.sysid)

    def goto(self, north: float, east: float, down: float) -> None:
        self.drain()
        ts, tc = self.target
        self.send(M.MAVLink_set_position_target_local_ned_message(0, ts, tc, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY,
                                                                  north, east, down, 0, 0, 0, 0, 0, 0, 0, 0))

    def param_read(self, name: str, timeout_s: float = 5.0):
        self.drain()
        ts, tc = self.target
        self.send(M.MAVLink_param_request_read_message(ts, tc, name.encode(), -1))
        return self.wait_type("PARAM_VALUE", timeout_s, param_id=name)

    def param_set(self, name: str, value: float, timeout_s: float = 5.0):
        self.drain()
        ts, tc = self.target
        self.send(M.MAVLink_param_set_message(ts, tc, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32))
        return self.wait_type("PARAM_VALUE", timeout_s, param_id=name)

    # ---------------------------------------------------------------- missions

    def upload(self, items, timeout_s: float = 10.0, drop_first_of: int | None = None):
        """The mission protocol's upload: MISSION_COUNT, then each MISSION_ITEM_INT requested; the MISSION_ACK.
        ``items``: (seq, frame, command, p1, p2, p3, p4, x, y, z) with x/y in the frame's units (local: m,
        sent ×1e4; global: degrees, sent ×1e7). ``drop_first_of``: the first request of that seq is not answered
        (a lost item: the autopilot must ask again)."""
        ts, tc = self.target
        self.drain()
        self.send(M.MAVLink_mission_count_message(ts, tc, len(items), M.MAV_MISSION_TYPE_MISSION))
        dropped = set()
        end = time.monotonic() + timeout_s
        requests = []
        while time.monotonic() < end:
            for m in self.pump(0.02):
                kind = m.get_type()
                if getattr(m, "target_system", None) != self.sysid:
                    continue  # another ground station's
                if kind == "MISSION_ACK" and m.get_srcComponent() == tc:
                    return m, requests
                if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.get_srcComponent() == tc:
                    requests.append(m.seq)
                    if m.seq == drop_first_of and m.seq not in dropped:
                        dropped.add(m.seq)
                        continue
                    self.send(item_int(ts, tc, items[m.seq]))
        raise AssertionError(f"no MISSION_ACK within {timeout_s} s; requests {requests}")

    def download(self, timeout_s: float = 10.0) -> list:
        """MISSION_REQUEST_LIST, then MISSION_REQUEST_INT for each item; the MISSION_ITEM_INTs (ACK sent)."""
        ts, tc = self.target
        self.drain()
        self.send(M.MAVLink_mission_request_list_message(ts, tc, M.MAV_MISSION_TYPE_MISSION))
        count = self.wait_type("MISSION_COUNT", timeout_s, target_system=self.sysid).count
        items = []
        for seq in range(count):
            self.send(M.MAVLink_mission_request_int_message(ts, tc, seq, M.MAV_MISSION_TYPE_MISSION))
            items.append(self.wait_type("MISSION_ITEM_INT", timeout_s, seq=seq, target_system=self.sysid))
        self.send(M.MAVLink_mission_ack_message(ts, tc, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION))
        return items


def item_int(ts: int, tc: int, it) -> object:
    seq, frame, cmd, p1, p2, p3, p4, x, y, z = it
    scale = 1e4 if frame in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED) else 1e7
    return M.MAVLink_mission_item_int_message(ts, tc, seq, frame, cmd, 0, 1, p1, p2, p3, p4,
                                              int(round(x * scale)), int(round(y * scale)), z,
                                              M.MAV_MISSION_TYPE_MISSION)


def wpl_text(items) -> str:
    """The same items as a QGC WPL 110 file (what ``--mission`` and MAVProxy's ``wp load`` read)."""
    rows = ["QGC WPL 110"]
    for seq, frame, cmd, p1, p2, p3, p4, x, y, z in items:
        rows.append("\t".join(str(v) for v in (seq, int(seq == 0), frame, cmd, p1, p2, p3, p4, x, y, z, 1)))
    return "\n".join(rows) + "\n"


class Flight:
    """``autopilot run --gcs`` and ``hil-plant`` as processes (see the module docstring).

    ``run_dir``: the autopilot writes ``run_dir/ap``, the plant ``run_dir/plant``. ``realtime``: both paced by
    the wall clock, the plant with ``--latency-ms``; else lockstep. ``ap_args``/``plant_args``: more options."""

    def __init__(self, run_dir, scenario: str = "bluerov-helix", duration_s: float = 20.0, realtime: bool = False,
                 latency_ms: float = 0.0, ap_args=(), plant_args=(), quiet: bool = True):
        self.dir = Path(run_dir)
        self.scenario, self.duration_s, self.realtime = scenario, float(duration_s), realtime
        self.ap_port, self.gcs_port = free_udp_port(), free_udp_port()
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
                   HIL_TRUTH_LOG_RATE="full")
        ap = [PY, "-m", "autopilot", "run", "--connect", f"udpin:127.0.0.1:{self.ap_port}", "--scenario", scenario,
              "--duration", f"{duration_s:g}", "--gcs", f"udpin:127.0.0.1:{self.gcs_port}",
              "--log-dir", str(self.dir / "ap"), *(() if realtime else ("--lockstep", "--exit-on-peer-loss")),
              *(("--quiet",) if quiet else ()), *map(str, ap_args)]
        # the plant runs a little longer in real time, so that the autopilot's duration ends the run
        plant = [PY, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{self.ap_port}", "--scenario", scenario,
                 "--mode", "realtime" if realtime else "lockstep",
                 "--duration", f"{duration_s + (5.0 if realtime else 0.0):g}", "--run-dir", str(self.dir / "plant"),
                 "--exit-with-parent", *(("--latency-ms", f"{latency_ms:g}") if latency_ms else ()),
                 *map(str, plant_args)]
        self.dir.mkdir(parents=True, exist_ok=True)
        self._ap_log = open(self.dir / "autopilot.stderr", "w")
        self._plant_log = open(self.dir / "plant.stderr", "w")
        self.ap = subprocess.Popen(ap, env=env, cwd=self.dir, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                   stderr=self._ap_log)
        self.plant = subprocess.Popen(plant, env=env, cwd=self.dir, stdin=subprocess.DEVNULL,
                                      stdout=subprocess.DEVNULL, stderr=self._plant_log)
        self.station = Station(self.gcs_port)
        self.stations = [self.station]

    def station_as(self, sysid: int, compid: int = 190) -> Station:
        s = Station(self.gcs_port, sysid, compid)
        s.target = self.station.target
        self.stations.append(s)
        return s

    def finish(self, timeout_s: float = 60.0, stop: bool = False) -> int:
        """Keep the ground station listening until the autopilot exits; its exit status. ``stop``: ask it to stop
        now (SIGINT, as Ctrl-C: it ends the run as at its duration)."""
        if stop and self.ap.poll() is None:
            self.ap.send_signal(signal.SIGINT)
        end = time.monotonic() + timeout_s
        while self.ap.poll() is None and time.monotonic() < end:
            for s in self.stations:
                s.pump(0.01)
        rc = self.ap.poll()
        self.close()
        return rc

    def close(self) -> None:
        end_processes(self.ap, self.plant)
        for s in self.stations:
            s.close()
        self._ap_log.close()
        self._plant_log.close()

    def stderr(self) -> str:
        return (self.dir / "autopilot.stderr").read_text()

    def summary(self) -> dict:
        return json.loads((self.dir / "ap" / "summary.json").read_text())

    def truth(self):
        from hil_plant.truth_log import load_truth

        truth, meta = load_truth(self.dir / "plant" / "truth.npz")
        assert meta["log_rate"]["full"], "the truth log must have every frame"
        return truth, meta


def frame_at(truth, t_ns: int) -> int:
    """The row of the last plant frame sent before CLOCK_MONOTONIC ``t_ns`` (a message heard then was made at or
    after that frame's answer)."""
    i = int(np.searchsorted(truth["sent_ns"], t_ns, side="right")) - 1
    assert i >= 0, "the event came before the plant's first frame"
    return i


def saturated(truth) -> np.ndarray:
    """Per frame: some thruster command applied at its limit (``|command| ≥ SAT_LEVEL``)."""
    return (np.abs(truth["command"]) >= SAT_LEVEL).any(axis=1)


def distance(truth, row: int, point) -> float:
    return float(np.linalg.norm(truth["x"][row, 0:3] - np.asarray(point, float)))


def closest(truth, point, rows=None) -> tuple[int, float]:
    d = np.linalg.norm(truth["x"][:, 0:3] - np.asarray(point, float), axis=1)
    if rows is not None:
        d = np.where(rows, d, math.inf)
    i = int(np.argmin(d))
    return i, float(d[i])


# -------------------------------------------------------------------- flows and figures shared with tools/gcs_figures.py

def guided_switch(st: Station, first_m: float = 20.0, second_m: float = 10.0, turn_deg: float = 75.0,
                  speed_mps: float = 0.5, timeout_s: float = 60.0) -> dict:
    """GUIDED ``first_m`` ahead along the reference's direction of travel (the cruise speed set to ``speed_mps``
    first, by GUID_SPEED), then, when the reference is half-way, a new target ``second_m`` away at ``turn_deg``
    to starboard of that direction. Returns the targets and the CLOCK_MONOTONIC ns at which each was sent."""
    got = st.param_set("GUID_SPEED", speed_mps).param_value
    assert abs(got - speed_mps) <= 1e-6 * speed_mps, f"GUID_SPEED {speed_mps} refused: {got}"  # float32
    pt = st.wait_type("POSITION_TARGET_LOCAL_NED")
    p0 = np.array([pt.x, pt.y, pt.z])
    psi = math.atan2(pt.vy, pt.vx)
    a = p0 + first_m * np.array([math.cos(psi), math.sin(psi), 0.0])
    st.goto(*a)
    t1 = time.monotonic_ns()
    end = time.monotonic() + timeout_s
    while True:
        pt = st.wait_type("POSITION_TARGET_LOCAL_NED", max(0.1, end - time.monotonic()))
        p = np.array([pt.x, pt.y, pt.z])
        if np.linalg.norm(p - p0) >= first_m / 2:
            break
    psi2 = psi + math.radians(turn_deg)
    b = p + second_m * np.array([math.cos(psi2), math.sin(psi2), 0.0])
    st.goto(*b)
    return {"p0": p0, "a": a, "b": b, "t_ns": [t1, time.monotonic_ns()]}


def switch_figures(truth, t_ns: int, span_s: float = 2.0) -> dict:
    """Around a command sent at CLOCK_MONOTONIC ``t_ns``: the fraction of frames with a thruster at its limit and
    the largest |command| in the ``span_s`` after it and the ``span_s`` before (plant frames of the truth log)."""
    k = frame_at(truth, t_ns)
    n = int(round(span_s / float(truth["t"][1] - truth["t"][0])))
    sat, u = saturated(truth), np.abs(truth["command"]).max(axis=1)
    after, before = slice(k, min(k + n, len(sat))), slice(max(0, k - n), k)
    return {"t_s": float(truth["t"][k]), "frame": k, "complete": k + n <= len(sat),
            "sat_after": float(sat[after].mean()), "sat_before": float(sat[before].mean()) if k else None,
            "peak_after": float(u[after].max()), "peak_before": float(u[before].max()) if k else None}


def leg_figures(st: Station, truth, items) -> list[dict]:
    """Per waypoint reached: the leg's start (its first MISSION_CURRENT), the report, the leg's time, the true
    distance to the point at the report, and the closest approach from the leg's start to the next leg's (the
    vehicle goes on towards the point after the report while it holds there or cuts the corner) (plant time, m)."""
    starts = {}
    for t, m in st.of("MISSION_CURRENT"):
        starts.setdefault(m.seq, t)
    out = []
    for t, m in st.of("MISSION_ITEM_REACHED"):
        it = items[m.seq]
        k = frame_at(truth, t)
        k0 = frame_at(truth, starts[m.seq]) if m.seq in starts else 0
        later = [frame_at(truth, ts) for seq, ts in starts.items() if seq > m.seq]
        rows = np.zeros(len(truth["t"]), bool)
        rows[k0:(min(later) if later else len(rows))] = True
        out.append({"seq": int(m.seq), "t_start_s": float(truth["t"][k0]), "t_reached_s": float(truth["t"][k]),
                    "leg_s": float(truth["t"][k] - truth["t"][k0]), "radius_m": float(it[4]),
                    "err_at_report_m": distance(truth, k, it[7:10]), "closest_m": closest(truth, it[7:10])[1],
                    "closest_in_leg_m": closest(truth, it[7:10], rows)[1]})
    return out
