"""Sensors at the rates vehicles give: staleness from each stream's measured interval, position
propagated between low-rate samples, the law's inputs time-aligned.

The loop cases run the real realtime loop (``Runner.run``: scheduler, idle reads, arrival stamps)
on a simulated clock against :class:`TimedVehicle`, a fake vehicle whose messages arrive at given
loop-clock times (its own clock's phase and drift, a transport delay with jitter, losses), so they
are deterministic. The vehicle is exactly on the paper helix (the messages do not depend on the
commands), so the law's e1 is the error of the position it is given.
"""
import math
from collections import deque

import numpy as np
import pytest

from auv.frames import rot_zyx
from auv.path import reference_of
from autopilot.core.estimator import FilterConfig, StateFilter, attitude_at
from autopilot.io.mavlink_link import FakeLink
from autopilot.loop.clock import SimulatedClock
from autopilot.loop.hold import SampleHold
from autopilot.loop.runner import Runner
from autopilot.loop.settings import GROUPS, REQUIRED, STALENESS_RULE, RunnerConfig
from autopilot.loop.state import Mode
from autopilot.pipeline import ControlPipeline
from tests.test_autopilot_bad_input import SC, VEH, frame_msgs

RATE = 100.0
ARDUSUB = {"ATTITUDE": 50.0, "LOCAL_POSITION_NED": 10.0}
"""An ArduSub-like stream set: ATTITUDE (attitude and rates) at 50 Hz, position at 10 Hz; no HIGHRES_IMU,
so no frame marker to align the loop's deadlines to (the loop's phase to the vehicle's is arbitrary)."""


class TimedVehicle(FakeLink):
    """A vehicle whose messages arrive at loop-clock times: ``poll`` advances the simulated clock to the
    next arrival (or by the timeout), as a real wait on a socket would.

    Parameters
    ----------
    clock : the loop's :class:`SimulatedClock`.
    streams : message name → rate (Hz) on the vehicle's clock.
    offset_s, drift : vehicle time ``t`` arrives (before the delay) at loop time ``offset_s + t (1 + drift)``.
    delay_s : (lo, hi) transport delay, uniform per message (seeded).
    drop_every : every n-th message of each stream is lost (isolated losses; 0: none).
    stop : message name → vehicle time (s) after which it is no longer sent.
    stalls : (start, length) pairs (s, loop clock): what would arrive in the window arrives at its end, in a
        burst (a router or a loaded host holding the stream back).
    outages : (start, length) pairs (s, loop clock): what would arrive in the window is lost.
    """

    def __init__(self, clock, streams, offset_s=0.0037, drift=50e-6, delay_s=(0.0005, 0.004), drop_every=0,
                 stop=None, seed=0, stalls=(), outages=()):
        super().__init__(clock=clock)
        rng = np.random.default_rng(seed)
        events = []
        for name, hz in streams.items():
            n = int(70.0 * hz)
            t_v = np.arange(n) / hz
            t_v = t_v[t_v <= (stop or {}).get(name, math.inf)]
            arrive = offset_s + t_v * (1.0 + drift) + rng.uniform(*delay_s, t_v.size)
            for start, length in stalls:
                arrive[(arrive >= start) & (arrive < start + length)] = start + length
            for start, length in outages:
                arrive[(arrive >= start) & (arrive < start + length)] = math.nan
            t_v, arrive = t_v[~np.isnan(arrive)], arrive[~np.isnan(arrive)]
            keep = (np.arange(t_v.size) % drop_every != drop_every - 1) if drop_every else np.ones(t_v.size, bool)
            events += [(round(a * 1e9), name, float(t)) for a, t, k in zip(arrive, t_v, keep) if k]
        events.sort()
        self.events = deque(events)
        self.arrivals: dict[str, list] = {name: [] for name in streams}

    def _release(self) -> None:
        now = self.clock.now_ns()
        while self.events and self.events[0][0] <= now:
            a, name, t = self.events.popleft()
            (m,) = frame_msgs(t, (name,))
            self.inject_msg(m)
            self.arrivals[name].append((a / 1e9, t))

    def poll(self, timeout_s: float) -> bool:
        self._release()
        if self.inbox:
            return True
        limit = self.clock.now_ns() + round(max(0.0, timeout_s) * 1e9)
        if self.events and self.events[0][0] <= limit:
            self.clock.set_ns(self.events[0][0])
            self._release()
            return True
        self.clock.set_ns(limit)
        return False

    def read(self, max_datagrams: int = 1000) -> list:
        self._release()
        return super().read(max_datagrams)


