"""The offline simulator on the compiled kernels (``simulate(..., engine="fast")``).

Built exactly as the reference run is (:func:`autopilot.sim.offline.simulate`: the same
:class:`~autopilot.pipeline.ControlPipeline` and :func:`~hil_plant.physics.build.build_plant`, so the same initial
weights, gains after the schedule, trim and generator), then every object's state is packed into the arrays of
its kernel and the whole run is one call of :func:`autopilot.sim.fast_loop.run_loop`. What is not in a compiled
kernel is computed before the loop: the reference the law tracks, η_d, η̇_d, η̈_d at each period (and at ``t +``
the predictor's lead: it does not depend on the state, only on the first measurement, which engages the approach
blend), the path for the true error, and the sensors' standard normals, drawn from the plant's generator in one
block (the same numbers as the reference draws per period: numpy's Generator, checked in the tests).

What the fast engine covers (:func:`unsupported` says why not, and ``engine="auto"`` then runs the reference):
the NN laws (mlnn, slnn-s, slnn-l) with every option of their configuration, the cascaded PID (pid:
:mod:`autopilot.core.kernels.pid`, its limits from the authority the pipeline set), the filters (TD, Kalman, none; the
model-propagated velocity), ideal actuators or thrusters through the allocation with limits (up to 12 thrusters)
with or without lag compensation, the three anti-windup modes, the delay predictor, the command delay, the
scenario's path with or without the approach blend, the gain schedule (fixed for the run, as offline). Not: a
guidance object or a hook (a ground station's commands), ``record`` of anything but the simulator's logs.

Agreement with the reference (measured, ``tests/test_fast_sim.py``): the kernels differ from the reference by
summation order only (numpy's BLAS against loops in index order), about 1e-12 relative per step; over a closed
loop those differences grow with the loop's own sensitivity, so runs are compared on their metrics with a stated
tolerance, and short runs step by step.
"""
from __future__ import annotations

import time

import numpy as np

from autopilot.core.law import NNBacksteppingLaw
from autopilot.core.pid import CascadedPID

ENGINES = ("auto", "reference", "fast")


def unsupported(pipe, guidance=None, hook=None, actuators: str = "ideal", plant=None) -> str | None:
    """Why the fast engine cannot run this pipeline and plant (None when it can)."""
    if guidance is not None or hook is not None:
        return "a guidance object or a hook (Python called every period): the reference engine"
    if not isinstance(pipe.law, (NNBacksteppingLaw, CascadedPID)):
        return (f"controller {getattr(pipe.law, 'name', type(pipe.law).__name__)!r}: only the NN laws and the "
                "cascaded PID are compiled")
    if isinstance(pipe.law, CascadedPID) and pipe.anti_windup == "compensate":  # the pipeline makes it "freeze"
        return "the PID with anti-windup 'compensate' (it takes no wrench error)"
    if pipe.reference != "scenario":
        return f"reference {pipe.reference!r}: only the scenario's path is precomputed"
    from autopilot.core.kernels.filter import unsupported as filter_unsupported

    why = filter_unsupported(pipe.filter.cfg)
    if why:
        return why
    if pipe.allocator is not None:
        from mixers.kernels import unsupported as alloc_unsupported

        why = alloc_unsupported(pipe.allocator)
        if why:
            return why
    if plant is not None:
        from hil_plant.physics.kernels import bank_params, dist_params

        try:  # the builders refuse what the kernels do not have (another disturbance, another curve class)
            dist_params(plant.dist)
            if plant.bank is not None:
                bank_params(plant.bank)
        except NotImplementedError as exc:
            return str(exc)
    if getattr(pipe.law, "gain_scale", None) is not None and tuple(pipe.law.gain_scale) != tuple(pipe.gain_target):
        return "a gain schedule ramping during the run"
    return None


