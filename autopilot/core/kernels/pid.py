"""Compiled step of the cascaded PID: what :meth:`autopilot.core.pid.CascadedPID.step` computes.

The reference (:mod:`autopilot.core.pid`) is the readable definition; :func:`pid_step` computes the same
expressions in the same order on flat float64 arrays, so that other njit code (the offline simulator's fused loop,
:mod:`autopilot.sim.fast_loop`) can call it with plain arrays. Every branch is here: the square-root position
loops and their speed bound, the feed-forwards (η̇_d, η̈_d, the net weight, the path's turn rate), the nose's end
of the force's line with its hysteresis, the heading hold below the steering force, the attitude and rate loops,
the passive axes, the integrators with their clamps and the anti-windup of ``adapt=False`` (an integrator may only
shrink). The only differences from the reference: the summation order of numpy's 3 × 3 products (``R v1``,
``Rᵀ F``, ``Rᵀ η̇_d``, ``Rᵀ (η1 − η_d)``: BLAS against loops in index order) and libm's ``hypot`` against
Python's (correctly rounded) one: ulps per step (tests/test_fast_pid.py measures it).

Python builds ``P`` and ``S`` from a constructed reference :class:`~autopilot.core.pid.CascadedPID`
(:func:`pack_params`, :func:`pack_state`), after :meth:`~autopilot.core.pid.CascadedPID.set_authority` (the
pipeline calls it in its constructor): the limits are the reference's own ``_derive()`` (run here if the reference
has not derived them for its ``cfg`` yet). ``P`` holds one ``cfg``; a ``cfg`` replaced later needs a new ``P``.

Layouts (the one place they are written; indices are the module constants below)
--------------------------------------------------------------------------------
``P`` (float64, :data:`P_SIZE`): parameters, read only.

================  ===  ===================================================================================
``P_DT``          1    control period (s)
``P_WN``          1    net weight ``m g − b`` (N), fed forward
``P_L1``          1    λ1 (the error definitions only)
``P_M, P_I``      3    diagonals of M, I
``P_RHO``         3    ρ (the error definitions only)
``P_ACTIVE``      3    1.0 on an active rotation [roll, pitch, yaw] (0 on a passive one)
``P_KP``          3    position P ``[kp_pos, kp_pos, kp_depth]``
``P_KV``          3    velocity P ``[kd_pos, kd_pos, kv_depth]``
``P_KI``          3    velocity I ``[ki_pos, ki_pos, ki_depth]``
``P_ACC``         3    the square-root position loops' accelerations (``_acc_use``, m/s²)
``P_ANG``         3    the attitude loops' angular accelerations (``_ang_use``, rad/s²)
``P_RMAX``        3    rate limits (``_rate_max``, rad/s)
``P_IVMAX``       3    velocity integrators' clamps (``_i_vel_max``, m/s²)
``P_IRMAX``       3    rate integrators' clamps (``_i_rate_max``, rad/s²)
``P_FSTEER``      1    ``F_b`` (``_f_steer``, N): below it the heading holds
``P_VCORR``       1    ``max_speed_correction_mps``
``P_FLIP``        1    ``flip_hysteresis_rad``
``P_KATT``        1    ``kp_att``
``P_KPR, P_KIR``  1    ``kp_rate``, ``ki_rate``
``P_KDR``         1    ``kd_rate``
================  ===  ===================================================================================

``S`` (float64, :data:`S_SIZE`): the state, written in place by :func:`pid_step`: ``S_IVEL`` (3) the velocity
integrators (m/s², NED), ``S_IRATE`` (3) the rate integrators (rad/s², body), ``S_SIGMA`` (1) the nose's end
(+1 on the force, −1 on its opposite), ``S_PREV`` (3) the last rate error (the derivative's memory).

``out_wrench`` (5): ``[T_x, T_z, τ_x, τ_y, τ_z]``. ``out_diag`` (:data:`PD_SIZE`), the fields of
:class:`~autopilot.core.pid.PIDDiagnostics` in order: ``PD_E1, PD_E2, PD_E3`` (3 each, at the offsets of the
NN law's ``D_E1, D_E2, D_E3``), ``PD_RATE_SP`` (3), ``PD_YAW_SP`` (1), ``PD_FORCE`` (3, ``force_ned``),
``PD_SIGMA`` (1, ``thrust_sign``), ``PD_IVEL`` (3), ``PD_IRATE`` (3), after the step.

Kernels are ``@njit(cache=True, error_model="numpy")``: a division by zero gives inf/NaN as numpy's would.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# ---------------------------------------------------------------------------------------------------- P layout
P_DT, P_WN, P_L1 = 0, 1, 2
P_M = 3
P_I = 6
P_RHO = 9
P_ACTIVE = 12
P_KP = 15
P_KV = 18
P_KI = 21
P_ACC = 24
P_ANG = 27
P_RMAX = 30
P_IVMAX = 33
P_IRMAX = 36
P_FSTEER, P_VCORR, P_FLIP, P_KATT, P_KPR, P_KIR, P_KDR = 39, 40, 41, 42, 43, 44, 45
P_SIZE = 46

# ---------------------------------------------------------------------------------------------------- S layout
S_IVEL, S_IRATE, S_SIGMA, S_PREV = 0, 3, 6, 7
S_SIZE = 10

# ------------------------------------------------------------------------------------------------ diag layout
PD_E1, PD_E2, PD_E3, PD_RATE_SP, PD_YAW_SP, PD_FORCE, PD_SIGMA, PD_IVEL, PD_IRATE = 0, 3, 6, 9, 12, 13, 16, 17, 20
PD_SIZE = 23


# ------------------------------------------------------------------------------------------ layout (Python)
def pack_params(pid) -> np.ndarray:
    """``P`` of a reference :class:`~autopilot.core.pid.CascadedPID` (its ``cfg``, authority and model now), from
    the limits the reference derives itself (``_derive()``, run first if they are not derived for ``cfg``)."""
    if pid._derived_for is not pid.cfg:
        pid._derive()
    c = pid.cfg
    P = np.zeros(P_SIZE)
    P[P_DT] = pid.dt
    P[P_WN] = pid.model.net_weight_N
    P[P_L1] = pid._lambda1
    P[P_M:P_M + 3] = pid._M
    P[P_I:P_I + 3] = pid._I
    P[P_RHO:P_RHO + 3] = pid._rho
    P[P_ACTIVE:P_ACTIVE + 3] = pid._active
    P[P_KP:P_KP + 3] = pid._kp
    P[P_KV:P_KV + 3] = pid._kv
    P[P_KI:P_KI + 3] = pid._ki
    P[P_ACC:P_ACC + 3] = pid._acc_use
    P[P_ANG:P_ANG + 3] = pid._ang_use
    P[P_RMAX:P_RMAX + 3] = pid._rate_max
    P[P_IVMAX:P_IVMAX + 3] = pid._i_vel_max
    P[P_IRMAX:P_IRMAX + 3] = pid._i_rate_max
    P[P_FSTEER] = pid._f_steer
    P[P_VCORR] = c.max_speed_correction_mps
    P[P_FLIP] = c.flip_hysteresis_rad
    P[P_KATT] = c.kp_att
    P[P_KPR], P[P_KIR], P[P_KDR] = c.kp_rate, c.ki_rate, c.kd_rate
    return P


def pack_state(pid) -> np.ndarray:
    """``S`` of a reference PID now (integrators, the nose's end, the last rate error)."""
    S = np.zeros(S_SIZE)
    S[S_IVEL:S_IVEL + 3] = pid.i_vel
    S[S_IRATE:S_IRATE + 3] = pid.i_rate
    S[S_SIGMA] = pid._sigma
    S[S_PREV:S_PREV + 3] = pid._prev_rate_err
    return S


# ------------------------------------------------------------------------------------------------- kernels
@njit(cache=True, error_model="numpy")
def _py_min(a, b):
    """Python's ``min(a, b)``: ``b`` only if ``b < a`` (so ``min(c, nan)`` is ``c``, ``min(nan, c)`` is nan)."""
    return b if b < a else a


@njit(cache=True, error_model="numpy")
def _py_max(a, b):
    """Python's ``max(a, b)``: ``b`` only if ``b > a``."""
    return b if b > a else a


@njit(cache=True, error_model="numpy")
def _np_clip(v, lo, hi):
    """``np.clip(v, lo, hi)`` of one entry (``lo ≤ hi``): NaN propagates."""
    if v != v:
        return v
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@njit(cache=True, error_model="numpy")
def wrap_pi(a):
    """:func:`auv.frames.wrap_pi` (numba's float ``%`` is Python's: the sign of the divisor)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, error_model="numpy")
def sqrt_controller(error, k, accel):
    """:func:`autopilot.core.pid.sqrt_controller`."""
    if accel <= 0.0 or k <= 0.0:
        return k * error
    linear = accel / (k * k)
    if abs(error) <= linear:
        return k * error
    return math.copysign(math.sqrt(2.0 * accel * (abs(error) - 0.5 * linear)), error)


@njit(cache=True, error_model="numpy")
def _integrate(S, o, inc, P, lo, i, adapt):
    """:meth:`autopilot.core.pid.CascadedPID._integrate` of entry ``i``: ``S[o + i]`` plus ``inc`` within
    ``±P[lo + i]``; with ``adapt`` False only a smaller magnitude is taken."""
    old = S[o + i]
    lim = P[lo + i]
    new = _np_clip(old + inc, -lim, lim)
    if not adapt and not (abs(new) < abs(old)):
        new = old
    S[o + i] = new


@njit(cache=True, error_model="numpy")
def pid_step(P, S, eta1, R, v1, v2, eta_d, deta_d, ddeta_d, adapt, out_wrench, out_diag):
    """One step of the cascaded PID (:meth:`autopilot.core.pid.CascadedPID.step`), in place on ``S``.

    Parameters
    ----------
    P, S : float64 arrays
        Parameters and state (module docstring); ``S`` is updated.
    eta1, v1, v2, eta_d, deta_d, ddeta_d : (3,) float64
        The estimate (η1 NED, v1, v2 body) and the reference (η_d, η̇_d, η̈_d NED).
    R : (3, 3) float64
        Attitude, body → NED.
    adapt : bool
        False (the last period saturated): the integrators may only shrink.
    out_wrench : (5,) float64
        Written: ``[T_x, T_z, τ_x, τ_y, τ_z]``.
    out_diag : (PD_SIZE,) float64
        Written: the diagnostics (module docstring, ``PD_*``).
    """
    dt = P[P_DT]
    D = out_diag
    # euler_from_rot (auv.frames)
    sth = -R[2, 0]
    sth = _py_max(-1.0, _py_min(1.0, sth))
    pitch = math.asin(sth)
    if abs(sth) > 1.0 - 1e-12:
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    else:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    # Position P → velocity set-point (square-root shaped, bounded), feed-forward of η̇_d.
    ep0 = eta_d[0] - eta1[0]
    ep1 = eta_d[1] - eta1[1]
    ep2 = eta_d[2] - eta1[2]
    vc = P[P_VCORR]
    corr0 = 0.0
    corr1 = 0.0
    eh = math.hypot(ep0, ep1)
    if eh > 0.0:
        g = _py_min(sqrt_controller(eh, P[P_KP], P[P_ACC]), vc) / eh
        corr0 = ep0 * g
        corr1 = ep1 * g
    cz = sqrt_controller(ep2, P[P_KP + 2], P[P_ACC + 2])
    corr2 = _py_max(-vc, _py_min(vc, cz))
    # Velocity PI → acceleration (feed-forward η̈_d) → world force (net weight fed forward).
    F = D[PD_FORCE:PD_FORCE + 3]
    for i in range(3):
        vn = R[i, 0] * v1[0] + R[i, 1] * v1[1] + R[i, 2] * v1[2]
        corr = corr0 if i == 0 else (corr1 if i == 1 else corr2)
        ev = deta_d[i] + corr - vn
        _integrate(S, S_IVEL, P[P_KI + i] * ev * dt, P, P_IVMAX, i, adapt)
        a = ddeta_d[i] + P[P_KV + i] * ev + S[S_IVEL + i]
        F[i] = P[P_M + (2 if i == 2 else 0)] * a
    F[2] = F[2] - P[P_WN]
    # The nose onto the nearer end of the horizontal force's line; below F_b it holds.
    ch = math.cos(yaw)
    sh = math.sin(yaw)
    fx = F[0]
    fy = F[1]
    fb = P[P_FSTEER]
    sigma = S[S_SIGMA]
    if math.hypot(fx, fy) > fb:
        off = wrap_pi(math.atan2(sigma * fy, sigma * fx) - yaw)
        if abs(off) > math.pi / 2.0 + P[P_FLIP]:
            sigma = -sigma
            S[S_SIGMA] = sigma
    yaw_sp = math.atan2(sigma * fy + fb * sh, sigma * fx + fb * ch)
    speed2 = deta_d[0] * deta_d[0] + deta_d[1] * deta_d[1]  # the path's turn rate, fed forward
    r_ff = (deta_d[0] * ddeta_d[1] - deta_d[1] * ddeta_d[0]) / speed2 if speed2 > 1e-4 else 0.0
    # F on the body axes: T_x = F·x_b, T_z = F·z_b
    out_wrench[0] = R[0, 0] * F[0] + R[1, 0] * F[1] + R[2, 0] * F[2]
    out_wrench[1] = R[0, 2] * F[0] + R[1, 2] * F[1] + R[2, 2] * F[2]
    # Attitude P (square-root shaped) → rate set-point → rate PID → moment.
    katt = P[P_KATT]
    rate_sp = D[PD_RATE_SP:PD_RATE_SP + 3]
    rate_sp[0] = sqrt_controller(-roll, katt, P[P_ANG])
    rate_sp[1] = sqrt_controller(-pitch, katt, P[P_ANG + 1])
    rate_sp[2] = sqrt_controller(wrap_pi(yaw_sp - yaw), katt, P[P_ANG + 2]) + r_ff
    for i in range(3):
        act = P[P_ACTIVE + i]
        lim = P[P_RMAX + i]
        rs = _np_clip(rate_sp[i], -lim, lim) * act
        rate_sp[i] = rs
        re = (rs - v2[i]) * act
        _integrate(S, S_IRATE, P[P_KIR] * re * dt, P, P_IRMAX, i, adapt)
        de = (re - S[S_PREV + i]) / dt
        S[S_PREV + i] = re
        out_wrench[2 + i] = P[P_I + i] * (P[P_KPR] * re + P[P_KDR] * de + S[S_IRATE + i]) * act
    # Errors with the NN law's definitions (λ1, ρ), for the metrics.
    l1 = P[P_L1]
    d0 = eta1[0] - eta_d[0]
    d1 = eta1[1] - eta_d[1]
    d2 = eta1[2] - eta_d[2]
    for i in range(3):
        c = R[0, i] * deta_d[0] + R[1, i] * deta_d[1] + R[2, i] * deta_d[2]
        e1 = R[0, i] * d0 + R[1, i] * d1 + R[2, i] * d2
        D[PD_E1 + i] = e1
        D[PD_E2 + i] = v1[i] - c + l1 * e1 / P[P_M + i] - P[P_RHO + i]
        D[PD_E3 + i] = v2[i] - rate_sp[i]
    D[PD_YAW_SP] = yaw_sp
    D[PD_SIGMA] = sigma
    for i in range(3):
        D[PD_IVEL + i] = S[S_IVEL + i]
        D[PD_IRATE + i] = S[S_IRATE + i]
