"""The control pipeline: filter → reference → law → mixer, one call per control period.

Pure (no clock, no I/O): the offline simulator, the live MAVLink/CAN loop and
replay all call :meth:`ControlPipeline.step` with a measurement and the time.

Anti-windup (``anti_windup``):

* ``compensate`` (default): the achieved − commanded wrench of the previous
  period (allocation limits, and lag-compensation clipping through the thrust
  model) goes back to the law, whose command-filtered form adapts on compensated
  errors (see :mod:`autopilot.core.law`); needs ``command_filter = true``,
  otherwise it behaves as ``freeze``;
* ``freeze``: when the previous period saturated (``‖unallocated‖`` above a small
  tolerance, or a clipped lag-compensated command), NN adaptation (or the PID's
  integrators) is frozen for this period;
* ``none``: adapt always (to show what the others prevent).

Thruster lag: with ``lag_compensation`` (default on; off with the argument or the scenario's ``[controller]
lag_compensation = false``) the per-thruster thrust goes through
:class:`~autopilot.core.actuator.LagCompensator` (deadbeat inverse of the first-order lag declared in the
vehicle file; ``[controller] lag_inverse`` κ < 1 a softer inverse) before it is sent; without it the stability
analysis and the schedule take the lag as it is.

Loop delay (``[controller] delay_compensation_s``: a number ``d``, or ``auto``, the default): the filtered
state goes through :class:`~autopilot.core.predictor.StatePredictor` (the state ``d`` ahead, integrated over
the wrenches already sent; ``d`` need not be a whole number of periods) and the reference is taken at
``t + d``, so the law computes the command for the moment it will act. ``auto``: ``d`` is the loop delay the
caller knows (``loop_delay_s``: the offline simulator's plant delay; the runner's measurement,
:meth:`ControlPipeline.set_delay_compensation`). The FIFO gets, per command, the wrench the lag model says it
delivers on average over its period and over the last fraction of one (the thrust ramps behind the lag; the
allocation's with ideal actuators or without lag compensation; zeros for a neutral output). ``est`` in the
output is then the predicted state. With ``d = 0`` nothing changes.

Gain schedule (``[controller] gain_schedule``, ``auto`` by default, NN laws only): λ2 and λ3 are flown at the
largest fraction of their configured values that keeps a gain margin of 2 in every loop at the loop delay and
its spread (:mod:`autopilot.core.schedule`), computed at construction for ``loop_delay_s`` and changed by the
runner as its measurement changes (:meth:`ControlPipeline.set_gain_target`: lower at once, higher at 10 % of
the configured gain per second). ``off``: the configured gains as they are (the paper's, for Table 3).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv.config import Scenario, Vehicle
from autopilot.core.actuator import LagCompensator
from autopilot.core.controllers import make_controller
from autopilot.core.estimator import FilterConfig, StateFilter
from autopilot.core.law import VehicleModel
from autopilot.core.predictor import StatePredictor
from autopilot.core.types import RefSample, StateEstimate
from autopilot.core.schedule import ScheduleRequest
from autopilot.core.stability import LoopGains, LoopTiming
from autopilot.guidance.approach import ApproachBlend
from autopilot.guidance.station import LOITER_RADIUS_M, LOITER_SPEED_MPS, Shifted, Station, loiter_through
from auv.path import reference_of
from mixers.allocation import Allocator
from mixers.geometry import PASSIVE_ROW

REFERENCES = ("scenario", "hold", "station", "path-at-engage", "guidance")
"""What the law tracks: ``scenario``: the scenario's path as written (HIL plant, paper); ``hold``: a slow
loiter circle through the pose at the first engage (the default on a real vehicle:
:func:`autopilot.guidance.station.loiter_through`); ``station``: the position at the first engage (the
vehicle keeps it but spins in place, see :mod:`autopilot.guidance.station`); ``path-at-engage``: the
scenario's path moved so that it starts where the loop engaged (with the runner's ``ref_origin = "start"``);
``guidance``: a guidance object's (the modes HOLD / GUIDED / AUTO of :mod:`autopilot.guidance`): it is engaged
with the vehicle's state (``engage(t, η1, v_ned, yaw)``, also after a FAILSAFE), evaluated as the reference
(``guidance(t)``), and told the measured position once per period (``update(t, η1)``, whose events, e.g. a
waypoint reached, collect in :attr:`ControlPipeline.guidance_events` for the caller to drain)."""
REENGAGE_MIN_M = 1e-3
"""A re-engage blends from any distance above this (m; below it the blend is the path itself)."""
REENGAGE_SPEED_MPS = 0.35
"""The blend's added speed on a re-engage when the scenario has no approach guidance (m/s)."""
REENGAGE_ACCEL_MPS2 = 0.1
"""The order of the acceleration a re-engage's blend adds (m/s²): it starts with the vehicle's velocity."""
ENGINES = ("reference", "fast")
"""How :class:`ControlPipeline` computes: the readable reference classes, or their compiled kernels (the law, the
filter, the allocation; ``fast``: :meth:`ControlPipeline._compile_parts`)."""
SATURATION_TOL = 1e-6
"""Unallocated wrench (N or N·m, any component) above which a period counts as saturated."""


