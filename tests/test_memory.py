"""Long runs must not grow: the recorded loop, the cycle log, the truth log and the announcements in constant memory.

Before (issue 12): the runner kept every row of its per-cycle log (about 870 B a cycle
with six thrusters, in a buffer that doubled), the plant every truth row and a Python
int per command received, the runner every announcement; a 20-minute real-time run
grew the autopilot by 114 MB and the plant by 37 MB. Each test here would see that
growth many times over its bound. The bounds are measured values with a margin
(stated at each); the oracle of the ring is an unbounded log fed the same rows.
"""
import collections
import math
import tracemalloc

import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from auv.frames import rot_zyx
from auv.path import reference_of
from auv.wire import mavlink as codec
from autopilot.io.mavlink_link import FakeLink
from autopilot.logs.cycle_log import CycleLog, LogRate, load_cycles
from autopilot.logs.events import EventLog
from autopilot.logs.recorder import RunRecorder
from autopilot.loop.clock import SimulatedClock
from autopilot.loop.runner import Runner
from autopilot.loop.settings import RunnerConfig
from autopilot.pipeline import ControlPipeline
from hil_plant.truth_log import TruthLog, load_truth

SC = load_scenario("paper-helix")
VEH = load_vehicle("paper")


def _rss_kb() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def _fill(row: dict, i: int, rng) -> None:
    row["t_clock"][0] = i * 0.01
    row["t_clock_ns"][0] = i * 10_000_000
    row["mode"][0] = 1
    row["stepped"][0] = 1
    row["e_norms"][:] = rng.random(3)
    row["wrench"][:] = rng.normal(size=5)
    row["thrust_N"][:] = rng.normal(size=row["thrust_N"].shape[0])


