"""The loop's timing, measured and acted on: clock sync, loop delay, predictor horizon, gain schedule.

The runner feeds :class:`LoopTimingTracker` with what it sees (TIMESYNC answers, SERVO_OUTPUT_RAW reports, the
commands it sends, the age of the rate sample it used) and calls :meth:`LoopTimingTracker.cycle` once per
cycle. Every ``every`` cycles the tracker re-estimates the loop delay (:class:`autopilot.timing.delays.LoopDelay`);
once it has converged and differs from what the gains were set for by more than ``max(1 ms, 10 %)`` (or its
spread by more than ``max(1 ms, 25 %)``), it asks the schedule worker
(:class:`autopilot.timing.gains.ScheduleWorker`) for the gains that keep the margin over ``[d − spread,
d + spread]``; before it has converged, only when a delay seen falls outside the range the gains were set for
(at start, the pipeline's assumption: live, up to twice the command prior), and then for the range that holds
both. It applies the answer ``apply_after`` cycles later, the same cycle whatever the
machine's speed (it waits for the worker if it must), so that replay reproduces the run: the gains go to the
schedule's (``gain_schedule = auto``: down at once, up at 10 %/s). The predictor's horizon
(``delay_compensation_s = auto``) does not wait: every ``every`` cycles it becomes the delay measured so far
(age plus command delay, once a report has matched), so a delay is predicted within a few periods of the first
report that shows it. With ``gain_schedule = off`` the configured gains are
checked instead, before the first cycle (at the assumed timing) and at every measured one: if a loop is unstable
(spectral radius ≥ 1) the tracker reports a fault naming the gain to lower and to what (the schedule's value,
a gain margin of 2); the runner then holds FAILSAFE (neutral), unless ``--allow-unstable-gains``.

Requests are rounded up to 0.5 ms (delay and spread), which bounds how many different schedules a run needs
and lets the disk cache answer repeated runs at once.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from autopilot.timing.clock_sync import ClockSync
from autopilot.timing.delays import DelayEstimate, LoopDelay

__all__ = ["LoopTimingTracker", "TimingDecision", "initial_timing"]

QUANTUM_S = 5e-4


def initial_timing(cfg, scenario) -> dict:
    """:class:`~autopilot.pipeline.ControlPipeline` timing arguments before anything is measured: in lockstep
    the scenario's fixed delay compensation, if it has one, else none (the plant steps on our answer), as the
    offline simulator assumes; live, a loop delay anywhere up to twice the command prior of the
    :class:`~autopilot.loop.settings.RunnerConfig` ``cfg``, predicted over the prior (the middle of the range:
    on the paper vehicle λ3 × 0.40 for 10 ± 10 ms with the predictor at 10 ms, × 0.19 without it)."""
    if cfg.lockstep:
        return {} if scenario.delay_compensation_auto else {"loop_delay_s": scenario.delay_compensation_s}
    return {"loop_delay_s": cfg.command_delay_prior_s, "loop_delay_spread_s": cfg.command_delay_prior_s,
            "horizon_s": cfg.command_delay_prior_s}


def _q(x: float) -> float:
    return math.ceil(max(0.0, x) / QUANTUM_S - 1e-9) * QUANTUM_S


@dataclass
class TimingDecision:
    """One applied (or refused) timing decision, for the console, STATUSTEXT and the summary."""

    cycle: int
    delay_s: float
    spread_s: float
    converged: bool
    k2: float
    k3: float
    met: bool
    fault: str | None = None
    text: str = ""


@dataclass
class _Job:
    apply_at: int
    future: object
    delay_s: float
    spread_s: float
    horizon_s: float
    converged: bool


class LoopTimingTracker:
    """See the module docstring.

    Parameters
    ----------
    pipeline : the :class:`~autopilot.pipeline.ControlPipeline` to act on.
    lockstep : the vehicle's time is the loop's (no TIMESYNC).
    command_prior_s : command delay assumed until reports match.
    allow_unstable : with ``gain_schedule = off``, fly gains the analysis calls unstable (experts).
    apply_after : cycles between a request and its application.
    every : cycles between estimates.
    worker : a :class:`~autopilot.timing.gains.ScheduleWorker` (made on first use).
    """

    def __init__(self, pipeline, lockstep: bool, command_prior_s: float = 0.02, allow_unstable: bool = False,
                 apply_after: int = 100, every: int = 10, worker=None):
        self.pipeline = pipeline
        self.lockstep = lockstep
        self.sync = ClockSync()
        self.delay = LoopDelay(command_prior_s=0.0 if lockstep else command_prior_s)
        self.allow_unstable = allow_unstable
        self.apply_after = apply_after
        self.every = every
        self._worker = worker
        self._job: _Job | None = None
        d0, s0 = getattr(pipeline, "assumed_delay", (0.0, 0.0))
        self.applied: tuple[float, float, bool] = (d0, s0, False)  # (delay, spread, converged) the gains are for
        self.estimate: DelayEstimate | None = None
        self.decisions: list[TimingDecision] = []
        #: replay: the cycles at which the recorded run applied its decisions, in order (None: decide here)
        self.replay_apply_cycles: deque | None = None
        self.late_cycles = 0  #: live: cycles a due answer was not ready yet (the loop never waits for it)
        self.nn = hasattr(pipeline.law, "set_gain_scale")  # the analysis is of the NN law's loops
        self.active = pipeline.delay_auto or self.nn
        self.fault: str | None = None
        res = getattr(pipeline, "schedule_result", None)
        if res is not None and pipeline.schedule_mode == "off":  # the configured gains, at the assumed timing
            self._refuse(res, pipeline.scenario.delay_compensation_s if not pipeline.delay_auto else 0.0)

    def _refuse(self, res, delay_s: float) -> str | None:
        """A fault naming the gains to lower, if the configured gains are unstable (schedule off)."""
        if not res.nominal_unstable:
            return None
        c = self.pipeline.law.cfg
        lower = []
        if res.k3 < 1.0:
            lower.append(f"λ3 {c.lambda3:g} → ≤ {c.lambda3 * res.k3:.4g}")
        if res.k2 < 1.0:
            lower.append(f"λ2 {c.lambda2:g} → ≤ {c.lambda2 * res.k2:.4g}")
        fault = (f"gains unstable at a loop delay of {1e3 * delay_s:.1f} ms ({', '.join(res.nominal_unstable)}): "
                 f"lower {', '.join(lower) or 'the gains'} (a gain margin of 2), or use gain_schedule = auto")
        if not self.allow_unstable:
            self.fault = fault
        return fault

    def warm(self) -> None:
        """Live, before the first cycle: start the worker now, not in the middle of the flight."""
        if self.nn and not self.lockstep:
            self._ensure_worker().warm()

    def _ensure_worker(self):
        if self._worker is None:
            from autopilot.timing.gains import ScheduleWorker

            self._worker = ScheduleWorker()
        return self._worker

    # ------------------------------------------------------------------ inputs

    def to_local_s(self, t_vehicle_s: float) -> float | None:
        """A vehicle time (s) on the loop clock (None before the first TIMESYNC answer, live)."""
        return t_vehicle_s if self.lockstep else self.sync.to_local_s(t_vehicle_s)

    def on_timesync(self, tc1_ns: int, ts1_ns: int, now_ns: int) -> None:
        self.sync.answer(tc1_ns, ts1_ns, now_ns)
        e = self.sync.estimate()
        if e is not None:
            self.delay.clock_uncertainty_s = e.uncertainty_s

    def on_outputs(self, t_vehicle_s: float, pwm_by_channel: dict[int, float]) -> None:
        t = self.to_local_s(t_vehicle_s)
        if t is not None:
            self.delay.command.reported(t, pwm_by_channel)

    def on_sent(self, t_s: float, pwm_by_channel: dict[int, float]) -> None:
        self.delay.command.sent(t_s, pwm_by_channel)

    def on_sample(self, now_s: float, t_sample_vehicle_s: float) -> None:
        """The rate sample the law used this cycle was taken at ``t_sample_vehicle_s`` (vehicle time)."""
        t = self.to_local_s(t_sample_vehicle_s)
        if t is not None:
            self.delay.age.add(now_s - t)

    # ------------------------------------------------------------------ per cycle

    def cycle(self, n: int) -> TimingDecision | None:
        """Cycle ``n`` ends: apply a due answer, maybe ask for a new one.

        Due: ``apply_at`` cycles after the request. In lockstep the loop waits for the answer there (the plant
        waits for us). Live it **never waits**: an answer not ready yet (a schedule at a long delay costs
        seconds of CPU on a loaded machine: 1.3 s at 0.1 s of delay, 35 s at 0.3 s) is applied at the first
        cycle after it is, the gains staying as they are meanwhile (counted in ``late_cycles``); replay
        applies each decision at the cycle the recorded run did (``replay_apply_cycles``)."""
        if not self.active:
            return None
        out = None
        job = self._job
        if job is not None and n >= job.apply_at and self._due(n, job):
            self._job = None
            out = self._apply(n, job, None if job.future is None else job.future.result())
        if n % self.every == 0 or not (self.estimate and self.estimate.converged):  # every cycle until measured
            est = self.estimate = self.delay.estimate()
            if self.pipeline.delay_auto:  # the predictor follows what is measured at once; the gains follow later
                h = _q(est.delay_s)  # the command part is the prior until a report has matched
                cur = self.pipeline.delay_compensation_s
                if abs(h - cur) > max(QUANTUM_S, 0.05 * cur):
                    self.pipeline.set_delay_compensation(h)
            if self._job is None and n % self.every == 0:
                self._maybe_request(n, est)
        return out

    def _due(self, n: int, job: _Job) -> bool:
        if self.replay_apply_cycles is not None:
            if not self.replay_apply_cycles:
                return False  # the recorded run applied no more decisions
            if n < self.replay_apply_cycles[0]:
                return False
            self.replay_apply_cycles.popleft()
            return True
        if self.lockstep or job.future is None or job.future.done():
            return True
        self.late_cycles += 1
        return False

    def _maybe_request(self, n: int, est: DelayEstimate) -> None:
        ad, as_, ac = self.applied
        if est.converged:
            d, s = _q(est.delay_s), _q(est.spread_s)
            horizon = d
            if abs(d - ad) <= max(1e-3, 0.1 * ad) and abs(s - as_) <= max(1e-3, 0.25 * as_):
                if not ac:  # measured as assumed: the gains stand
                    self.applied = (ad, as_, True)
                return
        else:  # safe for everything seen so far and for what the gains were set for
            lo, hi = min(ad - as_, est.min_seen_s), max(ad + as_, est.max_seen_s)
            if lo >= ad - as_ - 1e-9 and hi <= ad + as_ + 1e-9:
                return  # nothing seen outside the range the gains already cover
            lo = max(0.0, lo)
            d, s = _q(0.5 * (lo + hi)), _q(0.5 * (hi - lo))
            horizon = _q(est.delay_s)
        future = None
        if self.nn:
            req = self.pipeline.schedule_request(d, s, horizon if self.pipeline.delay_auto else None)
            future = self._ensure_worker().submit(req)
        self._job = _Job(n + self.apply_after, future, d, s, horizon, est.converged)

    def _apply(self, n: int, job: _Job, res) -> TimingDecision:
        p = self.pipeline
        self.applied = (job.delay_s, job.spread_s, job.converged)
        fault = None
        k2, k3 = p.law.gain_scale if hasattr(p.law, "gain_scale") else (1.0, 1.0)
        if res is None:  # not an NN law: the predictor's horizon only
            text = f"timing: loop delay {1e3 * job.delay_s:.1f} ± {1e3 * job.spread_s:.1f} ms"
            d = TimingDecision(n, job.delay_s, job.spread_s, job.converged, k2, k3, True, None, text)
            self.decisions.append(d)
            return d
        if p.schedule_mode == "auto":
            p.set_gain_target(res.k2, res.k3)
            k2, k3 = res.k2, res.k3
            text = (f"timing: loop delay {1e3 * job.delay_s:.1f} ± {1e3 * job.spread_s:.1f} ms"
                    f"{'' if job.converged else ' (not yet measured: safe for all seen)'}; "
                    f"λ2 × {res.k2:.2f}, λ3 × {res.k3:.2f}")
            if not res.met:
                text += f"; margin not met: {res.reason}"
        else:
            text = f"timing: loop delay {1e3 * job.delay_s:.1f} ± {1e3 * job.spread_s:.1f} ms; gains as configured"
            if job.converged:
                fault = self._refuse(res, job.delay_s)
                if fault:
                    text = fault
        d = TimingDecision(n, job.delay_s, job.spread_s, job.converged, k2, k3, res.met, fault, text)
        self.decisions.append(d)
        return d

    def summary(self) -> dict:
        e = self.estimate or self.delay.estimate()
        off = self.sync.estimate()
        cd = self.delay.command
        return {
            "loop_delay_s": e.delay_s, "spread_s": e.spread_s, "sensor_age_s": e.age_s, "command_s": e.command_s,
            "converged": e.converged, "max_seen_s": e.max_seen_s,
            "clock_offset_s": None if off is None else off.offset_s,
            "clock_uncertainty_s": None if off is None else off.uncertainty_s,
            "timesync_answers": self.sync.answers, "clock_resets": self.sync.resets,
            "output_reports": cd.reports, "reports_matched": cd.matched, "reports_ambiguous": cd.ambiguous,
            "predictor_s": self.pipeline.delay_compensation_s, "fault": self.fault, "late_cycles": self.late_cycles,
            "gain_scale": list(getattr(self.pipeline.law, "gain_scale", (1.0, 1.0))),
            "decisions": [{"cycle": d.cycle, "delay_s": d.delay_s, "spread_s": d.spread_s, "k2": d.k2, "k3": d.k3,
                           "converged": d.converged, "met": d.met, "fault": d.fault} for d in self.decisions],
        }

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()
