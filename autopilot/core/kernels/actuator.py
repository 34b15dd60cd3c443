"""Compiled thruster-lag compensation: :meth:`autopilot.core.actuator.LagCompensator.step` and
:meth:`~autopilot.core.actuator.LagCompensator.mean_factors` as numba kernels.

The reference (:mod:`autopilot.core.actuator`) is the readable definition and the tests' oracle
(``tests/test_fast_allocation.py``); the kernels do the same float operations per thruster (bit for bit).

Layout of the parameter array ``lp`` (float64, shape (5, n)), built by :func:`lag_params` from a constructed
:class:`~autopilot.core.actuator.LagCompensator` (the one place it is defined): row :data:`LP_TAU` the time
constants τ (s; 0 = no lag), :data:`LP_ALPHA` ``α = 1 − e^{−dt/τ}`` (1 without lag), :data:`LP_LOWER` and
:data:`LP_UPPER` the command limits (N), :data:`LP_KAPPA` the inverse's κ (1 = deadbeat; the same in every
column). The state is the reference's ``f_hat`` (n,) (N), changed in place;
``dt`` is the compensator's (:func:`lag_dt`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.core.actuator import LagCompensator

LP_TAU, LP_ALPHA, LP_LOWER, LP_UPPER, LP_KAPPA = 0, 1, 2, 3, 4
LP_ROWS = 5
LIMITED_TOL_N = 1e-9
"""``|u − raw|`` above which a command counts as clipped (the reference's literal)."""


def lag_params(lag: LagCompensator) -> np.ndarray:
    """The parameter array ``lp`` (5, n) of a constructed reference compensator (module docstring)."""
    return np.ascontiguousarray(np.stack([np.asarray(lag.tau, float), np.asarray(lag.alpha, float),
                                          np.broadcast_to(np.asarray(lag.lower, float), lag.tau.shape),
                                          np.broadcast_to(np.asarray(lag.upper, float), lag.tau.shape),
                                          np.full(lag.tau.shape, float(lag.kappa))]))


def lag_dt(lag: LagCompensator) -> float:
    """The control period (s) the compensator was built for (the ``dt`` of :func:`lag_mean_factors`)."""
    return float(lag.dt)


@njit(cache=True)
def lag_step(lp, f_hat, f_desired, u, limited):
    """One :meth:`LagCompensator.step`: the command ``u`` (n,) and the clipped flags ``limited`` (n,) bool, the
    thrust model ``f_hat`` (n,) advanced in place.

    ``raw = f̂ + (f_d − f̂)/α`` (κ = 1) or ``f̂ + κ (f_d − f̂)/α``, ``u = min(max(raw, lower), upper)`` (NaN
    propagates, as numpy's), ``limited = |u − raw| > 1e-9``, ``f̂ ← f̂ + α (u − f̂)``.
    """
    n = f_hat.shape[0]
    if lp.shape[0] != LP_ROWS or lp.shape[1] != n or f_desired.shape[0] != n or u.shape[0] != n \
            or limited.shape[0] != n:
        raise ValueError("lag_step: lp (5, n), f_hat, f_desired, u, limited (n,)")
    for i in range(n):
        fh = f_hat[i]
        kappa = lp[LP_KAPPA, i]
        if kappa == 1.0:
            raw = fh + (f_desired[i] - fh) / lp[LP_ALPHA, i]
        else:
            raw = fh + kappa * (f_desired[i] - fh) / lp[LP_ALPHA, i]
        lo, hi = lp[LP_LOWER, i], lp[LP_UPPER, i]
        v = lo if (lo != lo or raw < lo) else raw  # np.maximum (NaN propagates)
        v = hi if (hi != hi or v > hi) else v  # np.minimum
        u[i] = v
        limited[i] = abs(v - raw) > LIMITED_TOL_N
        f_hat[i] = fh + lp[LP_ALPHA, i] * (v - fh)


@njit(cache=True)
def lag_mean_factors(lp, dt, h, out):
    """:meth:`LagCompensator.mean_factors`: per thruster the :func:`~autopilot.core.actuator.lag_mean_factor`
    over the last ``h`` (s) of a period ``dt`` into ``out`` (n,)."""
    if lp.shape[0] != LP_ROWS or lp.shape[1] != out.shape[0]:
        raise ValueError("lag_mean_factors: lp (5, n), out (n,)")
    for i in range(out.shape[0]):
        tau = lp[LP_TAU, i]
        if tau <= 0.0 or h <= 0.0:
            out[i] = 1.0
        else:
            a = 1.0 - math.exp(-dt / tau)
            out[i] = (1.0 - tau * (math.exp(-(dt - h) / tau) - math.exp(-dt / tau)) / h) / a


@njit(cache=True)
def lag_mean_thrust(f0, f1, m, out):
    """``f0 + (f1 − f0) · m`` into ``out`` (n,): what a command moving the modelled thrust from ``f0`` to ``f1``
    delivers on average with the mean factors ``m`` (the pipeline's predictor and expected force)."""
    if f0.shape[0] != out.shape[0] or f1.shape[0] != out.shape[0] or m.shape[0] != out.shape[0]:
        raise ValueError("lag_mean_thrust: f0, f1, m, out (n,)")
    for i in range(out.shape[0]):
        out[i] = f0[i] + (f1[i] - f0[i]) * m[i]
