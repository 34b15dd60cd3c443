"""Gain schedule: the largest fraction of the law's gains that keeps a stated margin at the measured delay.

The shipped gains are tuned for an ideal loop; a real link adds a delay the state predictor cancels only as
well as the delay is known. :func:`schedule` takes the measured loop delay (a centre and a spread), the
predictor's horizon and the nominal gains, and returns the factors ``k3`` (on λ3: the rate loops) and ``k2``
(on λ2: the velocity loops, surge, heave and sway through the yaw rate) ``≤ 1`` such that every loop of
:mod:`autopilot.core.stability` is stable with a gain margin of at least ``min_gain_margin`` at each delay of
``[d − spread, d + spread]`` (the predictor fixed at its horizon). λ1, ρ (the position floor ``M ρ1/λ1``) and
the NNs are not touched. ``k3`` is chosen first (the rate loops depend on λ3 only), then ``k2`` with that
``k3``. Both are searched on ``[min_factor, 1]`` by bisection, which assumes that a lower gain does not lose
margin (true of these loops over the searched range: tests/test_stability.py).

:class:`ScheduleResult` says what was found, per loop, and whether the margin could be met at all (if not,
the gains at ``min_factor`` are still the safest found, and the caller decides: ``autopilot run`` refuses to
fly them unless told to).

Pure: no clock, no I/O. About 100–300 loop evaluations of 1–2 ms each: the runner computes a schedule off
its control thread in real time (autopilot/loop/runner.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from autopilot.core.estimator import FilterConfig
from autopilot.core.stability import (
    GAIN_OF,
    LOOPS,
    LoopGains,
    LoopReport,
    LoopTiming,
    analyse,
    gain_margin,
    loop_radius,
)

__all__ = ["ScheduleRequest", "ScheduleResult", "schedule", "MIN_GAIN_MARGIN"]

MIN_GAIN_MARGIN = 2.0
"""The default margin: the loop gain may double (6 dB) at every delay of the measured spread."""

RATE_LOOPS = ("rate p", "rate q", "rate r")
VELOCITY_LOOPS = ("surge", "heave", "sway")


@dataclass(frozen=True)
class ScheduleRequest:
    """What the schedule is for.

    Attributes
    ----------
    gains : the nominal gains and the law's model (what the scenario ships).
    timing : period, thruster lag, predictor horizon; ``delay_s`` is the centre of the measured loop delay.
    filter : the measurement filter.
    spread_s : half-width of the delay range that must keep the margin (its measured spread; at least the
        estimate's uncertainty).
    min_gain_margin : required gain margin of every loop at every delay of the range.
    min_factor : the smallest factor tried.
    command_filter : the law's command-filtered form is on.
    late_s : a timing kick the margin must also hold through (s; 0: none): the loop delay now and then this
        much above the top of the measured range, the predictor not knowing (a sample one period old because
        its frame came after the cycle's deadline, a late cycle; ``[controller] late_sample_s``).
    """

    gains: LoopGains
    timing: LoopTiming
    filter: FilterConfig
    spread_s: float = 0.0
    min_gain_margin: float = MIN_GAIN_MARGIN
    min_factor: float = 0.02
    command_filter: bool = True
    late_s: float = 0.0

    def delays(self) -> tuple[float, ...]:
        d, s = self.timing.delay_s, max(0.0, self.spread_s)
        out = {max(0.0, d - s), d, d + s}
        if self.late_s > 0.0:
            out.add(d + s + self.late_s)
        return tuple(sorted(out))


@dataclass
class ScheduleResult:
    """The factors found and the loops' measures at them (at the centre delay)."""

    k3: float
    k2: float
    met: bool
    reports: list[LoopReport] = field(default_factory=list)
    worst_gain_margin: dict[str, float] = field(default_factory=dict)  # over the delay range, per loop
    reason: str = ""
    nominal_unstable: list[str] = field(default_factory=list)  # loops unstable with the configured gains (centre)

    def gains(self, nominal: LoopGains) -> LoopGains:
        return replace(nominal, lambda2=nominal.lambda2 * self.k2, lambda3=nominal.lambda3 * self.k3)


def _worst_margin(req: ScheduleRequest, g: LoopGains, loops: tuple[str, ...]) -> dict[str, float]:
    out = {}
    for loop in loops:
        worst = math.inf
        for d in req.delays():
            t = replace(req.timing, delay_s=d)
            if loop_radius(loop, g, t, req.filter, req.command_filter) >= 1.0:
                worst = 0.0
                break
            worst = min(worst, gain_margin(loop, g, t, req.filter, req.command_filter, max_factor=10.0,
                                           iters=8))
        out[loop] = worst
    return out


def _holds(req: ScheduleRequest, g: LoopGains, loops: tuple[str, ...]) -> bool:
    """Every loop stable at every delay of the range with its gain and with its gain × ``min_gain_margin``
    (a gain margin of at least that much: these loops, stable at both, are stable in between)."""
    k = req.min_gain_margin
    for loop in loops:
        name = GAIN_OF[loop]
        g2 = replace(g, **{name: getattr(g, name) * k})
        for d in req.delays():
            t = replace(req.timing, delay_s=d)
            if loop_radius(loop, g2, t, req.filter, req.command_filter) >= 1.0:
                return False
            if loop_radius(loop, g, t, req.filter, req.command_filter) >= 1.0:
                return False
    return True


def _largest(ok, lo: float, iters: int = 14) -> float:
    """Largest factor in [lo, 1] with ``ok`` (1 if ``ok(1)``; ``lo`` if not even ``ok(lo)``)."""
    if ok(1.0):
        return 1.0
    if not ok(lo):
        return lo
    a, b = lo, 1.0
    for _ in range(iters):
        m = math.sqrt(a * b)
        a, b = (m, b) if ok(m) else (a, m)
    return a


def schedule(req: ScheduleRequest) -> ScheduleResult:
    """The factors ``k3``, ``k2`` (see the module docstring)."""
    g0 = req.gains
    need = req.min_gain_margin

    k3 = _largest(lambda k: _holds(req, replace(g0, lambda3=g0.lambda3 * k), RATE_LOOPS), req.min_factor)
    k2 = _largest(lambda k: _holds(req, replace(g0, lambda3=g0.lambda3 * k3, lambda2=g0.lambda2 * k), VELOCITY_LOOPS),
                  req.min_factor)
    g = replace(g0, lambda3=g0.lambda3 * k3, lambda2=g0.lambda2 * k2)
    worst = _worst_margin(req, g, LOOPS)
    met = _holds(req, g, LOOPS)
    reason = "" if met else (
        "no factor down to {:.2f} gives every loop a gain margin of {:.1f} over delays {:.1f}–{:.1f} ms "
        "(worst: {})".format(req.min_factor, need, 1e3 * req.delays()[0], 1e3 * req.delays()[-1],
                             ", ".join(f"{k} {v:.2f}" for k, v in worst.items() if v < need)))
    unstable = [loop for loop in LOOPS if loop_radius(loop, g0, req.timing, req.filter, req.command_filter) >= 1.0]
    return ScheduleResult(k3, k2, met, analyse(g, req.timing, req.filter, req.command_filter), worst, reason,
                          unstable)
