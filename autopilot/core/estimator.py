"""Measurement filtering ahead of the law: tracking differentiators (eqs. 53–55) or Kalman.

The law sees ``η1, v1, v2`` through one of:

* ``td``: the second-order tracking differentiator per component, discretised
  exactly (:mod:`autopilot.core.td`), bandwidths ``k_eta1, k_v1, k_v2`` (rad/s);
* ``kalman``: Kalman filters (filterpy) with a constant-velocity model per NED
  axis that fuse the position measurement *and* the measured velocity rotated to
  NED (``R v1``): position and velocity are redundant (η̇1 = R v1), which the
  per-signal TDs ignore; and a constant-rate model per body axis for v2.
  ``r_*`` are the measurement standard deviations, ``q_*`` the white-acceleration
  (or angular-acceleration) spectral densities;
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
    q_v1, q_v2 : float
        Kalman white-acceleration spectral densities: linear (m²/s³, per NED axis)
        and angular (rad²/s³, per body axis). ``q_eta1`` is unused (kept for
        symmetry of the configuration).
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


def _cv_blocks(n: int, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity transition and white-acceleration process noise for n axes, state [x0, ẋ0, x1, ẋ1, …]."""
    from filterpy.common import Q_discrete_white_noise

    F1 = np.array([[1.0, dt], [0.0, 1.0]])
    Q1 = Q_discrete_white_noise(dim=2, dt=dt, var=q)
    return np.kron(np.eye(n), F1), np.kron(np.eye(n), Q1)


class _KalmanTranslation:
    """Per NED axis: state [p, v]; measurements p (r_p) and v = R v1 (r_v)."""

    def __init__(self, dt: float, r_p: float, r_v: float, q: float):
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=6, dim_z=6)
        kf.F, kf.Q = _cv_blocks(3, dt, q)
        kf.H = np.eye(6)
        kf.R = np.diag([r_p * r_p, r_v * r_v] * 3)
        kf.P = np.diag([r_p * r_p, r_v * r_v] * 3)
        self.kf = kf
        self.initialised = False

    def step(self, p_ned: np.ndarray, v_ned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.empty(6)
        z[0::2] = p_ned
        z[1::2] = v_ned
        if not self.initialised:
            self.kf.x = z.reshape(6, 1).copy()
            self.initialised = True
        else:
            self.kf.predict()
            self.kf.update(z.reshape(6, 1))
        x = self.kf.x[:, 0]
        return x[0::2].copy(), x[1::2].copy()


class _KalmanRates:
    """Per body axis: state [ω, ω̇]; measurement ω."""

    def __init__(self, dt: float, r: float, q: float):
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.F, kf.Q = _cv_blocks(3, dt, q)
        H = np.zeros((3, 6))
        H[0, 0] = H[1, 2] = H[2, 4] = 1.0
        kf.H = H
        kf.R = np.eye(3) * r * r
        kf.P = np.diag([r * r, 1.0] * 3)
        self.kf = kf
        self.initialised = False

    def step(self, w: np.ndarray) -> np.ndarray:
        if not self.initialised:
            self.kf.x = np.zeros((6, 1))
            self.kf.x[0::2, 0] = w
            self.initialised = True
        else:
            self.kf.predict()
            self.kf.update(np.asarray(w, float).reshape(3, 1))
        return self.kf.x[0::2, 0].copy()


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
            self._kt = _KalmanTranslation(dt, cfg.r_eta1, cfg.r_v1, cfg.q_v1)
            self._kr = _KalmanRates(dt, cfg.r_v2, cfg.q_v2)
            self._f = None
        else:
            self._f = None

    def step(self, eta1: np.ndarray, R: np.ndarray, v1: np.ndarray, v2: np.ndarray) -> StateEstimate:
        """Filter one sample (SI, NED/FRD) and return the estimate."""
        if self.cfg.kind == "kalman":
            R = np.array(R, float)
            p, v = self._kt.step(np.asarray(eta1, float), R @ np.asarray(v1, float))
            return StateEstimate(eta1=p, R=R, v1=R.T @ v, v2=self._kr.step(v2))
        if self._f is None:
            return StateEstimate(eta1=np.array(eta1, float), R=np.array(R, float), v1=np.array(v1, float), v2=np.array(v2, float))
        fe, fv1, fv2 = self._f
        e, _ = fe.step(np.asarray(eta1, float))
        a, _ = fv1.step(np.asarray(v1, float))
        b, _ = fv2.step(np.asarray(v2, float))
        return StateEstimate(eta1=e, R=np.array(R, float), v1=a, v2=b)
