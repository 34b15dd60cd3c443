"""The plant's thrusters: wire command → thrust through the curve, first-order lag, limits.

Each thruster turns a command in wire units (normalised [-1, 1], as
HIL_ACTUATOR_CONTROLS carries it) into a target thrust through its curve (the
T200 tables include their dead band), saturates it at its asymmetric limits, and
follows it with a first-order lag (time constant from the vehicle file; exact
discretisation). :meth:`ThrusterBank.step` returns the *mean* wrench over the step, the exact impulse of
the lagged thrust, which the integrator holds over the step: holding the end-of-step thrust instead (as
before 2026-12) applied each command's full effect at once, so with one step per control period the
deadbeat lag compensation of the controller looked perfect in lockstep and the paper gains, whose rate
loop has a gain margin of 1.4 behind a real 50 ms lag (autopilot/core/stability.py), flew in lockstep and
diverged in real time. The body wrench comes from the plant's own copy of the geometry
(:func:`mixers.geometry.effectiveness_matrix`), so the plant may differ from what the
controller believes (for example a weak thruster via ``gains``). The curves and the
trim are the mixer's, the same functions the controller uses
(:func:`mixers.curves.curve_groups`, :func:`mixers.allocation.trim_thrust_N`).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from mixers.allocation import trim_thrust_N
from mixers.curves import curve_groups
from mixers.geometry import Thruster, effectiveness_matrix


class ThrusterBank:
    """State: the thrust each thruster produces now (N, along its axis)."""

    def __init__(self, thrusters: Sequence[Thruster], gains: Sequence[float] | None = None):
        self.thrusters = tuple(thrusters)
        n = len(self.thrusters)
        self.E = effectiveness_matrix(self.thrusters)  # (6, n) wrench per newton, body FRD
        # Thrusters sharing a curve and limits are converted in one call.
        self._groups = curve_groups(self.thrusters)
        self.upper = np.array([t.max_forward_N for t in self.thrusters])
        self.lower = -np.array([t.max_reverse_N for t in self.thrusters])
        self.tau = np.array([t.time_constant_s for t in self.thrusters])
        self.gains = np.ones(n) if gains is None else np.asarray(gains, float)
        self.thrust_N = np.zeros(n)
        self.target_N = np.zeros(n)
        # One group holding every thruster in order (the usual case): the curve converts the whole
        # command at once, no gather/scatter (the conversions are element-wise: same numbers).
        only = self._groups[0]
        self._single = only.curve if len(self._groups) == 1 and only.index.tolist() == list(range(n)) else None
        self._lag_by_dt: dict[float, tuple[np.ndarray, np.ndarray]] = {}  # dt → (end, mean) factors per thruster

    def set_normalised(self, u: np.ndarray) -> None:
        """Command in normalised units (non-finite entries stop that thruster)."""
        u = np.asarray(u, float)
        if self._single is not None and u.shape == self.thrust_N.shape:
            self.target_N = self._single.normalised_to_thrust(u)
            return
        target = np.empty(len(self.thrusters))
        for curve, ix in self._groups:
            target[ix] = curve.normalised_to_thrust(u[ix])
        self.target_N = target

    def set_thrust(self, thrust_N: np.ndarray) -> None:
        """Command in newtons, passed through the curve's wire quantisation and dead band
        (newtons → normalised → newtons), as a real ESC would see it."""
        f = np.asarray(thrust_N, float)
        if self._single is not None and f.shape == self.thrust_N.shape:
            self.set_normalised(self._single.thrust_to_normalised(f))
            return
        u = np.empty(len(self.thrusters))
        for curve, ix in self._groups:
            u[ix] = curve.thrust_to_normalised(f[ix])
        self.set_normalised(u)

    def trim(self, body_wrench: np.ndarray) -> np.ndarray:
        """Least-squares thrust (N) giving ``body_wrench`` (6,) with this plant's gains
        (:func:`mixers.allocation.trim_thrust_N`); sets it as the current thrust and target."""
        f = trim_thrust_N(self.thrusters, body_wrench, self.gains)
        self.thrust_N = f.copy()
        self.target_N = f.copy()
        return f

    def stop(self) -> None:
        self.target_N = np.zeros_like(self.target_N)

    def step(self, dt: float) -> np.ndarray:
        """Advance the lag by ``dt`` (s) and return the mean body wrench over it (6,).

        With ``c = clip(target)`` held over the step, ``f(s) = c + (f0 − c) e^{−s/τ}``: the end value is
        ``f0 + (1 − e^{−dt/τ}) (c − f0)`` and the mean ``c + (f0 − c) τ (1 − e^{−dt/τ}) / dt``.
        """
        ab = self._lag_by_dt.get(dt)
        if ab is None:
            a = np.array([1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau) for tau in self.tau])
            b = np.array([0.0 if tau <= 0.0 else tau * (1.0 - math.exp(-dt / tau)) / dt for tau in self.tau])
            ab = self._lag_by_dt[dt] = (a, b)
        a, b = ab
        f = self.thrust_N
        # minimum(maximum()) is what np.clip computes, without its Python-level dispatch.
        c = np.minimum(np.maximum(self.target_N, self.lower), self.upper)
        mean = c + b * (f - c)
        f += a * (c - f)  # in place
        return self.E @ (self.gains * mean)

    def wrench(self) -> np.ndarray:
        """Body wrench ``[X, Y, Z, K, M, N]`` (N, N·m) from the thrust now."""
        return self.E @ (self.gains * self.thrust_N)
