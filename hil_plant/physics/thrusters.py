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

from mixers.curves import LinearCurve, get_curve
from mixers.geometry import Thruster, effectiveness_matrix


# mixers.LinearCurve's conversions for one float, with the same operations in the same order
# (np.clip(x, lo, hi) is max-then-min; np.where evaluates the branch taken identically). The
# plant converts every command once per period: numpy's overhead on a handful of thrusters
# costs several times the arithmetic.
def _linear_thrust_to_normalised(f: float, fwd: float, rev: float) -> float:
    c = f if math.isfinite(f) else 0.0
    c = -rev if c < -rev else (fwd if c > fwd else c)
    return c / fwd if c >= 0.0 else c / rev


def _linear_normalised_to_thrust(u: float, fwd: float, rev: float) -> float:
    c = u if math.isfinite(u) else 0.0
    c = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)
    return c * fwd if c >= 0.0 else c * rev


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
        # One group holding every thruster in order (the usual case): the curve converts the whole
        # command at once, no gather/scatter (the conversions are element-wise: same numbers).
        self._single = self._groups[0][1] if len(self._groups) == 1 and list(self._groups[0][0]) == list(range(n)) \
            else None
        # ... and if that curve is linear, its (max_forward_N, max_reverse_N) for the float path.
        self._linear = (self._single.max_forward_N, self._single.max_reverse_N) \
            if type(self._single) is LinearCurve else None
        self._lag_by_dt: dict[float, np.ndarray] = {}  # dt → per-thruster lag factor (tau is fixed)

    def set_normalised(self, u: np.ndarray) -> None:
        """Command in normalised units (non-finite entries stop that thruster)."""
        u = np.asarray(u, float)
        if self._single is not None and u.shape == self.thrust_N.shape:
            if self._linear is not None:
                fwd, rev = self._linear
                self.target_N = np.array([_linear_normalised_to_thrust(v, fwd, rev) for v in u.tolist()])
            else:
                self.target_N = self._single.normalised_to_thrust(u)
            return
        target = np.empty(len(self.thrusters))
        for ix, curve in self._groups:
            target[ix] = curve.normalised_to_thrust(u[ix])
        self.target_N = target

    def set_thrust(self, thrust_N: np.ndarray) -> None:
        """Command in newtons, passed through the curve's wire quantisation and dead band
        (newtons → normalised → newtons), as a real ESC would see it."""
        f = np.asarray(thrust_N, float)
        if self._single is not None and f.shape == self.thrust_N.shape:
            if self._linear is not None:
                fwd, rev = self._linear
                self.target_N = np.array([_linear_normalised_to_thrust(_linear_thrust_to_normalised(v, fwd, rev), fwd, rev)
                                          for v in f.tolist()])
            else:
                self.set_normalised(self._single.thrust_to_normalised(f))
            return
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
        a = self._lag_by_dt.get(dt)
        if a is None:
            a = np.array([1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau) for tau in self.tau])
            self._lag_by_dt[dt] = a
        f = self.thrust_N
        # In place, element by element the same operations as a per-thruster loop; minimum(maximum())
        # is what np.clip computes, without its Python-level dispatch.
        f += a * (np.minimum(np.maximum(self.target_N, self.lower), self.upper) - f)

    def wrench(self) -> np.ndarray:
        """Body wrench ``[X, Y, Z, K, M, N]`` (N, N·m) from the thrust now."""
        return self.E @ (self.gains * self.thrust_N)
