"""The loop's delay, measured: sensor age at use and command to output.

The loop delay the predictor and the gain schedule need is the time from a measurement being taken on the
vehicle to the thrusters taking the command computed from it:

    d = (t_send − t_sample) + (t_output − t_send)

* **Sensor age at send** (:class:`AgeTracker`): ``t_sample`` is the message's own timestamp (``time_boot_ms`` /
  ``time_usec``, vehicle time) mapped to our clock by :class:`~autopilot.timing.clock_sync.ClockSync` (in
  lockstep the vehicle's time is ours); ``t_send`` the time the cycle's command left.
* **Command to output** (:class:`CommandDelay`): the vehicle reports what its outputs are (SERVO_OUTPUT_RAW
  with ``time_usec``: ArduSub, PX4; the HIL plant sends one each time its thrusters take a command, stamped
  with that plant time). A report whose PWM pattern matches exactly one command we sent recently, and differs
  from that command's neighbours (so that a steady output cannot be attributed to the wrong one), bounds the
  delay from above, ``t_output − t_send ≤ t_report − t_send(k)`` (equal when the vehicle reports as its outputs
  change, as the plant does; later by up to a report period when it streams at a fixed rate, as ArduSub does),
  and, when command ``k + 1`` had already left, from below: ``> t_report − t_send(k + 1)``. A vehicle that
  reports about once per command reports on change: the estimate is the 10th percentile of the upper bounds,
  the spread their 10–90 % range. Otherwise the delay is where the bounds overlap: between the 90th percentile
  of the lower bounds and the 10th of the upper ones; the estimate is the middle, the spread half the width
  (with report and command rates locked in phase that is a whole command period: the reports cannot tell more).

:class:`LoopDelay` combines them: centre ``age p50 + command p10``, half-width ``(age p90 − p10 + command
p90 − p10)/2`` plus the clock offset's uncertainty. Until both have enough samples it is not ``converged`` and
reports the smallest and largest totals it has measured (what the schedule must keep safe meanwhile).

Pure: every time is passed in (s, our loop clock).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["AgeTracker", "CommandDelay", "LoopDelay", "DelayEstimate"]


def _pct(values, qs) -> list[float]:
    return [float(v) for v in np.percentile(np.asarray(values, float), qs)]


class AgeTracker:
    """Recent ages (s) of the measurement when its command left."""

    def __init__(self, keep: int = 200):
        self.ages: deque[float] = deque(maxlen=keep)

    def add(self, age_s: float) -> None:
        if age_s == age_s and abs(age_s) < 10.0:  # finite and sane (a clock not yet synchronised gives nonsense)
            self.ages.append(float(age_s))

    def stats(self) -> tuple[float, float, float] | None:
        """(p10, p50, p90) in s, or None."""
        return tuple(_pct(self.ages, [10, 50, 90])) if self.ages else None


class CommandDelay:
    """Command-to-output delay from the vehicle's output reports (see the module docstring).

    Parameters
    ----------
    tolerance_us : how far (µs, per channel) a reported PWM may be from the one we sent (the vehicle's rounding).
    window_s : how far back a report may match a command.
    keep : delay samples kept.
    """

    def __init__(self, tolerance_us: float = 1.5, window_s: float = 1.0, keep: int = 200):
        self.tol = tolerance_us
        self.window_s = window_s
        self.sent_log: deque[tuple[float, tuple[float, ...], tuple[int, ...]]] = deque(maxlen=256)
        self.samples: deque[float] = deque(maxlen=keep)
        self.lower: deque[float] = deque(maxlen=keep)
        self.n_sent = 0
        self.reports = 0
        self.matched = 0
        self.ambiguous = 0
        self.unmatched = 0

    def sent(self, t_s: float, pwm_by_channel: dict[int, float]) -> None:
        """A command left at ``t_s``: the PWM (µs) it asks of each output channel (1-based)."""
        ch = tuple(sorted(pwm_by_channel))
        self.sent_log.append((t_s, tuple(float(pwm_by_channel[c]) for c in ch), ch))
        self.n_sent += 1

    def reported(self, t_report_s: float, pwm_by_channel: dict[int, float]) -> float | None:
        """The vehicle reports its outputs at ``t_report_s`` (our clock); the delay sample (s) if it matched."""
        self.reports += 1
        hits = []
        log = self.sent_log
        for i in range(len(log) - 1, -1, -1):
            t, vals, ch = log[i]
            if t > t_report_s:
                continue
            if t < t_report_s - self.window_s:
                break
            try:
                if all(abs(pwm_by_channel[c] - v) <= self.tol for c, v in zip(ch, vals)):
                    hits.append(i)
            except KeyError:  # the report lacks one of our channels
                self.unmatched += 1
                return None
        if not hits:
            self.unmatched += 1
            return None
        if len(hits) > 1:
            self.ambiguous += 1
            return None
        i = hits[0]
        t, vals, ch = log[i]
        for j in (i - 1, i + 1):  # a neighbour with the same outputs: the report could be either
            if 0 <= j < len(log) and all(abs(a - b) <= self.tol for a, b in zip(log[j][1], vals)):
                self.ambiguous += 1
                return None
        d = t_report_s - t
        self.samples.append(d)
        self.lower.append(t_report_s - log[i + 1][0] if i + 1 < len(log) and log[i + 1][0] <= t_report_s else 0.0)
        self.matched += 1
        return d

    @property
    def reports_on_change(self) -> bool:
        """The vehicle reports about once per command (the HIL plant), not at a fixed rate of its own."""
        return self.n_sent > 0 and self.reports >= 0.8 * self.n_sent

    def estimate(self) -> tuple[float, float] | None:
        """(delay, half-width) in s (see the module docstring), or None before a match."""
        if not self.samples:
            return None
        up10, up90 = _pct(self.samples, [10, 90])
        if self.reports_on_change:
            return up10, 0.5 * (up90 - up10)
        lo90 = min(_pct(self.lower, [90])[0], up10)
        return 0.5 * (lo90 + up10), 0.5 * (up10 - lo90) + 0.5 * (up90 - up10)

    def stats(self) -> tuple[float, float, float] | None:
        """(p10, p50, p90) of the upper bounds (s), or None."""
        return tuple(_pct(self.samples, [10, 50, 90])) if self.samples else None


@dataclass(frozen=True)
class DelayEstimate:
    """The loop delay (s): ``delay_s`` ± ``spread_s``; its parts; ``converged`` once both parts are measured."""

    delay_s: float
    spread_s: float
    age_s: float | None
    command_s: float | None
    converged: bool
    max_seen_s: float
    min_seen_s: float = 0.0


class LoopDelay:
    """Sensor age + command delay (see the module docstring).

    Parameters
    ----------
    command_prior_s : the command delay assumed before any report matched.
    min_samples : samples of each part before the estimate counts as converged.
    """

    def __init__(self, command_prior_s: float = 0.0, min_samples: int = 20, keep: int = 200):
        self.age = AgeTracker(keep)
        self.command = CommandDelay(keep=keep)
        self.command_prior_s = command_prior_s
        self.min_samples = min_samples
        self.clock_uncertainty_s = 0.0
        self.max_seen_s = 0.0
        self.min_seen_s = math.inf

    def estimate(self) -> DelayEstimate:
        a = self.age.stats()
        c = self.command.estimate()
        age_mid = 0.0 if a is None else a[1]
        cmd = self.command_prior_s if c is None else c[0]
        spread = (0.0 if a is None else 0.5 * (a[2] - a[0])) + (0.0 if c is None else c[1])
        spread += self.clock_uncertainty_s
        d = max(0.0, age_mid + cmd)
        converged = (len(self.age.ages) >= self.min_samples and len(self.command.samples) >= self.min_samples)
        if c is not None:  # the range seen: measured estimates only (the prior is the caller's assumption)
            self.max_seen_s = max(self.max_seen_s, d + spread)
            self.min_seen_s = min(self.min_seen_s, max(0.0, d - spread))
        return DelayEstimate(d, spread, None if a is None else age_mid, None if c is None else cmd, converged,
                             self.max_seen_s, self.min_seen_s)
