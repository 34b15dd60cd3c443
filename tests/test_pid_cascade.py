"""The cascaded PID baseline (autopilot/core/pid.py): the loops, the heading rule, the gains' rule, anti-windup.

Before this design (the PID of 7cf3b43, thrust vectoring that always pushed forward), measured with
``simulate(..., "pid", actuators="thrusters")``: paper-helix diverged at 80.6 s, paper-mismatch at 130.7 s (at
60 s already 37.5 m off the path: at 0.4 s a force behind the vehicle turned it round at the 0.5 rad/s rate
limit, and it never stopped turning), bluerov-helix 1.34 m over the last half of 120 s (1.65 m of 600 s).
The closed-loop runs below are short (60–120 s); the 600 s figures are in the report of issue 15.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auv.config import load_vehicle
from autopilot.core.controllers import make_controller
from autopilot.core.law import VehicleModel
from autopilot.core.pid import CascadedPID, PIDConfig, sqrt_controller, wrench_authority
from autopilot.core.types import RefSample, StateEstimate
from autopilot.pipeline import model_of
from autopilot.sim.offline import simulate
from mixers.allocation import Allocator

PAPER = load_vehicle("paper")
DT = 0.01


def _authority(veh):
    a = Allocator(veh.thrusters)
    lower = np.array([-t.max_reverse_N for t in veh.thrusters])
    upper = np.array([t.max_forward_N for t in veh.thrusters])
    return wrench_authority(a.P, lower, upper, a.P @ np.array([0.0, -veh.net_weight_N, 0.0, 0.0, 0.0]))


def _rot_z(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _state(yaw=0.0, v_body=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), pos=(0.0, 0.0, 0.0)):
    return StateEstimate(np.array(pos, float), _rot_z(yaw), np.array(v_body, float), np.array(rates, float))


def _ref(pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0)):
    return RefSample(np.array(pos, float), np.array(vel, float), np.array(acc, float))


def _pid(model=None, **cfg):
    return CascadedPID(model or model_of(PAPER), PIDConfig(**cfg), DT, lambda1=32.0, rho=(0.048, 0.0, 0.0))


# ------------------------------------------------------------------------------ closed loop (short runs)

def test_paper_helix_flies_past_where_it_diverged():
    """90 s: the old PID diverged at 80.6 s. Measured 0.217 m over the last half (0.280 m at most over the run),
    0.4 % of periods saturated; bound 0.5 m."""
    r = simulate("paper-helix", "pid", actuators="thrusters", duration_s=90.0, record=False).summary()
    assert r["diverged_at_s"] is None
    assert r["max_pos_err_last_half_m"] < 0.5
    assert r["thruster_saturation_fraction"] < 0.02  # measured 0.0039


def test_paper_mismatch_holds_the_heavier_plant_and_the_weak_thruster():
    """60 s of paper-mismatch (20 % heavier, a heave thruster 30 % weak): the old PID was 37.5 m off over the
    last half. Measured 0.264 m with the thrusters' authority (0.135 m on the default limits); bound 0.3 m. The 107 N of weight the model lacks sinks the vehicle 0.94 m at first;
    the heave integrator takes it within the first half (measured 0.015 m of depth error over the last half;
    bound 0.05 m). The nose's end settles: with the limits from the thrusters (``set_authority``, wired in the
    pipeline) the cascade flips once, at 0.44 s, braking the first sink, and keeps that end (measured: one flip,
    0.264 m); the old PID turned round at 0.4 s and then spun at its rate limit."""
    flips = []

    def hook(t, x, pipe):
        flips.append(pipe.law._sigma)

    res = simulate("paper-mismatch", "pid", actuators="thrusters", duration_s=60.0, hook=hook)
    r, a = res.summary(), res.arrays
    assert r["diverged_at_s"] is None
    assert r["max_pos_err_last_half_m"] < 0.3
    half = len(a["t"]) // 2
    assert np.max(np.abs(a["eta1"][half:, 2] - a["eta_d"][half:, 2])) < 0.05
    sigma = np.array(flips)
    changes = np.flatnonzero(np.diff(sigma) != 0)
    assert len(changes) <= 1 and (len(changes) == 0 or a["t"][changes[0]] < 1.0), a["t"][changes]


def test_bluerov_helix_tracks_far_better_than_the_old_pid():
    """120 s of bluerov-helix (realistic plant, noise, T200s): the old PID 1.34 m over the last half. Measured
    0.272 m (its worst stretch, 80–120 s, when the scaled Table 2 side force outgrows what the hull's drag at
    0.2 m/s can hold and it turns through it, as the NN law does); bound 0.5 m."""
    r = simulate("bluerov-helix", "pid", actuators="thrusters", duration_s=120.0, record=False).summary()
    assert r["diverged_at_s"] is None
    assert r["max_pos_err_last_half_m"] < 0.5


# ------------------------------------------------------------------------------ the heading rule (the fix)

def test_a_force_behind_the_vehicle_is_met_with_reverse_thrust_not_a_turn():
    """The old PID's failure: a braking force turned the nose round (no reverse thrust). Now the nose goes to the
    nearer end of the force's line: facing north, a force south gives reverse surge and no heading change."""
    pid = _pid()
    est = _state(yaw=0.0, v_body=(0.5, 0.0, 0.0))  # 0.5 m/s faster than the reference (at rest)
    wrench, d = pid.step(est, _ref())
    assert d.force_ned[0] < 0 and wrench[0] < 0  # brake: reverse thrust along the nose
    assert d.thrust_sign == -1.0 and abs(d.yaw_sp) < 1e-9 and abs(wrench[4]) < 1e-9  # and no yaw moment
    assert wrench[0] == pytest.approx(d.force_ned[0])  # all of the force delivered