def model_of(veh: Vehicle) -> VehicleModel:
    return VehicleModel(M=veh.M, I=veh.I, net_weight_N=veh.net_weight_N, passive_dofs=veh.passive_dofs)


@dataclass
class PipelineOutput:
    """What one period produces (body FRD, SI)."""

    wrench: np.ndarray  # (5,) commanded by the law [T_x, T_z, τ_x, τ_y, τ_z]
    achieved: np.ndarray  # (5,) what the allocation can produce (= wrench with ideal actuators)
    thrust_N: np.ndarray | None  # (n,) per-thruster thrust, None with ideal actuators
    saturated: np.ndarray | None  # (n,) bool
    adapted: bool  # NN adaptation ran this period
    ref: RefSample
    est: StateEstimate
    diag: object
    fault: str | None = None  # "nonfinite_input" / "nonfinite_output" / "law_exception": neutral output


def _all_finite(*arrays) -> bool:
    """``np.isfinite(a).all()`` for every array, on Python floats (cheaper on a few entries)."""
    for a in arrays:
        if not all(map(math.isfinite, (a if type(a) is np.ndarray else np.asarray(a)).ravel().tolist())):
            return False
    return True


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same products and differences (so the same numbers) without its
    axis handling (30 µs of the 60 a period spent in expected_accel_ned)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _max_abs(values: list) -> float:
    """``max |v|``; NaN if an entry is NaN (as numpy's max)."""
    m = 0.0
    for v in values:
        a = abs(v)
        if a > m:
            m = a
        elif a != a:
            return a
    return m