def fly(streams, duration_s=60.0, controller="pid", scenario=SC, **kw):
    """The realtime loop against a :class:`TimedVehicle` for ``duration_s`` of vehicle time."""
    vkw = {k: kw.pop(k) for k in ("offset_s", "drift", "delay_s", "drop_every", "stop", "seed", "stalls", "outages")
           if k in kw}
    clock = SimulatedClock()
    link = TimedVehicle(clock, streams, **vkw)
    pipe = ControlPipeline(VEH, scenario, controller, 1.0 / RATE, actuators="thrusters")
    cfg = RunnerConfig(rate_hz=RATE, duration_s=duration_s, arm=False, **kw)
    runner = Runner(link, pipe, VEH, cfg, clock=clock, watchdog=clock)
    end_ns = round((duration_s + 1.0) * 1e9)  # also when no vehicle time is left to count (its rates stopped)
    runner.run(stop_when=lambda: clock.now_ns() >= end_ns)
    return runner, link


def failsafes(runner) -> list[tuple[float, str]]:
    return [(t, text) for t, text in runner.events if text.startswith("FAILSAFE")]


# ---------------------------------------------------------------- staleness


def test_the_rule_is_stated_with_the_defaults():
    cfg = RunnerConfig()
    assert cfg.stale_periods is None and cfg.stale_intervals == 2.5
    assert "2.5 of its stream's intervals" in STALENESS_RULE and "--stale-periods" in STALENESS_RULE
    assert RunnerConfig(stale_periods=1.5).stale_intervals_of() == {}  # the explicit override: fixed limits
    assert set(RunnerConfig(staleness_s={"position": 0.2}).stale_intervals_of()) == set(GROUPS) - {"position"}


def test_limits_follow_the_measured_median_interval_and_ignore_a_dropped_message():
    hold = SampleHold(GROUPS, RunnerConfig().staleness(), required=REQUIRED, stale_intervals={g: 2.5 for g in GROUPS})

    class S:
        def __init__(self, t):
            self.time_s = t

    assert hold.limit_s("attitude", "ATTITUDE") == pytest.approx(0.625)  # before the first interval: 2.5 × 0.25 s
    times = [0.02 * k for k in range(12) if k != 5]  # 50 Hz, the sample at 0.10 s lost
    for t in times:
        hold.put("ATTITUDE", S(t), t)
    assert hold.interval_s("ATTITUDE") == pytest.approx(0.02)  # median of 10 × 20 ms and one 40 ms
    assert hold.limit_s("attitude", "ATTITUDE") == pytest.approx(0.05)
    last = times[-1]
    assert hold.best("attitude", last + 0.0499) is not None and hold.best("attitude", last + 0.0501) is None
    for k in range(1, 40):  # the stream slows to 2 Hz: the limit follows within 8 samples, capped at 1 s
        hold.put("ATTITUDE", S(last + 0.5 * k), last + 0.5 * k)
    assert hold.interval_s("ATTITUDE") == pytest.approx(0.5) and hold.limit_s("attitude", "ATTITUDE") == 1.0
    # at the loop rate the floor (1.5 periods) is below 2.5 intervals: 25 ms, stale at the third silent cycle
    fast = SampleHold(GROUPS, RunnerConfig().staleness(), stale_intervals={g: 2.5 for g in GROUPS})
    for k in range(5):
        fast.put("HIGHRES_IMU", S(0.01 * k), 0.01 * k)
    assert fast.limit_s("rates", "HIGHRES_IMU") == pytest.approx(0.025)


