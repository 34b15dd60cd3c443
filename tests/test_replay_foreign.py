"""Foreign logs (other people's vehicles): the loop runs open-loop on them, reports what is missing, never crashes.

The logs are byte-exact excerpts of real ArduSub and ArduCopter tlogs, committed with their source and licence
in ``tests/data/real-logs/README.md``. The oracle is pymavlink's own tlog reader
(``mavutil.mavlink_connection(path)``, what ``mavlogdump.py`` uses), not the project's
:func:`autopilot.logs.tlog.read_tlog`: every count the replay reports is compared with what pymavlink reads in
the same file, and pymavlink's reading is pinned to the numbers measured once with ``mavlogdump.py``-style
iteration (the literals below), so a change on either side shows.
"""
from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from autopilot.loop.settings import RunnerConfig
from pymavlink import mavutil

from autopilot.replay.foreign import replay_foreign

ROOT = Path(__file__).resolve().parents[1]
LOGS = ROOT / "tests" / "data" / "real-logs"
SUB = LOGS / "ardusub_00025_first7500.tlog"
COPTER = LOGS / "arducopter_flight_31000-42999.tlog"
REBOOT = LOGS / "arducopter_reboot_17168-17532.tlog"
VEHICLE = (1, 1)
RATE_HZ = 100.0  # the paper-helix scenario's loop rate, which replay_foreign uses by default
IMU_KINDS = ("RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "HIGHRES_IMU")


@dataclass
class LogView:
    """What pymavlink reads in a tlog (times in s from the first record's timestamp).

    Attributes
    ----------
    records : messages pymavlink returns, BAD_DATA included (one per tlog record on these logs).
    bad : BAD_DATA (bad CRC or length).
    by_source : decoded messages per (system, component).
    v1 : MAVLink 1 packets (start byte 0xFE).
    lost : sequence numbers missing from the vehicle (1/1), modulo 256.
    gaps : (from_s, to_s) of silences longer than 2 s between consecutive records.
    times : vehicle message kind → arrival times (s).
    imu_zero : IMU kind → whether every reading's accelerometer and gyro fields are exactly zero.
    reboots : times of a vehicle ATTITUDE whose ``time_boot_ms`` went backwards.
    """

    records: int = 0
    bad: int = 0
    by_source: Counter = field(default_factory=Counter)
    v1: int = 0
    lost: int = 0
    gaps: list = field(default_factory=list)
    times: dict = field(default_factory=dict)
    imu_zero: dict = field(default_factory=dict)
    reboots: list = field(default_factory=list)

    @property
    def span_s(self) -> float:
        """First to last vehicle message (s)."""
        t = np.concatenate(list(self.times.values()))
        return float(t.max() - t.min())

    def median_dt_s(self, kind: str) -> float:
        return float(np.median(np.diff(self.times[kind])))


def read_with_pymavlink(path: Path) -> LogView:
    """The oracle: iterate the tlog with pymavlink (ArduPilot's dialect, robust parsing as mavlogdump.py)."""
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    v = LogView()
    t0 = t_prev = seq_prev = boot_prev = None
    times: dict[str, list[float]] = {}
    while (m := conn.recv_msg()) is not None:
        v.records += 1
        t0 = m._timestamp if t0 is None else t0
        t = m._timestamp - t0
        if t_prev is not None and t - t_prev > 2.0:
            v.gaps.append((t_prev, t))
        t_prev = t
        if m.get_type() == "BAD_DATA":
            v.bad += 1
            continue
        src = (m.get_srcSystem(), m.get_srcComponent())
        v.by_source[src] += 1
        v.v1 += m.get_msgbuf()[0] == 0xFE
        if src != VEHICLE:
            continue
        if seq_prev is not None:
            v.lost += (m.get_seq() - seq_prev - 1) % 256
        seq_prev = m.get_seq()
        kind = m.get_type()
        times.setdefault(kind, []).append(t)
        if kind in IMU_KINDS:
            zero = all(getattr(m, f) == 0 for f in ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro"))
            v.imu_zero[kind] = v.imu_zero.get(kind, True) and zero
        if kind == "ATTITUDE":
            if boot_prev is not None and m.time_boot_ms < boot_prev:
                v.reboots.append(t)
            boot_prev = m.time_boot_ms
    v.times = {k: np.array(ts) for k, ts in times.items()}
    return v


def _codes(r: dict) -> dict:
    out: dict = {}
    for f in r["findings"]:
        out.setdefault(f["code"], []).append(f)
    return out


def _transitions(r: dict) -> list[tuple[float, str]]:
    """The announcements but a re-engage's (what the loop resets on going ACTIVE again)."""
    return [(e["t_s"], e["text"]) for e in r["loop"]["transitions"] if not e["text"].startswith("re-engaging")]


@pytest.fixture(scope="module")
def sub(tmp_path_factory):
    out = tmp_path_factory.mktemp("sub")
    return replay_foreign(SUB, controller="pid", out_dir=out).result


@pytest.fixture(scope="module")
def sub_view():
    return read_with_pymavlink(SUB)


@pytest.fixture(scope="module")
def copter():
    return replay_foreign(COPTER, controller="pid").result


@pytest.fixture(scope="module")
def copter_view():
    return read_with_pymavlink(COPTER)


@pytest.fixture(scope="module")
def reboot_view():
    return read_with_pymavlink(REBOOT)


def test_pymavlink_reads_what_the_excerpts_readme_says(sub_view, copter_view, reboot_view):
    """The oracle itself, pinned: counts pymavlink reads in the three excerpts (measured with this reader)."""
    s, c, b = sub_view, copter_view, reboot_view
    assert (s.records, s.bad, s.v1, s.lost) == (7500, 0, 2, 51)
    assert dict(s.by_source) == {(1, 1): 7427, (1, 194): 54, (255, 240): 19}
    assert "LOCAL_POSITION_NED" not in s.times and s.imu_zero == {"RAW_IMU": False, "SCALED_IMU2": True}
    assert len(s.times["SCALED_IMU2"]) == 101 and len(s.gaps) == 1
    assert s.gaps[0][0] == pytest.approx(45.088, abs=1e-3) and s.gaps[0][1] == pytest.approx(50.952, abs=1e-3)
    assert (c.records, c.bad, c.v1) == (12000, 158, 11842)  # MAVLink 1 throughout
    assert dict(c.by_source) == {(1, 1): 11346, (51, 68): 324, (255, 0): 172}
    lpn = c.times["LOCAL_POSITION_NED"]
    assert lpn[0] == pytest.approx(18.3546, abs=1e-4) and np.diff(lpn).max() == pytest.approx(17.9933, abs=1e-4)
    assert c.reboots == [] and c.gaps == []
    assert (b.records, b.bad) == (365, 18) and b.reboots == [pytest.approx(19.4022, abs=1e-4)]


def test_ardusub_log_reports_no_position_and_zero_imu2(sub, sub_view):
    """BlueROV2 on a bench: no LOCAL_POSITION_NED (no position source), SCALED_IMU2's gyro and accel all zeros."""
    c, v = _codes(sub), sub_view
    assert sub["packets"] == v.records and sub["undecodable"] == v.bad
    assert sub["from_vehicle"] == v.by_source[VEHICLE]
    assert sub["from_others"] == sum(n for s, n in v.by_source.items() if s != VEHICLE)
    assert sub["missing_inputs"] == ["position"]
    assert [f["messages"] for f in c["missing_input"]] == [["LOCAL_POSITION_NED"]]
    assert sub["dead_sensors"] == [k for k, z in v.imu_zero.items() if z] == ["SCALED_IMU2"]
    assert sub["excluded"] == len(v.times["SCALED_IMU2"])
    assert [(g["from_s"], g["to_s"]) for g in c["log_gap"]] == [pytest.approx(g, abs=1e-6) for g in v.gaps]
    assert c["sequence_gaps"][0]["count"] == v.lost
    assert c["mavlink1"][0]["count"] == v.v1
    # ATTITUDE (~10 Hz) carries attitude and rates; RAW_IMU (2 Hz) is not zero but slower
    assert sub["inputs"]["groups"]["rates"]["best"] == "ATTITUDE"
    assert sub["inputs"]["staleness_s"]["attitude"] == pytest.approx(2.5 * v.median_dt_s("ATTITUDE"), abs=1e-9)
    # without a position the loop never leaves WAIT_SENSORS: one neutral cycle per period over the whole log
    assert "never_active" in c and sub["loop"]["active_fraction"] == 0.0 and sub["loop"]["stepped_cycles"] == 0
    assert abs(sub["cycles"] - v.span_s * RATE_HZ) <= 1.0  # 5440 cycles for 54.397 s
    assert sub["commands"] == sub["cycles"] + 3 + 1  # and at shutdown: neutral three times, one disarm


def test_ardusub_replay_writes_what_the_autopilot_would_have_commanded(sub, sub_view):
    out = Path(sub["out_dir"])
    assert json.loads((out / "replay.json").read_text())["missing_inputs"] == ["position"]
    cyc = np.load(out / "autopilot.npz")
    assert cyc["t_clock"].shape[0] == sub["cycles"] and (cyc["controls"] == 0).all()
    conn = mavutil.mavlink_connection(str(out / "mavlink.tlog"))
    kinds: Counter = Counter()
    while (m := conn.recv_match()) is not None:
        kinds[(m.get_srcSystem(), m.get_type())] += 1
    # one neutral command per cycle, and three at shutdown (Runner.shutdown)
    assert kinds[(255, "HIL_ACTUATOR_CONTROLS")] == sub["cycles"] + 3
    # every vehicle message but the all-zero sensor is copied in
    assert kinds[(1, "ATTITUDE")] == len(sub_view.times["ATTITUDE"])
    assert sum(n for (s, k), n in kinds.items() if s == 1) == sub["from_vehicle"] - sub["excluded"]
    assert (1, "SCALED_IMU2") not in kinds


def test_arducopter_log_flies_open_loop_while_it_has_a_position(copter, copter_view):
    """ArduCopter: LOCAL_POSITION_NED starts 18 s into the excerpt and stops for 18 s; GCS packets do not decode.

    The loop's transitions are predicted from pymavlink's arrival times: ACTIVE on the first cycle after the
    first position (measured 5.4 ms after it), FAILSAFE one staleness limit after the last position before the
    gap (measured 8.6 ms after), ACTIVE again ``recover_cycles`` = 5 periods after it resumes (measured 45 ms).
    """
    c, v = _codes(copter), copter_view
    assert copter["packets"] == v.records and copter["undecodable"] == v.bad
    assert copter["from_vehicle"] == v.by_source[VEHICLE]
    assert copter["from_others"] == sum(n for s, n in v.by_source.items() if s != VEHICLE)
    assert copter["missing_inputs"] == [] and copter["dead_sensors"] == [] and not any(v.imu_zero.values())
    lpn = v.times["LOCAL_POSITION_NED"]
    k = int(np.argmax(np.diff(lpn)))
    part = [f for f in c["partial_input"] if f["input"] == "position"][0]
    assert part["message"] == "LOCAL_POSITION_NED"
    assert part["first_s"] == pytest.approx(lpn[0], abs=1e-6)
    assert part["max_gap_s"] == pytest.approx(lpn[k + 1] - lpn[k], abs=1e-6)
    assert {f["input"] for f in c["slow_input"]} == {"attitude", "position", "rates"}  # ~2.8 Hz streams
    stale_pos = copter["inputs"]["staleness_s"]["position"]
    assert stale_pos == pytest.approx(2.5 * v.median_dt_s("LOCAL_POSITION_NED"), abs=1e-9)
    period = 1.0 / RATE_HZ
    (t_on, on), (t_fs, fs), (t_back, back), (t_end, _) = _transitions(copter)
    assert on == "ACTIVE: all sensors fresh" and lpn[0] <= t_on <= lpn[0] + period
    assert fs == "FAILSAFE: stale position" and abs(t_fs - (lpn[k] + stale_pos)) <= period
    recover = RunnerConfig().recover_s  # healthy for 1 s before ACTIVE again
    assert back == "ACTIVE: sensors resumed" and abs(t_back - (lpn[k + 1] + recover)) <= period
    assert c["stale_input"][0]["count"] == 1
    predicted = ((lpn[k] + stale_pos - lpn[0]) + (v.span_s - lpn[k + 1] - recover)) / v.span_s
    assert copter["loop"]["active_fraction"] == pytest.approx(predicted, abs=2 * period / v.span_s)  # 0.7806
    assert abs(copter["cycles"] - v.span_s * RATE_HZ) <= 1.0
    assert c["sequence_gaps"][0]["count"] == v.lost and "mavlink1" not in c  # MAVLink 1 only: not a mix


def test_a_reboot_in_flight_is_reported_where_time_boot_ms_goes_back(reboot_view):
    """ArduCopter rebooted 254.5 s into the flight: ATTITUDE's time_boot_ms falls from 279402 to 18951 ms."""
    v = reboot_view
    r = replay_foreign(REBOOT, controller="pid").result
    c = _codes(r)
    assert [f["at_s"] for f in c["reboot"]] == [pytest.approx(t, abs=1e-6) for t in v.reboots]
    assert r["packets"] == v.records and r["undecodable"] == v.bad and r["missing_inputs"] == ["position"]
    assert c["sequence_gaps"][0]["count"] == v.lost


def _damaged(src: Path, dst: Path, seed: int) -> Path:
    data = bytearray(src.read_bytes()[:120_000])
    rng = random.Random(seed)
    for _ in range(40):  # flipped bytes, inserted garbage, a cut tail
        i = rng.randrange(len(data))
        data[i] ^= rng.randrange(1, 256)
    k = rng.randrange(len(data))
    data[k:k] = bytes(rng.randrange(256) for _ in range(57))
    dst.write_bytes(bytes(data[:-13]))
    return dst


@pytest.mark.parametrize("src,seed", [(SUB, 1), (COPTER, 2)])
def test_damaged_logs_replay_without_an_exception(tmp_path, src, seed):
    """42 damages (40 flipped bytes, one insertion, a cut tail) cost the replay at most two vehicle messages each.

    Measured against pymavlink's reading of the undamaged first 120,000 bytes: 41 (ArduSub) and 38 (ArduCopter)
    vehicle messages lost, the same number of cycles (2261, 4372) and the same missing inputs.
    """
    clean = tmp_path / "clean.tlog"
    clean.write_bytes(src.read_bytes()[:120_000])
    v = read_with_pymavlink(clean)
    r = replay_foreign(_damaged(src, tmp_path / "bad.tlog", seed), controller="pid").result
    assert v.by_source[VEHICLE] - 2 * 42 <= r["from_vehicle"] < v.by_source[VEHICLE]
    assert abs(r["cycles"] - v.span_s * RATE_HZ) <= 10  # the cut tail may drop the last record (0.1 s)
    assert r["missing_inputs"] == (["position"] if "LOCAL_POSITION_NED" not in v.times else [])
    assert r["tlog"]["truncated_tail_bytes"] > 0 and r["tlog"]["resyncs"] > 0


def test_empty_and_garbage_files_do_not_crash(tmp_path):
    """Nothing decodes (pymavlink agrees): no vehicle message, no cycle, all three required inputs missing."""
    (tmp_path / "empty.tlog").write_bytes(b"")
    (tmp_path / "junk.tlog").write_bytes(bytes(range(256)) * 20)
    for name in ("empty.tlog", "junk.tlog"):
        assert not read_with_pymavlink(tmp_path / name).by_source
        r = replay_foreign(tmp_path / name, controller="pid").result
        assert r["cycles"] == 0 and r["from_vehicle"] == 0 and r["from_others"] == 0
        assert r["undecodable"] == r["packets"]
        assert r["missing_inputs"] == ["attitude", "position", "rates"]


def test_cli_replay_of_a_foreign_log(sub):
    p = subprocess.run([sys.executable, "-m", "autopilot", "replay", str(SUB), "--json", "--no-out",
                        "--controller", "pid"], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["source"] == "foreign" and r["missing_inputs"] == ["position"] and r["first_divergence"] is None
    assert (r["cycles"], r["from_vehicle"], r["excluded"]) == (sub["cycles"], sub["from_vehicle"], sub["excluded"])


def test_a_corrupt_timestamp_is_dropped_not_believed(tmp_path):
    """The first record's timestamp set near 2^64 µs: that record is dropped, the rest replays as if clean."""
    data = SUB.read_bytes()[:200_000]
    clean, bad = tmp_path / "clean.tlog", tmp_path / "bad.tlog"
    clean.write_bytes(data)
    bad.write_bytes((2**64 - 5).to_bytes(8, "big") + data[8:])
    v = read_with_pymavlink(clean)
    r = replay_foreign(bad, controller="pid").result
    assert r["bad_timestamps"] == 1 and r["missing_inputs"] == ["position"]
    t = np.sort(np.concatenate(list(v.times.values())))
    assert t[0] == 0.0 and r["from_vehicle"] == v.by_source[VEHICLE] - 1  # the first record is the vehicle's
    assert abs(r["cycles"] - (t[-1] - t[1]) * RATE_HZ) <= 1.0  # from the second record on, at 100 Hz
