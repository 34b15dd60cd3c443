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

    KEEP_SENT = 256
    """Commands remembered for matching."""

    def __init__(self, tolerance_us: float = 1.5, window_s: float = 1.0, keep: int = 200):
        self.tol = tolerance_us
        self.window_s = window_s
        self.sent_log: deque[tuple[float, tuple[float, ...], tuple[int, ...]]] = deque(maxlen=self.KEEP_SENT)
        # The same log as arrays (send times, PWM per channel) while every command in it had the same channels (the
        # usual case): a report is then matched with a few array operations instead of a Python loop over the window
        # (1 s of commands, ~100 at 100 Hz: that loop was a fifth of a replay's time). Rows [end - len(log), end).
        self._t = np.empty(2 * self.KEEP_SENT)
        self._v: np.ndarray | None = None
        self._end = 0
        self._uniform = 0  # entries at the log's end that have the channels of the newest one
        self._sorted = True  # every send time in the arrays at or after the one before it: the window is a slice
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
        vals = tuple(float(pwm_by_channel[c]) for c in ch)
        log = self.sent_log
        same = bool(log) and log[-1][2] == ch
        log.append((t_s, vals, ch))
        self.n_sent += 1
        cap = self.KEEP_SENT
        if self._v is None or not same:  # new channels: the arrays start again from this command
            self._v = np.empty((2 * cap, len(ch)))
            self._end = 0
            self._uniform = 0
            self._sorted = True
        elif self._end == 2 * cap:  # slide the newest cap - 1 rows to the front
            keep = cap - 1
            self._t[:keep] = self._t[self._end - keep:self._end]
            self._v[:keep] = self._v[self._end - keep:self._end]
            self._end = keep
        if self._end and self._sorted and not t_s >= self._t[self._end - 1]:
            self._sorted = False  # a clock that went back (or NaN): the mask over the whole log from now on
        self._t[self._end] = t_s
        self._v[self._end] = vals
        self._end += 1
        self._uniform = min(self._uniform + 1, len(log))

    def reported(self, t_report_s: float, pwm_by_channel: dict[int, float]) -> float | None:
        """The vehicle reports its outputs at ``t_report_s`` (our clock); the delay sample (s) if it matched."""
        self.reports += 1
        if self._uniform == len(self.sent_log) and self.sent_log:
            return self._reported_arrays(t_report_s, pwm_by_channel)
        return self._reported_loop(t_report_s, pwm_by_channel)

    def _reported_loop(self, t_report_s: float, pwm_by_channel: dict[int, float]) -> float | None:
        """:meth:`reported` for any log (commands with different channels), newest first: the reference."""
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

    def _reported_arrays(self, t_report_s: float, pwm_by_channel: dict[int, float]) -> float | None:
        """:meth:`reported` on the arrays (every logged command has the same channels): the same decisions.

        The loop's order does not matter: send times only grow, so "newer than the report: skip; older than the
        window: stop" is the window ``t_report − window ≤ t ≤ t_report``; a report lacking one of the channels
        fails the loop at the first command in the window, or finds no hit without one: unmatched either way."""
        ch = self.sent_log[-1][2]
        try:
            rep = np.array([pwm_by_channel[c] for c in ch], float)
        except KeyError:
            self.unmatched += 1
            return None
        n = len(self.sent_log)
        T = self._t[self._end - n:self._end]
        V = self._v[self._end - n:self._end]
        tol = self.tol
        t_min = t_report_s - self.window_s
        if self._sorted:  # the window is the slice [a, b) of the log: the rows the mask below selects, fewer of them
            a = int(T.searchsorted(t_min, "left"))
            b = int(T.searchsorted(t_report_s, "right"))
            hits = a + np.flatnonzero((np.abs(V[a:b] - rep) <= tol).all(axis=1))
        else:
            close = np.abs(V - rep) <= tol
            hits = np.flatnonzero((T <= t_report_s) & (T >= t_min) & close.all(axis=1))
        if hits.size != 1:
            if hits.size:
                self.ambiguous += 1
            else:
                self.unmatched += 1
            return None
        i = int(hits[0])
        vi = V[i].tolist()
        for j in (i - 1, i + 1):  # a neighbour with the same outputs: the report could be either (float64 as numpy)
            if 0 <= j < n and all(abs(x - y) <= tol for x, y in zip(V[j].tolist(), vi)):
                self.ambiguous += 1
                return None
        d = t_report_s - float(T[i])
        self.samples.append(d)
        self.lower.append(t_report_s - float(T[i + 1]) if i + 1 < n and T[i + 1] <= t_report_s else 0.0)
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