@pytest.mark.parametrize("offset_s", [0.0037, 0.0081])
@pytest.mark.parametrize("streams", [{"ATTITUDE": 50.0, "LOCAL_POSITION_NED": 100.0}, ARDUSUB])
def test_50hz_attitude_with_a_100hz_loop_does_not_flap(streams, offset_s):
    """ATTITUDE (attitude and rates) at 50 Hz, position at 100 Hz or 10 Hz; the vehicle's clock 3.7 or
    8.1 ms out of phase with the loop's and 50 ppm fast, 0.5–4 ms delay, every 37th message of each stream
    lost; 60 s: no FAILSAFE, ACTIVE from the first second on (it waits up to 1 s for a frame marker).
    (Two lost in a row are a gap of 3 intervals, beyond the 2.5: FAILSAFE, then back after 5 cycles.)"""
    runner, _ = fly(streams, drop_every=37, offset_s=offset_s)
    assert failsafes(runner) == [] and runner.mode is Mode.ACTIVE
    active = runner.log.records()["mode"] == int(Mode.ACTIVE)
    assert active.mean() > 0.98  # measured 0.983 (from t = 1.0 s)


def test_the_old_fixed_limit_flaps_on_a_50hz_attitude():
    """The baseline: the same 50 Hz ATTITUDE with the fixed limit of 1.5 periods (``--stale-periods 1.5``,
    the rule before). Measured: 166 FAILSAFE transitions in 60 s, ACTIVE 81 % of the time (with the
    vehicle's clock 8.1 ms out of phase instead: 28 transitions, ACTIVE 0.65 %). With the recovery of
    then (5 good cycles; today's waits 1 s of healthy inputs, which hides the flapping it causes)."""
    runner, _ = fly({"ATTITUDE": 50.0, "LOCAL_POSITION_NED": 100.0}, drop_every=37, stale_periods=1.5,
                    recover_cycles=5)
    assert len(failsafes(runner)) > 80
    assert (runner.log.records()["mode"] == int(Mode.ACTIVE)).mean() < 0.9


@pytest.mark.parametrize("name, hz", [("ATTITUDE", 50.0), ("LOCAL_POSITION_NED", 10.0)])
def test_a_stream_that_stops_gives_failsafe_within_2_5_intervals_its_spread_and_a_period(name, hz):
    """The ArduSub-like streams, one stops at t = 10 s: FAILSAFE 2.5 of its intervals plus its arrival spread
    after the last sample arrived, at the next cycle, and it stays. The spread: this link's delay varies by at
    most 3.5 ms (measured: ATTITUDE 55 ms, position 252 ms); with a 50 ms floor, 50 ms more; with the spread
    off, 2.5 intervals (the rule before: 55 and 252 ms)."""
    jitter = 0.004 - 0.0005
    for kw, lo, hi in (({}, 0.0, jitter), ({"stale_spread_floor_s": 0.05}, 0.05, 0.05),
                       ({"stale_spread_max_s": 0.0}, 0.0, 0.0)):
        runner, link = fly(ARDUSUB, duration_s=20.0, stop={name: 10.0}, **kw)
        (t_fs, text), = failsafes(runner)[:1]
        last_arrival = link.arrivals[name][-1][0]
        after = t_fs - last_arrival
        assert ("position" if name == "LOCAL_POSITION_NED" else "attitude") in text
        # stale 2.5 intervals and the spread after the last arrival, seen at the next cycle
        assert 2.5 / hz + lo < after <= 2.5 / hz + hi + 1.0 / RATE + 1e-9, (kw, after)
        assert runner.mode is Mode.FAILSAFE


class _T:
    def __init__(self, t):
        self.time_s = t


