"""The HIL plant process: integrate the vehicle, speak MAVLink as a vehicle.

The plant mirrors :func:`autopilot.sim.offline.simulate` step for step, so that a
lockstep HIL run reproduces the offline simulator up to float32 on the wire:
the same initial state, one ``measure`` per control period from
``np.random.default_rng(scenario.seed)``, ``scenario.plant_substeps`` RK4
sub-steps per period (lockstep), thrusters driven by ``set_normalised`` with the
command the autopilot computed through the same thrust curve.

Time modes
----------
``lockstep`` (deterministic, as fast as both processes go). With ``dt`` the
control period and frame ``k`` at plant time ``t_k = k·dt``:

1. The plant samples the sensors at ``t_k`` (one ``measure`` call) and sends
   the frame as one UDP datagram of back-to-back MAVLink packets: the streams
   due at ``k`` (ATTITUDE_QUATERNION and LOCAL_POSITION_NED every frame by
   default; ATTITUDE, SCALED_PRESSURE, RAW_IMU, SYS_STATUS at their rates), each
   stamped ``t_k`` (``time_boot_ms`` / ``time_usec``), then HIGHRES_IMU with
   ``time_usec = round(t_k·1e6)``: the frame marker (always sent in lockstep,
   never dropped).
2. The autopilot, on a simulated clock set to ``t_k`` by the marker, runs one
   cycle and answers with HIL_ACTUATOR_CONTROLS with ``time_usec`` equal to the
   marker's and ``flags`` bit 0 (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP = 1) set.
3. The plant applies that command (if armed and the command's mode has
   MAV_MODE_FLAG_SAFETY_ARMED; else the thrusters stop), advances ``dt`` and
   goes to 1 with ``k + 1``. Commands for another time are ignored (counted).

Timeouts: the plant resends the current frame (identical bytes) every
``resend_s`` of wall time until it is answered; the autopilot answers a repeated
marker by repeating its command without stepping again. After ``peer_timeout_s``
without an answer the plant stops the thrusters and, per ``on_peer_loss``,
keeps waiting (``wait``) or ends the run (``exit``, exit status 4). The
autopilot's side: FAILSAFE after ``frame_timeout_s`` of wall time without a new
frame (:mod:`autopilot.loop.runner`). Sensor latency in lockstep is a transport
delay of ``d = round(latency_s / dt)`` frames (the frame at ``t_k`` carries the
sample of ``t_{k−d}``, stamped ``t_k``); dropouts never drop the marker.

``realtime``: paced by the wall clock. Until it is armed and commanded (unless
``wait_for_arm`` is off) the plant holds its initial state: time stays at 0 and
frame 0 is repeated at the frame rate, as a vehicle waiting at the start point
(with a flying start, the thrusters would otherwise stop and the vehicle sink
before the autopilot is up); then its clock starts on the same frame phase.
The plant sub-steps at ``substep_hz`` (1 kHz default) on absolute deadlines,
applies the newest command at each sub-step, stops the thrusters when none
arrived for ``esc_timeout_s`` (0.2 s) of plant time, and sends each frame at
``t_k`` with its due streams (one datagram per message). If it falls more than
0.1 s behind it re-anchors (counted as an overrun) instead of bursting.

Command delay: with ``[plant] command_delay_s`` in the scenario every thruster
command acts that much later (lockstep: ``round(d / dt)`` frames, exactly as the
offline simulator; realtime: on plant time at the sub-step rate), the bank keeping
its initial state until the first delayed command; so a delay scenario (and the
controller's delay compensation) can be flown across the two processes.

Failsafe triggers (``events``, :class:`~hil_plant.link.vehicle_link.VehicleEvents`; default none): a
battery that sags, a leak, an EKF that loses its position, the pilot's disarm, each on plant time
and in the vehicle's own messages, sent just before the frame of their time.

In both modes HEARTBEAT (and SYS_STATUS by default) go out at 1 Hz, the truth
log (:mod:`hil_plant.truth_log`) gets one row per frame, and the run ends after
``duration_s`` of plant time, on SIGINT/SIGTERM, or when the state diverges
(non-finite or beyond the codec's ±1e5 m: exit status 3).
"""
from __future__ import annotations

