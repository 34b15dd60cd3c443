"""Second-order linear tracking differentiator (paper eqs. 53–55), discretised exactly.

Per signal ``x`` (component-wise, independent channels):

    ẋ_f = x_m
    ẋ_m = −k² (x_f − x) − 2 k x_m

a critically damped second-order filter with both poles at ``−k``: ``x_f`` is the
filtered signal, ``x_m`` its derivative estimate. With ``x`` held constant over a
step (zero-order hold), the exact discrete map is ``s⁺ = Φ s + Γ x`` with
``Φ = exp(A dt)``, ``Γ = (I − Φ) [1, 0]ᵀ`` (the DC gain of the filter is one). The
map is stable for every ``k·dt > 0`` (the eigenvalues of Φ are ``e^{−k dt}``),
unlike forward Euler, which diverges for ``k·dt > 2``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def td_matrices(k: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of the TD.

    Parameters
    ----------
    k : float
        Bandwidth (rad/s), > 0.
    dt : float
        Step (s), > 0.

    Returns
    -------
    phi : (2, 2) array
        State transition for ``[x_f − x, x_m]`` dynamics written in absolute form.
    gamma : (2,) array
        Input gain, ``s⁺ = phi @ s + gamma * x``.
    """
    if not (k > 0.0 and dt > 0.0):
        raise ValueError(f"tracking differentiator needs k > 0 and dt > 0 (got k={k}, dt={dt})")
    e = math.exp(-k * dt)
    # exp(A t) for A = [[0, 1], [-k², -2k]] (double pole at -k):
    # exp(At) = e^{-kt} [[1 + kt, t], [-k² t, 1 - kt]]
    t = dt
    phi = np.array([[e * (1.0 + k * t), e * t], [-e * k * k * t, e * (1.0 - k * t)]])
    gamma = np.array([1.0 - phi[0, 0], -phi[1, 0]])
    return phi, gamma


@dataclass
class TrackingDifferentiator:
    """Vector TD with explicit state; ``n`` independent channels with one bandwidth each.

    Attributes
    ----------
    xf : (n,) array
        Filtered signal.
    xm : (n,) array
        Derivative estimate (units of the signal per second).
    """

    k: np.ndarray
    dt: float
    xf: np.ndarray
    xm: np.ndarray
    initialised: bool = False

    @classmethod
    def create(cls, k: float | np.ndarray, n: int, dt: float) -> "TrackingDifferentiator":
        kk = np.broadcast_to(np.asarray(k, dtype=float), (n,)).copy()
        td = cls(k=kk, dt=dt, xf=np.zeros(n), xm=np.zeros(n))
        td._build()
        return td

    def _build(self) -> None:
        n = self.k.size
        self._p00 = np.empty(n)
        self._p01 = np.empty(n)
        self._p10 = np.empty(n)
        self._p11 = np.empty(n)
        self._g0 = np.empty(n)
        self._g1 = np.empty(n)
        for i, ki in enumerate(self.k):
            phi, gamma = td_matrices(float(ki), self.dt)
            self._p00[i], self._p01[i], self._p10[i], self._p11[i] = phi.ravel()
            self._g0[i], self._g1[i] = gamma

    def reset(self, x: np.ndarray, xdot: np.ndarray | None = None) -> None:
        """Start the filter at ``x`` (and derivative ``xdot``, default zero)."""
        self.xf = np.array(x, dtype=float)
        self.xm = np.zeros_like(self.xf) if xdot is None else np.array(xdot, dtype=float)
        self.initialised = True

    def step(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one step with input ``x`` held over the step; returns ``(xf, xm)``.

        The first call initialises the state on the input (no start-up transient).
        """
        if not self.initialised:
            self.reset(x)
            return self.xf.copy(), self.xm.copy()
        xf = self._p00 * self.xf + self._p01 * self.xm + self._g0 * x
        xm = self._p10 * self.xf + self._p11 * self.xm + self._g1 * x
        self.xf, self.xm = xf, xm
        return xf, xm

    def step_limited(self, x: np.ndarray, mag_limit: np.ndarray, rate_limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Command filter: track ``clip(x, ±mag_limit)`` with the derivative state clipped to ``±rate_limit``.

        With infinite limits this is exactly :meth:`step`. When the rate limit is
        active the filtered value integrates the clipped rate (``xf += dt·xm``), so
        ``xm`` stays the derivative of ``xf`` (used as ν in the law); ``xf`` never
        moves more than ``rate_limit·dt`` in a period nor leaves ``±mag_limit``.
        """
        lo, hi = -mag_limit, mag_limit
        xin = np.minimum(np.maximum(x, lo), hi)
        if not self.initialised:
            self.reset(xin)
            return self.xf.copy(), self.xm.copy()
        xf = self._p00 * self.xf + self._p01 * self.xm + self._g0 * xin
        xm = self._p10 * self.xf + self._p11 * self.xm + self._g1 * xin
        if (np.abs(xm) > rate_limit).any():
            over = np.abs(xm) > rate_limit
            xm = np.minimum(np.maximum(xm, -rate_limit), rate_limit)
            xf = np.where(over, self.xf + self.dt * xm, xf)
        # The exact map can move xf by a little more than rate·dt within a period: clip the step too.
        step = self.dt * rate_limit
        xf = np.minimum(np.maximum(xf, np.maximum(self.xf - step, lo)), np.minimum(self.xf + step, hi))
        self.xf, self.xm = xf, xm
        return xf, xm
