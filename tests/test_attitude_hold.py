"""Roll/pitch attitude feedback in the law (autopilot/core/law.py) and in the rate-loop model (stability.py).

Oracles independent of the code under test:
* Θ = [u_x, u_z, A] built here from its definition: the attitude term lies in Θ's null space (Θ ω_d does not
  change), so the design's e2 dynamics are those of the paper;
* the continuous design of one rate axis with the attitude loop, ``I ω̇ = −λ3 (ω + k φ) − I k ω``, whose
  characteristic polynomial factors as ``(s + k)(I s + λ3)``: poles ``−k`` and ``−λ3/I`` at a short period;
* the closed loop on the offline simulator with a step moment added to the plant (a weak thruster, an offset
  centre of mass): the tilt with and without the feedback, measured.
"""
import dataclasses
import math

import numpy as np
import pytest

import autopilot.sim.offline as offline
from auv.config import load_scenario
from auv.frames import rot_zyx, skew
from autopilot.core.controllers import default_law_config
from autopilot.core.law import NNBacksteppingLaw, VehicleModel
from autopilot.core.schedule import ScheduleRequest, schedule
from autopilot.core.estimator import FilterConfig
from autopilot.core.stability import LoopGains, LoopTiming, _build, gain_margin, loop_radius
from autopilot.core.types import RefSample, StateEstimate

M = (54.5476, 54.595, 54.78)
I = (13.581, 20.397, 13.5904)
MODEL = VehicleModel(M=M, I=I, net_weight_N=54.54 * 9.81 - 53.4)
PAPER = LoopGains(M=M, I=I, lambda1=32.0, lambda2=3.0e4, lambda3=2000.0, rho1=0.048, nu_k=100.0, speed_mps=0.3148)
NONE = FilterConfig("none")


def _law(k: float) -> NNBacksteppingLaw:
    return NNBacksteppingLaw(MODEL, dataclasses.replace(default_law_config("mlnn"), attitude_gain=(k, k)), 0.01)


def _tilted_step(law, roll, pitch, yaw=-1.2):
    R = rot_zyx(roll, pitch, yaw)
    t = 10.0
    eta_d = np.array([30 * math.cos(math.pi * t / 300), -30 * math.sin(math.pi * t / 300), -0.02 * t])
    deta = np.array([-0.314 * math.sin(math.pi * t / 300), -0.314 * math.cos(math.pi * t / 300), -0.02])
    est = StateEstimate(eta_d + np.array([0.05, -0.03, 0.02]), R, R.T @ deta + np.array([0.05, 0.01, -0.01]),
                        np.array([0.01, -0.02, 0.03]))
    return law.step(est, RefSample(eta_d, deta, np.zeros(3)), adapt=False), R, deta


def test_the_attitude_term_is_in_the_null_space_of_theta_and_is_the_reduced_attitude_demand():
    roll, pitch = 0.2, -0.15
    k = 1.5
    (w1, d1), R, deta = _tilted_step(_law(k), roll, pitch)
    (w0, d0), _, _ = _tilted_step(_law(0.0), roll, pitch)
    np.testing.assert_array_equal(d1.e2, d0.e2)  # the same state, the same errors
    c = R.T @ deta
    Mv, rho = np.array(M), np.array([0.048, 0.0, 0.0])
    A = skew(Mv * rho) + skew(Mv * c) - Mv[:, None] * skew(c)
    Theta = np.zeros((3, 5))
    Theta[0, 0] = Theta[2, 1] = 1.0
    Theta[:, 2:] = A
    omega = lambda w, d: np.concatenate((w[:2], d.v2d))  # noqa: E731  ω_d = [T_x, T_z, v2d]
    d_omega = omega(w1, d1) - omega(w0, d0)
    # Θ ω_d is unchanged: |Θ Δω| ≤ 1e-9 of the terms it sums (measured 1e-13 N)
    assert np.abs(Theta @ d_omega).max() < 1e-9 * (np.abs(Theta) @ np.abs(d_omega)).max()
    g = R[2]  # gravity's direction in the body: [−sin θ, cos θ sin φ, cos θ cos φ]
    delta = np.array([-k * g[1], k * g[0], 0.0])
    np.testing.assert_allclose(delta, [-k * math.cos(pitch) * math.sin(roll), -k * math.sin(pitch), 0.0])
    # the rate demand gets δ; the weighted inverse changes it by no more than 1 % of δ (measured 1e-7 rad/s)
    assert np.abs(d1.v2d - d0.v2d - delta).max() < 0.01 * np.abs(delta).max()
    assert d_omega[0] != 0.0 or d_omega[1] != 0.0  # the thrusts took the part that would have moved e2


