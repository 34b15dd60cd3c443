"""The per-cycle controller log: schema v1, what the runner writes into it, the journal, the readers."""
import json
import math

import numpy as np
import pytest

from auv.wire import mavlink as codec
from auv.config import load_scenario, load_vehicle
from auv.frames import rot_zyx
from autopilot.io.mavlink_link import FakeLink
from autopilot.logs.cycle_log import (
    FIELDS,
    SCHEMA,
    SCHEMA_VERSION,
    CycleJournal,
    CycleLog,
    load_cycles,
    schema_json,
)
from autopilot.loop.clock import SimulatedClock
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.loop.state import Mode
from autopilot.pipeline import ControlPipeline
from auv.path import reference_of

SC = load_scenario("paper-helix")
VEH = load_vehicle("paper")


def _fly(controller: str, n: int = 30, sc=SC) -> Runner:
    """``n`` realtime cycles of 10 ms on a simulated clock, the vehicle exactly on the helix (FakeLink)."""
    clock = SimulatedClock(1_000_000_000)
    link = FakeLink(clock=clock)
    pipe = ControlPipeline(VEH, sc, controller, 0.01, actuators="thrusters")
    r = Runner(link, pipe, VEH, RunnerConfig(rate_hz=100.0), clock=clock, watchdog=clock)
    for _ in range(n):
        t = clock.now_ns() / 1e9 - 1.0
        eta, deta, _ = reference_of(SC)(t)
        R = rot_zyx(0.0, 0.0, math.atan2(deta[1], deta[0]))
        f = codec.SensorFrame(t, eta, R, R.T @ deta, np.array([0.0, 0.0, -SC.reference.omega_radps]), 5.0)
        for m in codec.sensor_messages(f, ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU")):
            link.inject_msg(m)
        r.cycle()
        clock.advance_ns(10_000_000)
    return r


def test_schema_table_matches_the_row_type_and_is_stored_as_json():
    log = CycleLog(6)
    names = [f[0] for f in FIELDS]
    assert list(log.dtype.names) == names and len(set(names)) == len(names)
    s = json.loads(schema_json(6))
    assert s["schema"] == "autopilot_cycles" and s["version"] == SCHEMA_VERSION == 1
    widths = {f["name"]: f["width"] for f in s["fields"]}
    assert widths["thrust_N"] == widths["controls"] == 6 and widths["e1"] == 3 and widths["w_norms"] == 4
    assert all(f["unit"] and f["doc"] for f in s["fields"])
    for required in ("eta1", "R", "v1", "v2", "est_eta1", "est_v1", "est_v2", "e1", "e2", "e3", "f1_hat", "f2_hat",
                     "w_norms", "wrench", "thrust_N", "controls", "jitter_us", "overrun", "compute_us",
                     "t_clock_ns", "deadline_ns"):
        assert required in names


def test_runner_fills_inputs_estimates_errors_and_nn_diagnostics():
    r = _fly("mlnn")
    a = r.log.arrays()
    assert r.mode is Mode.ACTIVE
    st = a["stepped"] == 1
    assert st.sum() >= 25
    # e_norms are the norms of the logged e vectors; NN diagnostics are finite where the law ran
    for j, key in enumerate(("e1", "e2", "e3")):
        np.testing.assert_allclose(a["e_norms"][st, j], np.linalg.norm(a[key][st], axis=1), rtol=1e-12, atol=1e-15)
    assert np.isfinite(a["f1_hat"][st]).all() and np.isfinite(a["w_norms"][st]).all()
    assert (a["w_norms"][st] > 0).all()
    # filter kind "none" in paper-helix, and in real time the shipped predictor carries the input over the
    # live prior's 10 ms horizon: on the helix (0.314 m/s horizontally) the estimate leads the input by the
    # path's own 10 ms step (from the second law cycle: the first has no command of its own to carry forward
    # and predicts nothing)
    idx = np.flatnonzero(st)
    np.testing.assert_array_equal(a["est_eta1"][idx[0]], a["eta1"][idx[0]])
    idx = idx[1:]
    lead = np.array([reference_of(SC)(tt - 1.0)[1] for tt in a["t_clock"][idx]])[:, :2] * 0.01
    np.testing.assert_allclose(a["est_eta1"][idx, :2] - a["eta1"][idx, :2], lead, rtol=0, atol=1e-4 * 0.314)
    # with the predictor off (a fixed horizon of 0) the estimate is the input
    a0 = _fly("mlnn", sc=SC.with_delay_compensation(0.0)).log.arrays()
    st0 = a0["stepped"] == 1
    np.testing.assert_array_equal(a0["est_eta1"][st0], a0["eta1"][st0])
    # the integer clock equals the float one, and deadlines are 0 when cycle() is driven directly
    np.testing.assert_array_equal(a["t_clock_ns"], np.round(a["t_clock"] * 1e9).astype(np.int64))
    assert (a["deadline_ns"] == 0).all()
    # not-stepped rows keep NaN in the estimate fields
    assert np.isnan(a["f1_hat"][~st]).all()


def test_controllers_without_nns_leave_the_estimates_nan():
    a = _fly("pid").log.arrays()
    st = a["stepped"] == 1
    assert st.any() and np.isnan(a["f1_hat"]).all() and np.isnan(a["w_norms"]).all()
    assert np.isfinite(a["e1"][st]).all()


def test_npz_loads_in_one_numpy_call_with_version_and_schema(tmp_path):
    r = _fly("mlnn", 10)
    path = r.log.save(tmp_path / "autopilot.npz", {"scenario": "paper-helix"})
    z = np.load(path)
    assert str(z["schema"]) == SCHEMA and int(z["schema_version"]) == 1
    assert json.loads(str(z["schema_json"]))["version"] == 1
    assert z["e1"].shape == (10, 3) and z["thrust_N"].shape == (10, 6) and z["t_clock"].shape == (10,)
    arrays, meta = load_cycles(path)
    assert meta == {"scenario": "paper-helix"}
    for k, v in r.log.arrays().items():
        np.testing.assert_array_equal(arrays[k], v)


def test_journal_is_a_valid_npy_after_every_append_and_survives_a_kill(tmp_path):
    log = CycleLog(6, capacity=8)
    j = CycleJournal(tmp_path / "cycles.npy", log.dtype)
    for i in range(30):
        row = log.row()
        row["t_clock"][0] = i * 0.01
        row["e1"][:] = (i, -i, 0.5)
        if i % 7 == 6:
            j.append(log.records(j.rows, log.n - 1))
            a = np.load(tmp_path / "cycles.npy")  # one numpy call, at any time
            assert a.shape == (log.n - 1,) and a["e1"][-1, 0] == log.n - 2
    j.append(log.records(j.rows, log.n))
    # a kill between the data write and the header update: the header counts fewer rows than are there
    with open(tmp_path / "cycles.npy", "r+b") as f:
        f.write(j._header(11))
    assert np.load(tmp_path / "cycles.npy").shape == (11,)
    with open(tmp_path / "cycles.npy", "ab") as f:  # and half a row written
        f.write(b"\x01" * (log.dtype.itemsize // 2))
    arrays, meta = load_cycles(tmp_path / "cycles.npy")
    assert arrays["t_clock"].shape == (30,) and meta["journal"] and meta["rows_in_header"] == 11
    np.testing.assert_array_equal(arrays["e1"], log.arrays()["e1"])
    assert load_cycles(tmp_path)[0]["t_clock"].shape == (30,)  # a run directory without autopilot.npz


def test_reader_refuses_other_schemas_and_newer_versions(tmp_path):
    np.savez(tmp_path / "a.npz", schema="hil_truth/1", meta="{}")
    np.savez(tmp_path / "b.npz", schema="autopilot_cycles/2", meta="{}")
    with pytest.raises(ValueError, match="schema"):
        load_cycles(tmp_path / "a.npz")
    with pytest.raises(ValueError, match="newer"):
        load_cycles(tmp_path / "b.npz")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError):
        load_cycles(tmp_path / "empty")
