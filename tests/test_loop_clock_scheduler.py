"""Clocks and the absolute-deadline scheduler (no test sleeps: simulated clocks)."""
import pytest

from autopilot.loop.clock import MonotonicClock, SimulatedClock
from autopilot.loop.scheduler import LoopStats, Scheduler

MS = 1_000_000


class OvershootClock(SimulatedClock):
    """Sleeps wake late by a fixed pattern (ns), like an OS timer."""

    def __init__(self, pattern):
        super().__init__()
        self.pattern, self.i = pattern, 0

    def sleep_until_ns(self, deadline_ns):
        super().sleep_until_ns(deadline_ns + self.pattern[self.i % len(self.pattern)])
        self.i += 1


def test_simulated_clock_moves_only_forward():
    c = SimulatedClock(5)
    c.sleep_until_ns(3)
    assert c.now_ns() == 5
    c.advance(0.001)
    assert c.now_ns() == 5 + MS
    c.set_ns(0)
    assert c.now_ns() == 5 + MS
    with pytest.raises(ValueError):
        c.advance_ns(-1)


def test_monotonic_clock_past_deadline_returns_at_once():
    c = MonotonicClock()
    a = c.now_ns()
    c.sleep_until_ns(a - 10 * MS)
    assert c.now_ns() >= a


def test_deadlines_are_absolute_no_drift():
    clock = SimulatedClock(1000)
    s = Scheduler(clock, 10 * MS)
    w = s.start()
    deadlines = [w.deadline_ns]
    for k in range(1, 500):
        clock.advance_ns(3 * MS + (k % 7) * 100_000)  # the cycle's work, variable
        w = s.wait_next()
        deadlines.append(w.deadline_ns)
        assert not w.overrun and w.jitter_ns == 0
    # next += period: deadline k is exactly start + k·period after 500 cycles of variable work.
    assert deadlines == [1000 + k * 10 * MS for k in range(500)]
    assert s.stats.overruns == 0


def test_overrun_is_counted_and_missed_periods_skipped():
    clock = SimulatedClock()
    s = Scheduler(clock, 10 * MS)
    s.start()
    clock.advance_ns(25 * MS)  # a cycle that takes 2.5 periods
    w = s.wait_next()
    assert w.overrun and w.skipped == 1  # deadline 10 ms passed, 20 ms too: skipped, run at once
    assert w.deadline_ns == 20 * MS and w.jitter_ns == 5 * MS
    w = s.wait_next()  # back on the grid, no burst
    assert not w.overrun and w.deadline_ns == 30 * MS and clock.now_ns() == 30 * MS
    assert s.stats.overruns == 1 and s.stats.skipped_periods == 1


def test_jitter_statistics():
    pattern = [10_000] * 98 + [400_000, 900_000]  # ns late per wake
    clock = OvershootClock(pattern)
    s = Scheduler(clock, 10 * MS)
    s.start()
    for _ in range(1000):
        s.wait_next()
    summ = s.stats.summary(100.0)
    assert summ["cycles"] == 1001 and summ["overruns"] == 0
    assert summ["jitter_p50_us"] == pytest.approx(10.0)
    assert 10.0 < summ["jitter_p99_us"] <= 900.0
    assert summ["jitter_max_us"] == pytest.approx(900.0)


def test_stats_ring_keeps_recent_samples():
    st = LoopStats(capacity=4)
    from autopilot.loop.scheduler import Wake

    for j in range(10):
        st.record(Wake(0, j, False, 0))
    assert sorted(st.jitter_ns().tolist()) == [6, 7, 8, 9] and st.jitter_max_ns == 9


def test_period_must_be_positive():
    with pytest.raises(ValueError):
        Scheduler(SimulatedClock(), 0)


def test_shift_moves_the_grid_forward_once():
    clock = SimulatedClock()
    s = Scheduler(clock, 10 * MS)
    s.start()
    s.wait_next()
    s.shift(3 * MS)
    assert s.wait_next().deadline_ns == 23 * MS and s.wait_next().deadline_ns == 33 * MS
    assert s.stats.shifts == 1
    with pytest.raises(ValueError):
        s.shift(10 * MS)


def test_phase_shift_puts_deadlines_just_after_the_frames():
    from autopilot.loop.scheduler import phase_shift_ns

    P = 10 * MS
    arrivals = [k * P + 4 * MS + (k % 3) * 50_000 for k in range(16)]  # frames at phase ≈ 4.05 ms
    delta = phase_shift_ns(arrivals, deadline_ns=0, period_ns=P, margin_ns=MS)
    assert delta == pytest.approx(5.05 * MS, abs=20_000)  # deadlines move to 1 ms after the frames
    assert phase_shift_ns(arrivals, deadline_ns=delta, period_ns=P, margin_ns=MS) == 0  # aligned: no change
    # Wrap-around: frames at phase 9.9 ms align to 0.9 ms of the next period.
    near_wrap = [k * P + 9_900_000 + (k % 2) * 200_000 for k in range(16)]
    assert phase_shift_ns(near_wrap, 0, P, MS) == pytest.approx(1.0 * MS, abs=20_000)
    assert phase_shift_ns(arrivals[:5], 0, P, MS) is None  # too few
    assert phase_shift_ns([k * 2 * P for k in range(16)], 0, P, MS) is None  # a 50 Hz stream: nothing to align to
