"""The plant's thrusters: wire command → thrust through the curve, first-order lag, limits.

Each thruster turns a command in wire units (normalised [-1, 1], as
HIL_ACTUATOR_CONTROLS carries it) into a target thrust through its curve (the
T200 tables include their dead band), saturates it at its asymmetric limits, and
follows it with a first-order lag (time constant from the vehicle file; exact
discretisation). The body wrench comes from the plant's own copy of the geometry
(``mixers.effectiveness_matrix``), so the plant may differ from what the
controller believes (for example a weak thruster via ``gains``).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from mixers import Thruster, effectiveness_matrix, get_curve


class ThrusterBank:
    """State: the thrust each thruster produces now (N, along its axis)."""

    def __init__(self, thrusters: Sequence[Thruster], gains: Sequence[float] | None = None):
        self.thrusters = tuple(thrusters)
        n = len(self.thrusters)
        self.E = effectiveness_matrix(self.thrusters)  # (6, n) wrench per newton, body FRD
        self.curves = [get_curve(t.curve, max_forward_N=t.max_forward_N, max_reverse_N=t.max_reverse_N)
                       for t in self.thrusters]
        # Thrusters sharing a curve and limits are converted in one array call.
        groups: dict[tuple, list[int]] = {}
        for i, t in enumerate(self.thrusters):
            groups.setdefault((t.curve, t.max_forward_N, t.max_reverse_N), []).append(i)
        self._groups = [(np.array(ix), self.curves[ix[0]]) for ix in groups.values()]
        self.upper = np.array([t.max_forward_N for t in self.thrusters])
        self.lower = -np.array([t.max_reverse_N for t in self.thrusters])
        self.tau = np.array([t.time_constant_s for t in self.thrusters])
        self.gains = np.ones(n) if gains is None else np.asarray(gains, float)
        self.thrust_N = np.zeros(n)
        self.target_N = np.zeros(n)

    def set_normalised(self, u: np.ndarray) -> None:
        """Command in normalised units (non-finite entries stop that thruster)."""
        u = np.asarray(u, float)
        target = np.empty(len(self.thrusters))
        for ix, curve in self._groups:
            target[ix] = curve.normalised_to_thrust(u[ix])
        self.target_N = target

    def set_thrust(self, thrust_N: np.ndarray) -> None:
        """Command in newtons, passed through the curve's wire quantisation and dead band
        (newtons → normalised → newtons), as a real ESC would see it."""
        f = np.asarray(thrust_N, float)
        u = np.empty(len(self.thrusters))
        for ix, curve in self._groups:
            u[ix] = curve.thrust_to_normalised(f[ix])
        self.set_normalised(u)

    def trim(self, body_wrench: np.ndarray) -> np.ndarray:
        """Least-squares thrust (N) giving ``body_wrench`` (6,); sets it as the current thrust and target."""
        f = np.linalg.pinv(self.E * self.gains) @ np.asarray(body_wrench, float)
        f = np.clip(f, self.lower, self.upper)
        self.thrust_N = f.copy()
        self.target_N = f.copy()
        return f

    def stop(self) -> None:
        self.target_N = np.zeros_like(self.target_N)

    def step(self, dt: float) -> None:
        """Advance the lag by ``dt`` (s): ``f += (1 − e^{−dt/τ}) (clip(target) − f)``."""
        target = np.clip(self.target_N, self.lower, self.upper)
        for i, tau in enumerate(self.tau):
            a = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
            self.thrust_N[i] += a * (target[i] - self.thrust_N[i])

    def wrench(self) -> np.ndarray:
        """Body wrench ``[X, Y, Z, K, M, N]`` (N, N·m) from the thrust now."""
        return self.E @ (self.gains * self.thrust_N)