def test_the_limit_learns_the_links_longest_gap_for_a_minute():
    """A 100 Hz stream, 2 ms of transport delay, its clock 100 ppm fast against the loop's (the drift adds
    nothing); at t = 1 s the link goes quiet for 70 ms and loses the 6 samples in it: the gap is 60 ms more than
    the interval. Oracle by hand: before, the limit is 2.5 × 10 ms; after, 25 ms + 60 ms for 60 s of vehicle
    time, then 25 ms again; a 400 ms gap is capped at the most (100 ms); with a floor, never below it."""
    hold = SampleHold(GROUPS, RunnerConfig().staleness(), stale_intervals={g: 2.5 for g in GROUPS},
                      spread_floor_s=0.0, max_spread_s=0.1)

    def feed(times):
        for t in times:
            hold.put("HIGHRES_IMU", _T(t), 0.002 + t * (1.0 + 100e-6))

    feed(0.01 * k for k in range(101))  # up to 1.00 s
    assert hold.spread_s("HIGHRES_IMU") < 2e-6
    assert hold.limit_s("rates", "HIGHRES_IMU") == pytest.approx(0.025, abs=2e-6)
    feed(0.01 * k for k in range(107, 1108))  # the samples at 1.01–1.06 s lost; then 10 s more
    expect = 0.060
    assert hold.spread_s("HIGHRES_IMU") == pytest.approx(expect, abs=1e-5)
    assert hold.limit_s("rates", "HIGHRES_IMU") == pytest.approx(0.025 + expect, abs=1e-5)
    last = 0.002 + 11.07 * (1.0 + 100e-6)  # the newest arrival: fresh up to the limit, stale after it
    assert hold.best("rates", last + 0.025 + expect - 1e-4) is not None
    assert hold.best("rates", last + 0.025 + expect + 1e-4) is None
    feed(0.01 * k for k in range(1108, 6107))  # up to 61.06 s: the outage still in the last minute
    assert hold.spread_s("HIGHRES_IMU") == pytest.approx(expect, abs=1e-5)
    feed([61.07, 61.08])  # 61.08 − 60 > 1.07: out of the window
    assert hold.spread_s("HIGHRES_IMU") < 2e-6
    feed([61.48 + 0.01 * k for k in range(20)])  # a 400 ms gap: the spread at its cap
    assert hold.spread_s("HIGHRES_IMU") == pytest.approx(0.1)
    floored = SampleHold(GROUPS, RunnerConfig().staleness(), stale_intervals={g: 2.5 for g in GROUPS},
                         spread_floor_s=0.05, max_spread_s=0.1)
    for k in range(50):
        floored.put("HIGHRES_IMU", _T(0.01 * k), 0.002 + 0.01 * k)
    assert floored.limit_s("rates", "HIGHRES_IMU") == pytest.approx(0.075)


OUTAGES = [(3.0 + 5.0 * i, 0.07) for i in range(3)]
"""Three 70 ms outages, 5 s apart, the messages in them lost: what MAVProxy 1.8.75 did to the 100 Hz streams
between the HIL plant and the loop on a 2-core machine (gaps of 58–83 ms, every 15 s there)."""


@pytest.mark.parametrize("kw, expect", [
    ({"stale_spread_max_s": 0.0}, 3),  # 2.5 intervals only (the rule before)
    ({}, 1),  # the default, the spread learnt: the first outage, not the ones after it
    ({"stale_spread_floor_s": 0.06}, 0),  # with a 60 ms floor (the gaps: at most 70 + 10 + 3.5 ms)
])
def test_a_router_that_loses_70_ms_every_5_s_does_not_flap_the_loop(kw, expect):
    """100 Hz attitude, rates and position through :data:`OUTAGES`; 16 s. FAILSAFEs counted."""
    streams = {"ATTITUDE_QUATERNION": 100.0, "HIGHRES_IMU": 100.0, "LOCAL_POSITION_NED": 100.0}
    runner, _ = fly(streams, duration_s=16.0, outages=OUTAGES, **kw)
    assert len(failsafes(runner)) == expect, failsafes(runner)
    assert runner.mode is Mode.ACTIVE


