"""C² trajectory pieces the guidance modes are made of: knots joined by quintics, and a blend of two references.

References are callables ``t -> (η_d, η̇_d, η̈_d)`` (NED world frame, m, m/s, m/s², each a (3,) array, ``t`` in
s), as in :mod:`autopilot.guidance.approach`. Both pieces here are pure and C² (position, velocity and
acceleration continuous), which the law needs: its tracking differentiators and the command filter ν
differentiate the reference's derivatives.

* :class:`KnotPath`: a trajectory sampled at knots ``t_k = t0 + k h`` with position, velocity and acceleration
  at each knot (what :mod:`autopilot.guidance.goto` integrates), joined on each interval by the quintic that
  matches all three at both ends (quintic Hermite). The returned velocity and acceleration are the
  polynomial's own derivatives, so they are exactly those of the returned position, and the path is C² at
  every knot by construction. Evaluation is one index and one Horner step (tens of µs). After its last knot,
  ``tail`` (another reference) takes over; the caller makes it agree with the last knot (a :class:`Blend`).
* :class:`Blend`: ``r = s·a + (1 − s)·b`` with ``s`` the quintic step 1 → 0 over ``[t0, t0 + T]``: C² when ``a``
  and ``b`` are, equal to ``a`` before ``t0`` and to ``b`` after ``t0 + T``. It adds at most
  ``1.875 ‖a − b‖ / T`` of speed and ``5.77 ‖a − b‖ / T² + 3.75 ‖ȧ − ḃ‖ / T + ‖ä − b̈‖`` of acceleration,
  hence :func:`blend_duration`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.guidance.approach import QUINTIC_PEAK_ACCEL, QUINTIC_PEAK_RATE, _quintic_down

__all__ = ["KnotPath", "Blend", "blend_duration"]


class KnotPath:
    """Quintic Hermite through knots ``(t0 + k h, P[k], V[k], A[k])``, then ``tail`` (or the last quintic
    extrapolated when there is none). Before ``t0``: ``before`` if given (the reference this one replaced),
    else the first quintic extrapolated.

    Parameters
    ----------
    t0_s, h_s : first knot time and knot spacing (s).
    P, V, A : (n, 3) arrays, n ≥ 2: position (m), velocity (m/s), acceleration (m/s²), NED.
    tail, before : references ``t -> (η, η̇, η̈)`` or None.
    """

    def __init__(self, t0_s: float, h_s: float, P: np.ndarray, V: np.ndarray, A: np.ndarray, tail=None,
                 before=None):
        P, V, A = (np.asarray(x, float) for x in (P, V, A))
        if P.ndim != 2 or P.shape[0] < 2 or P.shape[1] != 3 or V.shape != P.shape or A.shape != P.shape:
            raise ValueError(f"knots must be (n>=2, 3) arrays of equal shape (got {P.shape}, {V.shape}, {A.shape})")
        self.t0_s = float(t0_s)
        self.h_s = float(h_s)
        self.n = P.shape[0]
        self.t_end_s = self.t0_s + (self.n - 1) * self.h_s
        self.tail = tail
        self.before = before
        h = self.h_s
        p0, p1 = P[:-1], P[1:]
        v0, v1 = V[:-1] * h, V[1:] * h
        a0, a1 = A[:-1] * h * h, A[1:] * h * h
        dp = p1 - p0
        c = np.empty((self.n - 1, 6, 3))  # p(u) = Σ c_i u^i on u = (t − t_k)/h ∈ [0, 1]
        c[:, 0] = p0
        c[:, 1] = v0
        c[:, 2] = 0.5 * a0
        c[:, 3] = 10.0 * dp - 6.0 * v0 - 4.0 * v1 - 1.5 * a0 + 0.5 * a1
        c[:, 4] = -15.0 * dp + 8.0 * v0 + 7.0 * v1 + 1.5 * a0 - a1
        c[:, 5] = 6.0 * dp - 3.0 * v0 - 3.0 * v1 - 0.5 * a0 + 0.5 * a1
        self._c = c
        self.knots = (P, V, A)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t < self.t0_s and self.before is not None:
            return self.before(t)
        if t > self.t_end_s and self.tail is not None:
            return self.tail(t)
        x = (t - self.t0_s) / self.h_s
        k = min(max(int(math.floor(x)), 0), self.n - 2)
        u = x - k
        c = self._c[k]
        h = self.h_s
        p = c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))))
        dp = c[1] + u * (2.0 * c[2] + u * (3.0 * c[3] + u * (4.0 * c[4] + u * 5.0 * c[5])))
        ddp = 2.0 * c[2] + u * (6.0 * c[3] + u * (12.0 * c[4] + u * 20.0 * c[5]))
        return p, dp / h, ddp / (h * h)


@dataclass(frozen=True)
class Blend:
    """``s·a + (1 − s)·b``, ``s`` the quintic step from 1 (at ``t0_s``) to 0 (at ``t0_s + duration_s``)."""

    a: object
    b: object
    t0_s: float
    duration_s: float

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau = (t - self.t0_s) / self.duration_s
        if tau >= 1.0:
            return self.b(t)
        if tau <= 0.0:
            return self.a(t)
        s, ds, dds = _quintic_down(tau)
        T = self.duration_s
        ds, dds = ds / T, dds / (T * T)
        ea, dea, ddea = self.a(t)
        eb, deb, ddeb = self.b(t)
        d, dd, ddd = ea - eb, dea - deb, ddea - ddeb
        return eb + s * d, deb + s * dd + ds * d, ddeb + s * ddd + 2.0 * ds * dd + dds * d


def blend_duration(dist_m: float, dv_mps: float, speed_mps: float, accel_mps2: float, floor_s: float = 1.0) -> float:
    """The blend time (s) that keeps the speed a blend adds below ``speed_mps`` (``1.875 d / T``) and the
    acceleration it adds of the order of ``accel_mps2`` (``5.77 d / T²`` and ``3.75 Δv / T``), at least
    ``floor_s``. ``dist_m``, ``dv_mps``: the largest position and velocity mismatch over the blend."""
    return max(QUINTIC_PEAK_RATE * dist_m / speed_mps, math.sqrt(QUINTIC_PEAK_ACCEL * dist_m / accel_mps2),
               2.0 * QUINTIC_PEAK_RATE * dv_mps / accel_mps2, floor_s)
