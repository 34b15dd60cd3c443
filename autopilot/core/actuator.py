"""Thruster-lag compensation: invert each thruster's first-order lag with a model of it.

The backstepping law assumes the commanded wrench is applied at once. Real
thrusters follow their command with a lag, ``ḟ = (u − f)/τ_a``; with
τ_a = 50 ms the paper's law (rate-loop bandwidth λ3/I ≈ 150 rad/s) rings up and
diverges within a second even with unlimited thrust (measured; README, issue 3).

The controller knows τ_a (vehicle file), so it keeps a model ``f̂`` of the thrust
each thruster produces and commands the one-step deadbeat inverse of the exact
discrete lag, ``f⁺ = f + α (u − f)`` with ``α = 1 − e^{−dt/τ_a}``:

    u_k = clip(f̂_k + (f_d,k − f̂_k) / α, lower, upper)
    f̂_{k+1} = f̂_k + α (u_k − f̂_k)

so the thrust reaches the desired ``f_d,k`` one period later whenever the limits
allow it; when they do not, ``u`` sits at the limit, the thruster is reported as
saturated and ``f̂`` follows what is really produced. A thruster with τ_a = 0 is
passed through. Pure: explicit state ``f_hat``, ``dt`` fixed at construction.
"""
from __future__ import annotations

import math

import numpy as np


def lag_mean_factor(lag_s: float, dt: float, h: float) -> float:
    """Mean thrust over the last ``h`` of a period, as ``f0 + (f_d − f0)·m``, behind the deadbeat lag inverse.

    The command ``u = f0 + (f_d − f0)/α`` held over a period moves a first-order thruster (time constant
    ``τ``) from ``f0`` to ``f_d``; over ``[dt − h, dt]`` its mean is ``f0 + (f_d − f0)·m`` with
    ``m = (1 − τ (e^{−(dt−h)/τ} − e^{−dt/τ}) / h) / α``. Over a whole period ``m = 1/α − τ/dt`` (about ½:
    the thrust ramps), not 1 (the end value).
    """
    if lag_s <= 0.0 or h <= 0.0:
        return 1.0
    a = 1.0 - math.exp(-dt / lag_s)
    return (1.0 - lag_s * (math.exp(-(dt - h) / lag_s) - math.exp(-dt / lag_s)) / h) / a


class LagCompensator:
    """Deadbeat inverse of per-thruster first-order lags (N in, N out).

    Parameters
    ----------
    tau_s : (n,) array
        Time constants (s); 0 = no lag.
    dt : float
        Control period (s).
    lower_N, upper_N : (n,) arrays
        Command limits (negative reverse limit, positive forward limit).
    """

    def __init__(self, tau_s: np.ndarray, dt: float, lower_N: np.ndarray, upper_N: np.ndarray):
        tau = np.asarray(tau_s, float)
        self.tau, self.dt = tau, float(dt)
        self.alpha = np.array([1.0 if t <= 0.0 else 1.0 - math.exp(-dt / t) for t in tau])
        self.lower = np.asarray(lower_N, float)
        self.upper = np.asarray(upper_N, float)
        self.f_hat = np.zeros(tau.size)

    def mean_factors(self, h: float) -> np.ndarray:
        """Per thruster, the :func:`lag_mean_factor` over the last ``h`` (s) of a period."""
        return np.array([lag_mean_factor(t, self.dt, h) for t in self.tau])

    def step(self, f_desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Command for this period and which thrusters the limits stopped.

        Returns
        -------
        u : (n,) array
            Thrust command (N) to send, within limits.
        limited : (n,) bool array
            True where the deadbeat command had to be clipped.
        """
        raw = self.f_hat + (np.asarray(f_desired, float) - self.f_hat) / self.alpha
        u = np.minimum(np.maximum(raw, self.lower), self.upper)  # np.clip (same values), without its wrapper cost
        limited = np.abs(u - raw) > 1e-9
        self.f_hat = self.f_hat + self.alpha * (u - self.f_hat)
        return u, limited

    def reset(self) -> None:
        """Thrust known to be zero (disarmed, failsafe)."""
        self.f_hat[:] = 0.0
