"""Frames and rotations: NED world frame {U}, FRD body frame {B}.

Pure helpers shared by the controller, the HIL plant and the I/O codecs
(Fossen's notation and sign conventions, which are also MAVLink's).

* ``R = J(η2)`` rotates body vectors into the world frame; ``Ṙ = R S(v2)``.
* Euler angles are ZYX (yaw ψ, then pitch θ, then roll φ), in radians.
* Quaternions are ``[w, x, y, z]``, Hamilton, body→NED (as MAVLink
  ATTITUDE_QUATERNION).

The paper's world frame is z-up; ``F_ZUP = diag(1, -1, -1)`` maps a z-up vector
to NED (a proper rotation, det = +1).
"""
from __future__ import annotations

import math

import numpy as np

F_ZUP = np.diag([1.0, -1.0, -1.0])
"""Map from the paper's z-up world frame to NED (and back: F is its own inverse)."""


def skew(a: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix ``S(a)`` with ``S(a) b = a × b`` (paper §2.2.1).

    Parameters
    ----------
    a : (3,) array

    Returns
    -------
    (3, 3) array
    """
    return np.array(
        [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]]
    )


def rot_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation body→NED from ZYX Euler angles (Fossen's ``Rzyx``), radians.

    Returns
    -------
    (3, 3) array ``R`` with ``v_ned = R @ v_body``.
    """
    cphi, sphi = math.cos(roll), math.sin(roll)
    cth, sth = math.cos(pitch), math.sin(pitch)
    cpsi, spsi = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
            [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
            [-sth, cth * sphi, cth * cphi],
        ]
    )


def euler_from_rot(R: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) in radians from a body→NED rotation.

    Pitch is clamped to [-π/2, π/2]; at the singularity roll is set to 0.
    """
    sth = -float(R[2, 0])
    sth = max(-1.0, min(1.0, sth))
    pitch = math.asin(sth)
    if abs(sth) > 1.0 - 1e-12:
        roll = 0.0
        yaw = math.atan2(-float(R[0, 1]), float(R[1, 1]))
    else:
        roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
        yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return roll, pitch, yaw


def quat_from_rot(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` (Hamilton, body→NED) from a rotation matrix.

    Returns the representative with ``w >= 0``.
    """
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    qa = np.array(q, dtype=float)
    qa /= np.linalg.norm(qa)
    return qa if qa[0] >= 0.0 else -qa


def rot_entries_from_unit_quat(w: float, x: float, y: float, z: float) -> tuple[float, ...]:
    """The nine entries of ``R`` (body→NED, row-major) of a unit quaternion ``[w, x, y, z]``, on floats.

    The one formula for quaternion → rotation; the caller normalises. Plain floats because the
    rigid-body model (:mod:`auv.rigid_body`) evaluates it four times per integration step.
    """
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w),
            2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w),
            2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y))


def rot_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation body→NED, (3, 3), from a quaternion ``[w, x, y, z]`` (normalised here)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0:
        raise ValueError("quaternion has zero norm")
    return np.array(rot_entries_from_unit_quat(w / n, x / n, y / n, z / n)).reshape(3, 3)


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix to ``R`` (polar decomposition via SVD)."""
    u, _, vt = np.linalg.svd(R)
    Q = u @ vt
    if np.linalg.det(Q) < 0.0:
        u[:, -1] = -u[:, -1]
        Q = u @ vt
    return Q


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` of ``[w, x, y, z]`` quaternions."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-π, π) (Fossen's ``ssa``)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
