"""Plant dynamics: gravity sign, frame map equivariance, RK4 accuracy, attitude kept orthonormal."""
import math

import numpy as np
import pytest

from auv.frames import F_ZUP, rot_from_quat, rot_zyx
from hil_plant.physics.disturbances import Table2Disturbance, table2_paper_frame
from hil_plant.physics.dynamics import PlantParams, derivative, make_state, rk4_step

M = (54.5476, 54.595, 54.78)
I = (13.581, 20.397, 13.5904)
P = PlantParams(M=M, I=I, weight_N=54.54 * 9.81, buoyancy_N=53.4)


def test_no_thrust_the_paper_vehicle_sinks_in_ned():
    # Net weight m g − b > 0 pushes the vehicle down: z (NED, down) increases.
    x = make_state([0, 0, 0], rot_zyx(0, 0, 0.3), [0, 0, 0], [0, 0, 0])
    for k in range(100):
        x = rk4_step(x, np.zeros(6), k * 0.01, 0.01, P, None)
    expected = 0.5 * (P.net_weight_N / M[2]) * 1.0**2
    assert x[2] == pytest.approx(expected, rel=1e-6) and x[2] > 0


def test_positive_surge_force_accelerates_forward_and_yaw_moment_turns_to_starboard():
    x = make_state([0, 0, 0], np.eye(3), [0, 0, 0], [0, 0, 0])
    # Surge +X with heading north: the vehicle moves north (+x NED).
    xd = derivative(x, np.array([10.0, 0, P.net_weight_N * 0, 0, 0, 0]), 0.0, PlantParams(M, I, 1.0, 1.0), None)
    assert xd[7] > 0
    # Positive yaw moment N: r increases; with FRD, positive yaw turns the nose to starboard (east).
    xd = derivative(x, np.array([0, 0, 0, 0, 0, 5.0]), 0.0, PlantParams(M, I, 1.0, 1.0), None)
    assert xd[12] > 0
    x2 = make_state([0, 0, 0], np.eye(3), [1.0, 0, 0], [0, 0, 0.2])
    for k in range(10):
        x2 = rk4_step(x2, np.zeros(6), 0.0, 0.01, PlantParams(M, I, 1.0, 1.0), None)
    assert (rot_from_quat(x2[3:7]) @ [1, 0, 0])[1] > 0  # nose now points a little east


def test_frame_map_equivariance_of_the_dynamics():
    """The NED model under F equals the paper's z-up model: ẋ_zup(F x) = F ẋ_ned(x)."""
    rng = np.random.default_rng(5)
    P_zup = PlantParams(M=M, I=I, weight_N=53.4, buoyancy_N=54.54 * 9.81)  # gravity along −u_z

    def dist_zup(v1, v2, t):
        return table2_paper_frame(v1, v2, t)

    for _ in range(20):
        eta, v1, v2 = rng.normal(size=3), rng.normal(size=3), 0.3 * rng.normal(size=3)
        R = rot_zyx(*rng.uniform(-1, 1, size=3))
        wrench = rng.normal(size=6) * 20
        wrench[1] = 0.0
        t = rng.uniform(0, 600)
        xn = make_state(eta, R, v1, v2)
        xz = make_state(F_ZUP @ eta, F_ZUP @ R @ F_ZUP, F_ZUP @ v1, F_ZUP @ v2)
        dn = derivative(xn, wrench, t, P, Table2Disturbance())
        dz = derivative(xz, np.concatenate((F_ZUP @ wrench[:3], F_ZUP @ wrench[3:])), t, P_zup, dist_zup)
        np.testing.assert_allclose(dz[0:3], F_ZUP @ dn[0:3], atol=1e-10)
        np.testing.assert_allclose(dz[7:10], F_ZUP @ dn[7:10], atol=1e-10)
        np.testing.assert_allclose(dz[10:13], F_ZUP @ dn[10:13], atol=1e-10)


def test_rk4_converges_at_fourth_order_and_quaternion_stays_unit():
    x0 = make_state([0, 0, 0], rot_zyx(0.1, 0.2, 0.3), [0.5, 0.1, 0.0], [0.2, -0.3, 0.5])

    def run(dt, T=2.0):
        x = x0.copy()
        for k in range(int(round(T / dt))):
            x = rk4_step(x, np.array([5.0, 0, 0, 1.0, 0, -0.5]), k * dt, dt, P, Table2Disturbance())
        return x

    ref = run(0.001)
    e1 = np.linalg.norm(run(0.04)[7:] - ref[7:])
    e2 = np.linalg.norm(run(0.02)[7:] - ref[7:])
    assert e1 / e2 > 10  # 2^4 = 16 for a fourth-order method
    x = run(0.01, T=20.0)
    assert np.linalg.norm(x[3:7]) == pytest.approx(1.0, abs=1e-12)
    R = rot_from_quat(x[3:7])
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_realistic_profile_damps_and_rights_itself():
    p = PlantParams(M=M, I=I, weight_N=54.54 * 9.81, buoyancy_N=54.54 * 9.81, profile="realistic",
                    linear_damping=(20, 40, 40, 10, 10, 10), quadratic_damping=(40, 80, 80, 5, 5, 5),
                    cob_m=(0, 0, -0.05))
    x = make_state([0, 0, 0], rot_zyx(0.4, 0, 0), [1.0, 0, 0], [0, 0, 0])
    for k in range(3000):
        x = rk4_step(x, np.zeros(6), k * 0.01, 0.01, p, None)
    roll = math.atan2(rot_from_quat(x[3:7])[2, 1], rot_from_quat(x[3:7])[2, 2])
    assert abs(x[7]) < 0.05  # surge damped out
    assert abs(roll) < 0.05  # centre of buoyancy above CG rights the vehicle


def test_table2_fast_form_equals_the_printed_table_through_F():
    """The component-wise disturbance equals F · d_paper(F v, t) computed from the table as printed."""
    rng = np.random.default_rng(11)
    d = Table2Disturbance(scale=0.7)
    for _ in range(100):
        v1, v2, t = rng.normal(size=3), rng.normal(size=3), rng.uniform(0, 600)
        p1, p2 = table2_paper_frame(F_ZUP @ v1, F_ZUP @ v2, t)
        a1, a2 = d(v1, v2, t)
        np.testing.assert_allclose(a1, 0.7 * F_ZUP @ p1, atol=1e-12)
        np.testing.assert_allclose(a2, 0.7 * F_ZUP @ p2, atol=1e-12)
