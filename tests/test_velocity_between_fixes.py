"""The velocity between position fixes: propagated with the acceleration the nominal model expects.

Position and velocity come in one message (LOCAL_POSITION_NED); a DVL gives it at 4–10 Hz. Held between
fixes, the velocity the law sees lags the vehicle by up to a fix interval while the law keeps pushing, and
bluerov-helix at 5 Hz left the path (1.4–1.6 m, the thrusters saturated 90 % of the time). The filter now
propagates it with the pipeline's expected acceleration (autopilot/core/estimator.py,
ControlPipeline.expected_accel_ned). Oracles: the kinematics of a constant acceleration in closed form, and
Newton's law with the vehicle file's numbers for the expected acceleration.
"""
import math

import numpy as np
import pytest

from auv.config import load_scenario, load_vehicle
from auv.frames import rot_zyx
from autopilot.core.estimator import BIAS_TIME_S, FilterConfig, StateFilter
from autopilot.pipeline import ControlPipeline

DT = 0.01


def _fly_between_fixes(kind: str, a_ned, steps: int = 19, mode: str = "model"):
    """A fix at t = 0 (p0, v0), then ``steps`` periods without one, the acceleration ``a_ned`` given."""
    f = StateFilter(FilterConfig(kind=kind, velocity_between_fixes=mode), DT)
    R = rot_zyx(0.0, 0.0, 0.7)
    p0, v0 = np.array([1.0, -2.0, 3.0]), np.array([0.3, -0.1, 0.05])
    f.eta1_time_s = 0.0
    f.step(p0, R, R.T @ v0, np.zeros(3))
    out = []
    for _ in range(steps):
        f.eta1_time_s = 0.0  # the same sample: no new fix
        est = f.step(p0, R, R.T @ v0, np.zeros(3), accel_ned=a_ned)  # the caller's held inputs
        out.append((est.eta1, R @ est.v1))
    return p0, v0, out


@pytest.mark.parametrize("kind", ["none", "td"])
def test_between_fixes_the_velocity_and_position_follow_a_constant_acceleration(kind):
    a = np.array([0.5, -0.2, 0.1])
    p0, v0, out = _fly_between_fixes("none", a)
    for k, (p, v) in enumerate(out, start=1):
        t = k * DT
        np.testing.assert_allclose(v, v0 + a * t, rtol=0, atol=1e-12)
        # trapezoid in the velocity, exact for a constant acceleration
        np.testing.assert_allclose(p, p0 + v0 * t + 0.5 * a * t * t, rtol=0, atol=1e-12)
    if kind == "td":  # the td filter gets the propagated values as its input (its own lag on top)
        _, _, out_td = _fly_between_fixes("td", a)
        assert np.linalg.norm(out_td[-1][1] - v0) > 0.5 * np.linalg.norm(a * 19 * DT)


