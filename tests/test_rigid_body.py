"""The shared rigid-body model (auv/rigid_body.py) against oracles that do not use it.

Closed-form motions (rotation about a principal axis while falling, damped surge in a current) and
the conservation laws of the free body (momenta, energy; the roll pendulum's energy), integrated
with the model's own RK4 step at the plant's step (10 ms). Each bound is a measured error with a
stated margin; a wrong sign or a swapped index in the model moves these errors by orders of
magnitude (a 10 ms step of a fourth-order method leaves ~1e-12).
"""
import math

import numpy as np
import pytest

from auv.frames import quat_from_rot, quat_multiply, rot_from_quat, rot_zyx
from auv.rigid_body import body_constants, hydro_constants, rates, rk4_step

DT = 0.01
M_ANISO = (54.5, 71.2, 88.9)  # kg, unequal on purpose: the cross terms then matter
I_ANISO = (13.6, 20.4, 27.1)  # kg·m²


def _state(eta1, R, v1, v2) -> list[float]:
    return [*map(float, eta1), *map(float, quat_from_rot(np.asarray(R))), *map(float, v1), *map(float, v2)]


def _run(s, T, body, hydro=None, wrench=(0.0,) * 6, forces=None):
    for k in range(int(round(T / DT))):
        s = rk4_step(s, *wrench, k * DT, DT, body, hydro, forces)
    return s


def _no_hydro_but_gyroscopic():
    """Hydrodynamic terms with every coefficient zero: what is left is the gyroscopic −S(v2) I v2."""
    return hydro_constants((0.0, 0.0, 0.0), (0.0,) * 6, (0.0,) * 6, 0.0, (0.0, 0.0, 0.0))


@pytest.mark.parametrize("hydro", [None, _no_hydro_but_gyroscopic()], ids=["rigid", "gyroscopic"])
def test_yaw_about_a_principal_axis_while_falling_matches_the_closed_form(hydro):
    """Isotropic mass, constant yaw rate r about body z (a principal axis: no gyroscopic moment), net
    weight W: the world velocity is R0 v1(0) + (W/m) t u_z (the body turns under a velocity that does
    not), so η1(t) = η1(0) + R0 v1(0) t + ½ (W/m) t² u_z, ψ(t) = ψ0 + r t, v1(t) = R(t)ᵀ V(t).
    Attitudes from ZYX Euler angles, not from the quaternion formula the model uses."""
    m, W, r, psi0, T = 60.0, 25.0, 0.7, 0.4, 10.0
    body = body_constants((m, m, m), I_ANISO, W)
    eta0, v1_0 = np.array([1.0, -2.0, 3.0]), np.array([0.8, -0.3, 0.1])
    s = _run(_state(eta0, rot_zyx(0.0, 0.0, psi0), v1_0, [0.0, 0.0, r]), T, body, hydro)
    R0, RT = rot_zyx(0.0, 0.0, psi0), rot_zyx(0.0, 0.0, psi0 + r * T)
    V = R0 @ v1_0 + np.array([0.0, 0.0, W / m * T])
    eta_T = eta0 + R0 @ v1_0 * T + np.array([0.0, 0.0, 0.5 * W / m * T**2])
    # measured (both ids): position 5.7e-10 m, attitude 3.0e-12, velocity 1.05e-10 m/s; margins ~10×
    assert np.max(np.abs(np.array(s[0:3]) - eta_T)) < 5e-9
    assert np.max(np.abs(rot_from_quat(np.array(s[3:7])) - RT)) < 3e-11
    assert np.max(np.abs(np.array(s[7:10]) - RT.T @ V)) < 1e-9
    assert s[10:13] == [0.0, 0.0, r]  # no moment: the rate does not move at all
    assert s[2] > eta0[2] + 20.0  # heavy sinks (NED z grows): 20.8 m in 10 s


