"""The autopilot loop: read link → hold → mode → pipeline.step → thrust curves → write.

One cycle per control period. ``realtime``: the :class:`Scheduler` wakes the loop
on absolute deadlines of the loop clock (``time.monotonic_ns``); between
deadlines the link is read as datagrams arrive (each sample is stamped with its
arrival time), and the latest sample of each input is held. With
``align_to_frames`` the deadline grid is shifted once (and again only if it
drifts) to fall ``align_margin_s`` after the vehicle's frame marker arrives, when
the vehicle streams it at the loop rate: the measurement is then about a
millisecond old when the law uses it instead of up to a period (the law's
tracking degrades quickly with delay: measured, 5 ms ≈ 10× the position error).
``lockstep``: one cycle per sensor frame of the plant, on a
:class:`SimulatedClock` set to the frame time (the protocol is in
:mod:`hil_plant.server`); a wall-clock watchdog notices a silent peer.

Per cycle, in this order:

1. ingest messages from the vehicle's system id (others are counted and
   dropped); sensor messages are decoded to SI by :mod:`auv.wire.mavlink`
   (rejected values are counted) and held;
2. the mode machine (:mod:`autopilot.loop.state`) sees which inputs are stale;
3. in ACTIVE, the measurement ``(η1, R, v1 = Rᵀ v_ned, v2)`` goes through
   ``pipeline.step``; the per-thruster thrust (N) goes through each thruster's
   curve to a normalised command; in any other mode the command is neutral;
4. the vehicle is armed if ACTIVE and not armed yet; HIL_ACTUATOR_CONTROLS is
   sent (every cycle, also when neutral); HEARTBEAT at 1 Hz; stream requests
   (SET_MESSAGE_INTERVAL, then REQUEST_DATA_STREAM as a fallback) until the
   inputs arrive;
5. one row of the per-cycle log.

Every mode change is sent as STATUSTEXT and printed through ``console``.
:meth:`Runner.shutdown` (always run, also on error or signal) sends neutral
commands and a disarm.

Reference time: ``ref_origin = "vehicle"`` evaluates the reference at the
vehicle's clock (the plant's time in HIL; live, the newest rate sample's
timestamp plus its age), so HIL runs start where the plant starts; ``"start"``
counts from the first ACTIVE cycle.
"""
from __future__ import annotations

import gc
import math
import time
import traceback
from collections import Counter, deque
from contextlib import contextmanager
from dataclasses import asdict
from typing import Callable

import numpy as np

from auv.wire import mavlink as codec
from auv.wire.mavlink import FRAME_MARKER, SampleRejected, mavlink2
from autopilot.loop.clock import NS_PER_S, Clock, MonotonicClock, SimulatedClock
from autopilot.loop.housekeeping import Housekeeping
from autopilot.loop.liveness import LivenessCheck
from autopilot.loop.measurement import measurement
from autopilot.loop.reconnect import LinkKeeper
from autopilot.loop.scheduler import LoopStats, Scheduler, phase_shift_ns
from autopilot.loop.settings import GROUPS, REQUIRED, STREAMS, RunnerConfig
from autopilot.loop.state import Mode, StateMachine, Transition
from autopilot.loop.thrust import hover_trim_N, initial_thrust_of
from autopilot.loop.timing import LoopTimingTracker
from autopilot.io.dual_link import via_gcs
from autopilot.io.mavlink_link import LinkIOError
from autopilot.logs.cycle_log import CycleLog
from autopilot.logs.events import EventLog
from autopilot.routes.hil import HilRoute
from mixers.curves import curve_groups, normalised_to_pwm_us

__all__ = ["RunnerConfig", "Runner", "GROUPS", "REQUIRED", "STREAMS", "hover_trim_N", "initial_thrust_of"]

FAULT_REPEAT_NS = 10 * NS_PER_S
"""An internal error of the same kind in the same stage is announced at most once per 10 s (counted always)."""
WALL_BACKSTOP_S = 10.0
"""Live, with ``--duration`` on the reference clock (the HIL plant's): the run also ends this long after the
duration in wall time, when that clock has stopped (the plant died; seen: a run in FAILSAFE for ever after its
plant stopped)."""