def test_cycles_through_a_gap_are_counted_and_kept_out_of_the_delay_estimate():
    """200 ms outages every 5 s: the first fails over, the two after it are ridden through (the spread learnt:
    185–195 ms beyond the interval). Each cycle of those flown on a sample older than 2.5 intervals is a coast
    cycle: from 25 ms after the last sample to the next one, about 17 a gap. Their ages are not the loop's
    delay: the tracker is fed every other law cycle only (fed, the 250 ms gaps through MAVProxy raised
    the measured delay from 56 to 197 ms and the gain schedule's work starved the router)."""
    streams = {"ATTITUDE_QUATERNION": 100.0, "HIGHRES_IMU": 100.0, "LOCAL_POSITION_NED": 100.0}
    fed = []
    clock = SimulatedClock()
    link = TimedVehicle(clock, streams, outages=[(3.0 + 5.0 * i, 0.2) for i in range(3)])
    pipe = ControlPipeline(VEH, SC, "pid", 1.0 / RATE, actuators="thrusters")
    runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE, duration_s=16.0, arm=False), clock=clock,
                    watchdog=clock)
    on_sample = runner.timing.on_sample
    runner.timing.on_sample = lambda now_s, t_s: (fed.append(now_s), on_sample(now_s, t_s))
    runner.run(stop_when=lambda: clock.now_ns() >= 17_000_000_000)
    assert len(failsafes(runner)) == 1 and runner.mode is Mode.ACTIVE
    coast = runner.counters["coast_cycles"]
    assert 2 * 15 <= coast <= 2 * 20, coast
    stepped = int((runner.log.records()["stepped"] == 1).sum())
    assert len(fed) == stepped - coast


class RateDropVehicle(TimedVehicle):
    """A :class:`TimedVehicle` whose streams someone else on the link drops to 4 Hz at the loop-clock times
    ``drops`` (MAVProxy's REQUEST_DATA_STREAM, every 15 s there), until the loop asks for them again
    (SET_MESSAGE_INTERVAL): only the samples on a 250 ms grid of vehicle time arrive meanwhile."""

    def __init__(self, clock, streams, drops, **kw):
        super().__init__(clock, streams, **kw)
        self.drops = deque(drops)
        self.slow_from: int | None = None  # index in self.sent when the rates dropped

    def _asked_again(self) -> bool:
        return any(m.get_type() == "COMMAND_LONG" and m.command == 511 for m in self.sent[self.slow_from:])

    def _release(self) -> None:
        now = self.clock.now_ns()
        while self.events and self.events[0][0] <= now:
            if self.drops and self.events[0][0] >= self.drops[0] * 1e9:
                self.drops.popleft()
                self.slow_from = len(self.sent)
            if self.slow_from is not None and self._asked_again():
                self.slow_from = None
            a, name, t = self.events.popleft()
            if self.slow_from is not None and round(t * 100) % 25:
                continue
            (m,) = frame_msgs(t, (name,))
            self.inject_msg(m)
            self.arrivals[name].append((a / 1e9, t))


def _fly_rate_drops(**kw):
    streams = {"ATTITUDE_QUATERNION": 100.0, "HIGHRES_IMU": 100.0, "LOCAL_POSITION_NED": 100.0}
    clock = SimulatedClock()
    link = RateDropVehicle(clock, streams, drops=[3.0, 8.0, 13.0])
    pipe = ControlPipeline(VEH, SC, "pid", 1.0 / RATE, actuators="thrusters")
    runner = Runner(link, pipe, VEH, RunnerConfig(rate_hz=RATE, duration_s=16.0, arm=False, **kw), clock=clock,
                    watchdog=clock)
    runner.run(stop_when=lambda: clock.now_ns() >= 17_000_000_000)
    return runner


def test_streams_dropped_to_4_hz_by_someone_else_are_asked_for_again_while_flying(monkeypatch):
    """Every 5 s someone drops the streams to 4 Hz. The rule before (2.5 intervals, asking again only in
    FAILSAFE): a FAILSAFE each time. Now: the first drop fails over (no gap seen yet), the later ones are a
    coast, during which the loop asks for the streams at once: no FAILSAFE, one warning naming the likely
    cause. Without asking while coasting, the later drops fail over too."""
    before = _fly_rate_drops(stale_spread_max_s=0.0)
    assert len(failsafes(before)) == 3
    now = _fly_rate_drops()
    assert len(failsafes(now)) == 1 and now.mode is Mode.ACTIVE
    assert now.counters["coast_requests"] >= 2
    warned = [text for _, text in now.events if "asked for it again" in text]
    assert len(warned) == 1 and "--streamrate -1" in warned[0]
    from autopilot.loop.housekeeping import Housekeeping
    monkeypatch.setattr(Housekeeping, "on_coast", lambda self, now_ns: False)
    silent = _fly_rate_drops()
    assert len(failsafes(silent)) == 3