def test_zero_attitude_gain_does_no_attitude_arithmetic_and_bad_gains_are_refused():
    """(0, 0) is the paper's law: no attitude term at all (with leakage 0 too, Table 3 and the simulator's runs
    were checked bit-identical to the law before either existed when they were added)."""
    assert _law(0.0)._k_att is None
    for bad in ((-1.0, 1.0), (math.nan, 1.0), (1.0,)):
        with pytest.raises(ValueError, match="attitude_gain"):
            NNBacksteppingLaw(MODEL, dataclasses.replace(default_law_config("mlnn"), attitude_gain=bad), 0.01)


# ----------------------------------------------------------------- the rate-loop model


def test_rate_loop_with_attitude_has_the_designed_poles():
    """(s + k)(I s + λ3): the attitude pole −k and the rate pole −λ3/I (command filter fast, short period)."""
    dt, k, lam3, inertia = 1e-4, 2.0, 40.0, 2.0
    g = LoopGains(M=(1.0,) * 3, I=(inertia,) * 3, lambda1=1.0, lambda2=1.0, lambda3=lam3, rho1=0.05, nu_k=2000.0,
                  speed_mps=0.3, attitude_gain=(k, k))
    L = _build("rate p", g, LoopTiming(dt), NONE, True)
    z = np.linalg.eigvals(L.one_period())
    s = np.sort(np.log(z[np.abs(z) > 1e-12].astype(complex)).real / dt)[::-1]
    assert s[0] == pytest.approx(-k, rel=0.02)
    assert s[1] == pytest.approx(-lam3 / inertia, rel=0.02)  # −20 rad/s; the filter's pair is near −2000
    assert s[2] < -10 * lam3 / inertia


def test_the_attitude_loop_keeps_the_rate_loops_margin():
    """k = 1 on the paper vehicle behind the 50 ms lag: the λ3 margin moves by < 0.5 % (measured 1.405 → 1.404),
    and k itself could grow 70-fold (on bluerov-helix's gains the delay margin goes 34.5 → 33.2 ms)."""
    t = LoopTiming(0.01, 0.0, lag_s=0.05)
    for loop in ("rate p", "rate q"):
        base = gain_margin(loop, PAPER, t, NONE)
        att = gain_margin(loop, dataclasses.replace(PAPER, attitude_gain=(1.0, 1.0)), t, NONE)
        assert att == pytest.approx(base, rel=0.005)
    # the slowest pole is the attitude's, exp(−k dt) = 0.990
    assert loop_radius("rate p", dataclasses.replace(PAPER, attitude_gain=(1.0, 1.0)), t, NONE) == pytest.approx(
        math.exp(-0.01), abs=5e-4)
    # and k's own margin: stable at k = 70, unstable at k = 100 (measured boundary 86)
    assert loop_radius("rate p", dataclasses.replace(PAPER, attitude_gain=(70.0, 70.0)), t, NONE) < 1.0
    assert loop_radius("rate p", dataclasses.replace(PAPER, attitude_gain=(100.0, 100.0)), t, NONE) > 1.0
    # yaw has no attitude feedback: rate r is the same model with or without it
    assert loop_radius("rate r", dataclasses.replace(PAPER, attitude_gain=(1.0, 1.0)), t, NONE) == loop_radius(
        "rate r", PAPER, t, NONE)


