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

Position slower than the loop (a DVL gives 4–10 Hz): the loop tells the filter the
vehicle time of the position sample in each step's input (:attr:`StateFilter.eta1_time_s`),
so the filter knows whether the sample is new. Between new samples the position is
propagated over each control period ``dt`` with the kinematics ``η̇1 = R v1`` (Fossen
2021, eq. 2.18), R the newest attitude, so that e1 does not step when the next sample
arrives:

* ``td`` and ``none``: the propagated position is their input (``none``: the output);
* the velocity (``velocity_between_fixes``): held, or (``model``), when the caller gives the acceleration
  its model expects over the period (``accel_ned``: the pipeline's thrust delivered, net weight and the
  vehicle file's damping, :meth:`autopilot.pipeline.ControlPipeline.expected_accel_ned`), propagated with it, the position then with
  the mean of the two velocities; for ``kalman`` it is the predict step's input. A vehicle's EKF does this
  between DVL fixes with its accelerometers. What the model misses (a steady disturbance the thrust holds:
  the model alone then predicts an acceleration the vehicle does not have) is learnt from each fix: the
  fix's velocity minus the propagated one, over the fix interval, is the mean acceleration missed, taken with
  a time constant into a body-frame bias (:attr:`StateFilter.accel_bias_body`, :data:`BIAS_TIME_S`) added to
  ``accel_ned``. Position at the loop rate never propagates, so nothing of this runs there;
* ``kalman``: the predict step runs every period, the update (position and velocity,
  one message) only when a new sample arrives, with the measurement variances
  ``r²·dt/Δt`` for a sample ``Δt`` after the previous one: ``r`` is the noise of a sample
  of one control period, and a sample that stands for ``Δt`` carries the information of
  ``Δt/dt`` of them, so the estimate keeps the bandwidth (the lag) it was tuned for at the
  loop rate. Measured, bluerov-helix 40 s in lockstep against the HIL plant with ATTITUDE at
  50 Hz and position at 25 / 10 Hz (tests/test_sensor_rates_hil.py): true position error
  0.071 / 0.071 m with the scaling, 1.39 / 2.36 m with ``r²`` (full rate: 0.067 m).

A new sample (or ``eta1_time_s`` None, the offline simulator) is used as it is: with
position at the loop rate the filter computes what it computed without timestamps, bit
for bit. The age a sample has when it arrives (latency) is not compensated here
(:mod:`autopilot.core.predictor`).

:func:`attitude_at` brings an attitude sample forward to a later instant with the body
rates (the loop aligns a slower attitude stream with the rates, see
:meth:`autopilot.loop.runner.Runner._measurement`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv.frames import skew

from autopilot.core.td import TrackingDifferentiator
from autopilot.core.types import StateEstimate

FILTER_KINDS = ("td", "kalman", "none")
VELOCITY_BETWEEN_FIXES = ("hold", "model")
BIAS_TIME_S = 0.4
"""Time constant (s) of the acceleration bias: each fix ``T`` after the previous one moves it by ``T/(T + τ)`` of
its velocity innovation per ``T`` (a 5 Hz DVL: a third; 25 Hz: a tenth, where the velocity's noise over the
shorter interval is five times larger in an acceleration)."""


def attitude_at(R: np.ndarray, rate_body_radps: np.ndarray, h_s: float) -> np.ndarray:
    """The attitude ``h_s`` after ``R`` at constant body rate: ``R · exp(S(ω) h)`` (Rodrigues).

    Parameters
    ----------
    R : (3, 3) array
        Attitude, body FRD → NED.
    rate_body_radps : (3,) array
        Body rate ω (rad/s, FRD), held over the step.
    h_s : float
        Step (s); 0 gives ``R`` itself.

    Returns
    -------
    (3, 3) array, orthonormal (``Ṙ = R S(ω)``, Fossen 2021 eq. 2.27, integrated exactly).
    """
    if h_s == 0.0:
        return R
    th = np.asarray(rate_body_radps, float) * h_s
    a = math.sqrt(float(th @ th))
    K = skew(th)
    if a < 1e-9:  # sin a / a → 1, (1 − cos a) / a² → 1/2
        return R @ (np.eye(3) + K + 0.5 * (K @ K))
    return R @ (np.eye(3) + (math.sin(a) / a) * K + ((1.0 - math.cos(a)) / (a * a)) * (K @ K))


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
    velocity_between_fixes : str
        ``hold`` (the last fix's velocity, the default) or ``model`` (propagated with the caller's expected
        acceleration and the learnt bias; the module docstring). ``model`` is for a vehicle whose file models
        its damping: measured in lockstep against the HIL plant, bluerov-helix 40 s with position at 5 / 10 / 25
        Hz: 1.38 / 0.071 / 0.071 m held, 0.076 / 0.070 / 0.071 m propagated (0.067 m at full rate). On the
        paper vehicle (no damping in its file, Table 2's time-varying forces held by the thrust) propagation
        stepped e1 by millimetres at each 5 Hz fix while the bias learnt, where holding steps it by 3e-6 m
        (tests/test_sensor_rates.py), and did not make 10 or 25 Hz fly; it holds.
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
    velocity_between_fixes: str = "hold"

    def __post_init__(self) -> None:
        if self.kind not in FILTER_KINDS:
            raise ValueError(f"filter kind {self.kind!r} not in {FILTER_KINDS}")
        if self.velocity_between_fixes not in VELOCITY_BETWEEN_FIXES:
            raise ValueError(f"velocity_between_fixes {self.velocity_between_fixes!r} not in {VELOCITY_BETWEEN_FIXES}")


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
        self.R_period = kf.R  # measurement covariance of a sample that stands for one control period

    def predict(self, accel_ned: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One period without a measurement: NED position, velocity. The constant-velocity model, or with
        ``accel_ned`` (m/s², NED) the acceleration the caller expects over the period as its input."""
        if accel_ned is None:
            self.kf.predict()
        else:
            dt = self.kf.F[0, 1]
            Bu = np.zeros((6, 1))
            Bu[0::2, 0] = 0.5 * dt * dt * np.asarray(accel_ned, float)
            Bu[1::2, 0] = dt * np.asarray(accel_ned, float)
            self.kf.predict()
            self.kf.x = self.kf.x + Bu
        x = self.kf.x[:, 0]
        return x[0::2].copy(), x[1::2].copy()

    def step(self, p_ned: np.ndarray, v_ned: np.ndarray, periods: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Predict one period and update with a sample that stands for ``periods`` control periods
        (its measurement covariance divided by ``periods``, see the module docstring)."""
        z = np.empty(6)
        z[0::2] = p_ned
        z[1::2] = v_ned
        if not self.initialised:
            self.kf.x = z.reshape(6, 1).copy()
            self.initialised = True
        else:
            self.kf.predict()
            self.kf.update(z.reshape(6, 1), R=self.R_period if periods == 1 else self.R_period / periods)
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
    """Filters a measured state into the estimate the law uses; explicit state inside.

    Attributes
    ----------
    eta1_time_s : float or None
        Vehicle time (s) of the position sample in the next :meth:`step`'s input, set by the
        caller that holds the samples (the loop, :meth:`autopilot.loop.runner.Runner._measurement`);
        a step whose time equals the previous step's has no new position (see the module
        docstring). None: every step brings a new sample.
    """

    def __init__(self, cfg: FilterConfig, dt: float):
        self.cfg = cfg
        self.dt = dt
        self.eta1_time_s: float | None = None
        self._t_eta1: float | None = None  # vehicle time of the previous step's position sample
        self._periods = 1  # control periods since the previous new position sample, this step's included
        self._eta1_in: np.ndarray | None = None  # the previous step's position input (measured or propagated), NED m
        self._v_ned_in: np.ndarray | None = None  # the previous step's NED velocity input (measured or propagated)
        #: body-frame acceleration (m/s²) the caller's model misses (a disturbance the thrust holds, say),
        #: learnt from each new fix's velocity against the propagated one; added to ``accel_ned``
        self.accel_bias_body = np.zeros(3)
        self._propagated = False  # whether a propagation with accel_ned ran since the previous fix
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

    def _learn_bias(self, dv_ned: np.ndarray, R: np.ndarray, periods: int) -> None:
        """A new fix's velocity minus the one propagated to it over ``periods`` control periods: the mean
        acceleration the model missed over them, in the body frame, taken in with the gain ``T/(T + τ)``
        (:data:`BIAS_TIME_S`)."""
        T = periods * self.dt
        self.accel_bias_body = self.accel_bias_body + (T / (T + BIAS_TIME_S)) * (R.T @ dv_ned) / T

    def _new_position(self) -> bool:
        """Whether this step's position sample is new (and remember its time)."""
        t = self.eta1_time_s
        new = t is None or self._eta1_in is None or t != self._t_eta1
        self._t_eta1 = t
        self._periods = 1 if new else self._periods + 1
        return new

    def step(self, eta1: np.ndarray, R: np.ndarray, v1: np.ndarray, v2: np.ndarray,
             accel_ned: np.ndarray | None = None) -> StateEstimate:
        """Filter one sample (SI, NED/FRD) and return the estimate.

        Parameters
        ----------
        eta1 : (3,) array
            Position sample, NED (m); ignored when it is not new (:attr:`eta1_time_s`).
        R : (3, 3) array
            Attitude, body FRD → NED.
        v1 : (3,) array
            Body velocity (m/s, FRD): the position sample's NED velocity in the body frame of ``R``.
        v2 : (3,) array
            Body rates (rad/s, FRD).
        accel_ned : (3,) array or None
            The NED acceleration (m/s²) the caller's model expects over the period just ended (the thrust
            delivered, weight, damping): with ``velocity_between_fixes = "model"`` the velocity is propagated
            with it between position samples, and at a new one it closes the last period of the propagation
            the bias is learnt from (module docstring). None (or ``hold``) holds the velocity.
        """
        periods = self._periods  # periods the previous sample stood for, if this one is new
        new = self._new_position()
        R_arr = np.asarray(R, float)
        if self.cfg.velocity_between_fixes == "hold":
            accel_ned = None
        if accel_ned is not None:
            accel_ned = np.asarray(accel_ned, float) + R_arr @ self.accel_bias_body
        if self.cfg.kind == "kalman":
            R = np.array(R, float)
            if new:
                v_meas = R @ np.asarray(v1, float)
                if self._propagated and self._kt.initialised and accel_ned is not None:
                    # the propagation carried on to this fix's instant, against the fix
                    self._learn_bias(v_meas - (self._kt.kf.x[1::2, 0] + self.dt * accel_ned), R, periods)
                self._propagated = False
                p, v = self._kt.step(np.asarray(eta1, float), v_meas, periods)
            else:
                self._propagated = self._propagated or accel_ned is not None
                p, v = self._kt.predict(accel_ned)
            self._eta1_in = p
            return StateEstimate(eta1=p, R=R, v1=R.T @ v, v2=self._kr.step(v2))
        if new:
            e_in = eta1
            v_meas = R_arr @ np.asarray(v1, float)
            if self._propagated and self._v_ned_in is not None and accel_ned is not None:
                # the propagation carried on to this fix's instant, against the fix
                self._learn_bias(v_meas - (self._v_ned_in + self.dt * accel_ned), R_arr, periods)
            self._propagated = False
            self._v_ned_in = v_meas
        else:  # η̇1 = R v1 over one period, from the previous input; v̇_ned = accel_ned if given
            if accel_ned is not None and self._v_ned_in is not None:
                self._propagated = True
                v_prev = self._v_ned_in
                self._v_ned_in = v_prev + self.dt * np.asarray(accel_ned, float)
                v1 = np.asarray(R, float).T @ self._v_ned_in
                e_in = self._eta1_in + 0.5 * self.dt * (v_prev + self._v_ned_in)
            else:
                e_in = self._eta1_in + self.dt * (np.asarray(R, float) @ np.asarray(v1, float))
        if self._f is None:
            out = StateEstimate(eta1=np.array(e_in, float), R=np.array(R, float), v1=np.array(v1, float),
                                v2=np.array(v2, float))
            self._eta1_in = out.eta1.copy()  # the estimate is the caller's (the predictor may work on it)
            return out
        fe, fv1, fv2 = self._f
        self._eta1_in = np.array(e_in, float)
        e, _ = fe.step(self._eta1_in)
        a, _ = fv1.step(np.asarray(v1, float))
        b, _ = fv2.step(np.asarray(v2, float))
        return StateEstimate(eta1=e, R=np.array(R, float), v1=a, v2=b)
