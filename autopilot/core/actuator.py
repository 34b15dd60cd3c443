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

Softer inverse (``kappa`` = κ < 1, the scenario's ``[controller] lag_inverse``): the model is asked to close
only the fraction κ of its gap each period,

    u_k = clip(f̂_k + κ (f_d,k − f̂_k) / α, lower, upper)

so that, within the limits, ``f̂_{k+1} = f̂_k + κ (f_d,k − f̂_k)``: the desired thrust is reached
geometrically (1 − (1 − κ)^n after n periods) and a step of the desired thrust is multiplied by κ/α on the
wire instead of 1/α (5.5 for τ_a = 50 ms at 100 Hz). κ = 1 is the deadbeat inverse (the same numbers as
before κ existed), κ = α sends ``u = f_d`` (no inversion, the model only tracks the lag). What κ = 0.3 does
for the paper vehicle's timing kicks, and why it is not its default: docs/design.md §8.7. The stability
analysis models the same update (:mod:`autopilot.core.stability`, ``LoopTiming.lag_inverse``).
"""
from __future__ import annotations

import math

import numpy as np


def lag_mean_factor(lag_s: float, dt: float, h: float) -> float:
    """Mean thrust over the last ``h`` of a period, as ``f0 + (f1 − f0)·m``, behind the lag inverse.

    The command ``u = f0 + (f1 − f0)/α`` held over a period moves a first-order thruster (time constant
    ``τ``) from ``f0`` to ``f1`` (the model's end value: ``f_d`` for the deadbeat inverse, ``f0 + κ (f_d − f0)``
    for the softer one); over ``[dt − h, dt]`` its mean is ``f0 + (f1 − f0)·m`` with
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
    kappa : float
        κ in (0, 1], the fraction of the model's gap to the desired thrust closed per period (module
        docstring); 1 = deadbeat.
    """

    def __init__(self, tau_s: np.ndarray, dt: float, lower_N: np.ndarray, upper_N: np.ndarray,
                 kappa: float = 1.0):
        if not 0.0 < kappa <= 1.0:
            raise ValueError(f"kappa must be in (0, 1] (got {kappa!r})")
        tau = np.asarray(tau_s, float)
        self.tau, self.dt = tau, float(dt)
        self.kappa = float(kappa)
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
            True where the command had to be clipped.
        """
        if self.kappa == 1.0:  # deadbeat: the expression as it always was (the same floats)
            raw = self.f_hat + (np.asarray(f_desired, float) - self.f_hat) / self.alpha
        else:
            raw = self.f_hat + self.kappa * (np.asarray(f_desired, float) - self.f_hat) / self.alpha
        u = np.minimum(np.maximum(raw, self.lower), self.upper)  # np.clip (same values), without its wrapper cost
        limited = np.abs(u - raw) > 1e-9
        self.f_hat = self.f_hat + self.alpha * (u - self.f_hat)
        return u, limited

    def reset(self) -> None:
        """Thrust known to be zero (disarmed, failsafe)."""
        self.f_hat[:] = 0.0