def test_a_burst_after_a_stall_does_not_flap_the_loop():
    """The same streams held back for 45 ms every 5 s and delivered in a burst (nothing lost): with the
    rule before, a FAILSAFE at each stall; by default at the first only."""
    streams = {"ATTITUDE_QUATERNION": 100.0, "HIGHRES_IMU": 100.0, "LOCAL_POSITION_NED": 100.0}
    stalls = [(3.0 + 5.0 * i, 0.045) for i in range(3)]
    before, _ = fly(streams, duration_s=16.0, stalls=stalls, stale_spread_max_s=0.0)
    now, _ = fly(streams, duration_s=16.0, stalls=stalls)
    assert len(failsafes(before)) == 3
    (t, _), = failsafes(now)
    assert 3.0 < t < 3.045


# ---------------------------------------------------------------- position between samples


def _helix_filter_run(kind, stamps, pos_hz=5.0, att_hz=50.0, duration_s=20.0):
    """A :class:`StateFilter` fed a vehicle on the paper helix, position every 1/pos_hz s, attitude every
    1/att_hz s (``v1 = Rᵀ v_ned`` with the held attitude, as the loop pairs them). Returns ‖e1‖ =
    ‖Rᵀ(η̂1 − η_d)‖ per cycle (R the vehicle's attitude, η_d its position) and the cycles at which a
    new position sample arrives."""
    path = reference_of(SC)
    dt = 1.0 / RATE
    extra = {"r_eta1": 0.02, "r_v1": 0.005, "q_v1": 1e-3} if kind == "kalman" else {}  # bluerov-helix's
    f = StateFilter(FilterConfig(kind=kind, **extra), dt)
    n_pos, n_att = round(RATE / pos_hz), round(RATE / att_hz)
    e1, arrivals = [], []
    for k in range(round(duration_s * RATE)):
        t = k * dt
        eta, deta, _ = path(t)
        R_now = rot_zyx(0.0, 0.0, math.atan2(deta[1], deta[0]))
        if k % n_att == 0:
            R = R_now
        if k % n_pos == 0:
            p, v_ned, t_p = eta, deta, t
            arrivals.append(k)
        f.eta1_time_s = t_p if stamps else None
        est = f.step(p, R, R.T @ v_ned, np.array([0.0, 0.0, -SC.reference.omega_radps]))
        e1.append(np.linalg.norm(R_now.T @ (est.eta1 - eta)))
    return np.array(e1), np.array(arrivals[1:])


# measured (20 s): per-cycle change of ‖e1‖ at an arrival without → with propagation, and the largest
# difference of ‖e1‖ from the same filter fed position at the loop rate, without → with
STEP_CASES = [
    # kind, jump without (m), jump with (m), off full rate without (m), off full rate with (m)
    ("none", 6.0e-2, 5.9e-5, 6.0e-2, 5.9e-5),
    ("td", 1.2e-3, 4.2e-9, 3.7e-2, 4.3e-8),
    ("kalman", 1.5e-4, 1.1e-4, 3.0e-2, 8.7e-5),  # the update pulls a little at each sample
]