def test_free_body_keeps_its_momenta_and_rotational_energy():
    """No force, no moment, W = 0, gyroscopic term on, anisotropic M and I, tumbling: the world-frame
    linear momentum R M v1 and angular momentum R I v2 are constant (ṗ = −v2 × p in the body, which
    turns by Ṙ = R S(v2)), and so is ½ v2ᵀ I v2 (Euler's equations). It spins about the middle
    principal axis, which is unstable: the spin flips over and back (the tennis-racket effect)."""
    body = body_constants(M_ANISO, I_ANISO, 0.0)
    R0 = rot_zyx(0.3, -0.4, 1.1)
    s = _state([0.0, 0.0, 0.0], R0, [0.9, -0.4, 0.3], [0.02, 1.5, 0.03])

    def invariants(s):
        R, v1, v2 = rot_from_quat(np.array(s[3:7])), np.array(s[7:10]), np.array(s[10:13])
        return R @ (np.array(M_ANISO) * v1), R @ (np.array(I_ANISO) * v2), 0.5 * v2 @ (np.array(I_ANISO) * v2)

    p0, h0, e0 = invariants(s)
    hydro, q_body = _no_hydro_but_gyroscopic(), []
    for k in range(2000):  # 20 s
        s = rk4_step(s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, k * DT, DT, body, hydro, None)
        q_body.append(s[11])
    p, h, e = invariants(s)
    assert min(q_body) < -1.4 and max(q_body) > 1.4  # flipped: the body rate moved by 3 rad/s (measured ±1.5002)
    # measured: |Δp| 6.0e-7 kg·m/s (of 63), |Δh| 1.9e-9 kg·m²/s (of 31), ΔE/E 1.3e-13; margins 5-10×
    assert np.max(np.abs(p - p0)) < 3e-6
    assert np.max(np.abs(h - h0)) < 2e-8
    assert abs(e - e0) / e0 < 1e-12


def test_roll_pendulum_keeps_its_energy():
    """Neutral (W = 0), centre of buoyancy h above the CG, no damping: roll is a pendulum with
    ½ i1 p² + b h (1 − cos φ) constant, and it swings through upright (the moment restores)."""
    b, h, phi0 = 500.0, 0.05, 0.6
    body = body_constants(M_ANISO, I_ANISO, 0.0)
    hydro = hydro_constants((0.0, 0.0, 0.0), (0.0,) * 6, (0.0,) * 6, b, (0.0, 0.0, -h))
    s = _state([0.0, 0.0, 0.0], rot_zyx(phi0, 0.0, 0.0), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    e0 = b * h * (1.0 - math.cos(phi0))
    period = 2.0 * math.pi * math.sqrt(I_ANISO[0] / (b * h))  # small-angle period, 4.6 s
    rolls, worst = [], 0.0
    for k in range(int(round(2.0 * period / DT))):
        s = rk4_step(s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, k * DT, DT, body, hydro, None)
        R = rot_from_quat(np.array(s[3:7]))
        phi = math.atan2(R[2, 1], R[2, 2])
        rolls.append(phi)
        worst = max(worst, abs(0.5 * I_ANISO[0] * s[10] ** 2 + b * h * (1.0 - math.cos(phi)) - e0) / e0)
    assert min(rolls) < -0.599 and max(rolls) > 0.599  # swings to the other side and back (measured ±0.5999997)
    assert s[11:13] == [0.0, 0.0]  # a pure roll stays a pure roll
    assert worst < 1e-9  # measured 9.5e-11


def test_a_heavy_body_at_rest_falls_straight_down_whatever_its_attitude():
    """Isotropic mass, no rotation, tilted and turned: the net weight acts along NED z, so
    η1(t) = ½ (W/m) t² u_z and v1(t) = Rᵀ (W/m) t u_z (the body sees it along its tilted axes)."""
    m, W, T = 60.0, 25.0, 5.0
    R = rot_zyx(0.5, -0.3, 1.0)
    s = _run(_state([0.0, 0.0, 0.0], R, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]), T, body_constants((m, m, m), I_ANISO, W))
    # measured: 2.0e-14 m (of 5.2 m), 8.9e-15 m/s (rounding: the solution is a polynomial RK4 integrates
    # exactly); margins 5-10×
    assert np.max(np.abs(np.array(s[0:3]) - [0.0, 0.0, 0.5 * W / m * T**2])) < 2e-13
    assert np.max(np.abs(np.array(s[7:10]) - R.T @ [0.0, 0.0, W / m * T])) < 5e-14
    np.testing.assert_array_equal(s[10:13], 0.0)