def _same_rows(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    for name in a.dtype.names:  # field by field: NaN equals NaN
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_ring_hands_on_every_row_once_in_order_and_keeps_the_newest():
    """The bounded log against an unbounded one fed the same rows: what is taken, held and last."""
    rng = np.random.default_rng(3)
    ring, full = CycleLog(6), CycleLog(6)
    taken = []
    ring.bound(16, on_full=lambda: taken.append(ring.take(ring.n - 1)))
    for i in range(100):
        seed = int(rng.integers(1 << 30))
        _fill(ring.row(), i, np.random.default_rng(seed))
        _fill(full.row(), i, np.random.default_rng(seed))
        if i % 7 == 3:  # flushes at odd moments; in between, on_full takes what the ring needs
            taken.append(ring.take(ring.n - 1))
    taken.append(ring.take(ring.n))
    starts = [s for s, a in taken if a.shape[0]]
    got = np.concatenate([a for _, a in taken])
    assert starts == sorted(starts) and got.shape[0] == 100
    _same_rows(got, full.records())
    np.testing.assert_array_equal(got["cycle"], np.arange(100))
    assert ring.first == 84 and not ring.complete and ring.n == 100
    _same_rows(ring.records(), full.records(84, 100))
    assert ring.last("t_clock") == full.last("t_clock")
    with pytest.raises(IndexError):
        ring.records(80, 100)


def test_recorder_keeps_constant_python_memory_over_28000_rows(tmp_path):
    """28 000 rows (almost 5 min at 100 Hz) through the recorder: ring, running statistics, journals, segments.

    tracemalloc counts numpy's buffers too. Measured: 25 kB between row 8000 and row 28 000 (the
    statistics' queues and the compressor's last buffers); before the fix the log alone grew by
    20 000 × 870 B = 17 MB. Bound: 1 MB.
    """
    rec = RunRecorder(tmp_path / "run", lockstep=True, clock=SimulatedClock(), segment_bytes=256 << 10,
                      log_rate=LogRate(2.0, head_s=10.0))

    class R:  # what attach() needs of a runner
        log = CycleLog(6)
        cfg = RunnerConfig(rate_hz=100.0)

    rec.attach(R)
    rng = np.random.default_rng(0)

    def rows(a, b):
        for i in range(a, b):
            _fill(R.log.row(), i, rng)
            if i % 100 == 99:
                rec.flush()

    rows(0, 8000)
    rec._compressor.wait()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        rows(8000, 28_000)
        rec._compressor.wait()
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 1 << 20, f"{grown} bytes"
    rec.close_streams()
    rec.finish({"test": True}, {"ok": True})
    cyc, _ = load_cycles(tmp_path / "run")
    assert cyc["all_t_clock_ns"].shape == (28_000,)
    assert cyc["t_clock"].shape == (1000 + math.ceil(27_000 / 50),)  # the head, then one in 50
    assert rec.stats.figures()["cycles"] == 28_000


def test_truth_log_keeps_constant_python_memory(tmp_path):
    """The plant's truth log: 24 000 frames (4 min at 100 Hz) with commands. Measured growth between frame
    4000 and 24 000: under 1 kB; before, 20 000 rows × 248 B = 5 MB and a Python int per command. Bound: 256 kB."""
    t = TruthLog(6, {"scenario": "x"}, run_dir=tmp_path, rate_hz=100.0)
    x = np.zeros(13)
    x[3] = 1.0

    def frames(a, b):
        for k in range(a, b):
            x[0] = 0.001 * k
            t.append(k * 0.01, x, np.zeros(3), np.full(6, 0.5), 1000 * k)
            t.command_received(1000 * k + 10)
            t.set_command(np.full(6, 0.1), True)

    frames(0, 4000)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        frames(4000, 24_000)
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 256 << 10, f"{grown} bytes"
    t.flush()  # as if the plant were killed now: the journals read as a truth log
    j, jmeta = load_truth(tmp_path)
    assert jmeta["journal"] and jmeta["frames"] == 23_999 and not jmeta["complete"]
    np.testing.assert_array_equal(j["all_t"], np.arange(23_999) * 0.01)
    np.testing.assert_array_equal(j["all_pos_err_m"], 0.001 * np.arange(23_999))
    t.save()
    a, meta = load_truth(tmp_path / "truth.npz")
    assert a["all_t"].shape == (24_000,) and meta["frames"] == 24_000 and meta["cmd_rx_total"] == 24_000
    np.testing.assert_array_equal(a["all_t"], np.arange(24_000) * 0.01)
    np.testing.assert_array_equal(a["all_pos_err_m"], 0.001 * np.arange(24_000))
    assert a["t"].shape == (2000 + math.ceil(22_000 / 50),)  # 20 s head, then one in 50
    assert a["cmd_rx_ns"].shape == (2000,)  # the arrivals during the head


def test_event_log_keeps_the_first_and_the_newest():
    ev = EventLog(head=3, tail=4)
    for i in range(100):
        ev.append((float(i), f"event {i}"))
    assert [e[0] for e in ev] == [0, 1, 2, 96, 97, 98, 99]
    assert ev.total == 100 and ev.dropped == 93 and ev[-1] == (99.0, "event 99") and isinstance(ev, list)


def _fly(runner, link, clock, n: int) -> None:
    """``n`` realtime cycles of 10 ms on the simulated clock, the vehicle exactly on the helix."""
    ref = reference_of(SC)
    for _ in range(n):
        t = clock.now_ns() / 1e9 - 1.0
        eta, deta, _ = ref(t)
        R = rot_zyx(0.0, 0.0, math.atan2(deta[1], deta[0]))
        f = codec.SensorFrame(t, eta, R, R.T @ deta, np.array([0.0, 0.0, -SC.reference.omega_radps]), 5.0)
        for m in codec.sensor_messages(f, ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU")):
            link.inject_msg(m)
        runner.cycle()
        clock.advance_ns(10_000_000)


def test_recorded_loop_does_not_grow(tmp_path):
    """The real loop (mlnn, realtime cycles on a simulated clock) recorded by a RunRecorder: resident memory
    from cycle 1500 to cycle 4500.

    Measured: 12 kB of RSS growth over those 3000 cycles (30 s of flight); before the fix the rows alone
    took 3000 × 870 B = 2.6 MB, and the log's buffer doubled from 2048 to 4096 rows (1.8 MB more) on the
    way. Bound: 1.5 MB (RSS also sees the allocator's own slack).
    """
    clock = SimulatedClock(1_000_000_000)
    fake = FakeLink(clock=clock)
    fake.sent = collections.deque(maxlen=64)  # the fake link's own record of what was sent: not the loop's
    rec = RunRecorder(tmp_path / "run", lockstep=True, clock=clock, segment_bytes=128 << 10, ring_rows=512,
                      log_rate=LogRate(2.0, head_s=5.0))
    link = rec.wrap(fake)
    pipe = ControlPipeline(VEH, SC, "mlnn", 0.01, actuators="thrusters")
    runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=100.0), clock=clock, watchdog=clock)
    rec.attach(runner)
    _fly(runner, fake, clock, 1500)
    rec.flush()
    rec._compressor.wait()
    before = _rss_kb()
    _fly(runner, fake, clock, 3000)
    rec.flush()
    rec._compressor.wait()
    grown_kb = _rss_kb() - before
    assert grown_kb < 1536, f"{grown_kb} kB"
    assert runner.log.n == 4500 and not runner.log.complete and rec.stats.figures()["cycles_stepped"] > 4000
    rec.close_streams()
    rec.finish({}, None)
    cyc, _ = load_cycles(tmp_path / "run")
    assert cyc["all_stepped"].shape == (4500,) and cyc["t_clock"].shape == (500 + math.ceil(4000 / 50),)
