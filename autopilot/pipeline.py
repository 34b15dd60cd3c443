"""The control pipeline: filter → reference → law → mixer, one call per control period.

Pure (no clock, no I/O): the offline simulator, the live MAVLink/CAN loop and
replay all call :meth:`ControlPipeline.step` with a measurement and the time.

Anti-windup: when the previous period's allocation saturated (some commanded
wrench could not be produced, ``‖unallocated‖`` above a small tolerance), NN
adaptation is frozen for this period (``adapt=False``; the 1-period delay keeps
the law and the mixer separate). The PID's integrators freeze the same way.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.config import Scenario, Vehicle
from autopilot.core.controllers import make_controller
from autopilot.core.estimator import FilterConfig, StateFilter
from autopilot.core.law import VehicleModel
from autopilot.core.types import RefSample, StateEstimate
from autopilot.reference import Helix
from mixers import Allocator

SATURATION_TOL = 1e-6
"""Unallocated wrench (N or N·m, any component) above which a period counts as saturated."""


def reference_of(sc: Scenario) -> Helix:
    r = sc.reference
    return Helix(radius_m=r.radius_m, omega_radps=r.omega_radps, direction=r.direction,
                 climb_mps=r.climb_mps, centre_ned_m=r.centre_ned_m)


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
    fault: str | None = None  # "nonfinite_input" / "nonfinite_output": neutral output


class ControlPipeline:
    """Explicit state: filter, law (NN weights, ν), the previous saturation flag."""

    def __init__(self, vehicle: Vehicle, scenario: Scenario, controller: str, dt: float,
                 actuators: str = "thrusters", thrust_scale: float = 1.0):
        if actuators not in ("ideal", "thrusters"):
            raise ValueError(f"actuators must be 'ideal' or 'thrusters' (got {actuators!r})")
        self.dt = dt
        self.vehicle = vehicle
        self.ref = reference_of(scenario)
        self.filter = StateFilter(FilterConfig(**scenario.filter), dt)
        self.law = make_controller(controller, model_of(vehicle), dt, scenario.controller,
                                   source=scenario.source, seed=scenario.seed)
        self.allocator = Allocator(vehicle.thrusters, limit_scale=thrust_scale) if actuators == "thrusters" else None
        self.saturated_prev = False
        self.n_thrusters = len(vehicle.thrusters)

    def neutral(self) -> np.ndarray:
        return np.zeros(self.n_thrusters)

    def step(self, t: float, eta1: np.ndarray, R: np.ndarray, v1: np.ndarray, v2: np.ndarray) -> PipelineOutput:
        """One period at time ``t`` (s) with a measurement (η1 NED m, R body→NED, v1 m/s, v2 rad/s body)."""
        eta_d, deta_d, ddeta_d = self.ref(t)
        ref = RefSample(eta_d, deta_d, ddeta_d)
        if not (np.isfinite(eta1).all() and np.isfinite(R).all() and np.isfinite(v1).all() and np.isfinite(v2).all()):
            return self._neutral_output(ref, "nonfinite_input")
        est = self.filter.step(eta1, R, v1, v2)
        adapt = not self.saturated_prev
        wrench, diag = self.law.step(est, ref, adapt=adapt)
        if not np.isfinite(wrench).all():
            return self._neutral_output(ref, "nonfinite_output", est, diag)
        if self.allocator is None:
            return PipelineOutput(wrench, wrench.copy(), None, None, adapt, ref, est, diag)
        res = self.allocator.allocate(wrench)
        self.saturated_prev = bool(np.max(np.abs(res.unallocated)) > SATURATION_TOL)
        return PipelineOutput(wrench, np.array(res.achieved), np.array(res.thrust_N), np.array(res.saturated),
                              adapt, ref, est, diag)

    def _neutral_output(self, ref, fault, est=None, diag=None) -> PipelineOutput:
        z = np.zeros(5)
        thrust = None if self.allocator is None else self.neutral()
        sat = None if self.allocator is None else np.zeros(self.n_thrusters, bool)
        return PipelineOutput(z, z.copy(), thrust, sat, False, ref, est, diag, fault)