@pytest.mark.parametrize("u0", [1.5, -0.5], ids=["faster-than-the-current", "against-it"])
def test_surge_damped_towards_a_current_matches_the_closed_form(u0):
    """Level, heading ψ, current V_c (NED) along the heading, linear damping d only on surge: with the
    relative velocity u_r = u − V_c, m u̇_r = −d u_r, so u(t) = V_c + (u0 − V_c) e^{−d t / m}.
    With quadratic damping q only: u_r(t) = u_r0 / (1 + q |u_r0| t / m). Either way u tends to V_c."""
    m, psi, Vc, T = 50.0, 0.8, 0.3, 8.0
    body = body_constants((m, m, m), I_ANISO, 0.0)
    cur = (Vc * math.cos(psi), Vc * math.sin(psi), 0.0)
    s0 = _state([0.0, 0.0, 0.0], rot_zyx(0.0, 0.0, psi), [u0, 0.0, 0.0], [0.0, 0.0, 0.0])
    d, q = 20.0, 40.0
    lin = _run(s0, T, body, hydro_constants(cur, (d, 0, 0, 0, 0, 0), (0.0,) * 6, 0.0, (0.0, 0.0, 0.0)))
    quad = _run(s0, T, body, hydro_constants(cur, (0.0,) * 6, (q, 0, 0, 0, 0, 0), 0.0, (0.0, 0.0, 0.0)))
    u_lin = Vc + (u0 - Vc) * math.exp(-d * T / m)
    u_quad = Vc + (u0 - Vc) / (1.0 + q * abs(u0 - Vc) * T / m)
    assert abs(lin[7] - Vc) < 0.1 and abs(quad[7] - Vc) < 0.2  # most of the way from u0 to V_c
    # measured (both ids, at most): 3.4e-13 and 1.9e-12 m/s; margins ~10×
    assert abs(lin[7] - u_lin) < 5e-12 and abs(quad[7] - u_quad) < 2e-11
    assert abs(lin[8]) < 1e-15 and abs(quad[8]) < 1e-15  # along the heading: no sway appears
    # the position: the integral of the closed form, along the heading, nothing across it
    x_lin = Vc * T + (u0 - Vc) * m / d * (1.0 - math.exp(-d * T / m))
    along, across = lin[0] * math.cos(psi) + lin[1] * math.sin(psi), lin[1] * math.cos(psi) - lin[0] * math.sin(psi)
    assert along == pytest.approx(x_lin, abs=1e-11)  # measured 8.4e-13 m
    assert abs(across) < 2e-14  # measured 2.7e-15 m


def test_quaternion_rate_and_position_rate_by_a_second_formulation():
    """q̇ = ½ q ⊗ [0, v2] by the Hamilton product, η̇1 = R v1 with R from ZYX Euler angles; the model
    normalises q first, so a scaled q gives the rate of the unit one."""
    rng = np.random.default_rng(7)
    body = body_constants(M_ANISO, I_ANISO, 30.0)
    for _ in range(50):
        R = rot_zyx(*rng.uniform(-3.0, 3.0, 3))
        v1, v2 = rng.normal(size=3), rng.normal(size=3)
        q = quat_from_rot(R)
        s = [*rng.normal(size=3), *(2.5 * q), *v1, *v2]
        sd = np.array(rates(s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, body, None, None))
        # measured: 2.2e-16 and 8.9e-16 (rounding); margins 5-10×
        np.testing.assert_allclose(sd[3:7], 0.5 * quat_multiply(q, np.array([0.0, *v2])), rtol=0, atol=1e-15)
        np.testing.assert_allclose(sd[0:3], R @ v1, rtol=0, atol=1e-14)


def test_wrench_and_forces_enter_as_body_forces_over_the_masses():
    """ẋ for a body at rest, level: v̇1 = (F + d1 + W u_z) / M, v̇2 = (τ + d2) / I, each on its own axis."""
    body = body_constants(M_ANISO, I_ANISO, 30.0)
    s = _state([0.0, 0.0, 0.0], np.eye(3), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    F, tau, d = (10.0, -20.0, 30.0), (1.0, -2.0, 3.0), (0.5, 0.25, -0.75, 0.125, -0.5, 2.0)
    sd = rates(s, *F, *tau, 0.0, body, None, lambda *_: d)
    np.testing.assert_allclose(sd[7:10], [(F[0] + d[0]) / M_ANISO[0], (F[1] + d[1]) / M_ANISO[1],
                                          (F[2] + 30.0 + d[2]) / M_ANISO[2]], rtol=1e-15)
    np.testing.assert_allclose(sd[10:13], [(tau[i] + d[3 + i]) / I_ANISO[i] for i in range(3)], rtol=1e-15)


def test_the_step_keeps_the_quaternion_unit_with_w_nonnegative():
    """After a half turn the quaternion's w has crossed zero: the step returns the w >= 0 representative."""
    body = body_constants(M_ANISO, I_ANISO, 0.0)
    s = _state([0.0, 0.0, 0.0], np.eye(3), [0.0, 0.0, 0.0], [0.0, 0.0, 2.0])
    ws = []
    for k in range(300):  # 3 s at 2 rad/s: through 180° (w = 0) at 1.57 s
        s = rk4_step(s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, k * DT, DT, body, None, None)
        ws.append(s[3])
        assert abs(math.sqrt(sum(c * c for c in s[3:7])) - 1.0) < 1e-15  # measured 2.2e-16
    assert min(ws) >= 0.0 and min(ws) < 0.01  # measured 8.0e-4: it came close to 180° and kept w >= 0
    # measured 1.8e-10 after 3 s at 2 rad/s (the RK4 error, not the representative's)
    np.testing.assert_allclose(rot_from_quat(np.array(s[3:7])), rot_zyx(0.0, 0.0, 6.0), rtol=0, atol=1e-9)
