"""Offline simulation: controller and plant in one process on a simulated clock.

This wires the pure pieces together exactly as the live loop does (measure →
filter → law → actuators → plant), without any I/O, so the results are
reproducible bit for bit from (scenario, vehicle, controller, rate, seed).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from auv.config import Scenario, Vehicle, load_scenario, load_vehicle
from autopilot.pipeline import ControlPipeline
from autopilot.report import DIVERGE_POS_ERR_M, run_summary
from hil_plant.physics.build import build_plant
from hil_plant.physics.dynamics import rk4_step
from hil_plant.physics.sensors import measure

_RUNAWAY = (ValueError, ZeroDivisionError, OverflowError, FloatingPointError)
"""What a runaway plant state raises in the sensor model or the integrator (counted as divergence)."""

__all__ = ["simulate", "SimResult"]


@dataclass
class SimResult:
    """Per-step arrays (one row per control period) and the summary metrics."""

    scenario: str
    controller: str
    rate_hz: float
    duration_s: float
    arrays: dict[str, np.ndarray]
    weights_within_bounds: bool
    diverged_at_s: float | None
    wall_s: float
    actuators: str = "ideal"
    extra: dict = field(default_factory=dict)
    engine: str = "reference"  # what ran: "reference" or "fast" (autopilot.sim.fast)

    def summary(self) -> dict:
        """The run's summary (:func:`autopilot.report.run_summary` of the arrays), plus ``extra``."""
        a = self.arrays
        out = run_summary(
            scenario=self.scenario, controller=self.controller, rate_hz=self.rate_hz, duration_s=self.duration_s,
            wall_s=self.wall_s, weights_within_bounds=self.weights_within_bounds, actuators=self.actuators,
            e_norms=a["e_norms"], wrench=a["wrench"], t_s=a["t"], pos_err_m=a["pos_err"],
            diverged_at_s=self.diverged_at_s, saturated_any=a.get("saturated_any"), thrust_N=a.get("thrust"),
        )
        out.update(self.extra)
        return out


