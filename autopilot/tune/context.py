"""What the loops of a tune are: the vehicle's model, the period, the thrusters' lag, the delay and the filter.

:func:`loop_context` takes them from the pipeline a campaign case builds (:class:`autopilot.pipeline.ControlPipeline`:
its ``loop_gains`` and ``schedule_request``, the one definition of what the stability analysis is told), with the
law's roll/pitch attitude feedback added (:mod:`autopilot.tune.margins` says why). :meth:`LoopContext.loop_gains`
puts a candidate's λ1, λ2, λ3 and ρ1 in.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace

from auv.config import Scenario, Vehicle
from autopilot.core.estimator import FilterConfig
from autopilot.core.stability import LoopGains, LoopTiming
from autopilot.tune.gains import Gains

__all__ = ["LoopContext", "loop_context"]


@dataclass(frozen=True)
class LoopContext:
    """The loops a candidate is judged in (SI).

    Attributes
    ----------
    base : the law's model and the scenario's gains as :class:`~autopilot.core.stability.LoopGains` (M, I, path
        speed, damping, ν bandwidth, attitude feedback, passive DOFs).
    timing : period, loop delay (the centre), the slowest thruster's lag (0 with ideal actuators), the predictor's
        horizon and whether the lag is compensated.
    filter : the measurement filter; ``command_filter``: the law's command-filtered form.
    spread_s : half-width of the delay range the margins must hold over.
    configured : the gains the scenario flies (its ``[controller]`` tables over the shipped ``LawConfig``).
    """

    base: LoopGains
    timing: LoopTiming
    filter: FilterConfig
    command_filter: bool = True
    spread_s: float = 0.0
    configured: Gains | None = None

    def loop_gains(self, g: Gains) -> LoopGains:
        return replace(self.base, lambda1=float(g.lambda1), lambda2=float(g.lambda2), lambda3=float(g.lambda3),
                       rho1=float(g.rho1))

    def delays(self) -> tuple[float, ...]:
        """``d − spread, d, d + spread`` (the negative end at 0), sorted, without repeats."""
        d, s = self.timing.delay_s, max(0.0, self.spread_s)
        return tuple(sorted({max(0.0, d - s), d, d + s}))

    @property
    def dt(self) -> float:
        return self.timing.dt


def loop_context(scenario: Scenario, vehicle: Vehicle, controller: str = "mlnn", rate_hz: float | None = None,
                 delay_s: float | None = None, spread_s: float = 0.0, actuators: str = "thrusters") -> LoopContext:
    """The loops of ``controller`` flying ``vehicle`` on ``scenario`` (its gains, filter and path speed).

    Parameters
    ----------
    rate_hz : the control rate (default: the scenario's).
    delay_s : the loop delay (s; default: the scenario's plant command delay, as the offline simulator flies it:
        whole periods). The predictor is at this delay when the scenario's ``delay_compensation_s`` is ``auto``,
        else at the scenario's fixed horizon.
    spread_s : the delay range's half-width.
    actuators : ``thrusters`` (the lag of the vehicle file's slowest thruster, compensated as the scenario says)
        or ``ideal`` (no lag).
    """
    from autopilot.pipeline import ControlPipeline  # the pipeline is the definition of the loops' inputs

    rate = float(rate_hz or scenario.rate_hz)
    dt = 1.0 / rate
    d = float(scenario.plant_command_delay_s if delay_s is None else delay_s)
    sc = dataclasses.replace(scenario, gain_schedule="off")  # nothing computed at construction
    pipe = ControlPipeline(vehicle, sc, controller, dt, actuators=actuators, loop_delay_s=d)
    req = pipe.schedule_request(d, spread_s)
    cfg = pipe.law.cfg
    att = tuple(float(k) for k in getattr(cfg, "attitude_gain", (0.0, 0.0)))
    base = replace(req.gains, attitude_gain=att)
    configured = Gains(lambda1=cfg.lambda1, lambda2=cfg.lambda2, lambda3=cfg.lambda3, rho1=cfg.rho[0],
                       rho_rest=(float(cfg.rho[1]), float(cfg.rho[2])))
    return LoopContext(base=base, timing=req.timing, filter=req.filter, command_filter=req.command_filter,
                       spread_s=float(spread_s), configured=configured)