@pytest.mark.parametrize("kind, jump_then, jump_now, off_then, off_now", STEP_CASES)
def test_5hz_position_does_not_step_e1(kind, jump_then, jump_now, off_then, off_now):
    """Paper helix (0.31 m/s), position at 5 Hz. Without propagation (the filter as it was: every step's
    sample taken as new) e1 follows a held position: it steps by v / 5 Hz ≈ 6 cm at each sample with
    ``none``, and the smoothing filters lag and ripple by 3–4 cm; with it, e1 is the full-rate one but
    for the propagation's error (½ a T² on the helix's curve, 6e-5 m, with ``none``; the Kalman update's
    pull). Bounds: 2× the measured values with propagation; the run without stays far above them."""
    full, _ = _helix_filter_run(kind, stamps=True, pos_hz=RATE)
    then, arrivals = _helix_filter_run(kind, stamps=False)
    now, _ = _helix_filter_run(kind, stamps=True)

    def jump(e1):  # after the first 2 s (the filters' start)
        return float(np.abs(np.diff(e1))[arrivals[arrivals > 200] - 1].max())

    def off(e1):
        return float(np.abs(e1 - full)[200:].max())  # after the first 2 s (the filters' start)

    assert jump(now) < 2.0 * jump_now and off(now) < 2.0 * off_now
    assert jump(then) > 0.5 * jump_then and off(then) > 0.5 * off_then  # the baseline still shows the problem
    assert off(then) > 10 * 2.0 * off_now


def test_position_at_the_loop_rate_is_taken_as_it_is():
    """With a new sample every step the timestamps change nothing, bit for bit (every kind)."""
    rng = np.random.default_rng(3)
    for kind in ("none", "td", "kalman"):
        a, b = StateFilter(FilterConfig(kind=kind), 0.01), StateFilter(FilterConfig(kind=kind), 0.01)
        for k in range(200):
            x = rng.normal(size=12)
            R = rot_zyx(*(0.1 * x[9:12]))
            b.eta1_time_s = 0.01 * k
            ea, eb = a.step(x[0:3], R, x[3:6], x[6:9]), b.step(x[0:3], R, x[3:6], x[6:9])
            for f in ("eta1", "R", "v1", "v2"):
                assert np.array_equal(getattr(ea, f), getattr(eb, f)), (kind, k, f)


def test_5hz_position_does_not_step_e1_in_the_loop():
    """Through the loop (mlnn, paper-helix's filter ``none``): position at 5 Hz, ATTITUDE at 50 Hz, a
    constant 2 ms delay (a jittered one moves the reference time, hence e1, by v × jitter ≈ 1 mm: not what
    this is about). The largest per-cycle change of the law's ‖e1‖ at a position arrival: measured
    3.0e-6 m (4.0e-7 m between arrivals after the first 1.5 s; in that first second the vehicle settles
    from the engagement under the live timing prior, and ‖e1‖ moves by up to 1.5e-5 m per cycle for real),
    no FAILSAFE. The loop before this change (main at fb81f1d, the
    same run with ``stale_periods=25`` to keep it ACTIVE): 5.98e-2 m at every arrival; with its default
    limit it went to FAILSAFE at the first gap and stayed there."""
    runner, link = fly({"ATTITUDE": 50.0, "LOCAL_POSITION_NED": 5.0}, duration_s=20.0, controller="mlnn",
                       delay_s=(0.002, 0.002))
    assert failsafes(runner) == []
    rows = runner.log.records()
    st = rows["stepped"] > 0.5
    t, e1 = rows["t_clock"][st], rows["e_norms"][st, 0]
    d = np.abs(np.diff(e1))
    arrive = np.array([a for a, _ in link.arrivals["LOCAL_POSITION_NED"]])
    first_use = np.searchsorted(t, arrive)  # the cycle that first uses each sample
    idx = first_use[(first_use > 10) & (first_use < t.size)] - 1
    assert idx.size > 90
    assert d[idx].max() < 1e-5  # 3.3× the measured 3.0e-6 m; 6000× below the held position's step
    settled = t[:-1] - t[0] > 1.5
    between = np.ones(d.size, bool)
    between[idx] = False
    assert d[between & settled].max() < 1e-5  # measured 4.0e-7 m


def test_attitude_at_integrates_a_constant_rate_exactly():
    R0 = rot_zyx(0.1, -0.2, 0.3)
    w = np.array([0.0, 0.0, 0.5])  # pure yaw rate about body z
    R1 = attitude_at(R0, w, 0.2)
    np.testing.assert_allclose(R1, R0 @ rot_zyx(0.0, 0.0, 0.1), atol=1e-15)
    np.testing.assert_allclose(R1.T @ R1, np.eye(3), atol=1e-15)
    assert attitude_at(R0, w, 0.0) is R0