def _reference_arrays(pipe, n: int, dt: float, eta1_0: np.ndarray, R0: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(ref (n, 3, 3), path (n, 3))``: what the law tracks at each period (η_d, η̇_d, η̈_d at ``t`` plus the
    predictor's lead), engaged as the pipeline's first step engages it; the scenario's path at ``t``."""
    t = np.arange(n) * dt
    pipe._engage(0.0, eta1_0, None, R0)  # the first period's engage (approach blend from the first measurement)
    path = pipe.path.samples(t)[0] if hasattr(pipe.path, "samples") else np.array([pipe.path(x)[0] for x in t])
    lead = pipe._lead if pipe.predictor is not None else 0.0
    ref = np.empty((n, 3, 3))
    if pipe.ref is pipe.path and hasattr(pipe.path, "samples"):
        e, d, a = pipe.path.samples(t + lead)
        ref[:, 0], ref[:, 1], ref[:, 2] = e, d, a
    else:
        for k in range(n):
            e, d, a = pipe.ref(k * dt + lead)
            ref[k, 0], ref[k, 1], ref[k, 2] = e, d, a
    return ref, path


def run_fast(pipe, plant, sc, n_steps: int, dt: float, lag: int, record: bool, diverge_m: float):
    """The run on the kernels: ``(arrays, diverged_at_s, weights_within_bounds, wall_s)`` as the reference
    loop of :func:`autopilot.sim.offline.simulate` would give them."""
    from autopilot.core.kernels.actuator import LP_ROWS, lag_params
    from autopilot.core.kernels.filter import accel_params, filter_params, filter_state
    from autopilot.core.kernels.predictor import predictor_arrays
    from autopilot.sim.fast_loop import (AW_COMPENSATE, AW_FREEZE, AW_NONE, C_AW, C_CTRL, C_DIST, C_IDEAL, C_LAG,
                                         C_N, C_NOISE, C_PARTIAL, C_PRED, C_PROP, C_RECORD, C_SIZE, C_SUB, CTRL_LAW,
                                         CTRL_PID, REC_FIELDS, REC_OFF, REC_SIZE, run_loop)
    from hil_plant.physics.fast import FastPlant
    from hil_plant.physics.kernels import MEAS_SIZE, measure
    from mixers.kernels import allocator_params

    t0 = time.perf_counter()
    fpl = FastPlant.from_plant(plant)
    noisy = not fpl.noise_is_zero
    z = plant.rng.standard_normal((n_steps, 12)) if noisy else np.zeros((1, 12))
    meas = np.zeros(MEAS_SIZE)
    x = np.array(plant.x, float)
    if measure(x, fpl.noise, z[0] if noisy else np.zeros(12), meas) == 0:
        ref, path = _reference_arrays(pipe, n_steps, dt, meas[0:3].copy(), meas[3:12].reshape(3, 3).copy())
    else:  # the first measurement already fails: the loop stops at once
        ref, path = np.zeros((n_steps, 3, 3)), np.zeros((n_steps, 3))
    if isinstance(pipe.law, CascadedPID):  # its limits are set (set_authority in the pipeline's constructor)
        from autopilot.core.kernels.pid import pack_params, pack_state

        ctrl, law_p, law_s = CTRL_PID, pack_params(pipe.law), pack_state(pipe.law)
        within = pipe.law.weights_within_bounds  # the PID has no weights: True, as the reference reports
    else:
        from autopilot.core.fast_law import FastNNLaw

        law = FastNNLaw.from_reference(pipe.law)
        ctrl, law_p, law_s, within = CTRL_LAW, law.params, law.state, law.weights_within_bounds
    ideal = pipe.allocator is None
    nth = 0 if ideal else pipe.n_thrusters
    cfg = np.zeros(C_SIZE, np.int64)
    cfg[C_N] = n_steps
    cfg[C_SUB] = int(sc.plant_substeps)
    cfg[C_IDEAL] = int(ideal)
    cfg[C_LAG] = int(pipe.lag is not None)
    cfg[C_AW] = {"compensate": AW_COMPENSATE, "freeze": AW_FREEZE, "none": AW_NONE}[pipe.anti_windup]
    cfg[C_PROP] = int(pipe._propagate_velocity)
    cfg[C_PRED] = int(pipe.predictor is not None)
    cfg[C_PARTIAL] = int(pipe.predictor is not None and pipe.predictor.partial_s > 0.0)
    cfg[C_NOISE] = int(noisy)
    cfg[C_RECORD] = int(record)
    cfg[C_DIST] = int(record and plant.dist is not None)
    cfg[C_CTRL] = ctrl
    one = np.zeros(max(nth, 1))
    alp = allocator_params(pipe.allocator) if not ideal else np.zeros(1)
    lp = lag_params(pipe.lag) if pipe.lag is not None else np.zeros((LP_ROWS, max(nth, 1)))
    f_hat = np.array(pipe.lag.f_hat, float) if pipe.lag is not None else one.copy()
    if pipe.lag is not None:
        m_period = np.asarray(pipe.lag.mean_factors(dt), float)
        m_full = np.asarray(getattr(pipe, "_m_full", m_period), float)
        m_tail = np.asarray(getattr(pipe, "_m_tail", m_period), float)
    else:
        m_full = m_tail = m_period = one.copy()
    if pipe.predictor is not None:
        pred_rb, pred_steps, pred_queue, pred_head = predictor_arrays(pipe.predictor)
    else:
        pred_rb, pred_steps, pred_queue, pred_head = np.zeros(27), np.zeros(0), np.zeros((0, 2, 5)), np.zeros(1, np.int64)
    fp, fs = filter_params(pipe.filter), filter_state(pipe.filter)
    ap = accel_params(pipe._M, pipe._W, pipe._d_lin, pipe._d_quad)
    e_norms = np.zeros((n_steps, 3))
    pos_err = np.zeros(n_steps)
    wrench_log = np.zeros((n_steps, 5))
    thrust_log = np.zeros((n_steps, max(nth, 1)))
    sat_log = np.zeros(n_steps, np.bool_)
    rec = np.zeros((n_steps if record else 1, REC_SIZE))
    ring = np.zeros((lag, max(nth, 1)))
    filled, div_k, _reason = run_loop(
        cfg, float(dt), float(diverge_m), x, z, ref, path,
        fpl.noise, fpl.rb, fpl.dist, fpl.trig, fpl.bp, fpl.bs, fpl.work, ring, np.zeros(2),
        fp, fs, ap, law_p, law_s, alp, lp, f_hat, m_full, m_tail, m_period,
        pred_rb, pred_steps, pred_queue, pred_head,
        e_norms, pos_err, wrench_log, thrust_log, sat_log, rec)
    wall = time.perf_counter() - t0
    diverged = None if div_k < 0 else div_k * dt
    n = filled if diverged is not None else n_steps
    arrays = {"t": (np.arange(n_steps) * dt)[:n], "e_norms": e_norms[:n], "pos_err": pos_err[:n],
              "wrench": wrench_log[:n]}
    if not ideal:
        arrays["thrust"] = thrust_log[:n, :nth]
        arrays["saturated_any"] = sat_log[:n]
    if record:
        for name, w in REC_FIELDS:
            o = REC_OFF[name]
            arrays[name] = rec[:n, o:o + w]
    return arrays, diverged, within(), wall


def warm_up() -> float:
    """Compile (or load from the disk cache) the fast loop once: a 0.1 s run of paper-helix with thrusters and
    of bluerov-helix; returns the wall time (s). The first call in a fresh process pays numba's start-up."""
    from autopilot.sim.offline import simulate

    t0 = time.perf_counter()
    for sc, act in (("paper-helix", "ideal"), ("bluerov-helix", "thrusters")):
        simulate(sc, "mlnn", duration_s=0.1, record=False, actuators=act, engine="fast")
    return time.perf_counter() - t0


__all__ = ["ENGINES", "unsupported", "run_fast", "warm_up"]