def test_the_nose_changes_end_only_beyond_the_hysteresis():
    """σ = +1 keeps the force's own end until it is more than 90° + flip_hysteresis_rad (118.6°) off the nose."""
    pid = _pid()
    pid._derive()
    h = PIDConfig().flip_hysteresis_rad
    m = pid._M[0]
    for angle_deg, sign in ((100.0, 1.0), (118.0, 1.0), (119.5, -1.0)):
        pid._sigma = 1.0
        ang = math.radians(angle_deg)
        # A velocity error making the force point at `ang` from the nose (north), 10 N: far above F_b = 5.5 N.
        dv = 10.0 / (m * PIDConfig().kd_pos)
        est = _state(yaw=0.0, v_body=(-dv * math.cos(ang), -dv * math.sin(ang), 0.0))
        _, d = pid.step(est, _ref(), adapt=False)
        assert math.degrees(math.atan2(d.force_ned[1], d.force_ned[0])) == pytest.approx(angle_deg, abs=1e-6)
        assert d.thrust_sign == sign, angle_deg
        want = ang if sign > 0 else ang - math.pi
        # The set-point is the end's direction, pulled towards the nose by F_b (5.5 N of 10 N).
        assert abs(math.degrees(d.yaw_sp - want)) < math.degrees(math.atan2(5.5, 10.0 - 5.5))
    assert math.degrees(math.pi / 2 + h) == pytest.approx(118.65, abs=0.01)


def test_a_small_force_does_not_swing_the_heading():
    """Below F_b = M_x · steer_accel_mps2 (5.45 N on the paper vehicle) the nose holds: a 0.5 N force at 90° moves
    the set-point by atan(0.5 / 5.45) = 5.2°, not 90°."""
    pid = _pid()
    dv = 0.5 / (54.5476 * PIDConfig().kd_pos)
    _, d = pid.step(_state(yaw=0.3, v_body=(0.0, 0.0, 0.0)),
                    _ref(vel=(-dv * math.sin(0.3), dv * math.cos(0.3), 0.0)))
    assert math.degrees(d.yaw_sp - 0.3) == pytest.approx(math.degrees(math.atan2(0.5, 5.45)), abs=0.05)


# ------------------------------------------------------------------------------ the gains' rule

def test_gains_are_per_unit_mass_and_inertia():
    """Scale M, I and the net weight by 3: the same state and reference give 3 times the wrench (the rule carries
    to a new vehicle: gains are accelerations per error, the forces and moments come from M and I)."""
    base = model_of(PAPER)
    big = VehicleModel(M=tuple(3 * m for m in base.M), I=tuple(3 * i for i in base.I),
                       net_weight_N=3 * base.net_weight_N)
    rng = np.random.default_rng(5)
    for _ in range(20):
        est = _state(yaw=rng.uniform(-3, 3), v_body=rng.normal(0, 0.3, 3), rates=rng.normal(0, 0.2, 3),
                     pos=rng.normal(0, 0.5, 3))
        ref = _ref(vel=rng.normal(0, 0.3, 3), acc=rng.normal(0, 0.05, 3))
        a, b = _pid(base), _pid(big)
        for _ in range(3):  # integrators included
            wa, _ = a.step(est, ref)
            wb, _ = b.step(est, ref)
        np.testing.assert_allclose(wb, 3 * wa, rtol=1e-12, atol=1e-9)


def test_wrench_authority_of_the_paper_vehicle_by_hand():
    """Two ±250 N surge thrusters at y = ±0.30 m, four ±250 N heave thrusters at (±0.45, ±0.25) m, hovering at
    481.6 / 4 = 120.4 N each: X 500 N, Z (up, the smaller side) 4 (250 − 120.4) = 518.4 N, K 4 · 0.25 · 129.6,
    M 4 · 0.45 · 129.6, N 2 · 0.30 · 250 = 150 N·m."""
    up = 250.0 - PAPER.net_weight_N / 4
    want = [500.0, 4 * up, 4 * 0.25 * up, 4 * 0.45 * up, 150.0]
    np.testing.assert_allclose(_authority(PAPER), want, rtol=1e-9)


