"""Foreign logs (other people's vehicles): the loop runs open-loop on them, reports what is missing, never crashes.

The logs are byte-exact excerpts of real ArduSub and ArduCopter tlogs, committed
with their source and licence in ``tests/data/real-logs/README.md``. The full
originals, when present in ``../shared/data/real-logs/``, are replayed by the
``slow`` tests.
"""
import json
import random
import subprocess
import sys
import os
from pathlib import Path

import numpy as np
import pytest

from autopilot.logs.tlog import read_tlog
from autopilot.replay.foreign import replay_foreign
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
LOGS = ROOT / "tests" / "data" / "real-logs"
SUB = LOGS / "ardusub_00025_first7500.tlog"
COPTER = LOGS / "arducopter_flight_31000-42999.tlog"
SHARED = ROOT.parent / "shared" / "data" / "real-logs"


def _codes(r: dict) -> dict:
    out: dict = {}
    for f in r["findings"]:
        out.setdefault(f["code"], []).append(f)
    return out


@pytest.fixture(scope="module")
def sub(tmp_path_factory):
    out = tmp_path_factory.mktemp("sub")
    return replay_foreign(SUB, controller="pid", out_dir=out).result


@pytest.fixture(scope="module")
def copter():
    return replay_foreign(COPTER, controller="pid").result


def test_ardusub_log_reports_no_position_and_zero_imu2(sub):
    """BlueROV2 on a bench: no LOCAL_POSITION_NED (no position source), SCALED_IMU2 all zeros."""
    c = _codes(sub)
    assert sub["missing_inputs"] == ["position"]
    assert [f["messages"] for f in c["missing_input"]] == [["LOCAL_POSITION_NED"]]
    assert sub["dead_sensors"] == ["SCALED_IMU2"] and sub["excluded"] == 101
    assert sub["undecodable"] == 0 and sub["packets"] == 7500
    gap = c["log_gap"][0]
    assert abs((gap["to_s"] - gap["from_s"]) - 5.86) < 0.05 and 44.5 < gap["from_s"] < 45.5
    assert c["sequence_gaps"][0]["count"] == 51
    assert c["mavlink1"][0]["count"] == 2
    # ATTITUDE (~10 Hz) carries attitude and rates: the staleness limit is raised for it
    assert sub["inputs"]["groups"]["rates"]["best"] == "ATTITUDE"
    assert 0.2 <= sub["inputs"]["staleness_s"]["attitude"] <= 0.3
    # without a position the loop never leaves WAIT_SENSORS: neutral commands only
    assert "never_active" in c and sub["loop"]["active_fraction"] == 0.0
    assert sub["cycles"] > 5000 and sub["commands"] >= sub["cycles"]
    assert sub["from_vehicle"] == 7427 and sub["from_others"] == 73


def test_ardusub_replay_writes_what_the_autopilot_would_have_commanded(sub):
    out = Path(sub["out_dir"])
    assert json.loads((out / "replay.json").read_text())["missing_inputs"] == ["position"]
    cyc = np.load(out / "autopilot.npz")
    assert cyc["t_clock"].shape[0] == sub["cycles"] and (cyc["controls"] == 0).all()
    conn = mavutil.mavlink_connection(str(out / "mavlink.tlog"))
    kinds = set()
    while (m := conn.recv_match()) is not None:
        kinds.add((m.get_srcSystem(), m.get_type()))
    assert (255, "HIL_ACTUATOR_CONTROLS") in kinds and (1, "ATTITUDE") in kinds
    assert (1, "SCALED_IMU2") not in kinds  # left out (all zeros)


def test_arducopter_log_flies_open_loop_while_it_has_a_position(copter):
    """ArduCopter: LOCAL_POSITION_NED starts 18 s into the excerpt and stops for 18 s; GCS packets do not decode."""
    c = _codes(copter)
    assert copter["undecodable"] == 158 and copter["packets"] == 12000
    assert copter["missing_inputs"] == [] and copter["dead_sensors"] == []
    part = [f for f in c["partial_input"] if f["input"] == "position"][0]
    assert part["message"] == "LOCAL_POSITION_NED" and 18.0 < part["first_s"] < 19.0
    assert 17.5 < part["max_gap_s"] < 18.5
    assert {f["input"] for f in c["slow_input"]} == {"attitude", "position", "rates"}  # ~2.8 Hz streams
    loop = copter["loop"]
    assert loop["transitions"][0]["text"] == "ACTIVE: all sensors fresh"
    assert 18.0 < loop["transitions"][0]["t_s"] < 19.5
    assert 0.5 < loop["active_fraction"] < 0.9 and loop["stepped_cycles"] > 5000
    assert "stale_input" in c and "position" in c["stale_input"][0]["text"]
    assert copter["from_others"] == 496  # ground station (255/0) and radio (51/68)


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
    r = replay_foreign(_damaged(src, tmp_path / "bad.tlog", seed), controller="pid").result
    assert r["packets"] > 1000 and r["cycles"] > 0
    assert r["tlog"]["truncated_tail_bytes"] > 0 or r["tlog"]["resyncs"] > 0


def test_empty_and_garbage_files_do_not_crash(tmp_path):
    (tmp_path / "empty.tlog").write_bytes(b"")
    (tmp_path / "junk.tlog").write_bytes(bytes(range(256)) * 20)
    for name in ("empty.tlog", "junk.tlog"):
        r = replay_foreign(tmp_path / name, controller="pid").result
        assert r["cycles"] >= 0 and "missing_inputs" in r


def test_cli_replay_of_a_foreign_log(tmp_path):
    p = subprocess.run([sys.executable, "-m", "autopilot", "replay", str(SUB), "--json", "--no-out",
                        "--controller", "pid"], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["source"] == "foreign" and r["missing_inputs"] == ["position"] and r["first_divergence"] is None


@pytest.mark.slow
@pytest.mark.skipif(not (SHARED / "arducopter_dronekit_flight_replay.tlog").is_file(), reason="no shared logs")
def test_full_arducopter_log():
    r = replay_foreign(SHARED / "arducopter_dronekit_flight_replay.tlog", controller="pid").result
    c = _codes(r)
    assert r["undecodable"] == 1314 and r["packets"] == 76791
    assert len(c["reboot"]) == 1 and 254 < c["reboot"][0]["at_s"] < 255
    part = [f for f in c["partial_input"] if f["input"] == "position"][0]
    assert 65.5 < part["max_gap_s"] < 66.5


@pytest.mark.slow
@pytest.mark.skipif(not (SHARED / "ardusub_mavlink-server_00025.tlog").is_file(), reason="no shared logs")
def test_full_ardusub_log():
    r = replay_foreign(SHARED / "ardusub_mavlink-server_00025.tlog", controller="pid").result
    c = _codes(r)
    assert r["missing_inputs"] == ["position"] and r["dead_sensors"] == ["SCALED_IMU2"]
    assert c["sequence_gaps"][0]["count"] == 51 and c["mavlink1"][0]["count"] == 2
    assert read_tlog(SHARED / "ardusub_mavlink-server_00025.tlog")[1].records == 30439


def test_a_corrupt_timestamp_is_dropped_not_believed(tmp_path):
    data = SUB.read_bytes()
    bad = tmp_path / "bad.tlog"
    bad.write_bytes((2**64 - 5).to_bytes(8, "big") + data[8:200_000])
    r = replay_foreign(bad, controller="pid").result
    assert r["bad_timestamps"] == 1 and r["missing_inputs"] == ["position"] and r["cycles"] > 1000
