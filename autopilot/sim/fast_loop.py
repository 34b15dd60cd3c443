"""The offline simulator's period loop compiled: one ``njit`` call runs a whole run.

:func:`run_loop` is :func:`autopilot.sim.offline.simulate`'s loop with :meth:`autopilot.pipeline.ControlPipeline.step`
inlined, for what the fast engine covers (:func:`autopilot.sim.fast.unsupported`), step for step in the same
order: the sensors (the plant's kernel with the reference's noise stream), the model-propagated velocity's
expected acceleration, the filter, the delay predictor, the law, the allocation, the lag compensation, the
anti-windup memory, the logs, the divergence checks, the command delay and the plant's substeps. Each piece is
the compiled kernel of its module, tested against that module's reference; the reference loop stays the
definition and :mod:`tests.test_fast_sim` holds the two runs to each other.

Integer settings ``cfg`` (int64): :data:`C_N` periods, :data:`C_SUB` plant substeps, :data:`C_IDEAL` 1 for ideal
actuators, :data:`C_LAG` 1 with lag compensation, :data:`C_AW` anti-windup (0 compensate, 1 freeze, 2 none),
:data:`C_PROP` 1 for the model-propagated velocity, :data:`C_PRED` 1 with the predictor, :data:`C_PARTIAL` 1 when
its delay has a fraction of a period, :data:`C_NOISE` 1 when the sensors draw noise, :data:`C_RECORD` 1 to fill
the full logs, :data:`C_DIST` 1 to log the disturbance, :data:`C_CTRL` the controller: :data:`CTRL_LAW` the NN law
(``P``, ``S`` of :mod:`autopilot.core.kernels.law`, :func:`law_step`) or :data:`CTRL_PID` the cascaded PID (``P``,
``S`` of :mod:`autopilot.core.kernels.pid`, :func:`pid_step`; as the pipeline calls it: no wrench error, ``adapt``
False after a saturated period unless the anti-windup is ``none``; its diagnostics have no NN fields, so the logs'
``f1_hat``, ``f2_hat`` and ``norms`` stay 0, as the reference loop leaves them).

Returns ``(filled, diverged, reason)``: the periods logged, the period at which the run diverged (−1: it did
not), and why (:data:`REASON_*`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.core.kernels.actuator import lag_step
from autopilot.core.kernels.filter import OUT_ETA1, OUT_V1, OUT_V2, expected_accel_ned, filter_step
from autopilot.core.kernels.law import D_E1, D_E2, D_E3, D_F1, D_F2, D_V1N, D_V2N, D_W1N, D_W2N, law_step
from autopilot.core.kernels.pid import PD_E1, PD_SIZE, pid_step
from autopilot.core.kernels.predictor import predict, predictor_push
from hil_plant.physics.kernels import measure, plant_period, plant_period_delayed, table2_forces, PERIOD_IDEAL
from mixers.kernels import AL_OFF_B, allocate

C_N, C_SUB, C_IDEAL, C_LAG, C_AW, C_PROP, C_PRED, C_PARTIAL, C_NOISE, C_RECORD, C_DIST, C_CTRL = range(12)
C_SIZE = 12
AW_COMPENSATE, AW_FREEZE, AW_NONE = 0, 1, 2
CTRL_LAW, CTRL_PID = 0, 1
REASON_NONE, REASON_SENSOR, REASON_FAULT, REASON_POSITION, REASON_PREDICTOR = 0, 1, 2, 3, 4

# Rows of the full log ``rec`` (n, REC_SIZE), in the simulator's names (autopilot.sim.offline).
REC_FIELDS = (("eta1", 3), ("eta_d", 3), ("eta1_meas", 3), ("eta1_filt", 3), ("v1", 3), ("v1_meas", 3),
              ("v1_filt", 3), ("v2", 3), ("v2_meas", 3), ("v2_filt", 3), ("e1", 3), ("e2", 3), ("e3", 3),
              ("f1", 3), ("f1_hat", 3), ("f2", 3), ("f2_hat", 3), ("norms", 4), ("achieved", 5))
REC_OFF = {}
_o = 0
for _name, _w in REC_FIELDS:
    REC_OFF[_name] = _o
    _o += _w
REC_SIZE = _o
(R_ETA1, R_ETAD, R_ETA1M, R_ETA1F, R_V1, R_V1M, R_V1F, R_V2, R_V2M, R_V2F, R_E1, R_E2, R_E3, R_F1, R_F1H, R_F2,
 R_F2H, R_NORMS, R_ACH) = (REC_OFF[n] for n, _ in REC_FIELDS)
del _o, _name, _w

SATURATION_TOL = 1e-6  # autopilot.pipeline.SATURATION_TOL (the test checks they are the same)


@njit(cache=True)
def _finite(a, n):
    for i in range(n):
        if not math.isfinite(a[i]):
            return False
    return True


@njit(cache=True)
def _matvec_b(alp, n, f, out):
    """``B f`` (5,) with ``B`` the allocator's controlled rows (row-major in ``alp``), summed in index order."""
    ob = int(alp[AL_OFF_B])
    for r in range(5):
        acc = 0.0
        for i in range(n):
            acc += alp[ob + r * n + i] * f[i]
        out[r] = acc