class Runner:
    """The loop (see the module docstring).

    Parameters
    ----------
    link : :class:`autopilot.io.mavlink_link.Link`
    pipeline : :class:`autopilot.pipeline.ControlPipeline` with thruster actuators.
    vehicle : the autopilot's vehicle (thruster curves and channels).
    config : :class:`RunnerConfig`
    clock : loop clock (default: monotonic live, simulated in lockstep).
    watchdog : wall clock for the lockstep frame timeout and heartbeats (default: monotonic).
    console : called with each announcement (e.g. print to stderr).
    initial_thrust_N : what the thrusters produce when the loop first goes ACTIVE (N, per thruster;
        e.g. :func:`hover_trim_N` for a simulated flying start); None = zero. After FAILSAFE it is zero.
    route : output route (:mod:`autopilot.routes`): the messages that carry the commands and neutral
        (default: :class:`~autopilot.routes.hil.HilRoute`, HIL_ACTUATOR_CONTROLS).
    safety : :class:`autopilot.safety.monitor.SafetyMonitor` (the failsafes: every vehicle message goes
        through it, and its missing inputs and latched fault drive the mode), or None.
    operator : :class:`autopilot.safety.operator.OperatorGate` for commands addressed to us, or None (ignored).
    gcs : :class:`autopilot.gcs.component.GroundStationComponent`: our MAVLink component (modes, targets,
        missions, parameters, the operator's commands through its gate, telemetry), or None (then ``operator``).
    """

    def __init__(self, link, pipeline, vehicle, config: RunnerConfig, clock: Clock | None = None,
                 watchdog: Clock | None = None, console: Callable[[str], None] | None = None,
                 initial_thrust_N: np.ndarray | None = None, route=None, safety=None, operator=None, gcs=None):
        self.link = link
        self.pipeline = pipeline
        self.cfg = config
        self.period_ns = round(NS_PER_S / config.rate_hz)
        self.dt = 1.0 / config.rate_hz
        self.clock = clock or (SimulatedClock() if config.lockstep else MonotonicClock())
        self.watchdog = watchdog or MonotonicClock()
        self.console = console
        thr = vehicle.thrusters
        self.curves = curve_groups(thr)
        self.channels = [t.channel for t in thr]
        self.route = route if route is not None else HilRoute(thr)
        self.safety, self.operator, self.gcs = safety, operator, gcs
        self.hold = config.sample_hold()  # staleness limits from the streams' measured intervals
        self.liveness = LivenessCheck()  # gyros stuck at exactly zero: rejected; dead after alive is missing
        self.sm = StateMachine(config.recover, config.recover_cycles_at_rate())
        self.counters: Counter = Counter()
        self.log = CycleLog(len(thr))
        self.loop_stats = LoopStats()
        self.make_scheduler = Scheduler  # replay substitutes one that wakes at the recorded times (autopilot.replay.run)
        self.events = EventLog()  # (t_s, text): the first and the newest announcements (autopilot.logs.events)
        self.vehicle_seen = False
        self.vehicle_armed = False
        self.diverged_at_s: float | None = None
        self._stop = False
        self._shut = False
        self._t0_ref: float | None = None  # ref_origin "start"
        self._frame_t: float | None = None  # lockstep: time of the frame being answered
        self._last_cmd = None
        self._pending: deque = deque()
        self._last_arm_ns: int | None = None
        self._stop_when: Callable[[], bool] | None = None
        n = len(thr)
        self._thrust_on_activate = np.zeros(n) if initial_thrust_N is None else np.asarray(initial_thrust_N, float)
        self._markers: deque = deque(maxlen=16)  # arrival times of the vehicle's frame marker (ns)
        self._aligned = False
        self._gate_on_phase = False  # realtime loop with align_to_frames: wait for the phase (≤ 1 s)
        self._unaligned_cycles = 0
        self.timing = LoopTimingTracker(pipeline, config.lockstep, config.command_delay_prior_s,
                                        config.allow_unstable_gains, config.schedule_apply_cycles)
        self._timing_fault_said = False
        self._fault_said: dict = {}
        self.keeper = LinkKeeper(link, self.counters, self._on_link_down,
                                 lambda: self._announce("link re-established", mavlink2.MAV_SEVERITY_NOTICE))
        self.housekeeping = Housekeeping(link, config, self.timing, self.counters)
        if gcs is not None:  # our heartbeat announces the guidance mode; parameter checks at the applied delay
            self.housekeeping.heartbeat = gcs.heartbeat
            gcs.timing = self.timing
        self._operator_hold: str | None = None  # an operator hold latches also without a safety monitor
        self._engaged_before = False
        self._text_id = 0
        self._started_ns: int | None = None

    # ---------------------------------------------------------------- public

    @property
    def link(self):
        return self._link

    @link.setter
    def link(self, link) -> None:  # the link keeper and the housekeeping use the same one
        self._link = link
        if hasattr(self, "keeper"):
            self.keeper.link = self.housekeeping.link = link

    @property
    def mode(self) -> Mode:
        return self.sm.mode

    def preload(self, msgs: list) -> None:
        """Messages read before the loop started (the wait for the vehicle's HEARTBEAT): ingested first."""
        self._pending.extend(msgs)

    def request_stop(self) -> None:
        """Ask the loop to end after the current cycle (safe from a signal handler)."""
        self._stop = True

    def run(self, progress: Callable[[float], None] | None = None,
            stop_when: Callable[[], bool] | None = None) -> None:
        """Run until stopped, the duration is reached, divergence, or ``stop_when()`` is true
        (checked while waiting for frames and every realtime cycle); always ends with :meth:`shutdown`.

        ``progress(t_ref)`` is called every 100 cycles.

        Python's cyclic garbage collector is kept off what exists before the loop (``gc.freeze``, undone at the
        end): a full collection scans every tracked object, ~160 000 of them once the pipeline (numba, pymavlink's
        dialect) is built, and took 83-150 ms here, measured: 15 periods at 100 Hz, four times in a 40 s lockstep
        replay (0.36 s of its 6.5 s) and, live, a stall of the loop whenever one falls due (more often under a
        flood of datagrams, each a few objects). Frozen objects are still freed by reference counting; cycles
        among them are collected after the run. A full collection in the loop now scans what the loop made.
        """
        self._stop_when = stop_when
        gc.freeze()
        try:
            if self.cfg.lockstep:
                self._run_lockstep(progress)
            else:
                self._run_realtime(progress)
        finally:
            try:
                self.shutdown()
            finally:
                gc.unfreeze()

    def cycle(self, wake=None) -> None:
        """One realtime cycle at the clock's current time (tests drive this directly).

        Never raises for what a cycle meets (see :meth:`_guard`): a link error reconnects, any other
        exception gives neutral thrust and FAILSAFE, and the loop goes on."""
        now_ns = self.clock.now_ns()
        now_s = now_ns / NS_PER_S
        msgs = self._read(self.cfg.max_datagrams_per_cycle, now_ns)
        if self._pending:  # preloaded (realtime: only before the first cycle)
            msgs = [*self._pending, *msgs]
            self._pending.clear()
        self._ingest_all(msgs, now_s, now_ns)
        with self._guard("cycle"):
            self._housekeeping(now_ns)
            self._control(now_ns, self._vehicle_time(now_s), wake)

    # ---------------------------------------------------------------- faults inside a cycle

    @contextmanager
    def _guard(self, where: str):
        """Run a stage of the cycle; an exception becomes FAILSAFE, neutral thrust and an announcement."""
        try:
            yield
        except LinkIOError as exc:
            self._link_down(exc)
        except Exception as exc:  # noqa: BLE001 - the loop must not die; the fault is named and counted
            self._internal_fault(where, exc)

    def _internal_fault(self, where: str, exc: BaseException) -> None:
        self.counters["internal_errors"] += 1
        text = f"internal error in {where}: {type(exc).__name__}: {exc}"[:200]
        tr = self.sm.fail(text)
        self._transition(tr)  # a mode change is always announced (naming the error)
        try:
            self._send_controls(np.zeros(len(self.channels)), False)
        except Exception:  # noqa: BLE001 - the watchdog (realtime) and shutdown still send neutral
            self.counters["neutral_send_errors"] += 1
        now = self.watchdog.now_ns()
        key = (where, type(exc).__name__)
        last = self._fault_said.get(key)
        if last is None or now - last >= FAULT_REPEAT_NS:  # once per kind and 10 s, counted every time
            self._fault_said[key] = now
            if tr is None:  # already in FAILSAFE: say it once in a while, not every cycle
                self._announce(text, mavlink2.MAV_SEVERITY_CRITICAL)
            if self.console is not None and last is None:
                self._console("".join(traceback.format_exception(exc)).rstrip())

    def _read(self, max_datagrams: int, now_ns: int) -> list:
        """The link's messages; [] while it is down (reconnect attempts with back-off: :mod:`autopilot.loop.reconnect`)."""
        return self.keeper.read(max_datagrams, now_ns)

    def _link_down(self, exc: BaseException, now_ns: int | None = None) -> None:
        self.keeper.failed(exc, self.clock.now_ns() if now_ns is None else now_ns)

    def _on_link_down(self, text: str) -> None:
        """The transport failed: FAILSAFE (the link's inputs are missing), reconnect with back-off."""
        self._transition(self.sm.fail(f"link error: {text}"))
        self._announce(f"link error: {text}: reconnecting", mavlink2.MAV_SEVERITY_CRITICAL)

    def _ingest_all(self, msgs: list, now_s: float, now_ns: int | None) -> None:
        """:meth:`_ingest` each message; one that raises is a fault (:meth:`_internal_fault`), the rest go on."""
        i, n = 0, len(msgs)
        while i < n:
            try:
                for i in range(i, n):  # noqa: B020 - on an exception, i is the message that raised
                    self._ingest(msgs[i], now_s, now_ns)
                return
            except Exception as exc:  # noqa: BLE001
                self._internal_fault("input", exc)
                i += 1

    def shutdown(self) -> None:
        """Neutral commands (three times, against datagram loss), disarm, announce. Idempotent."""
        if self._shut:
            return
        self._shut = True
        t = self._command_time(self.clock.now_ns() / NS_PER_S)
        neutral = self.route.neutral(t, self.cfg.lockstep)
        try:
            for _ in range(3):
                for m in neutral:
                    self.link.send(m)
            if self.cfg.arm and self.vehicle_seen:
                self.link.send(codec.arm_disarm(self.cfg.vehicle_system, self.cfg.vehicle_component, False))
            self._announce("autopilot stopped: neutral thrust, disarm sent", mavlink2.MAV_SEVERITY_NOTICE)
        except Exception as exc:  # the link may be what failed; the console still says so
            self._console(f"shutdown: could not send neutral commands: {exc}")
        finally:
            self.route.close()
            self.timing.close()

    def input_age_us(self) -> dict | None:
        """Age of the oldest required input when the law used it (µs): p50, p99, max over the
        cycles that stepped; None before the first. Live, half of what ``--delay-compensation``
        should cover comes from here (the rest is the command path to the thrusters)."""
        rows = self.log.records()
        a = rows["input_age_us"][rows["stepped"] == 1]
        if a.size == 0:
            return None
        p50, p99 = np.percentile(a, [50, 99])
        return {"p50": round(float(p50), 1), "p99": round(float(p99), 1), "max": round(float(a.max()), 1)}

    def summary(self) -> dict:
        st = self.link.stats
        return {"mode": self.mode.name, "cycles": self.log.n, "messages_in": st.messages_in,
                "messages_out": st.messages_out, "counters": dict(self.counters), "link": st.as_dict(),
                "loop": self.loop_stats.summary(self.cfg.rate_hz), "input_age_us": self.input_age_us(),
                "streams": self.hold.streams(), "events": self.events, "timing": self.timing.summary(),
                "diverged_at_s": self.diverged_at_s, "config": asdict(self.cfg), **(self.route.summary() or {}),
                **({"gcs": self.gcs.summary()} if self.gcs is not None else {})}

    # ---------------------------------------------------------------- loops

    def _run_realtime(self, progress) -> None:
        self.timing.warm()
        sched = self.make_scheduler(self.clock, self.period_ns, self.loop_stats)
        self._gate_on_phase = self.cfg.align_to_frames
        wake = sched.start()
        while not self._stop:
            if self._stop_when is not None and self._stop_when():
                break
            self.cycle(wake)
            if progress is not None and self.log.n % 100 == 0:
                progress(self._last_t_ref())
            if self._done(self._vehicle_time(self.clock.now_ns() / NS_PER_S)):
                break
            if self.cfg.align_to_frames and (self.sm.mode is not Mode.ACTIVE or self.log.n % 25 == 0):
                self._align(sched)
            wake = sched.wait_next(idle=self._idle)

    def _idle(self, deadline_ns: int) -> None:
        """Receive until shortly before ``deadline_ns``, stamping samples with their arrival time."""
        guard = 200_000  # ns left for the final sleep, so that the wake-up is on time
        while not self._stop:
            now = self.clock.now_ns()
            remaining = deadline_ns - guard - now
            if remaining <= 0:
                return
            if self.keeper.down:  # down: wait out the period, _read retries at its back-off
                time.sleep(remaining / NS_PER_S)
                return
            if self.keeper.poll(remaining / NS_PER_S, now):
                now = self.clock.now_ns()  # read just before link.read, as in cycle(): the tlog records this stamp
                self._ingest_all(self._read(self.cfg.max_datagrams_per_cycle, now), now / NS_PER_S, now)

    def _align(self, sched: Scheduler) -> None:
        """Shift the deadline grid to fall ``align_margin_s`` after the frame marker arrives (see module doc).

        Until this has been decided (aligned, or nothing to align to), the loop stays in
        WAIT_SENSORS, so that the grid never moves in the first seconds of flight.
        """
        if sched.next_deadline_ns is None:
            return
        delta = phase_shift_ns(list(self._markers), sched.next_deadline_ns, self.period_ns,
                               round(self.cfg.align_margin_s * NS_PER_S),
                               tolerance_ns=2_000_000 if self._aligned and self.sm.mode is Mode.ACTIVE else 500_000)
        if delta is None:
            self._aligned |= len(self._markers) >= 8  # markers, but not at the loop rate: nothing to align to
            return
        self._aligned = True
        if delta:
            sched.shift(delta)
            self.counters["realignments"] += 1

    def _run_lockstep(self, progress) -> None:
        got_frames = False
        while not self._stop:
            t = self._next_frame()
            if t is None:
                if self._stop:
                    break
                self.counters["frame_timeouts"] += 1
                if self.sm.mode is Mode.ACTIVE:
                    self._transition(self.sm.fail(f"no sensor frame for {self.cfg.frame_timeout_s:g} s"))
                    self._send_controls(np.zeros(len(self.channels)), False)
                if self.cfg.exit_on_peer_loss and got_frames:
                    break
                continue
            got_frames = True
            with self._guard("cycle"):
                self._housekeeping(self.watchdog.now_ns())
                self._control(self.clock.now_ns(), t, None)
            if progress is not None and self.log.n % 100 == 0:
                progress(self._last_t_ref())
            if self._done(t):
                break

    def _done(self, t_vehicle: float | None) -> bool:
        if self.diverged_at_s is not None:
            return True
        d = self.cfg.duration_s
        if d is not None and not self.cfg.lockstep:
            now = self.clock.now_ns()
            if self._started_ns is None:
                self._started_ns = now
            wall = (now - self._started_ns) / NS_PER_S
            if self.cfg.duration_clock == "wall":  # a real vehicle: wall time since the loop started
                return wall >= d
            if wall >= d + WALL_BACKSTOP_S:  # the reference clock stopped: the vehicle (a HIL plant) went silent
                self._announce(f"run ended on wall time: {wall:.1f} s since the start and the reference clock "
                               f"short of --duration {d:g} s (no fresh rate samples: the vehicle stopped sending?)",
                               mavlink2.MAV_SEVERITY_WARNING)
                return True
        t = self._ref_time(t_vehicle)
        return d is not None and t >= d - 1.5 * self.dt  # the cycle at d − dt is the last (as the offline simulator's)

    def _last_t_ref(self) -> float | None:
        return self.log.last("t_ref")

    def _next_frame(self) -> float | None:
        """Lockstep: ingest until a new frame marker; its time (s), or None after the timeout."""
        start = self.watchdog.now_ns()
        limit = round(self.cfg.frame_timeout_s * NS_PER_S)
        while not self._stop:
            while self._pending:
                m = self._pending.popleft()
                if m.get_type() == FRAME_MARKER and m.get_srcSystem() == self.cfg.vehicle_system:
                    t = codec.frame_time_s(m)
                    if self._frame_t is not None and t <= self._frame_t:
                        if t == self._frame_t and self._last_cmd is not None:
                            self.counters["duplicate_frames"] += 1
                            self.link.send(self._last_cmd)  # our answer was lost: repeat it
                        else:
                            self.counters["rejected_time_backwards"] += 1
                        continue
                    self._frame_t = t
                    if isinstance(self.clock, SimulatedClock):
                        self.clock.set_ns(round(t * NS_PER_S))
                    self._ingest_all([m], t, None)
                    return t
                self._ingest_all([m], self.clock.now_ns() / NS_PER_S, None)
            waited = self.watchdog.now_ns() - start
            if waited >= limit:
                return None
            if self._stop_when is not None and self._stop_when():
                self._stop = True
                return None
            with self._guard("housekeeping"):
                self._housekeeping(self.watchdog.now_ns())
            now = self.watchdog.now_ns()
            ready = self.keeper.down or self.keeper.poll(min(0.05, (limit - waited) / NS_PER_S), self.clock.now_ns())
            if ready:
                self._pending.extend(self._read(self.cfg.max_datagrams_per_cycle, now))
                if self.keeper.down:
                    time.sleep(0.05)
        return None

    # ---------------------------------------------------------------- input

    def _ingest(self, m, now_s: float, now_ns: int | None = None) -> None:
        c = self.counters
        if self.gcs is not None:
            h = self.gcs.handle(m, now_s, via_gcs(m))
            if h is not None:
                self._on_gcs(m, h)
                return
        elif self.operator is not None and self.operator.addressed_to_us(m):
            self._on_operator(m)
            return
        if m.get_srcSystem() != self.cfg.vehicle_system:
            c["foreign_system"] += 1
            return
        kind = m.get_type()
        self.vehicle_seen = True
        if self.safety is not None:  # on the wall clock (lockstep time runs faster), as the heartbeat timeout
            for text in self.safety.on_message(m, self.watchdog.now_ns() / NS_PER_S):
                self._announce(text, mavlink2.MAV_SEVERITY_CRITICAL)
        if kind == "HEARTBEAT":
            if m.get_srcComponent() == self.cfg.vehicle_component:  # not a camera's or gimbal's heartbeat
                self.vehicle_armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
            return
        if kind == "COMMAND_ACK":
            self._on_ack(m)
            return
        if kind == "TIMESYNC":  # the answer to our request (a request has tc1 = 0: not ours to answer)
            if m.tc1 != 0:
                self.timing.on_timesync(m.tc1, m.ts1, round(now_s * NS_PER_S) if now_ns is None else now_ns)
            return
        if kind == "SERVO_OUTPUT_RAW":
            t_us, pwm = codec.decode_servo_output_raw(m)
            ref = self._frame_t if self.cfg.lockstep else self._vehicle_time(now_s)
            self.timing.on_outputs(codec.unwrap_us(t_us, t_us / 1e6 if ref is None else ref), pwm)
            return
        if not self.hold.accepts(kind):
            c["ignored"] += 1
            return
        try:
            s = codec.decode_sensor(m)
            if s is None:
                c["ignored"] += 1
                return
            self.liveness.check(kind, s)
            if self.cfg.lockstep:
                self.hold.put(kind, s, s.time_s, self._frame_t)
            else:
                vnow = None if self.sm.mode is not Mode.ACTIVE else self._vehicle_time(now_s)
                self.hold.put(kind, s, now_s, vnow)
                if kind == FRAME_MARKER and now_ns is not None:
                    self._markers.append(now_ns)
        except SampleRejected as e:
            c["rejected_" + e.reason] += 1
            return
        c["samples"] += 1

    def _on_ack(self, m) -> None:
        if m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM and m.result == mavlink2.MAV_RESULT_ACCEPTED:
            self.vehicle_armed = self.sm.mode is Mode.ACTIVE
        elif m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.housekeeping.on_interval_ack(m.result)

    def _on_gcs(self, m, h) -> None:
        """What our component made of a message addressed to it: replies on the link it came on, texts as
        STATUSTEXT, events into the run's event list, an operator's command acted on."""
        send = self._gcs_send if via_gcs(m) else self.link.send
        for r in h.replies:
            send(r)
        t = self.clock.now_ns() / NS_PER_S
        for text in h.events:
            self.events.append((t, text))
        for sev, text in h.texts:
            self._announce(text, sev, event=False)
        if h.operator is not None:
            self._operator_action(h.operator)

    def _gcs_send(self, msg) -> None:
        """To the ground station: its own endpoint (``--gcs``) if there is one, else the vehicle's link."""
        getattr(self.link, "send_gcs", self.link.send)(msg)

    def _on_operator(self, m) -> None:
        """A command addressed to us (see :class:`autopilot.safety.operator.OperatorGate`): ack it, act, announce."""
        ack, action = self.operator.handle(m)
        self.link.send(ack)
        self._operator_action(action)

    def _operator_action(self, action) -> None:
        self.counters["operator_" + action.kind] += 1
        if action.kind == "refused":
            self._announce(action.text, mavlink2.MAV_SEVERITY_WARNING)
        elif action.kind in ("hold", "terminate"):  # obeyed with or without a safety monitor
            self._operator_hold = action.text
            if self.safety is not None:
                self.safety.hold(action.text)
            self._transition(self.sm.fail(action.text))
            self._send_controls(np.zeros(len(self.channels)), False)  # neutral now, not at the next cycle
            if action.kind == "terminate":
                if self.gcs is not None:
                    self.gcs.terminating()
                self._announce(f"{action.text}: ending the run", mavlink2.MAV_SEVERITY_CRITICAL)
                self._stop = True
        elif action.kind == "release" and (self._operator_hold is not None
                                           or (self.safety is not None and self.safety.latched)):
            self._operator_hold = None
            still = self.safety.release() if self.safety is not None else None
            self._announce(action.text if still is None else f"{action.text}; still latched: {still}",
                           mavlink2.MAV_SEVERITY_NOTICE)

    def _vehicle_time(self, now_s: float) -> float | None:
        """Vehicle time (s): the frame time in lockstep; live, the newest fresh rate sample's
        time plus its age (so it follows the vehicle's clock, also when that clock starts late)."""
        if self.cfg.lockstep:
            return self._frame_t
        h = self.hold.best("rates", now_s)
        return None if h is None else h.time_s + (now_s - h.stamp_s)

    def _measurement(self, now_s: float):
        """``(η1, R, v1, v2)`` for the law at the newest rate sample's time (:mod:`autopilot.loop.measurement`)."""
        return measurement(self.hold, self.pipeline, now_s)

    # ---------------------------------------------------------------- control and output

    def _control(self, now_ns: int, t_vehicle: float | None, wake) -> None:
        wall0 = self.watchdog.now_ns()
        now_s = now_ns / NS_PER_S
        missing = self.hold.missing(now_s) + self.liveness.missing()
        if t_vehicle is None and not missing:
            missing = ["vehicle time"]
        if self._gate_on_phase and not self._aligned and not missing and self.sm.mode is Mode.WAIT_SENSORS:
            self._unaligned_cycles += 1
            if self._unaligned_cycles < self.cfg.rate_hz:  # at most 1 s (a vehicle without the marker)
                missing = ["frame phase"]
        self.route.service(now_s)  # a route with its own transport (can): read it, reopen it if down
        missing = missing + self.route.missing()
        fault = self._operator_hold
        if self.keeper.down:
            missing = missing + ["link"]
        if self.safety is not None:  # heartbeat on the wall clock (lockstep time runs faster); latched faults
            missing = missing + self.safety.missing(wall0 / NS_PER_S)
            fault = fault or self.safety.latched
        if fault is None and self.timing.fault is not None:  # gains the analysis calls unstable (schedule off)
            fault = self.timing.fault
            if not self._timing_fault_said:
                self._timing_fault_said = True
                self._announce(f"refusing to fly: {fault}", mavlink2.MAV_SEVERITY_CRITICAL)
        self._transition(self.sm.update(missing, fault))
        row = self.log.row()
        n = len(self.channels)
        u = np.zeros(n)
        active = self.sm.mode is Mode.ACTIVE
        if active and self._t0_ref is None:
            self._t0_ref = t_vehicle
        t_ref = self._ref_time(t_vehicle)
        gcs = self.gcs
        if gcs is not None and math.isfinite(t_ref):  # parameter changes take effect between cycles
            for rec in gcs.before_step(t_ref, self.safety):
                self.events.append((now_s, f"parameter {rec.name}: {rec.event} {rec.old:g} -> {rec.new:g}"
                                    + (f" over {rec.ramp_s:g} s" if rec.ramp_s else "")
                                    + (f" ({rec.reason})" if rec.reason else "")))
        out = None
        if active:
            eta1, R, v1, v2 = self._measurement(now_s)
            row["input_age_us"][0] = 1e6 * (now_s - min(self.hold.best(g, now_s).stamp_s for g in REQUIRED))
            if self.hold.coasting(now_s):  # through a gap: not the loop's delay (the schedule designs for that)
                self.counters["coast_cycles"] += 1
                if self.housekeeping.on_coast(now_ns) and self.counters["coast_requests"] == 1:
                    self._announce("a sensor stream went quiet while flying: asked for it again (a router or ground "
                                   "station may be setting the stream rates: MAVProxy needs --streamrate -1)",
                                   mavlink2.MAV_SEVERITY_WARNING)
            else:
                self.timing.on_sample(now_s, self.hold.best("rates", now_s).sample.time_s)
            out = self.pipeline.step(t_ref, eta1, R, v1, v2)
            if out.fault is not None:
                self._transition(self.sm.fail(f"pipeline fault: {out.fault}"))
                active = False
                if self.cfg.stop_on_fault:
                    self.diverged_at_s = t_ref
            else:
                d = out.diag
                row["e_norms"][:] = (math.sqrt(float(d.e1 @ d.e1)), math.sqrt(float(d.e2 @ d.e2)),
                                     math.sqrt(float(d.e3 @ d.e3)))
                row["wrench"][:] = out.wrench
                row["thrust_N"][:] = out.thrust_N
                row["saturated_any"][0] = bool(out.saturated.any())
                row["eta1"][:] = eta1
                row["R"][:] = R.ravel()
                row["v1"][:] = v1
                row["v2"][:] = v2
                row["stepped"][0] = 1.0
                self.log.record_step(row, out)  # filtered state, e1–e3, f̂1, f̂2, weight norms (autopilot.logs)
                for curve, idx in self.curves:  # newtons → normalised (wire units) through each thruster's curve
                    u[idx] = curve.thrust_to_normalised(out.thrust_N[idx])
                limit = self.cfg.diverge_limit_m
                if limit is not None:
                    path = getattr(self.pipeline, "path", None)
                    dp = eta1 - (path(t_ref)[0] if path is not None else out.ref.eta_d)
                    if not math.sqrt(float(dp @ dp)) < limit:
                        self.diverged_at_s = t_ref
                        self._announce(f"diverged at t = {t_ref:.2f} s: stopping", mavlink2.MAV_SEVERITY_CRITICAL)
        if active and self.safety is not None:  # tracking-error bound, fence and depth envelope (latched)
            tr = self.safety.tracking(float(np.linalg.norm(eta1 - out.ref.eta_d)))
            if tr is None:
                depth = self.hold.best("depth", now_s)
                tr = self.safety.pose(eta1, None if depth is None else depth.sample.depth_m)
            if tr is not None:
                self._transition(self.sm.fail(tr))
                active = False
                u[:] = 0.0
        if gcs is not None:
            for text in gcs.after_step(t_ref):
                self._announce(text, mavlink2.MAV_SEVERITY_INFO)
        if active and self.cfg.arm and not self.vehicle_armed and self.vehicle_seen:
            if self._last_arm_ns is None or now_ns - self._last_arm_ns >= NS_PER_S // 2:
                self._last_arm_ns = now_ns
                self.link.send(codec.arm_disarm(self.cfg.vehicle_system, self.cfg.vehicle_component, True))
                self.counters["arm_requests"] += 1
        self._send_controls(u, active, t_vehicle, now_s)
        if active:
            self.timing.on_sent(now_s, dict(zip(self.channels, np.asarray(normalised_to_pwm_us(u), float).tolist())))
        self.route.fill_row(row, now_s)
        row["controls"][:] = u
        row["t_clock"][0] = now_s
        row["t_clock_ns"][0] = now_ns
        row["t_ref"][0] = t_ref
        row["mode"][0] = int(self.sm.mode)
        if wake is not None:
            row["jitter_us"][0] = wake.jitter_ns / 1e3
            row["overrun"][0] = float(wake.overrun)
            row["deadline_ns"][0] = wake.deadline_ns
        row["compute_us"][0] = (self.watchdog.now_ns() - wall0) / 1e3  # wall time, also in lockstep
        if gcs is not None:  # after the command left: protocol retries, streamed parameters, telemetry
            for msg in gcs.tick(now_s, t_ref, self.sm.mode, out if active else None):
                self._gcs_send(msg)
        decision = self.timing.cycle(self.log.n)  # after the command left: never delays it
        if decision is not None:
            self._announce(decision.text, mavlink2.MAV_SEVERITY_CRITICAL if decision.fault
                           else mavlink2.MAV_SEVERITY_INFO, event=False)  # the decisions: summary "timing"

    def _ref_time(self, t_vehicle: float | None) -> float:
        """Reference time (s) from vehicle time; NaN while unknown (logged only, never sent)."""
        if t_vehicle is None:
            return math.nan
        if self.cfg.ref_origin == "start":
            return math.nan if self._t0_ref is None else t_vehicle - self._t0_ref
        return t_vehicle

    def _command_time(self, now_s: float, t_vehicle: float | None = None) -> float:
        if self.cfg.lockstep:
            return self._frame_t or 0.0
        t = t_vehicle if t_vehicle is not None else self._vehicle_time(now_s)
        return max(0.0, t if t is not None else now_s)

    def _send_controls(self, u: np.ndarray, armed: bool, t_vehicle: float | None = None,
                       now_s: float | None = None) -> None:
        # now_s: the cycle's time (not a fresh clock read), so that replay reproduces the command's time
        t = self._command_time(self.clock.now_ns() / NS_PER_S if now_s is None else now_s, t_vehicle)
        msgs = self.route.command(u, armed, t, self.cfg.lockstep) if armed else self.route.neutral(t, self.cfg.lockstep)
        for msg in msgs:
            self.link.send(msg)
        self._last_cmd = msgs[-1] if msgs else None

    def _housekeeping(self, now_ns: int) -> None:
        """HEARTBEAT at 1 Hz; TIMESYNC (live); stream requests while an input is missing (:mod:`autopilot.loop.housekeeping`)."""
        self.housekeeping(now_ns, self.sm.mode, self.vehicle_seen)

    # ---------------------------------------------------------------- announcements

    def _transition(self, tr: Transition | None) -> None:
        if tr is None:
            return
        if tr.new is Mode.ACTIVE and self._engaged_before and hasattr(self.pipeline, "reengage"):
            self.pipeline.reengage()  # start clean: filter, law signals, commands in flight; blend from here
            self.counters["reengagements"] += 1
            self._announce("re-engaging after FAILSAFE: filter and command state reset, approach blend from "
                           "the current pose, NN weights kept", mavlink2.MAV_SEVERITY_NOTICE)
        if tr.new is Mode.ACTIVE:
            self._engaged_before = True
            if self.safety is not None:
                self.safety.engage()  # from now on a disarm or a mode change is the pilot's (autopilot.safety.takeover)
        if tr.new is Mode.ACTIVE and hasattr(self.pipeline, "set_thrust_state"):
            # The pipeline's thrust model starts from what the thrusters produce now:
            # the configured initial thrust the first time, zero after a FAILSAFE (neutral sent).
            self.pipeline.set_thrust_state(self._thrust_on_activate)
            self._thrust_on_activate = np.zeros_like(self._thrust_on_activate)
        sev = {Mode.ACTIVE: mavlink2.MAV_SEVERITY_INFO, Mode.FAILSAFE: mavlink2.MAV_SEVERITY_CRITICAL,
               Mode.WAIT_SENSORS: mavlink2.MAV_SEVERITY_NOTICE}[tr.new]
        self._announce(tr.text(), sev)

    def _announce(self, text: str, severity: int, event: bool = True) -> None:
        """STATUSTEXT and the console; ``event``: also the run's list of mode events (summary ``events``)."""
        t = self.clock.now_ns() / NS_PER_S
        if event:
            self.events.append((t, text))
        self._text_id = self._text_id % 0x7FFF + 1  # a long text goes out in chunks of one id (0x8000.. are the servers')
        gcs = getattr(self.link, "has_gcs_endpoint", False)  # --gcs: the ground station hears it there too
        for msg in codec.statustext_chunks(severity, text, self._text_id):
            self.link.send(msg)
            if gcs:
                self.link.send_gcs(msg)
        self._console(f"t={t:.3f} s {text}")

    def _console(self, text: str) -> None:
        if self.console is not None:
            self.console(text)
