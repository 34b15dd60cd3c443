"""The stability check of a live gain change: the sampled loops at the run's loop delay, before it is accepted.

A ground station may ask for any λ1, λ2, λ3, ρ1, ν_k or attitude gain inside the parameter's range; whether
the loop stays stable depends on the rate, the thruster lag, the filter, the predictor and the loop delay
(:mod:`autopilot.core.stability`). :class:`GainCheck` answers for one candidate set of gains:

* the gains flown are the candidate's nominal values times the gain schedule's factors in use
  (``λ2·k2``, ``λ3·k3``: the schedule stays as it is, :meth:`autopilot.pipeline.ControlPipeline.set_gain_target`);
* the loops a changed gain enters (``LOOPS_OF``) are built at every delay of the run's range
  ``[d − spread, d, d + spread]`` (:meth:`autopilot.core.schedule.ScheduleRequest.delays`);
* each must be stable (spectral radius < 1) and keep a gain margin (the factor on its own gain, λ3 for the
  rate loops, λ2 for the velocity loops, :data:`autopilot.core.stability.GAIN_OF`) of at least what the run
  requires: ``min(2, the smallest margin those loops have now)``, and never less than 1. So a run that holds
  the schedule's margin of 2 (:data:`autopilot.core.schedule.MIN_GAIN_MARGIN`) keeps it, and a run already
  below it (the paper's gains with ``gain_schedule = off``, Table 3) may not lose more; lowering a gain that
  only raises the margins is always accepted;
* a refusal names the gain to lower (or raise) and the value that passes: the boundary on the segment from
  the gains in use to the candidate, by bisection (:meth:`GainCheck.check`).

The attitude feedback is part of the rate loops here (``LoopGains.attitude_gain``: the law's), so a change of
``NNB_ATT_KR`` / ``NNB_ATT_KP`` or ν_k is checked where it acts. The PID has no model here (its gains get the
range check only).

Cost, measured on this machine (2 shared cores; paper-helix, :func:`autopilot.params.store.context_of` then
``ParamStore.validate``): 1–25 ms per request, the current margins (computed once per :class:`GainCheck`) and a
refusal's suggestion (10 bisection steps) included, at 0 ms of delay (one delay) and at 20 ± 10 ms (three). A
PARAM_SET is rare; the caller may run it between cycles (at 100 Hz it can overrun one cycle) or beside the
schedule's worker.

Pure: no clock, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from autopilot.core.schedule import MIN_GAIN_MARGIN, ScheduleRequest
from autopilot.core.stability import GAIN_OF, LoopGains, gain_margin, loop_radius

__all__ = ["GainCheck", "CheckResult", "LOOPS_OF", "GAINS"]

GAINS = ("lambda1", "lambda2", "lambda3", "rho1", "nu_k", "attitude_gain")
"""The :class:`~autopilot.core.stability.LoopGains` fields a live parameter may change."""

LOOPS_OF = {
    "lambda1": ("surge", "heave"),
    "lambda2": ("surge", "heave", "sway"),
    "lambda3": ("rate p", "rate q", "rate r", "sway"),
    "rho1": ("sway",),
    "nu_k": ("rate p", "rate q", "sway"),
    "attitude_gain": ("rate p", "rate q"),
}
"""The loops each gain enters (the models of :mod:`autopilot.core.stability`)."""


@dataclass(frozen=True)
class CheckResult:
    ok: bool
    reason: str = ""
    #: the changed value that passes, on the segment from the value in use to the candidate (None: none found)
    suggestion: float | None = None
    loop: str = ""  #: the first loop that failed
    in_use_fails: bool = False  #: the gains in use fail the same loops (lower them first)


class GainCheck:
    """See the module docstring.

    Parameters
    ----------
    request : the run's :class:`~autopilot.core.schedule.ScheduleRequest` (``pipeline.schedule_request(d,
        spread)``: timing, filter, command-filter form; its ``gains`` are the nominal gains in use).
    gain_scale : ``(k2, k3)`` the schedule flies (``pipeline.gain_target``).
    attitude_gain : the law's ``(k_φ, k_θ)`` in use (the pipeline's ``loop_gains`` leaves it out).
    min_gain_margin : what a run holding it must keep.
    """

    def __init__(self, request: ScheduleRequest, gain_scale: tuple[float, float] = (1.0, 1.0),
                 attitude_gain: tuple[float, float] = (0.0, 0.0), min_gain_margin: float = MIN_GAIN_MARGIN):
        self.request = request
        self.gain_scale = (float(gain_scale[0]), float(gain_scale[1]))
        self.nominal = replace(request.gains, attitude_gain=tuple(float(k) for k in attitude_gain))
        self.min_gain_margin = float(min_gain_margin)
        self._now: dict[str, float] = {}  # loop → smallest gain margin over the delays, at the gains in use

    # ------------------------------------------------------------------ pieces

    def flown(self, nominal: LoopGains) -> LoopGains:
        k2, k3 = self.gain_scale
        return replace(nominal, lambda2=nominal.lambda2 * k2, lambda3=nominal.lambda3 * k3)

    def _timings(self):
        return [replace(self.request.timing, delay_s=d) for d in self.request.delays()]

    def _radius(self, loop: str, g: LoopGains, timing) -> float:
        r = self.request
        return loop_radius(loop, g, timing, r.filter, r.command_filter)

    def margin_now(self, loop: str) -> float:
        """The smallest gain margin of ``loop`` over the delay range at the gains in use (cached)."""
        if loop not in self._now:
            g = self.flown(self.nominal)
            r = self.request
            worst = math.inf
            for t in self._timings():
                if self._radius(loop, g, t) >= 1.0:
                    worst = 0.0
                    break
                worst = min(worst, gain_margin(loop, g, t, r.filter, r.command_filter, max_factor=10.0, iters=8))
            self._now[loop] = worst
        return self._now[loop]

    def required(self, loop: str) -> float:
        return max(1.0, min(self.min_gain_margin, self.margin_now(loop)))

    def _fails(self, g_nominal: LoopGains, loops: tuple[str, ...]) -> tuple[str, str] | None:
        """(loop, why) of the first loop that is unstable or below its required margin, else None."""
        g = self.flown(g_nominal)
        closed = g.closed_loops(loops)
        for t in self._timings():
            for loop in closed:
                d_ms = 1e3 * t.delay_s
                if self._radius(loop, g, t) >= 1.0:
                    return loop, f"{loop} loop unstable at {d_ms:.1f} ms of loop delay"
                need = self.required(loop)
                if need > 1.0:
                    name = GAIN_OF[loop]
                    g2 = replace(g, **{name: getattr(g, name) * need})
                    if self._radius(loop, g2, t) >= 1.0:
                        return loop, (f"{loop} loop gain margin below {need:.2g} at {d_ms:.1f} ms of loop delay")
        return None

    # ------------------------------------------------------------------ the check

    def check(self, changes: dict[str, float | tuple[float, float]], iters: int = 10) -> CheckResult:
        """Check the gains in use with ``changes`` (:data:`GAINS` → the candidate nominal value).

        On a refusal with one changed gain, ``suggestion`` is the value closest to the candidate, between the
        value in use and it, that passes (``iters`` bisection steps; the value in use must pass, else None)."""
        unknown = set(changes) - set(GAINS)
        if unknown:
            raise ValueError(f"not a checked gain: {', '.join(sorted(unknown))}")
        loops: tuple[str, ...] = ()
        for name in changes:
            loops += tuple(lp for lp in LOOPS_OF[name] if lp not in loops)
        cand = replace(self.nominal, **changes)
        bad = self._fails(cand, loops)
        if bad is None:
            return CheckResult(True)
        loop, why = bad
        suggestion = None
        in_use_fails = self._fails(self.nominal, loops) is not None
        if len(changes) == 1 and not in_use_fails:
            (name, new), = changes.items()
            old = getattr(self.nominal, name)
            lo, hi = 0.0, 1.0  # fractions of the way from old to new: lo passes, hi fails

            def at(s: float):
                if isinstance(new, tuple):
                    return tuple(a + (b - a) * s for a, b in zip(old, new))
                return old + (new - old) * s

            for _ in range(iters):
                mid = 0.5 * (lo + hi)
                if self._fails(replace(self.nominal, **{name: at(mid)}), loops) is None:
                    lo = mid
                else:
                    hi = mid
            suggestion = at(lo)
        return CheckResult(False, why, suggestion, loop, in_use_fails)