def test_the_schedule_with_the_attitude_loop_flies_the_same_gains():
    t = LoopTiming(0.01, 0.0, lag_s=0.05)
    a = schedule(ScheduleRequest(PAPER, t, NONE))
    b = schedule(ScheduleRequest(dataclasses.replace(PAPER, attitude_gain=(1.0, 1.0)), t, NONE))
    assert b.met and b.k3 == pytest.approx(a.k3, rel=0.01) and b.k2 == a.k2  # measured k3 0.702 → 0.7015


# ----------------------------------------------------------------- closed loop under a step moment


def _run_with_step_moment(law: dict, moment_Nm, t_on: float = 20.0, duration_s: float = 80.0):
    """paper-helix with thrusters and a constant body moment added to the plant from ``t_on``; the tilt
    (angle between body z and down, degrees) per period and the summary. ``law``: ``[controller.all]`` entries."""
    sc = load_scenario("paper-helix")
    over = {kk: dict(v) for kk, v in sc.controller.items()}
    over.setdefault("all", {}).update(law)
    sc = dataclasses.replace(sc, controller=over)
    build, measure = offline.build_plant, offline.measure
    tilt = []

    def with_moment(*a, **kw):
        plant = build(*a, **kw)
        table2 = plant.dist

        def dist(v1, v2, t):
            d1, d2 = table2(v1, v2, t)
            return d1, (np.asarray(d2) + moment_Nm) if t >= t_on else d2

        plant.dist = dist
        return plant

    def measuring(x, noise, rng):
        m = measure(x, noise, rng)
        tilt.append(math.degrees(math.acos(min(1.0, float(m.R[2, 2])))))
        return m

    offline.build_plant, offline.measure = with_moment, measuring
    try:
        res = offline.simulate(sc, "mlnn", actuators="thrusters", duration_s=duration_s)
    finally:
        offline.build_plant, offline.measure = build, measure
    return np.array(tilt[: len(res.arrays["t"])]), res


def test_a_step_moment_tilts_the_vehicle_far_less_with_attitude_feedback():
    """50 N·m in roll and in pitch from t = 20 s (a third of the paper vehicle's roll authority), thrusters.

    Measured (the plant's thrusters delivering the exact impulse of their lag, the gain schedule on): with the
    paper's law (no feedback, no leakage) the tilt, 3.4° before the step (the Table 2 moments alone), grows
    after it until the vehicle turns over (141°) and the run diverges at 75 s (with the earlier plant, which
    applied the thrust at the end of its lag, it reached 11.6° and 0.91 m of error); with the shipped law
    (k = 1, σ-leakage) 1.76° (0.21° before) and 0.067 m. (The paper's law with leakage but no attitude feedback
    diverges here at 60 s: without the feedback only NN2 holds the attitude, and a leaking NN2 lets go.)
    """
    paper_law = {"attitude_gain": [0.0, 0.0], "nn1": {"leakage": "none"}, "nn2": {"leakage": "none"}}
    before, res0 = _run_with_step_moment(paper_law, np.array([50.0, 50.0, 0.0]))
    after, res1 = _run_with_step_moment({}, np.array([50.0, 50.0, 0.0]))  # the shipped law
    on = slice(2000, None)
    assert res1.diverged_at_s is None
    assert before[on].max() > 8.0  # measured 141° (turned over)
    assert after[on].max() < 3.5  # measured 1.76°: 2x margin
    assert after[:2000].max() < 0.5  # level before the step, too (Table 2 moments only; measured 0.21°)
    assert res1.summary()["max_pos_err_last_half_m"] < 0.1  # measured 0.067 m
    assert res0.diverged_at_s is not None or res0.summary()["max_pos_err_last_half_m"] > 0.5
