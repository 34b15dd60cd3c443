"""Frames, rotations and skew identities (paper eqs. 2, 3; docs/design.md §2)."""
import math

import numpy as np
import pytest

from auv.frames import (F_ZUP, euler_from_rot, orthonormalize, quat_from_rot, quat_multiply, rot_from_quat, rot_zyx,
                        skew, wrap_pi)

rng = np.random.default_rng(42)


def test_skew_is_cross_product_and_identities():
    for _ in range(50):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-12)
        # (2): b1ᵀ S(b2) b1 = 0
        assert abs(a @ skew(b) @ a) < 1e-12
        # (3): S(b1) b2 = −S(b2) b1
        np.testing.assert_allclose(skew(a) @ b, -skew(b) @ a, atol=1e-12)
        np.testing.assert_allclose(skew(a).T, -skew(a), atol=0)


def test_rot_zyx_known_values():
    # Yaw +90°: body x (forward) points east in NED.
    R = rot_zyx(0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # Pitch +90° (nose up): body x points up, i.e. −z in NED.
    R = rot_zyx(0.0, math.pi / 2, 0.0)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    # Roll +90° (starboard down): body y (right) points down (+z NED).
    R = rot_zyx(math.pi / 2, 0.0, 0.0)
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)


def test_euler_quaternion_round_trips():
    for _ in range(200):
        roll, pitch, yaw = rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi)
        R = rot_zyx(roll, pitch, yaw)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        r2, p2, y2 = euler_from_rot(R)
        np.testing.assert_allclose(rot_zyx(r2, p2, y2), R, atol=1e-10)
        q = quat_from_rot(R)
        np.testing.assert_allclose(rot_from_quat(q), R, atol=1e-12)


def test_quaternion_known_value():
    # 90° about NED z (yaw right): q = [cos 45°, 0, 0, sin 45°]
    q = np.array([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])
    np.testing.assert_allclose(rot_from_quat(q), rot_zyx(0, 0, math.pi / 2), atol=1e-12)


def test_hamilton_product_composes_rotations_and_rot_from_quat_normalises():
    """R(p ⊗ q) = R(p) R(q) (rotations from Euler angles, the product by quat_multiply); a scaled quaternion
    gives the rotation of the unit one, a zero one is refused."""
    for _ in range(100):
        Ra, Rb = rot_zyx(*rng.uniform(-3.0, 3.0, 3)), rot_zyx(*rng.uniform(-3.0, 3.0, 3))
        pq = quat_multiply(quat_from_rot(Ra), quat_from_rot(Rb))
        np.testing.assert_allclose(rot_from_quat(pq), Ra @ Rb, rtol=0, atol=1e-14)  # measured 8.9e-16 (2000 draws)
        np.testing.assert_allclose(rot_from_quat(3.7 * quat_from_rot(Ra)), Ra, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="zero norm"):
        rot_from_quat(np.zeros(4))


def test_frame_map_is_proper_rotation():
    assert np.linalg.det(F_ZUP) == pytest.approx(1.0)
    np.testing.assert_allclose(F_ZUP @ F_ZUP, np.eye(3))
    # z-up "up" maps to NED "up" (−z).
    np.testing.assert_allclose(F_ZUP @ [0, 0, 1], [0, 0, -1])


def test_orthonormalize_and_wrap():
    R = rot_zyx(0.3, -0.2, 1.0) + 1e-3 * rng.normal(size=(3, 3))
    Q = orthonormalize(R)
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)
    assert wrap_pi(3 * math.pi) == pytest.approx(-math.pi)
    assert wrap_pi(0.5) == pytest.approx(0.5)