def test_limits_follow_the_authority_rule():
    pid = _pid()
    A = _authority(PAPER)
    pid.set_authority(A)
    pid._derive()
    M, I = np.array(model_of(PAPER).M), np.array(model_of(PAPER).I)
    alpha = A[2:] / I
    np.testing.assert_allclose(pid._rate_max, np.sqrt(0.5 * alpha * math.pi / 2), rtol=1e-12)
    np.testing.assert_allclose(pid._i_vel_max, 0.5 * np.array([A[0] / M[0], A[0] / M[0], A[1] / M[2]]), rtol=1e-12)
    np.testing.assert_allclose(pid._i_rate_max, 0.5 * alpha, rtol=1e-12)
    # Without an authority: g and 5 rad/s² (the class defaults); i_limit (N, N·m) caps both.
    pid.set_authority(None)
    pid.cfg = dataclasses.replace(pid.cfg, i_limit=20.0)  # as a parameter set replaces it, between steps
    pid.step(_state(), _ref())
    np.testing.assert_allclose(pid._rate_max, math.sqrt(2.5 * math.pi / 2), rtol=1e-12)
    np.testing.assert_allclose(pid._i_vel_max, np.minimum(9.81 / 2, 20.0 / M[[0, 0, 2]]), rtol=1e-12)
    np.testing.assert_allclose(pid._i_rate_max, np.minimum(2.5, 20.0 / I), rtol=1e-12)


def test_sqrt_controller_is_the_stopping_speed():
    """Beyond a/k² the set-point is the speed from which decelerating at a ends at the target: v²/(2a) equals the
    error less the linear region's half, and it is continuous with slope k at the joint."""
    k, a = 0.5, 2.0
    for e in (9.0, 20.0, 100.0):
        v = sqrt_controller(e, k, a)
        assert v ** 2 / (2 * a) == pytest.approx(e - a / (2 * k * k), rel=1e-12)
        assert sqrt_controller(-e, k, a) == -v
    joint = a / k ** 2
    assert sqrt_controller(joint, k, a) == pytest.approx(k * joint)
    eps = 1e-6
    assert (sqrt_controller(joint + eps, k, a) - sqrt_controller(joint, k, a)) / eps == pytest.approx(k, rel=1e-4)


# ------------------------------------------------------------------------------ anti-windup, passive axes, API

def test_saturated_periods_only_let_the_integrators_shrink():
    pid = _pid()
    est, ref = _state(v_body=(0.0, 0.0, 0.1)), _ref()  # sinking at 0.1 m/s: the heave integrator winds up
    for _ in range(10):
        pid.step(est, ref, adapt=True)
    grown = pid.i_vel.copy()
    assert grown[2] < 0  # pushing up (NED)
    for _ in range(10):
        pid.step(est, ref, adapt=False)  # the pipeline says the last period saturated
    np.testing.assert_array_equal(pid.i_vel, grown)
    for _ in range(10):
        pid.step(_state(v_body=(0.0, 0.0, -0.1)), ref, adapt=False)  # the error reversed: it may unwind
    assert abs(pid.i_vel[2]) < abs(grown[2])
    fast = _state(v_body=(0.0, 0.0, 5.0))  # 5 m/s down: ki_depth · 5 = 7.8 m/s³, the 4.9 m/s² clamp within 1 s
    for _ in range(300):
        pid.step(fast, ref, adapt=True)
    assert pid.i_vel[2] == -pid._i_vel_max[2] == pytest.approx(-9.81 / 2)


def test_a_passive_pitch_gets_no_moment():
    veh = load_vehicle("bluerov2")
    pid = _pid(model_of(veh))
    for _ in range(5):
        w, d = pid.step(_state(rates=(0.1, 0.2, 0.1)), _ref())
    assert w[3] == 0.0 and d.rate_sp[1] == 0.0 and pid.i_rate[1] == 0.0 and w[2] != 0.0


def test_the_pipeline_builds_it_with_its_defaults():
    pid = make_controller("pid", model_of(PAPER), DT)
    assert isinstance(pid, CascadedPID) and pid.cfg == PIDConfig()
    # The rule at 100 Hz: rate 0.2/dt, each outer loop 4 times slower, position 5 below velocity, ki = k²/4.
    c = PIDConfig()
    assert c.kp_rate == 0.2 / DT and c.kp_att == c.kp_rate / 4 and c.kd_pos == c.kp_att / 4
    assert c.kp_pos == c.kd_pos / 5 and c.ki_rate == c.kp_rate ** 2 / 4 and c.ki_pos == c.kd_pos ** 2 / 4
    assert c.kv_depth == 2 * c.kd_pos and c.kp_depth == c.kv_depth / 5 and c.ki_depth == c.kv_depth ** 2 / 4
