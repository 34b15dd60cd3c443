"""Thruster-lag compensation and the limited command filter."""
import math

import numpy as np

from autopilot.core.actuator import LagCompensator
from autopilot.core.td import TrackingDifferentiator


def _lag(f, u, tau, dt):
    return f + (1 - math.exp(-dt / tau)) * (u - f)


def test_deadbeat_inverse_reaches_the_desired_thrust_one_period_later():
    """A real first-order thruster driven by the compensated command produces f_d one period later."""
    tau, dt = np.array([0.05, 0.1, 0.0]), 0.01
    comp = LagCompensator(tau, dt, -np.full(3, 1e4), np.full(3, 1e4))
    f_true = np.zeros(3)
    rng = np.random.default_rng(0)
    for _ in range(200):
        f_d = rng.uniform(-100, 100, size=3)
        u, limited = comp.step(f_d)
        assert not limited.any()
        f_true = np.array([_lag(f, uu, t, dt) if t > 0 else uu for f, uu, t in zip(f_true, u, tau)])
        np.testing.assert_allclose(f_true, f_d, atol=1e-9)
        np.testing.assert_allclose(comp.f_hat, f_true, atol=1e-9)


def test_limits_are_respected_and_reported_and_the_model_follows_the_clipped_command():
    tau, dt = np.array([0.05]), 0.01
    comp = LagCompensator(tau, dt, np.array([-40.0]), np.array([50.0]))
    f_true = 0.0
    for _ in range(100):
        u, limited = comp.step(np.array([49.0]))
        assert -40.0 <= u[0] <= 50.0
        f_true = _lag(f_true, u[0], 0.05, dt)
        assert abs(comp.f_hat[0] - f_true) < 1e-9
    assert limited[0] == False  # noqa: E712 (settled: 49 N is reachable)
    u, limited = comp.step(np.array([-39.0]))  # a big step down: the deadbeat command clips at −40
    assert limited[0] and u[0] == -40.0


def test_limited_filter_equals_the_plain_td_without_limits_and_obeys_limits_with_them():
    dt = 0.01
    a = TrackingDifferentiator.create(100.0, 3, dt)
    b = TrackingDifferentiator.create(100.0, 3, dt)
    rng = np.random.default_rng(1)
    inf = np.full(3, np.inf)
    for _ in range(300):
        x = rng.normal(size=3)
        np.testing.assert_array_equal(a.step(x)[0], b.step_limited(x, inf, inf)[0])
    c = TrackingDifferentiator.create(100.0, 3, dt)
    mag, rate = np.array([1.0, 1.0, 2.0]), np.array([3.0, 3.0, 8.0])
    prev = None
    for _ in range(500):
        xf, xm = c.step_limited(10 * rng.normal(size=3), mag, rate)
        assert np.all(np.abs(xf) <= mag + 1e-12) and np.all(np.abs(xm) <= rate + 1e-12)
        if prev is not None:  # the filtered command moves no faster than the rate limit
            assert np.all(np.abs(xf - prev) <= rate * dt + 1e-12)
        prev = xf