import gc
import os
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv.wire import mavlink as codec
from auv.config.validate import ConfigError
from auv.config import load_scenario, load_vehicle
from hil_plant.physics.build import Plant, build_plant
from hil_plant.physics.dynamics import rk4_step
from hil_plant.physics.sensors import measure
from hil_plant.truth_log import TruthLog, parse_rows_hz
from hil_plant.firmware import personalities
from mixers.curves import normalised_to_pwm_us
from hil_plant.link.vehicle_link import EscInput, VehicleEvents, VehicleLink

__all__ = ["PlantConfig", "PlantServer", "build_plant", "Plant", "EXIT_DIVERGED", "EXIT_PEER_LOST"]

EXIT_OK = 0
EXIT_DIVERGED = 3
EXIT_PEER_LOST = 4
_HOLD = object()  # command delay: nothing delayed has arrived yet, keep the bank as it is
ARITHMETIC_FAULTS = (ZeroDivisionError, OverflowError, FloatingPointError, ValueError)
"""What a runaway state raises inside the integrator (a zero quaternion norm, math.sqrt of inf/NaN, …)."""


@dataclass
class PlantConfig:
    """Settings of one plant run (SI; rates in Hz, times in s)."""

    scenario: str = "paper-helix"
    vehicle: str | None = None
    url: str = "udpout:127.0.0.1:14550"
    mode: str = "lockstep"
    duration_s: float | None = None
    rate_hz: float | None = None
    run_dir: str | None = None
    system_id: int = 1
    component_id: int = 1
    substep_hz: float = 1000.0
    stream_hz: dict = field(default_factory=dict)
    latency_s: float = 0.0
    command_delay_s: float | None = None  # overrides the scenario's [plant] command_delay_s
    dropout: float = 0.0
    esc_timeout_s: float = 0.2
    resend_s: float = 0.1
    peer_timeout_s: float = 5.0
    on_peer_loss: str = "wait"
    depth_at_origin_m: float = 50.0
    exit_with_parent: bool = False
    wait_for_arm: bool = True
    personality: str = "px4-hil"  # hil_plant.firmware.personalities: px4-hil, ardusub, px4
    params: dict = field(default_factory=dict)  # personality parameter overrides (None removes one)
    signing_key: str | None = None
    signing_allow_unsigned: bool = False
    can: str | None = None  # CAN channel: the thrusters follow RawCommands on it (hil_plant.link.can_bus)
    events: VehicleEvents = field(default_factory=VehicleEvents)  # failsafe triggers (default none)
    # truth log rows after its first 20 s (hil_plant.truth_log): "default" (2 a second), "full" or rows a second;
    # `autopilot demo --log-rate` sets it through HIL_TRUTH_LOG_RATE until hil-plant has an option for it
    truth_log_rate: str = field(default_factory=lambda: os.environ.get("HIL_TRUTH_LOG_RATE", "default"))

    def __post_init__(self) -> None:
        if self.mode not in ("lockstep", "realtime"):
            raise ConfigError(f"mode must be 'lockstep' or 'realtime' (got {self.mode!r})")
        if self.on_peer_loss not in ("wait", "exit"):
            raise ConfigError(f"on_peer_loss must be 'wait' or 'exit' (got {self.on_peer_loss!r})")
        if self.command_delay_s is not None and not 0.0 <= self.command_delay_s <= 2.0:
            raise ConfigError(f"command_delay_s must be in [0, 2] s (got {self.command_delay_s})")
        for name in ("latency_s", "esc_timeout_s", "resend_s", "peer_timeout_s"):
            if not getattr(self, name) >= 0.0:
                raise ConfigError(f"{name} must be >= 0 (got {getattr(self, name)})")
        try:
            parse_rows_hz(self.truth_log_rate)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


# ------------------------------------------------------------------ server


