"""The loops' stability margins a candidate must keep: the gate before any simulation.

A tune flies its candidates with the configured gains as they are: the pipeline's gain schedule
(:mod:`autopilot.core.schedule`) would otherwise lower λ2, λ3 of any set that does not keep a gain margin of 2
(``MIN_GAIN_MARGIN``) in every loop at the loop delay and its spread, and the search would score gains that are
not flown. So a candidate passes only if every loop of :mod:`autopilot.core.stability` (the rate loops, surge,
heave, and sway through the yaw rate; a passive DOF's rate loop left out) is stable at each delay of
``[d − spread, d, d + spread]``, the predictor at its horizon, with its gain (``GAIN_OF``: λ3 or λ2) and with its
gain × the margin: the schedule's own test (``schedule._holds``), made here through the analysis' public
:func:`~autopilot.core.stability.loop_radius`. One exception to the schedule's model: the loops are analysed with
the law's roll/pitch attitude feedback (``LawConfig.attitude_gain``), which the pipeline's
``ControlPipeline.loop_gains`` leaves out; it costs the rate loops a little margin (law.py), so the gate is the
stricter of the two.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from autopilot.core.schedule import MIN_GAIN_MARGIN
from autopilot.core.stability import GAIN_OF, analyse, loop_radius
from autopilot.tune.context import LoopContext
from autopilot.tune.gains import Gains

__all__ = ["MarginCheck", "check_margins", "loop_margins"]


@dataclass(frozen=True)
class MarginCheck:
    """The gate's verdict: ``ok``, and if not, the first loop that fails and why (``reason``)."""

    ok: bool
    loop: str | None = None
    delay_s: float | None = None
    reason: str = ""


def check_margins(ctx: LoopContext, g: Gains, margin: float = MIN_GAIN_MARGIN,
                  loops: tuple[str, ...] | None = None) -> MarginCheck:
    """Every closed loop (of ``loops``, default all) stable with its gain and with its gain × ``margin`` at every
    delay of the context's range (module docstring); stops at the first failure."""
    lg = ctx.loop_gains(g)
    for loop in lg.closed_loops(loops):
        name = GAIN_OF[loop]
        lg2 = replace(lg, **{name: getattr(lg, name) * margin})
        for d in ctx.delays():
            t = replace(ctx.timing, delay_s=d)
            r = loop_radius(loop, lg, t, ctx.filter, ctx.command_filter)
            if r >= 1.0:
                return MarginCheck(False, loop, d, f"{loop} unstable at {1e3 * d:.1f} ms (radius {r:.3f})")
            r2 = loop_radius(loop, lg2, t, ctx.filter, ctx.command_filter)
            if r2 >= 1.0:
                return MarginCheck(False, loop, d, f"{loop}: gain margin below {margin:g} at {1e3 * d:.1f} ms "
                                                   f"({name} × {margin:g}: radius {r2:.3f})")
    return MarginCheck(True)


def loop_margins(ctx: LoopContext, g: Gains) -> dict[str, dict]:
    """Each closed loop's radius, gain margin and delay margin at the centre delay
    (:func:`autopilot.core.stability.analyse`), for the report: ``{loop: {radius, gain_margin, delay_margin_s,
    gain}}`` (an infinite margin as None)."""
    out = {}
    for r in analyse(ctx.loop_gains(g), ctx.timing, ctx.filter, ctx.command_filter):
        out[r.loop] = {"radius": r.radius, "gain_margin": None if r.gain_margin == float("inf") else r.gain_margin,
                       "delay_margin_s": None if r.delay_margin_s == float("inf") else r.delay_margin_s,
                       "gain": r.gain}
    return out