def simulate(
    scenario: str | Scenario,
    controller: str = "mlnn",
    vehicle: str | Vehicle | None = None,
    rate_hz: float | None = None,
    duration_s: float | None = None,
    progress: Callable[[float, float], None] | None = None,
    record: bool = True,
    actuators: str = "ideal",
    lag_compensation: bool = True,
    anti_windup: str = "compensate",
    thrust_scale: float = 1.0,
    guidance=None,
    hook: Callable[[float, np.ndarray, ControlPipeline], None] | None = None,
    plant_vehicle: Vehicle | None = None,
    engine: str = "auto",
) -> SimResult:
    """Run one closed-loop simulation.

    Parameters
    ----------
    scenario, vehicle : name, path or loaded config (vehicle defaults to the scenario's).
    controller : ``mlnn``, ``slnn-s``, ``slnn-l`` or ``pid``.
    rate_hz, duration_s : override the scenario's.
    progress : called as ``progress(t, duration)`` about 100 times.
    record : keep the full per-step arrays (False keeps only what the metrics need).
    actuators : ``ideal`` (the paper's: the plant gets the law's wrench) or ``thrusters``
        (mixer → per-thruster thrust → the plant's thrusters: curve, limits, lag).
    lag_compensation, anti_windup, thrust_scale : see :class:`autopilot.pipeline.ControlPipeline`
        (``thrust_scale`` < 1 limits what the controller commands, as for a first dive).
    guidance : a guidance object (:mod:`autopilot.guidance`) to fly instead of the scenario's path
        (the pipeline's ``reference = "guidance"``); the true error is then measured to its reference.
    hook : called as ``hook(t, x, pipeline)`` before each period (true state ``x``), e.g. to change
        the guidance's target mid-run as a ground station would.
    plant_vehicle : the plant's vehicle (model mismatch as an object, e.g. a campaign's perturbed copy of
        ``vehicle``); default the scenario's ``[plant] vehicle`` or ``vehicle``.
    engine : ``reference`` (this module's loop, the definition), ``fast`` (the compiled kernels,
        :mod:`autopilot.sim.fast`; an error naming why when it does not cover the run) or ``auto`` (fast when it
        covers the run, else the reference). ``SimResult.engine`` says which ran.
    """
    from autopilot.sim.fast import ENGINES

    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)} (got {engine!r})")
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    veh = vehicle if isinstance(vehicle, Vehicle) else load_vehicle(vehicle or sc.vehicle)
    rate = float(rate_hz or sc.rate_hz)
    dur = float(duration_s or sc.duration_s)
    dt = 1.0 / rate
    n_steps = int(round(dur * rate))
    # Transport delay of thruster commands: the plant applies the command sent `lag` periods ago. The
    # simulator knows it exactly: it is the loop delay a measured one would be (delay_compensation_s = auto).
    lag = int(round(sc.plant_command_delay_s / dt))
    pipe = ControlPipeline(veh, sc, controller, dt, actuators=actuators, lag_compensation=lag_compensation,
                           anti_windup=anti_windup, thrust_scale=thrust_scale, loop_delay_s=lag * dt,
                           reference="scenario" if guidance is None else "guidance", guidance=guidance)
    plant = build_plant(sc, veh, rate, thrusters=actuators == "thrusters", plant_vehicle=plant_vehicle)
    pp, bank, dist, noise, rng, x = plant.params, plant.bank, plant.dist, plant.noise, plant.rng, plant.x
    if bank is not None and sc.initial.thrusters == "trim":
        pipe.set_thrust_state(bank.thrust_N)  # the plant starts trimmed: tell the lag model
    if engine != "reference":
        from autopilot.sim.fast import run_fast, unsupported

        why = unsupported(pipe, guidance, hook, actuators, plant)
        if why is not None and engine == "fast":
            raise ValueError(f"engine 'fast' does not cover this run: {why}")
        if why is None:
            arrays, diverged, within, wall = run_fast(pipe, plant, sc, n_steps, dt, lag, record, DIVERGE_POS_ERR_M)
            if progress is not None:  # one call ran the whole run
                progress(dur if diverged is None else diverged, dur)
            return SimResult(scenario=sc.name, controller=controller, rate_hz=rate, duration_s=dur, arrays=arrays,
                             weights_within_bounds=within, diverged_at_s=diverged, wall_s=wall, actuators=actuators,
                             engine="fast")
    sub = sc.plant_substeps
    hdt = dt / sub
    pending: list[np.ndarray] = []

    t_arr = np.arange(n_steps) * dt
    e_norms = np.zeros((n_steps, 3))
    pos_err = np.zeros(n_steps)
    wrench_log = np.zeros((n_steps, 5))
    rec: dict[str, np.ndarray] = {}
    if bank is not None:
        rec["thrust"] = thrust_log = np.zeros((n_steps, len(bank.thrusters)))
        rec["saturated_any"] = saturated_log = np.zeros(n_steps, bool)
    if record:
        for key, width in (("eta1", 3), ("eta_d", 3), ("eta1_meas", 3), ("eta1_filt", 3), ("v1", 3), ("v1_meas", 3),
                           ("v1_filt", 3), ("v2", 3), ("v2_meas", 3), ("v2_filt", 3), ("e1", 3), ("e2", 3), ("e3", 3),
                           ("f1", 3), ("f1_hat", 3), ("f2", 3), ("f2_hat", 3), ("norms", 4), ("achieved", 5)):
            rec[key] = np.zeros((n_steps, width))
    diverged = None
    every = max(1, n_steps // 100)
    isfinite = math.isfinite
    diverge_m = DIVERGE_POS_ERR_M
    t0 = time.perf_counter()
    filled = 0  # rows of the log written
    for k in range(n_steps):
        t = k * dt
        try:
            m = measure(x, noise, rng)
        except _RUNAWAY:  # a state that broke the sensor model (e.g. a zero quaternion): diverged
            diverged = t
            break
        if hook is not None:
            hook(t, x, pipe)
        out = pipe.step(t, m.eta1, m.R, m.v1, m.v2)
        if out.fault is not None:  # non-finite state or law output: the run has diverged
            diverged = t
            break
        diag, wrench, eta_d = out.diag, out.wrench, out.ref.eta_d
        e_norms[k, 0] = math.sqrt(float(diag.e1 @ diag.e1))
        e_norms[k, 1] = math.sqrt(float(diag.e2 @ diag.e2))
        e_norms[k, 2] = math.sqrt(float(diag.e3 @ diag.e3))
        dp = x[0:3] - pipe.path(t)[0]  # true error to the path (not to the approach blend)
        pos_err[k] = pe = math.sqrt(float(dp @ dp))
        wrench_log[k] = wrench
        if bank is not None:
            thrust_log[k] = bank.thrust_N
            saturated_log[k] = bool(out.saturated.any())
        if record:
            est = out.est
            rec["eta1"][k] = x[0:3]; rec["eta_d"][k] = eta_d  # the reference the law tracked
            rec["eta1_meas"][k] = m.eta1; rec["eta1_filt"][k] = est.eta1
            rec["v1"][k] = x[7:10]; rec["v1_meas"][k] = m.v1; rec["v1_filt"][k] = est.v1
            rec["v2"][k] = x[10:13]; rec["v2_meas"][k] = m.v2; rec["v2_filt"][k] = est.v2
            rec["e1"][k] = diag.e1; rec["e2"][k] = diag.e2; rec["e3"][k] = diag.e3
            rec["achieved"][k] = out.achieved
            if dist is not None:
                d1, d2 = dist(x[7:10], x[10:13], t)
                rec["f1"][k] = d1; rec["f2"][k] = d2
            if hasattr(diag, "f1_hat"):
                rec["f1_hat"][k] = diag.f1_hat; rec["f2_hat"][k] = diag.f2_hat
                rec["norms"][k] = (diag.w1_norm, diag.v1_norm, diag.w2_norm, diag.v2_norm)
        filled = k + 1
        # Plain floats (the plant takes any 6-sequence): cheaper than numpy on 5 elements.
        wl = wrench.tolist()
        if not (all(map(isfinite, wl)) and pe < diverge_m):
            diverged = t
            break
        try:
            if bank is None:
                w6 = (wl[0], 0.0, wl[1], wl[2], wl[3], wl[4])  # no sway actuation
                for j in range(sub):
                    x = rk4_step(x, w6, t + j * hdt, hdt, pp, dist)
            else:
                pending.append(out.thrust_N)
                if len(pending) > lag:
                    bank.set_thrust(pending.pop(0))
                for j in range(sub):
                    x = rk4_step(x, bank.step(hdt), t + j * hdt, hdt, pp, dist)
        except _RUNAWAY:  # the integrator itself failed on a runaway state
            diverged = t
            break
        if progress is not None and k % every == 0:
            progress(t, dur)
    wall = time.perf_counter() - t0
    n = filled if diverged is not None else n_steps
    arrays = {"t": t_arr[:n], "e_norms": e_norms[:n], "pos_err": pos_err[:n], "wrench": wrench_log[:n]}
    arrays.update({key: v[:n] for key, v in rec.items()})
    return SimResult(
        scenario=sc.name, controller=controller, rate_hz=rate, duration_s=dur, arrays=arrays,
        weights_within_bounds=pipe.law.weights_within_bounds(), diverged_at_s=diverged, wall_s=wall,
        actuators=actuators,
    )