@njit(cache=True)
def run_loop(cfg, dt, diverge_m, x, z, ref, path,
             noise, rb, dist, trig, bp, bs, work, ring, ring_state,
             fp, fs, ap, P, S, alp, lp, f_hat, m_full, m_tail, m_period,
             pred_rb, pred_steps, pred_queue, pred_head,
             e_norms, pos_err, wrench_log, thrust_log, sat_log, rec):
    n_steps = cfg[C_N]
    sub = cfg[C_SUB]
    ideal = cfg[C_IDEAL] == 1
    lag_on = cfg[C_LAG] == 1
    aw = cfg[C_AW]
    prop = cfg[C_PROP] == 1
    pred_on = cfg[C_PRED] == 1
    partial = cfg[C_PARTIAL] == 1
    noisy = cfg[C_NOISE] == 1
    record = cfg[C_RECORD] == 1
    log_dist = cfg[C_DIST] == 1
    pid = cfg[C_CTRL] == CTRL_PID
    hdt = dt / sub
    nth = 0 if ideal else int(alp[0])
    meas = np.zeros(18)
    zero12 = np.zeros(12)
    R = np.zeros((3, 3))
    eta1 = np.zeros(3)
    v1 = np.zeros(3)
    v2 = np.zeros(3)
    accel = np.zeros(3)
    force_prev = np.zeros(2)
    est_out = np.zeros(9)
    e_eta1 = np.zeros(3)
    e_v1 = np.zeros(3)
    e_v2 = np.zeros(3)
    e_R = np.zeros((3, 3))
    p_s = np.zeros(13)
    p_w6 = np.zeros(6)
    p_d6 = np.zeros(6)
    p_q = np.zeros(4)
    wrench = np.zeros(5)
    diag = np.zeros(36)  # the NN law's (D_*); the PID writes e1, e2, e3 there only
    pdiag = np.zeros(PD_SIZE)
    werr = np.zeros(5)
    achieved = np.zeros(5)
    aout = np.zeros(nth + 10)
    asat = np.zeros(max(nth, 1), np.bool_)
    limited = np.zeros(max(nth, 1), np.bool_)
    thrust = np.zeros(max(nth, 1))
    f0 = np.zeros(max(nth, 1))
    tmp = np.zeros(max(nth, 1))
    full = np.zeros(5)
    tail = np.zeros(5)
    cmd = np.zeros(max(nth, 1))
    w6 = np.zeros(6)
    dd = np.zeros(6)
    sat_prev = False
    for k in range(n_steps):
        t = k * dt
        # ---- the sensors
        if measure(x, noise, z[k] if noisy else zero12, meas) != 0:
            return k, k, REASON_SENSOR
        for i in range(3):
            eta1[i] = meas[i]
            v1[i] = meas[12 + i]
            v2[i] = meas[15 + i]
            for j in range(3):
                R[i, j] = meas[3 + 3 * i + j]
        # ---- ControlPipeline.step
        if not (_finite(eta1, 3) and _finite(meas[3:12], 9) and _finite(v1, 3) and _finite(v2, 3)):
            return k, k, REASON_FAULT  # nonfinite_input: a fault, the run diverged
        if prop:
            expected_accel_ned(ap, force_prev, R, v1, v2, accel)
        filter_step(fp, fs, eta1, R, v1, v2, math.nan, prop, accel, est_out)
        for i in range(3):
            e_eta1[i] = est_out[OUT_ETA1 + i]
            e_v1[i] = est_out[OUT_V1 + i]
            e_v2[i] = est_out[OUT_V2 + i]
            for j in range(3):
                e_R[i, j] = R[i, j]
        if pred_on:
            if not predict(pred_rb, pred_steps, pred_queue, pred_head, partial, e_eta1, R, e_v1, e_v2, p_s, p_w6,
                           p_d6, work, p_q, e_eta1, e_R, e_v1, e_v2):
                return k, k, REASON_PREDICTOR
        if pid:  # ControlPipeline.step: the PID's anti-windup is never "compensate" (no command filter)
            adapt = aw == AW_NONE or not sat_prev
            pid_step(P, S, e_eta1, e_R, e_v1, e_v2, ref[k, 0], ref[k, 1], ref[k, 2], adapt, wrench, pdiag)
            for i in range(9):
                diag[D_E1 + i] = pdiag[PD_E1 + i]  # e1, e2, e3 (the same order in both layouts)
        elif aw == AW_COMPENSATE:
            adapt = True
            law_step(P, S, e_eta1, e_R, e_v1, e_v2, ref[k, 0], ref[k, 1], ref[k, 2], werr, True, True, wrench, diag)
        else:
            adapt = aw == AW_NONE or not sat_prev
            law_step(P, S, e_eta1, e_R, e_v1, e_v2, ref[k, 0], ref[k, 1], ref[k, 2], werr, False, adapt, wrench,
                     diag)
        if not _finite(wrench, 5):
            return k, k, REASON_FAULT  # nonfinite_output
        if ideal:
            for j in range(5):
                achieved[j] = wrench[j]
            if pred_on:
                predictor_push(pred_queue, pred_head, wrench, wrench)
        else:
            allocate(alp, wrench, aout, asat)
            m = 0.0  # pipeline._max_abs: NaN if an entry is NaN
            for j in range(5):
                a = abs(aout[nth + 5 + j])
                if a > m:
                    m = a
                elif a != a:
                    m = a
                    break
            sat = m > SATURATION_TOL
            if lag_on:
                for i in range(nth):
                    f0[i] = f_hat[i]
                    tmp[i] = aout[i]
                lag_step(lp, f_hat, tmp[:nth], thrust[:nth], limited[:nth])
                for i in range(nth):
                    asat[i] = asat[i] or limited[i]
                    sat = sat or limited[i]
                _matvec_b(alp, nth, f_hat, achieved)
            else:
                for i in range(nth):
                    thrust[i] = aout[i]
                for j in range(5):
                    achieved[j] = aout[nth + j]
            if pred_on:
                if lag_on:  # the thrust ramps from f0 to f̂ over the period: its mean, not its end
                    for i in range(nth):
                        tmp[i] = f0[i] + (f_hat[i] - f0[i]) * m_full[i]
                    _matvec_b(alp, nth, tmp, full)
                    for i in range(nth):
                        tmp[i] = f0[i] + (f_hat[i] - f0[i]) * m_tail[i]
                    _matvec_b(alp, nth, tmp, tail)
                    predictor_push(pred_queue, pred_head, full, tail)
                else:
                    predictor_push(pred_queue, pred_head, achieved, achieved)
            sat_prev = sat
            for j in range(5):
                werr[j] = achieved[j] - wrench[j]
            if prop:
                if lag_on:
                    for i in range(nth):
                        tmp[i] = f0[i] + (f_hat[i] - f0[i]) * m_period[i]
                    _matvec_b(alp, nth, tmp, full)
                    force_prev[0], force_prev[1] = full[0], full[1]
                else:
                    force_prev[0], force_prev[1] = achieved[0], achieved[1]
        # ---- the simulator's logs
        e_norms[k, 0] = math.sqrt(diag[D_E1] ** 2 + diag[D_E1 + 1] ** 2 + diag[D_E1 + 2] ** 2)
        e_norms[k, 1] = math.sqrt(diag[D_E2] ** 2 + diag[D_E2 + 1] ** 2 + diag[D_E2 + 2] ** 2)
        e_norms[k, 2] = math.sqrt(diag[D_E3] ** 2 + diag[D_E3 + 1] ** 2 + diag[D_E3 + 2] ** 2)
        dx, dy, dz = x[0] - path[k, 0], x[1] - path[k, 1], x[2] - path[k, 2]
        pe = math.sqrt(dx * dx + dy * dy + dz * dz)
        pos_err[k] = pe
        for j in range(5):
            wrench_log[k, j] = wrench[j]
        if not ideal:
            any_sat = False
            for i in range(nth):
                thrust_log[k, i] = bs[i]  # the thrust the plant's thrusters produce now
                any_sat = any_sat or asat[i]
            sat_log[k] = any_sat
        if record:
            for i in range(3):
                rec[k, R_ETA1 + i] = x[i]
                rec[k, R_ETAD + i] = ref[k, 0, i]
                rec[k, R_ETA1M + i] = eta1[i]
                rec[k, R_ETA1F + i] = e_eta1[i]
                rec[k, R_V1 + i] = x[7 + i]
                rec[k, R_V1M + i] = v1[i]
                rec[k, R_V1F + i] = e_v1[i]
                rec[k, R_V2 + i] = x[10 + i]
                rec[k, R_V2M + i] = v2[i]
                rec[k, R_V2F + i] = e_v2[i]
                rec[k, R_E1 + i] = diag[D_E1 + i]
                rec[k, R_E2 + i] = diag[D_E2 + i]
                rec[k, R_E3 + i] = diag[D_E3 + i]
                rec[k, R_F1H + i] = diag[D_F1 + i]
                rec[k, R_F2H + i] = diag[D_F2 + i]
            for j in range(5):
                rec[k, R_ACH + j] = achieved[j]
            rec[k, R_NORMS + 0] = diag[D_W1N]
            rec[k, R_NORMS + 1] = diag[D_V1N]
            rec[k, R_NORMS + 2] = diag[D_W2N]
            rec[k, R_NORMS + 3] = diag[D_V2N]
            if log_dist:
                table2_forces(x[7], x[8], x[9], x[10], x[11], x[12], t, dist, trig, dd)
                for i in range(3):
                    rec[k, R_F1 + i] = dd[i]
                    rec[k, R_F2 + i] = dd[3 + i]
        if not (pe < diverge_m):
            return k + 1, k, REASON_POSITION
        # ---- the plant
        if ideal:
            plant_period(x, t, hdt, sub, PERIOD_IDEAL, wrench, cmd, rb, dist, trig, bp, bs, work, w6)
        else:
            plant_period_delayed(x, t, hdt, sub, thrust[:nth], ring, ring_state, cmd[:nth], rb, dist, trig, bp, bs,
                                 work, w6)
    return n_steps, -1, REASON_NONE


def _refresh_cache() -> None:
    """The loop inlines the kernels of eight other files: flush its cache when one of them changed
    (:mod:`auv.kernel_cache`)."""
    from pathlib import Path

    import auv.kernels
    import autopilot.core.kernels.actuator
    import autopilot.core.kernels.filter
    import autopilot.core.kernels.law
    import autopilot.core.kernels.pid
    import autopilot.core.kernels.predictor
    import hil_plant.physics.kernels
    import mixers.kernels
    from auv.kernel_cache import refresh

    mods = (auv.kernels, autopilot.core.kernels.actuator, autopilot.core.kernels.filter, autopilot.core.kernels.law,
            autopilot.core.kernels.pid, autopilot.core.kernels.predictor, hil_plant.physics.kernels, mixers.kernels)
    refresh([run_loop, _finite, _matvec_b], [Path(__file__)] + [Path(m.__file__) for m in mods])


_refresh_cache()