class PlantServer:
    """Runs one plant (see the module docstring). ``run()`` returns the exit status."""

    def __init__(self, cfg: PlantConfig, log=None):
        self.cfg = cfg
        self.log = log or (lambda s: print(f"hil-plant: {s}", flush=True, file=sys.stderr))
        sc = load_scenario(cfg.scenario)
        veh = load_vehicle(cfg.vehicle) if cfg.vehicle else None
        self.plant = build_plant(sc, veh, cfg.rate_hz)
        p = self.plant
        self.n_frames = int(round(float(cfg.duration_s or sc.duration_s) / p.dt))
        self.channels = tuple(t.channel for t in p.veh.thrusters)
        self.link = VehicleLink(cfg.url, p.dt, cfg.system_id, cfg.component_id, cfg.stream_hz, cfg.dropout,
                                cfg.latency_s, sc.seed, self.log)
        self.link.events = cfg.events  # on the link itself: the personality wrapper forwards reads, not this write
        self.esc = EscInput(len(self.channels), self.channels, cfg.esc_timeout_s)
        self._plant_t = 0.0  # plant time of the current frame: the firmware's clock in lockstep
        now = (lambda: self._plant_t) if cfg.mode == "lockstep" else time.monotonic
        self.link, self.esc = personalities.attach(cfg, self.link, self.esc, self.channels, self.log, now=now)
        if cfg.can:
            if cfg.personality != "px4-hil":
                self.link.close()
                raise ConfigError(f"--can drives the thrusters from the bus: it needs personality px4-hil "
                                  f"(got {cfg.personality})")
            from hil_plant.link.can_bus import CanEscInput, CanSetupError  # here: python-can and dronecan take
            # 0.4-0.7 s to import, a tenth of a 40 s lockstep run's wall time, and only --can needs them

            try:
                self.esc = CanEscInput(p.veh.thrusters, cfg.can, cfg.esc_timeout_s, log=self.log)
            except CanSetupError as exc:
                self.link.close()
                raise ConfigError(str(exc)) from None
        self.truth = TruthLog(len(self.channels), {
            "scenario": sc.name, "scenario_source": sc.source, "vehicle": p.veh.name, "mode": cfg.mode,
            "rate_hz": 1.0 / p.dt, "seed": sc.seed, "thrusters": [t.name for t in p.veh.thrusters],
            "channels": list(self.channels), "plant_substeps": sc.plant_substeps, "substep_hz": cfg.substep_hz},
            run_dir=cfg.run_dir, rate_hz=1.0 / p.dt, rows_hz=parse_rows_hz(cfg.truth_log_rate), dt_s=p.dt)
        self.counters = {"frames": 0, "resends": 0, "stale_commands": 0, "overruns": 0, "thrust_stops": 0}
        self._stop = False
        self._ppid = os.getppid()
        self._next_hb = 0
        self._delay: deque = deque()
        # [plant] command_delay_s: every thruster command acts this much later (whole frames in lockstep, as
        # the offline simulator does; on plant time realtime); until the first delayed one the bank keeps its
        # initial state (trim or off)
        self.cmd_delay_s = float(self.plant.sc.plant_command_delay_s if cfg.command_delay_s is None
                                 else cfg.command_delay_s)
        self._cmd_queue: deque = deque()
        self._last_delayed = _HOLD  # realtime: the delayed command now acting (_HOLD before the first)
        self._row: tuple | None = None
        # TIMESYNC answers and output reports are on plant time: the frame's in lockstep, the running clock
        # realtime (none while holding at t = 0, when the vehicle's clock does not run)
        self._rt_t0: int | None = None
        self.link.clock_ns = ((lambda: round(self._plant_t * 1e9)) if cfg.mode == "lockstep"
                              else (lambda: None if self._rt_t0 is None else time.monotonic_ns() - self._rt_t0))
        self._reported: tuple | None = None
        self._report_buf: bytes | None = None  # lockstep: the output report, sent in front of the next frame

    def request_stop(self) -> None:
        self._stop = True

    def run(self) -> int:
        """Serve the frames. The objects made before (~33 000: pymavlink's dialect, numpy, the plant) are kept off
        the cyclic collector's scans (``gc.freeze``, as the autopilot's runner does): a full collection of them
        took 20 ms here, measured, two frames of sensor messages held back in real time."""
        c = self.cfg
        self.log(f"{c.mode} {self.plant.sc.name} at {1 / self.plant.dt:g} Hz, {self.n_frames} frames, {c.url}")
        gc.freeze()
        try:
            return self._lockstep() if c.mode == "lockstep" else self._realtime()
        finally:
            gc.unfreeze()
            esc_stats = getattr(self.esc, "stats", None)
            if callable(esc_stats):
                self.counters.update(esc_stats())
            if hasattr(self.esc, "close"):
                self.esc.close()
            if c.run_dir:
                self.truth.meta["counters"] = {**self.counters, **self.link.counters}
                path = self.truth.save(Path(c.run_dir) / "truth.npz")
                self.log(f"truth log: {path} ({self.truth.n} frames, {self.truth.rows_kept} rows)")
            self.link.close()

    # ---------------------------------------------------------------- shared

    def _housekeeping(self) -> None:
        now = time.monotonic_ns()
        self.link.flush_delayed(now)
        if now >= self._next_hb:
            self._next_hb = now + 1_000_000_000
            self.link.heartbeat()
            if self.cfg.exit_with_parent and os.getppid() != self._ppid:
                self.log("parent process gone: stopping")
                self._stop = True

    def _frame(self, k: int, lockstep: bool) -> list[bytes] | None:
        """Sample, log and encode frame ``k``; None if the state diverged."""
        p = self.plant
        t = k * p.dt
        x = p.x
        if not (np.isfinite(x).all() and np.abs(x[0:3]).max() < codec.MAX_POSITION_M):
            self.log(f"plant state diverged at t = {t:.3f} s: stopping")
            return None
        try:
            m = measure(x, p.noise, p.rng)
        except ARITHMETIC_FAULTS as exc:  # e.g. a zero quaternion: the state has run away
            self.log(f"plant state diverged at t = {t:.3f} s ({exc}): stopping")
            return None
        d = round(self.cfg.latency_s / p.dt) if lockstep else 0
        if d:
            self._delay.append(m)
            m = self._delay[0] if len(self._delay) <= d else self._delay.popleft()
        self._vehicle_events(t)
        eta_d = p.ref(t)[0]
        frame = codec.SensorFrame(t, m.eta1, m.R, m.v1, m.v2, float(m.eta1[2]) + self.cfg.depth_at_origin_m)
        try:
            bufs = self.link.frame_datagrams(frame, k, lockstep)
        except codec.CodecError as exc:
            self.log(f"cannot encode frame at t = {t:.3f} s ({exc}): stopping")
            return None
        self.counters["frames"] += 1
        self._row = (t, x, eta_d, p.bank.thrust_N.copy())
        return bufs

    def _vehicle_events(self, t: float) -> None:
        """The failsafe triggers due at plant time ``t`` (:class:`VehicleEvents`), sent before the frame."""
        ev = self.cfg.events
        if not ev.any:
            return
        msgs, disarm = ev.step(t)
        for msg in msgs:
            self.link.send(msg)
        if disarm and self.link.armed:
            self.link.armed = False
            self.log(f"t = {t:.3f} s: disarmed by the pilot (--disarm-at)")
            self.link.heartbeat()
        mode = ev.mode_change(t)
        if mode is not None:
            self.link.custom_mode = mode
            self.log(f"t = {t:.3f} s: the pilot switched the flight mode to {mode} (--mode-change-at)")
            self.link.heartbeat()

    def _diverged(self, t: float, exc: BaseException) -> int:
        """The integration itself failed (the state has run away): say so and end with EXIT_DIVERGED."""
        self._flush_report()
        self.log(f"plant state diverged at t = {t:.3f} s ({type(exc).__name__}: {exc}): stopping")
        return EXIT_DIVERGED

    def _log_row(self, sent_ns: int) -> None:
        """The truth row of the frame just sent (off the lockstep critical path)."""
        self.truth.append(*self._row, sent_ns)

    def _report_outputs(self, t: float, u, defer: bool = False) -> None:
        """SERVO_OUTPUT_RAW at plant time ``t`` when the thrusters take a new command (``u`` normalised; None:
        stopped, 1500 µs): what ArduSub and PX4 report of their outputs, here stamped when they change, so the
        autopilot can measure its command-to-output delay (autopilot/timing/delays.py).

        ``defer`` (lockstep): packed now, sent by :meth:`_send_frame` in front of the next frame in the same
        datagram (the autopilot reads it there, before the frame's marker, as it did as a datagram of its own:
        one wake-up and one system call a frame fewer on each side); sent at once when the link delays its
        datagrams (``--latency-ms``: the report is not a sample)."""
        key = None if u is None else tuple(float(v) for v in u)
        if key == self._reported:
            return
        self._reported = key
        pwm = normalised_to_pwm_us(np.zeros(len(self.channels)) if u is None else np.asarray(u, float))
        msg = codec.servo_output_raw(t, dict(zip(self.channels, np.asarray(pwm, float).tolist())))
        if defer and not self.link.latency_ns:
            self._flush_report()  # (never two: each frame sends the one before)
            self._report_buf = self.link.pack(msg)
        else:
            self.link.send_now(msg)

    def _flush_report(self) -> None:
        """Send a deferred output report on its own (before anything else goes out)."""
        if self._report_buf is not None:
            buf, self._report_buf = self._report_buf, None
            self.link.send_bufs([buf])

    def _send_frame(self, bufs: list[bytes]) -> None:
        """Lockstep: the frame's datagram, with the deferred output report in front of it."""
        if self._report_buf is not None and len(bufs) == 1:
            buf, self._report_buf = self._report_buf, None
            bufs = [buf + bufs[0]]
        self.link.send_bufs(bufs)

    def _take(self, cmds) -> None:
        for _, _, rx in cmds:
            self.truth.command_received(rx)

    # ---------------------------------------------------------------- lockstep

    def _lockstep(self) -> int:
        p = self.plant
        sub = p.sc.plant_substeps
        hdt = p.dt / sub
        hb_every = max(1, round(1.0 / p.dt))
        n_delay = int(round(self.cmd_delay_s / p.dt))
        for k in range(self.n_frames):
            if self._stop:
                self._flush_report()
                return EXIT_OK
            t = k * p.dt
            self._plant_t = t
            if k % hb_every == 0:
                # In lockstep the vehicle's time is plant time: a HEARTBEAT with the first frame and then
                # every second of plant time (as well as every wall second, in _housekeeping). A run
                # much faster than real time would otherwise carry a single heartbeat, sent before the
                # first frame, and an autopilot that missed it would never see the vehicle.
                self._flush_report()  # the report first, as it was sent (the order the autopilot reads)
                self.link.heartbeat()
            if self.cfg.events.any:  # the failsafe triggers go out before the frame: the report before them
                self._flush_report()
            bufs = self._frame(k, lockstep=True)
            if bufs is None:
                self._flush_report()
                return EXIT_DIVERGED
            sent_ns = time.monotonic_ns()
            self._send_frame(bufs)
            self._log_row(sent_ns)
            got = self._await_command(round(t * 1e6), bufs)
            if got is None:
                return EXIT_OK if self._stop else EXIT_PEER_LOST
            cmd, armed = got
            u = self.esc.answer(cmd, armed, t)  # HIL command, the firmware's outputs, or the CAN ESCs'
            if n_delay:
                self._cmd_queue.append(u)
                u = self._cmd_queue.popleft() if len(self._cmd_queue) > n_delay else _HOLD
            if u is None:
                p.bank.stop()
            elif u is not _HOLD:
                p.bank.set_normalised(u)
            if u is not _HOLD:
                self._report_outputs(t, u, defer=True)
            self.truth.set_command(None if u is _HOLD else u, armed)
            x = p.x
            try:
                for j in range(sub):
                    x = rk4_step(x, p.bank.step(hdt), t + j * hdt, hdt, p.params, p.dist)
            except ARITHMETIC_FAULTS as exc:
                return self._diverged(t, exc)
            p.x = x
        self._flush_report()  # the last command's report (no frame follows)
        self.log(f"done: {self.n_frames} frames")
        return EXIT_OK

    def _await_command(self, t_us: int, bufs: list[bytes]):
        """Wait for the lockstep answer to the frame at ``t_us``; ``(cmd, armed)`` or None (stop / peer lost)."""
        c = self.cfg
        start = last = time.monotonic()
        lost = False
        while not self._stop:
            if self.link.poll(min(c.resend_s, 0.05)):
                cmds = self.link.service()
                self._take(cmds)
                for cmd, armed, _ in cmds:
                    if cmd.lockstep and cmd.time_us == t_us:
                        if lost:
                            self.log("peer back")
                        return cmd, armed
                    self.counters["stale_commands"] += 1
            self._housekeeping()
            now = time.monotonic()
            if now - last >= c.resend_s:
                last = now
                self.counters["resends"] += 1
                self.link.heartbeat()  # an unanswered frame: the peer may have missed the last HEARTBEAT too
                self.link.send_bufs(bufs)
            if not lost and now - start >= c.peer_timeout_s:
                lost = True
                self.plant.bank.stop()
                self.log(f"no command for {c.peer_timeout_s:g} s: thrusters stopped")
                if c.on_peer_loss == "exit":
                    return None
        return None

    # ---------------------------------------------------------------- realtime

    def _realtime(self) -> int:
        p, c = self.plant, self.cfg
        sub = max(1, int(round(c.substep_hz * p.dt)))
        h = p.dt / sub
        h_ns = h * 1e9
        first = self._frame(0, lockstep=False)
        if first is None:
            return EXIT_DIVERGED
        t0 = time.monotonic_ns()
        if c.wait_for_arm:
            t0 = self._hold_until_armed(first)
            if t0 is None:
                return EXIT_OK
        i = 0  # sub-step index since t = 0
        self._rt_t0 = t0
        u_now = None
        while not self._stop:
            k, j = divmod(i, sub)
            if k >= self.n_frames:
                self.log(f"done: {self.n_frames} frames")
                return EXIT_OK
            t = i * h
            deadline = t0 + round(i * h_ns)
            now = time.monotonic_ns()
            if now < deadline:
                time.sleep((deadline - now) / 1e9)
            elif now - deadline > 100_000_000:
                self.counters["overruns"] += 1
                t0 += now - deadline
                self._rt_t0 = t0
            if j == 0:
                if k > 0:
                    self.truth.set_command(u_now, self.link.armed)
                bufs = first if k == 0 else self._frame(k, lockstep=False)
                if bufs is None:
                    return EXIT_DIVERGED
                sent_ns = time.monotonic_ns()
                self.link.send_bufs(bufs)
                self._log_row(sent_ns)
            self._housekeeping()
            cmds = self.link.service()
            self._take(cmds)
            for cmd, armed, _ in cmds:
                self.esc.put(cmd, armed, t)
            u = self.esc.target(t, self.link.armed)
            if self.cmd_delay_s > 0.0:
                u = self._delayed(t, u)
            if u is None:
                if u_now is not None:
                    self.counters["thrust_stops"] += 1
                p.bank.stop()
            elif u is not _HOLD:
                p.bank.set_normalised(u)
            if u is not _HOLD:
                self._report_outputs(t, u)
            u_now = None if u is _HOLD else u
            w = p.bank.step(h)
            try:
                p.x = rk4_step(p.x, w, t, h, p.params, p.dist)
            except ARITHMETIC_FAULTS as exc:
                return self._diverged(t, exc)
            i += 1
        return EXIT_OK

    def _delayed(self, t: float, u):
        """Realtime command delay: the command that was current ``cmd_delay_s`` ago (``_HOLD`` before any)."""
        q = self._cmd_queue
        q.append((t, u))
        while q and q[0][0] <= t - self.cmd_delay_s + 1e-9:
            self._last_delayed = q.popleft()[1]
        return self._last_delayed

    def _hold_until_armed(self, first: list[bytes]) -> int | None:
        """Realtime start: repeat frame 0 at the frame rate, time frozen at 0, until an armed command
        arrives while armed (so that the vehicle does not sink before the autopilot flies it).

        Returns the monotonic time (ns) for t = 0: the next slot of the same frame grid, so that
        the frames keep their phase (the autopilot aligns its deadlines to it); None if stopped.
        """
        p = self.plant
        period_ns = round(p.dt * 1e9)
        nxt = time.monotonic_ns()
        self.log("holding at t = 0 until armed")
        streams = dict(self.link.intervals)
        while not self._stop:
            now = time.monotonic_ns()
            if now >= nxt:
                nxt += period_ns
                if self.link.intervals != streams:  # stream rates changed while holding: frame 0 with the new set
                    streams = dict(self.link.intervals)
                    first = self._frame(0, lockstep=False) or first
                self.link.send_bufs(first)
            self._housekeeping()
            if self.link.poll(max(0.0, min(0.005, (nxt - time.monotonic_ns()) / 1e9))):
                cmds = self.link.service()
                self._take(cmds)
                for cmd, armed, _ in cmds:
                    self.esc.put(cmd, armed, 0.0)
            if self.esc.target(0.0, self.link.armed) is not None:  # every pass: CAN commands come off the link
                self.log("armed and commanded: starting the clock")
                return nxt - period_ns  # frame 0 was just sent in this slot: t = 0 is its time
        return None
