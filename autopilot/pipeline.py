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

Thruster lag: with ``lag_compensation`` (default on) the per-thruster thrust goes
through :class:`~autopilot.core.actuator.LagCompensator` (deadbeat inverse of the
first-order lag declared in the vehicle file) before it is sent.

Command delay (``[controller] delay_compensation_s`` = ``d``, default 0 = off):
the filtered state goes through :class:`~autopilot.core.predictor.StatePredictor`
(the state ``d`` ahead, integrated over the wrenches already sent; ``d`` need not be
a whole number of periods) and the reference is taken at ``t + d``, so the law
computes the command for the moment it will act. The FIFO gets ``achieved``, the wrench the thrusters deliver at the end
of the period (the lag model's thrust; the allocation's with ideal actuators or
without lag compensation; zeros for a neutral output), held over the period.
``est`` in the output is then the predicted state. Off, nothing changes.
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
from autopilot.guidance.approach import ApproachBlend
from auv.path import reference_of
from mixers.allocation import Allocator

SATURATION_TOL = 1e-6
"""Unallocated wrench (N or N·m, any component) above which a period counts as saturated."""


def model_of(veh: Vehicle) -> VehicleModel:
    return VehicleModel(M=veh.M, I=veh.I, net_weight_N=veh.net_weight_N)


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
                 anti_windup: str = "compensate"):
        if anti_windup not in ("compensate", "freeze", "none"):
            raise ValueError(f"anti_windup must be compensate, freeze or none (got {anti_windup!r})")
        self.anti_windup = anti_windup
        if actuators not in ("ideal", "thrusters"):
            raise ValueError(f"actuators must be 'ideal' or 'thrusters' (got {actuators!r})")
        self.dt = dt
        self.vehicle = vehicle
        self.path = reference_of(scenario)
        self.ref = self.path
        self._approach = (scenario.approach_speed_mps, scenario.approach_min_m) if scenario.approach else None
        self._engaged = False
        self.filter = StateFilter(FilterConfig(**scenario.filter), dt)
        self.law = make_controller(controller, model_of(vehicle), dt, scenario.controller,
                                   source=scenario.source, seed=scenario.seed)
        self.allocator = Allocator(vehicle.thrusters, limit_scale=thrust_scale) if actuators == "thrusters" else None
        self.saturated_prev = False
        self.wrench_error_prev = np.zeros(5)
        self.n_thrusters = len(vehicle.thrusters)
        cf = getattr(getattr(self.law, "cfg", None), "command_filter", False)
        if anti_windup == "compensate" and not cf:
            self.anti_windup = "freeze"
        self.lag = None
        if self.allocator is not None and lag_compensation:
            th = vehicle.thrusters
            self.lag = LagCompensator(np.array([t.time_constant_s for t in th]), dt,
                                      -thrust_scale * np.array([t.max_reverse_N for t in th]),
                                      thrust_scale * np.array([t.max_forward_N for t in th]))
        self.predictor = None
        self._lead = 0.0
        if scenario.delay_compensation_s > 0.0:
            self.predictor = StatePredictor.for_delay(model_of(vehicle), dt, scenario.delay_compensation_s)
            self._lead = self.predictor.delay_s
            if self.predictor.n == 0:
                self.predictor = None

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
        if not self._engaged and np.isfinite(eta1).all():
            self._engaged = True
            if self._approach is not None:
                self.ref = ApproachBlend.engage(self.path, t, eta1, *self._approach)
        eta_d, deta_d, ddeta_d = self.ref(t) if self.predictor is None else self.ref(t + self._lead)
        ref = RefSample(eta_d, deta_d, ddeta_d)
        if not _all_finite(eta1, R, v1, v2):
            return self._neutral_output(ref, "nonfinite_input")
        try:
            est = self.filter.step(eta1, R, v1, v2)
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
            thrust, limited = self.lag.step(res.thrust_N)
            saturated = res.saturated | limited
            sat = sat or any(limited.tolist())
            achieved = self.allocator.B @ self.lag.f_hat  # what the modelled thrusters deliver
        else:  # writable copies of the allocator's read-only arrays
            thrust, saturated, achieved = np.array(res.thrust_N), np.array(res.saturated), np.array(res.achieved)
        if self.predictor is not None:
            self.predictor.push(achieved)
        self.saturated_prev = sat
        self.wrench_error_prev = achieved - wrench
        return PipelineOutput(wrench, achieved, thrust, saturated, adapt, ref, est, diag)

    def _neutral_output(self, ref, fault, est=None, diag=None) -> PipelineOutput:
        z = np.zeros(5)
        thrust = None if self.allocator is None else self.neutral()
        sat = None if self.allocator is None else np.zeros(self.n_thrusters, bool)
        if self.predictor is not None:
            self.predictor.push(z)  # what is sent: nothing
        return PipelineOutput(z, z.copy(), thrust, sat, False, ref, est, diag, fault)
