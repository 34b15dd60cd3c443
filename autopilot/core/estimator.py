"""Measurement filtering ahead of the law: tracking differentiators (eqs. 53–55) or Kalman.

The law sees ``η1, v1, v2`` through one of:

* ``td``: the second-order tracking differentiator per component, discretised
  exactly (:mod:`autopilot.core.td`), bandwidths ``k_eta1, k_v1, k_v2`` (rad/s);
* ``kalman``: a constant-velocity Kalman filter per component (filterpy), with
  measurement standard deviation ``r`` and white-acceleration spectral density ``q``
  per signal;
* ``none``: the measurements as they are.

The attitude ``R`` is passed through (the paper filters η1, v1, v2 only).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.core.td import TrackingDifferentiator
from autopilot.core.types import StateEstimate

FILTER_KINDS = ("td", "kalman", "none")


@dataclass(frozen=True)
class FilterConfig:
    """Which filter and its parameters.

    Attributes
    ----------
    kind : str
        ``td``, ``kalman`` or ``none``.
    k_eta1, k_v1, k_v2 : float
        TD bandwidths (rad/s) for position, body velocity, body rate.
    r_eta1, r_v1, r_v2 : float
        Kalman measurement standard deviations (m, m/s, rad/s).
    q_eta1, q_v1, q_v2 : float
        Kalman white-acceleration spectral densities (signal units² / s³).
    """

    kind: str = "td"
    k_eta1: float = 20.0
    k_v1: float = 20.0
    k_v2: float = 40.0
    r_eta1: float = 0.05
    r_v1: float = 0.01
    r_v2: float = 0.005
    q_eta1: float = 1.0
    q_v1: float = 1.0
    q_v2: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in FILTER_KINDS:
            raise ValueError(f"filter kind {self.kind!r} not in {FILTER_KINDS}")


class _KalmanChannels:
    """Constant-velocity Kalman filters, one per component (filterpy)."""

    def __init__(self, n: int, dt: float, r: float, q: float):
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter

        self.filters = []
        for _ in range(n):
            kf = KalmanFilter(dim_x=2, dim_z=1)
            kf.F = np.array([[1.0, dt], [0.0, 1.0]])
            kf.H = np.array([[1.0, 0.0]])
            kf.R = np.array([[r * r]])
            kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=q)
            kf.P = np.diag([r * r, 1.0])
            self.filters.append(kf)
        self.initialised = False

    def step(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xf = np.empty(len(self.filters))
        xm = np.empty(len(self.filters))
        for i, kf in enumerate(self.filters):
            if not self.initialised:
                kf.x = np.array([[z[i]], [0.0]])
            else:
                kf.predict()
                kf.update(np.array([[z[i]]]))
            xf[i] = kf.x[0, 0]
            xm[i] = kf.x[1, 0]
        self.initialised = True
        return xf, xm


class StateFilter:
    """Filters a measured state into the estimate the law uses; explicit state inside."""

    def __init__(self, cfg: FilterConfig, dt: float):
        self.cfg = cfg
        if cfg.kind == "td":
            self._f = (
                TrackingDifferentiator.create(cfg.k_eta1, 3, dt),
                TrackingDifferentiator.create(cfg.k_v1, 3, dt),
                TrackingDifferentiator.create(cfg.k_v2, 3, dt),
            )
        elif cfg.kind == "kalman":
            self._f = (
                _KalmanChannels(3, dt, cfg.r_eta1, cfg.q_eta1),
                _KalmanChannels(3, dt, cfg.r_v1, cfg.q_v1),
                _KalmanChannels(3, dt, cfg.r_v2, cfg.q_v2),
            )
        else:
            self._f = None

    def step(self, eta1: np.ndarray, R: np.ndarray, v1: np.ndarray, v2: np.ndarray) -> StateEstimate:
        """Filter one sample (SI, NED/FRD) and return the estimate."""
        if self._f is None:
            return StateEstimate(eta1=np.array(eta1, float), R=np.array(R, float), v1=np.array(v1, float), v2=np.array(v2, float))
        fe, fv1, fv2 = self._f
        e, _ = fe.step(np.asarray(eta1, float))
        a, _ = fv1.step(np.asarray(v1, float))
        b, _ = fv2.step(np.asarray(v2, float))
        return StateEstimate(eta1=e, R=np.array(R, float), v1=a, v2=b)