def test_kalman_predicts_with_the_acceleration_as_its_input():
    a = np.array([0.5, -0.2, 0.1])
    p0, v0, out = _fly_between_fixes("kalman", a)
    _, _, held = _fly_between_fixes("kalman", None)
    for k, ((p, v), (ph, vh)) in enumerate(zip(out, held), start=1):
        t = k * DT
        # the input adds exactly the constant-acceleration terms to the constant-velocity prediction
        np.testing.assert_allclose(v - vh, a * t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(p - ph, 0.5 * a * t * t, rtol=0, atol=1e-12)


def test_without_an_acceleration_the_velocity_is_held_as_before():
    p0, v0, out = _fly_between_fixes("none", None)
    for k, (p, v) in enumerate(out, start=1):
        np.testing.assert_allclose(v, v0, rtol=0, atol=1e-15)
        np.testing.assert_allclose(p, p0 + v0 * k * DT, rtol=0, atol=1e-12)


def test_expected_acceleration_is_newtons_law_with_the_vehicle_files_numbers():
    veh = load_vehicle("bluerov")
    pipe = ControlPipeline(veh, load_scenario("bluerov-helix"), "mlnn", DT, actuators="thrusters")
    M = np.array([veh.mass_kg - a for a in veh.added_mass])  # the file's mass and added mass (FRD)
    w = veh.mass_kg * veh.gravity_mps2 - veh.buoyancy_N
    # at rest, level, no thrust yet: the net weight alone, straight down
    a = pipe.expected_accel_ned(np.eye(3), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(a, [0.0, 0.0, w / M[2]], rtol=0, atol=1e-12)
    # a surge thrust of 10 N on a vehicle yawed 90° (nose east), moving at 0.2 m/s ahead, no rates:
    # (10 − d_lin·0.2 − d_quad·0.04) / M_x to the east, the weight down
    pipe._force_prev = np.array([10.0, 0.0])
    R = rot_zyx(0.0, 0.0, math.pi / 2)
    a = pipe.expected_accel_ned(R, np.array([0.2, 0.0, 0.0]), np.zeros(3))
    drag = veh.linear_damping[0] * 0.2 + veh.quadratic_damping[0] * 0.04
    np.testing.assert_allclose(a, [0.0, (10.0 - drag) / M[0], w / M[2]], rtol=0, atol=1e-12)
    # a pure yaw rate at forward speed, no force, M_x = M_y: the NED velocity does not turn (no sway force)
    # a yaw rate at forward speed and no force: the body sway equation M_y v̇ = −M_x u r, seen in NED
    # (d/dt R v1 = R (v̇1 + ω × v1)): r u (1 − M_x/M_y) sideways, besides the drag and the weight
    pipe._force_prev = np.zeros(2)
    u, r = 0.2, 0.5
    a = pipe.expected_accel_ned(np.eye(3), np.array([u, 0.0, 0.0]), np.array([0.0, 0.0, r]))
    np.testing.assert_allclose(a, [-drag / M[0], r * u * (1.0 - M[0] / M[1]), w / M[2]], rtol=0, atol=1e-12)


def test_hold_ignores_the_acceleration():
    p0, v0, out = _fly_between_fixes("none", np.array([0.5, -0.2, 0.1]), mode="hold")
    for k, (p, v) in enumerate(out, start=1):
        np.testing.assert_allclose(v, v0, rtol=0, atol=1e-15)
        np.testing.assert_allclose(p, p0 + v0 * k * DT, rtol=0, atol=1e-12)


def test_an_acceleration_the_model_misses_is_learnt_from_the_fixes():
    """The vehicle accelerates at a constant ``a`` the caller's model does not know (it says 0), with 5 Hz fixes
    of the true velocity. Each fix's innovation over its interval ``T`` is ``a − b``, taken with the gain
    ``g = T/(T + τ)``: after ``n`` fixes the bias is ``a (1 − (1 − g)^n)`` in the body frame (closed form)."""
    a = np.array([0.3, 0.0, -0.1])
    R = rot_zyx(0.1, -0.05, 1.0)
    f = StateFilter(FilterConfig(kind="none", velocity_between_fixes="model"), DT)
    v0 = np.array([0.2, 0.1, 0.0])
    T = 20 * DT
    g = T / (T + BIAS_TIME_S)
    for k in range(20 * 12 + 1):  # fixes at k = 0, 20, …, 240
        fix = 20 * (k // 20)
        f.eta1_time_s = fix * DT
        f.step(np.zeros(3), R, R.T @ (v0 + a * fix * DT), np.zeros(3), accel_ned=np.zeros(3))
        if k % 20 == 0:
            n = k // 20
            np.testing.assert_allclose(f.accel_bias_body, R.T @ a * (1.0 - (1.0 - g) ** n), rtol=0, atol=1e-12)
    assert np.linalg.norm(f.accel_bias_body - R.T @ a) < 0.01 * np.linalg.norm(a)  # 12 fixes: (2/3)^12 = 0.8 %