class ControlPipeline:
    """Explicit state: filter, law (NN weights, ν), the previous saturation flag."""

    def __init__(self, vehicle: Vehicle, scenario: Scenario, controller: str, dt: float,
                 actuators: str = "thrusters", thrust_scale: float = 1.0, lag_compensation: bool = True,
                 anti_windup: str = "compensate", loop_delay_s: float = 0.0, loop_delay_spread_s: float = 0.0,
                 horizon_s: float | None = None, check_gains: bool = False, reference: str = "scenario",
                 loiter: tuple[float, float] = (LOITER_RADIUS_M, LOITER_SPEED_MPS), guidance=None,
                 engine: str = "reference"):
        if anti_windup not in ("compensate", "freeze", "none"):
            raise ValueError(f"anti_windup must be compensate, freeze or none (got {anti_windup!r})")
        self.anti_windup = anti_windup
        if actuators not in ("ideal", "thrusters"):
            raise ValueError(f"actuators must be 'ideal' or 'thrusters' (got {actuators!r})")
        self.dt = dt
        self.vehicle = vehicle
        if reference not in REFERENCES:
            raise ValueError(f"reference must be one of {', '.join(REFERENCES)} (got {reference!r})")
        self.reference = reference
        self.loiter = (float(loiter[0]), float(loiter[1]))
        if (reference == "guidance") != (guidance is not None):
            raise ValueError("reference 'guidance' needs a guidance object, and a guidance object needs it")
        self.guidance = guidance
        self.guidance_events: list = []
        if guidance is not None:
            self.path = guidance
        elif reference == "station":
            self.path = Station((math.nan,) * 3)
        elif reference == "hold":  # a placeholder of the loiter's speed (the schedule's linearisation)
            self.path = loiter_through((0.0, 0.0, 0.0), 0.0, 0.0, *self.loiter)
        else:
            self.path = reference_of(scenario)
        self.ref = self.path
        self._approach = (scenario.approach_speed_mps, scenario.approach_min_m) if scenario.approach else None
        self._engaged = False
        self._anchored = reference in ("scenario", "guidance")  # hold / path-at-engage: anchored at the first engage
        self.reengagements = 0
        self.filter = StateFilter(FilterConfig(**scenario.filter), dt)
        self.law = make_controller(controller, model_of(vehicle), dt, scenario.controller,
                                   source=scenario.source, seed=scenario.seed)
        passive_rows = [PASSIVE_ROW[d] for d in vehicle.passive_dofs]  # no thrust on a passive axis
        self.allocator = (Allocator(vehicle.thrusters, limit_scale=thrust_scale, passive=passive_rows)
                          if actuators == "thrusters" else None)
        if self.allocator is not None and hasattr(self.law, "set_authority"):  # the PID's limits from the thrusters
            from autopilot.core.pid import wrench_authority

            th = vehicle.thrusters
            lo = -thrust_scale * np.array([t.max_reverse_N for t in th])
            up = thrust_scale * np.array([t.max_forward_N for t in th])
            trim = np.clip(self.allocator.P @ np.array([0.0, -vehicle.net_weight_N, 0.0, 0.0, 0.0]), lo, up)
            self.law.set_authority(wrench_authority(self.allocator.P, lo, up, trim))
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)} (got {engine!r})")
        self.engine = engine
        self.compiled: list[str] = []  # the parts on their compiled kernels (engine "fast")
        if engine == "fast":
            self._compile_parts()
        self.saturated_prev = False
        self.wrench_error_prev = np.zeros(5)
        self.n_thrusters = len(vehicle.thrusters)
        cf = getattr(getattr(self.law, "cfg", None), "command_filter", False)
        if anti_windup == "compensate" and not cf:
            self.anti_windup = "freeze"
        self.lag = None
        if self.allocator is not None and lag_compensation and scenario.lag_compensation:
            th = vehicle.thrusters
            self.lag = LagCompensator(np.array([t.time_constant_s for t in th]), dt,
                                      -thrust_scale * np.array([t.max_reverse_N for t in th]),
                                      thrust_scale * np.array([t.max_forward_N for t in th]),
                                      kappa=scenario.lag_inverse)
        self.scenario = scenario
        self.delay_auto = scenario.delay_compensation_auto
        self.predictor = None
        self._lead = 0.0
        self._sent: list = []  # (f0, f̂) of the last commands (the lag model's thrust before and after), newest last
        m = model_of(vehicle)
        self._M = np.array(m.M, float)
        self._W = float(m.net_weight_N)
        self._d_lin = np.array(vehicle.linear_damping[:3], float)
        self._d_quad = np.array(vehicle.quadratic_damping[:3], float)
        self._force_prev = np.zeros(2)  # [T_x, T_z] (N, body) the last command delivers over its period
        self._m_period = None  # the lag's mean factors over a period (made on first use)
        self._propagate_velocity = self.filter.cfg.velocity_between_fixes == "model"
        self.assumed_delay = (float(loop_delay_s), float(loop_delay_spread_s))  #: what the gains were set for
        if horizon_s is None:
            horizon_s = loop_delay_s
        self.set_delay_compensation(horizon_s if self.delay_auto else scenario.delay_compensation_s)
        self.schedule_mode = scenario.gain_schedule if hasattr(self.law, "set_gain_scale") else "off"
        self.gain_target = (1.0, 1.0)
        self.schedule_result = None
        if hasattr(self.law, "set_gain_scale") and (self.schedule_mode == "auto" or check_gains):
            from autopilot.timing.gains import cached_schedule  # disk cache: not in the pure path

            res = cached_schedule(self.schedule_request(loop_delay_s, loop_delay_spread_s, self.delay_compensation_s))
            self.schedule_result = res
            if self.schedule_mode == "auto":
                self.set_gain_target(res.k2, res.k3, ramp=False)

    def _compile_parts(self) -> None:
        """``engine = "fast"``: the law, the filter and the allocation on their compiled kernels (the same numbers
        to ~1e-12 relative: tests/test_fast_law.py, test_fast_filter.py, test_fast_allocation.py), each built from
        the reference object just made; a part the kernels do not cover stays the reference (``compiled`` says
        which are). numba is imported here only."""
        from autopilot.core.law import NNBacksteppingLaw

        if isinstance(self.law, NNBacksteppingLaw):
            from autopilot.core.fast_law import FastNNLaw

            name = getattr(self.law, "name", None)
            self.law = FastNNLaw.from_reference(self.law)
            if name is not None:
                self.law.name = name
            self.compiled.append("law")
        from autopilot.core.kernels.filter import unsupported as filter_unsupported

        if filter_unsupported(self.filter.cfg) is None:
            from autopilot.core.fast_filter import FastStateFilter

            self.filter = FastStateFilter.from_reference(self.filter)
            self.compiled.append("filter")
        if self.allocator is not None:
            from mixers.kernels import unsupported as alloc_unsupported

            if alloc_unsupported(self.allocator) is None:
                from mixers.fast_allocation import FastAllocator

                self.allocator = FastAllocator.from_allocator(self.allocator)
                self.compiled.append("allocation")
        self._warm_compiled()

    def _warm_compiled(self) -> None:
        """One call of each compiled part on throwaway copies, now: numba loads its cache (or compiles) on a
        kernel's first call, 0.5-1 s in a fresh process, which must not be the live loop's first period (measured:
        a 163 ms first-cycle delay made the schedule cut λ2 to 27 % until the measurement converged)."""
        import copy

        est = StateEstimate(eta1=np.zeros(3), R=np.eye(3), v1=np.zeros(3), v2=np.zeros(3))
        if "law" in self.compiled:
            copy.deepcopy(self.law).step(est, RefSample(np.zeros(3), np.zeros(3), np.zeros(3)), adapt=True,
                                         wrench_error=np.zeros(5))
        if "filter" in self.compiled:
            copy.deepcopy(self.filter).step(est.eta1, est.R, est.v1, est.v2, accel_ned=None)
        if "allocation" in self.compiled:
            self.allocator.allocate(np.zeros(5))  # stateless

    # ------------------------------------------------------------------ timing and gains

    def set_delay_compensation(self, delay_s: float) -> None:
        """Predict the state over ``delay_s`` (s; 0 = off) from the next period on, from the commands already
        in flight (the predictor's FIFO is refilled from the last ones sent)."""
        delay_s = max(0.0, float(delay_s))
        self.delay_compensation_s = delay_s
        pred = StatePredictor.for_delay(model_of(self.vehicle), self.dt, delay_s) if delay_s > 0.0 else None
        if pred is not None and pred.n == 0:
            pred = None
        self.predictor = pred
        self._lead = 0.0 if pred is None else pred.delay_s
        if pred is None:
            return
        if self.lag is not None:  # what each command delivers behind the lag, over a period and its tail
            self._m_full = self.lag.mean_factors(self.dt)
            self._m_tail = self.lag.mean_factors(pred.partial_s or self.dt)
        if self.allocator is not None and self._sent:
            pred.reset(self.allocator.B @ self._sent[-1][1])
            for f0, f1 in self._sent[-pred.n:]:
                self._push(f0, f1)

    def _push(self, f0: np.ndarray, f1: np.ndarray) -> None:
        df = f1 - f0
        B = self.allocator.B
        self.predictor.push(B @ (f0 + df * self._m_full), B @ (f0 + df * self._m_tail))

    def loop_gains(self) -> LoopGains:
        """What the stability analysis needs of the vehicle and the law (the configured gains)."""
        c = self.law.cfg
        U = float(self.path.speed_mps()) if hasattr(self.path, "speed_mps") else 0.0
        lin = tuple(self.vehicle.linear_damping)
        quad = tuple(self.vehicle.quadratic_damping)
        damping = tuple(l + (q * U if i == 0 else 0.0) for i, (l, q) in enumerate(zip(lin, quad)))
        return LoopGains(M=tuple(self.vehicle.M), I=tuple(self.vehicle.I), lambda1=c.lambda1, lambda2=c.lambda2,
                         lambda3=c.lambda3, rho1=c.rho[0], nu_k=c.nu_k, speed_mps=U, damping=damping,
                         passive_dofs=tuple(self.vehicle.passive_dofs))

    def schedule_request(self, delay_s: float, spread_s: float = 0.0,
                         predictor_s: float | None = None) -> ScheduleRequest:
        """The schedule for a loop delay of ``delay_s`` ± ``spread_s`` (s), with the predictor at ``predictor_s``
        (default: what ``delay_compensation_s = auto`` would set, ``delay_s``; else the fixed horizon)."""
        if predictor_s is None:
            predictor_s = delay_s if self.delay_auto else self.scenario.delay_compensation_s
        lag = max((t.time_constant_s for t in self.vehicle.thrusters), default=0.0) if self.allocator else 0.0
        timing = LoopTiming(dt=self.dt, delay_s=float(delay_s), lag_s=lag, predictor_s=float(predictor_s),
                            lag_compensation=self.lag is not None,
                            lag_inverse=self.lag.kappa if self.lag is not None else 1.0)
        return ScheduleRequest(self.loop_gains(), timing, self.filter.cfg, spread_s=float(spread_s),
                               command_filter=bool(self.law.cfg.command_filter),
                               late_s=float(self.scenario.late_sample_s))

    def set_gain_target(self, k2: float, k3: float, ramp: bool = True) -> None:
        """Fly λ2·k2, λ3·k3: at once when lower (or ``ramp`` is False), else at 10 % of the gain per second."""
        self.gain_target = (float(k2), float(k3))
        if not ramp:
            self.law.set_gain_scale(k2, k3)

    def _ramp_gains(self) -> None:
        now = getattr(self.law, "gain_scale", None)
        if now is None or now == self.gain_target:
            return
        up = 0.1 * self.dt
        k = tuple(t if t <= n else min(t, n + up) for n, t in zip(now, self.gain_target))
        self.law.set_gain_scale(*k)

    def set_thrust_state(self, thrust_N: np.ndarray) -> None:
        """Tell the lag model what the thrusters produce now (0 after disarm/failsafe, trim at a flying start)."""
        if self.lag is not None:
            self.lag.f_hat = np.asarray(thrust_N, float).copy()
        if self.predictor is not None and self.allocator is not None:
            self.predictor.reset(self.allocator.B @ np.asarray(thrust_N, float))

    def neutral(self) -> np.ndarray:
        return np.zeros(self.n_thrusters)

    def step(self, t: float, eta1: np.ndarray, R: np.ndarray, v1: np.ndarray, v2: np.ndarray) -> PipelineOutput:
        """One period at time ``t`` (s) with a measurement (η1 NED m, R body→NED, v1 m/s, v2 rad/s body).

        The first finite measurement engages the guidance: off the path, the
        reference blends from the vehicle's position onto it (``ApproachBlend``).
        """
        g = self.guidance
        if not self._engaged and np.isfinite(eta1).all():
            moving = self.reengagements or self.reference != "scenario"
            self._engage(t, eta1, np.asarray(R, float) @ np.asarray(v1, float) if moving else None, R)
        if g is not None and self._engaged and np.isfinite(eta1).all():
            self.guidance_events.extend(g.update(t, eta1))
        eta_d, deta_d, ddeta_d = self.ref(t) if self.predictor is None else self.ref(t + self._lead)
        ref = RefSample(eta_d, deta_d, ddeta_d)
        if not _all_finite(eta1, R, v1, v2):
            return self._neutral_output(ref, "nonfinite_input")
        self._ramp_gains()
        try:
            accel = self.expected_accel_ned(R, v1, v2) if self._propagate_velocity else None
            est = self.filter.step(eta1, R, v1, v2, accel_ned=accel)
            if self.predictor is not None:
                est = self.predictor.predict(est)
            if self.anti_windup == "compensate":
                adapt = True
                wrench, diag = self.law.step(est, ref, adapt=True, wrench_error=self.wrench_error_prev)
            else:
                adapt = self.anti_windup == "none" or not self.saturated_prev
                wrench, diag = self.law.step(est, ref, adapt=adapt)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            # A numerical failure inside the filter or the law (e.g. a singular Θ D² Θᵀ, or a value
            # that overflowed): neutral output and a fault flag, never an exception in the loop.
            return self._neutral_output(ref, "law_exception")
        if not _all_finite(wrench):
            return self._neutral_output(ref, "nonfinite_output", est, diag)
        if self.allocator is None:
            if self.predictor is not None:
                self.predictor.push(wrench)
            return PipelineOutput(wrench, wrench.copy(), None, None, adapt, ref, est, diag)
        res = self.allocator.allocate(wrench)
        sat = _max_abs(res.unallocated.tolist()) > SATURATION_TOL
        if self.lag is not None:
            f0 = self.lag.f_hat
            thrust, limited = self.lag.step(res.thrust_N)
            self._sent.append((f0, self.lag.f_hat))
            if len(self._sent) > 64:
                del self._sent[:-32]
            saturated = res.saturated | limited
            sat = sat or any(limited.tolist())
            achieved = self.allocator.B @ self.lag.f_hat  # what the modelled thrusters deliver
        else:  # writable copies of the allocator's read-only arrays
            thrust, saturated, achieved = np.array(res.thrust_N), np.array(res.saturated), np.array(res.achieved)
        if self.predictor is not None:
            if self.lag is not None:  # the thrust ramps from f0 to f̂ over the period: its mean, not its end
                self._push(f0, self.lag.f_hat)
            else:
                self.predictor.push(achieved)
        self.saturated_prev = sat
        self.wrench_error_prev = achieved - wrench
        if self._propagate_velocity:  # only expected_accel_ned reads it
            if self.lag is not None:
                if self._m_period is None:
                    self._m_period = self.lag.mean_factors(self.dt)
                self._force_prev = (self.allocator.B @ (f0 + (self.lag.f_hat - f0) * self._m_period))[:2]
            else:
                self._force_prev = np.array(achieved[:2], float)
        return PipelineOutput(wrench, achieved, thrust, saturated, adapt, ref, est, diag)

    def _engage(self, t: float, eta1: np.ndarray, v_ned: np.ndarray | None = None, R: np.ndarray | None = None) -> None:
        """The guidance from this measurement on: anchor the reference at the first engage (``hold``: the
        point; ``path-at-engage``: the path moved there), then the approach blend onto it. A re-engage (after
        :meth:`reengage`) always blends, from any distance (a step in η_d is a step in the command)."""
        self._engaged = True
        if self.guidance is not None:  # the guidance anchors and blends itself (first engage and re-engage)
            yaw = 0.0 if R is None else math.atan2(float(R[1, 0]), float(R[0, 0]))
            self.guidance.engage(t, np.asarray(eta1, float), np.zeros(3) if v_ned is None else v_ned, yaw)
            return
        if not self._anchored:
            self._anchored = True
            p = tuple(float(v) for v in eta1)
            if self.reference == "station":
                self.path = Station(p)
            elif self.reference == "hold":
                yaw = 0.0 if R is None else math.atan2(float(R[1, 0]), float(R[0, 0]))
                self.path = loiter_through(p, yaw, t, *self.loiter)
            else:
                self.path = Shifted.starting_at(self.path, p)
        if self.reengagements or self.reference != "scenario":  # from the vehicle's state, C²
            speed = self._approach[0] if self._approach is not None else REENGAGE_SPEED_MPS
            self.ref = ApproachBlend.engage_moving(self.path, t, eta1, np.zeros(3) if v_ned is None else v_ned,
                                                   speed, REENGAGE_ACCEL_MPS2, REENGAGE_MIN_M)
        elif self._approach is not None:
            self.ref = ApproachBlend.engage(self.path, t, eta1, *self._approach)

    @property
    def engaged(self) -> bool:
        """The reference is engaged (a finite measurement was seen since the start or the last re-engage)."""
        return self._engaged

    def use_guidance(self, guidance, t: float) -> None:
        """From period ``t`` on, track ``guidance`` (a ground station asked for HOLD, GUIDED or AUTO on a run that
        flew another reference): it is engaged from the CURRENT REFERENCE's position and velocity (not the
        vehicle's), so η_d and η̇_d do not jump; η̈_d restarts from the blend's (zero at its start). Before the
        first engage it only replaces the reference (the engage then starts it from the vehicle's state)."""
        if guidance is self.guidance:
            return
        self.guidance, self.reference = guidance, "guidance"
        if self._engaged:
            p, v, _ = self.ref(t)
            yaw = math.atan2(float(v[1]), float(v[0])) if float(np.hypot(v[0], v[1])) > 1e-6 else 0.0
            guidance.engage(t, np.asarray(p, float), np.asarray(v, float), yaw)
        self.path = self.ref = guidance
        self._anchored = True

    def reengage(self) -> None:
        """Start clean after a FAILSAFE (the runner calls this when the loop goes ACTIVE again).

        Reset: the state filter (a new one: no stale position, velocity or bias), the law's signals (the
        command filter ν and the compensating filters ξ2, ξ3, as at the first engage), the anti-windup
        memory, the commands in flight (the lag model and the predictor start from the thrust the runner
        sets, zero after neutral). The next measurement re-engages the approach blend from the current pose
        onto the reference (the path, or the held point). Kept: the NN weights (what the law has learnt of
        the vehicle and its disturbances; bounded by the projection and the σ-leakage, so they cannot be
        what runs away) and the gain schedule's state.
        """
        self.filter = type(self.filter)(self.filter.cfg, self.dt)  # the reference's or the compiled one, new
        reset = getattr(self.law, "reset_signals", None)
        if reset is not None:
            reset()
        self.saturated_prev = False
        self.wrench_error_prev = np.zeros(5)
        self._force_prev = np.zeros(2)
        self._sent.clear()
        self._engaged = False
        self.reengagements += 1

    def expected_accel_ned(self, R: np.ndarray, v1: np.ndarray, v2: np.ndarray) -> np.ndarray:
        """The NED acceleration (m/s²) the nominal model expects of the vehicle over the period: the thrust the
        last command delivers (its mean behind the lag), the net weight, the vehicle file's damping, with the
        rigid body's Coriolis terms (``M v̇1 = −S(v2) M v1 + F``, ``d/dt (R v1) = R (v̇1 + v2 × v1)``). The filter
        propagates the velocity with it between position samples (:mod:`autopilot.core.estimator`)."""
        R = np.asarray(R, float)
        v1 = np.asarray(v1, float)
        v2 = np.asarray(v2, float)
        F = np.array([self._force_prev[0], 0.0, self._force_prev[1]]) + self._W * R[2]
        F -= (self._d_lin + self._d_quad * np.abs(v1)) * v1
        v1dot = (F - _cross(v2, self._M * v1)) / self._M
        return R @ (v1dot + _cross(v2, v1))

    def _neutral_output(self, ref, fault, est=None, diag=None) -> PipelineOutput:
        z = np.zeros(5)
        thrust = None if self.allocator is None else self.neutral()
        sat = None if self.allocator is None else np.zeros(self.n_thrusters, bool)
        if self.predictor is not None:
            self.predictor.push(z)  # what is sent: nothing
        self._force_prev = np.zeros(2)
        return PipelineOutput(z, z.copy(), thrust, sat, False, ref, est, diag, fault)
