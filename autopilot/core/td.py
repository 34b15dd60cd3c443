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
        # Per channel (p00, p01, p10, p11, g0, g1) as Python floats: the steps below run
        # on floats, the same IEEE operations as the array form in their comments
        # (bit-identical), without numpy's per-call cost on 3-vectors.
        self._coef = tuple(zip(*(a.tolist() for a in (self._p00, self._p01, self._p10, self._p11, self._g0, self._g1))))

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
        # xf⁺ = p00 xf + p01 xm + g0 x,  xm⁺ = p10 xf + p11 xm + g1 x   (component-wise)
        xf, xm = [], []
        for (p00, p01, p10, p11, g0, g1), f, m, u in zip(self._coef, self.xf.tolist(), self.xm.tolist(),
                                                         _floats(x, len(self._coef))):
            xf.append(p00 * f + p01 * m + g0 * u)
            xm.append(p10 * f + p11 * m + g1 * u)
        self.xf, self.xm = np.array(xf), np.array(xm)
        return self.xf, self.xm

    def step_limited(self, x: np.ndarray, mag_limit: np.ndarray, rate_limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Command filter: track ``clip(x, ±mag_limit)`` with the derivative state clipped to ``±rate_limit``.

        With infinite limits this is exactly :meth:`step`. When the rate limit is
        active the filtered value integrates the clipped rate (``xf += dt·xm``), so
        ``xm`` stays the derivative of ``xf`` (used as ν in the law); ``xf`` never
        moves more than ``rate_limit·dt`` in a period nor leaves ``±mag_limit``.
        """
        n = len(self._coef)
        return self.step_limited_floats(_floats(x, n), _floats(mag_limit, n), _floats(rate_limit, n))

    def step_limited_floats(self, x, mag, rate) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step_limited` with ``x`` and the limits given as sequences of n floats."""
        if not self.initialised:
            self.reset([_clip(u, -m, m) for u, m in zip(x, mag)])
            return self.xf.copy(), self.xm.copy()
        dt = self.dt
        xf, xm = [], []
        any_over = False
        for (p00, p01, p10, p11, g0, g1), f, m, u, lim, r in zip(self._coef, self.xf.tolist(), self.xm.tolist(),
                                                                 x, mag, rate):
            u = _clip(u, -lim, lim)  # the input, clipped to ±mag_limit
            f1 = p00 * f + p01 * m + g0 * u
            m1 = p10 * f + p11 * m + g1 * u
            if abs(m1) > r:  # rate limit: clip the derivative, integrate it
                any_over = True
                m1 = _clip(m1, -r, r)
                f1 = f + dt * m1
            # The exact map can move xf by a little more than rate·dt within a period: clip the step too.
            step = dt * r
            xf.append(_clip(f1, _max(f - step, -lim), _min(f + step, lim)))
            xm.append(m1)
        if any_over:  # as the array form: once one channel is over, xm is clipped on all (the identity but for -0.0 or NaN limits)
            xm = [_clip(m, -r, r) for m, r in zip(xm, rate)]
        self.xf, self.xm = np.array(xf), np.array(xm)
        return self.xf, self.xm


def _floats(a, n: int) -> list:
    """``a`` broadcast to ``n`` entries, as a list of Python floats."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (n,):
        return a.tolist()
    return np.broadcast_to(np.asarray(a, dtype=float), (n,)).tolist()


def _max(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN propagates; of two equal values, ``b``, as numpy's SIMD loop)."""
    return a if (a > b or a != a) else b


def _min(a: float, b: float) -> float:
    """``np.minimum`` of two floats (NaN propagates; of two equal values, ``b``, as numpy's SIMD loop)."""
    return a if (a < b or a != a) else b


def _clip(v: float, lo: float, hi: float) -> float:
    """``np.minimum(np.maximum(v, lo), hi)`` of floats."""
    v = v if (v > lo or v != v) else lo
    return v if (v < hi or v != v) else hi
