"""Compiled delay predictor: :meth:`autopilot.core.predictor.StatePredictor.predict` as a numba kernel.

The reference (:mod:`autopilot.core.predictor`) is the readable definition and the oracle
(``tests/test_fast_sim.py``); the kernel integrates the same nominal rigid body (:mod:`auv.kernels`, the law's
``M``, ``I`` and net weight, no hydrodynamic terms, no disturbance) over the same steps: the oldest command over
the last ``δ`` of its period when the delay is not a whole number of periods, then whole periods, each under
the wrench the command delivers on average (its ``tail`` mean for the partial step). The quaternion in and out
goes through :func:`quat_from_rot` and :func:`rot_from_quat`, the same formulas as :mod:`auv.frames`.

Layout (the one place it is defined): the FIFO ``queue`` (n, 2, 5) float64, oldest command first, ``queue[i,
0]`` the mean wrench ``[T_x, T_z, τ_x, τ_y, τ_z]`` over a period, ``queue[i, 1]`` over its last ``δ``; ``head``
the index of the oldest entry (a ring: :func:`predictor_push` overwrites it). ``steps`` (n,) the step lengths
(s), oldest first. ``rb`` the nominal model as :func:`auv.kernels.rigid_body_params` of the reference's
``_body`` (no hydro).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from auv.kernels import rigid_body_params, rk4_step

__all__ = ["predictor_arrays", "predictor_push", "predictor_reset", "predict", "quat_from_rot", "rot_from_quat"]


def predictor_arrays(pred) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(rb, steps, queue, head)`` of a constructed :class:`~autopilot.core.predictor.StatePredictor` as it is
    now (its FIFO copied, oldest first; ``head`` a 1-element int64 array)."""
    rb = rigid_body_params(pred._body, None)
    steps = np.array(pred._steps, float)
    queue = np.zeros((pred.n, 2, 5))
    for i, (full, tail) in enumerate(pred.queue):
        queue[i, 0] = full
        queue[i, 1] = tail
    return rb, steps, queue, np.zeros(1, np.int64)


@njit(cache=True)
def predictor_reset(queue, head, wrench):
    """:meth:`StatePredictor.reset`: every entry ``wrench`` (5,), full and tail."""
    for i in range(queue.shape[0]):
        for j in range(5):
            queue[i, 0, j] = wrench[j]
            queue[i, 1, j] = wrench[j]
    head[0] = 0


@njit(cache=True)
def predictor_push(queue, head, full, tail):
    """:meth:`StatePredictor.push`: the newest command's mean wrenches; the oldest falls out."""
    n = queue.shape[0]
    if n == 0:
        return
    h = head[0]
    for j in range(5):
        queue[h, 0, j] = full[j]
        queue[h, 1, j] = tail[j]
    head[0] = (h + 1) % n


@njit(cache=True)
def quat_from_rot(R, q):
    """:func:`auv.frames.quat_from_rot` into ``q`` (4,): the unit quaternion with ``w >= 0``."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q[0], q[1], q[2], q[3] = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q[0], q[1], q[2], q[3] = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q[0], q[1], q[2], q[3] = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q[0], q[1], q[2], q[3] = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    nrm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sgn = 1.0 if q[0] / nrm >= 0.0 else -1.0
    for i in range(4):
        q[i] = sgn * (q[i] / nrm)


@njit(cache=True)
def rot_from_quat(q, R):
    """:func:`auv.frames.rot_from_quat` into ``R`` (3, 3); False for a quaternion of zero or non-finite norm."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0:
        return False
    w, x, y, z = w / n, x / n, y / n, z / n
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)
    R[1, 0], R[1, 1], R[1, 2] = 2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)
    R[2, 0], R[2, 1], R[2, 2] = 2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)
    return True


@njit(cache=True)
def predict(rb, steps, queue, head, partial, eta1, R, v1, v2, s, w6, d6, work, q, eta1_out, R_out, v1_out, v2_out):
    """:meth:`StatePredictor.predict` of the estimate ``(eta1, R, v1, v2)`` into the ``*_out`` arrays.

    ``partial``: the delay has a fraction of a period (the oldest command acts over its last ``δ`` only).
    Scratch: ``s`` (13,), ``w6``, ``d6`` (6,), ``work`` (rk4's), ``q`` (4,). Returns False when the predicted
    quaternion has no finite norm (the reference raises ``ValueError``)."""
    n = queue.shape[0]
    quat_from_rot(R, q)
    for i in range(3):
        s[i] = eta1[i]
        s[7 + i] = v1[i]
        s[10 + i] = v2[i]
    for i in range(4):
        s[3 + i] = q[i]
    for j in range(6):
        d6[j] = 0.0
    h0 = head[0]
    for i in range(n):
        e = (h0 + i) % n
        col = 1 if (i == 0 and partial) else 0
        w6[0] = queue[e, col, 0]
        w6[1] = -0.0  # no sway force: x + (-0.0) is x (the reference's literal)
        w6[2] = queue[e, col, 1]
        w6[3] = queue[e, col, 2]
        w6[4] = queue[e, col, 3]
        w6[5] = queue[e, col, 4]
        rk4_step(s, w6, d6, True, steps[i], rb, work, s)
    for i in range(3):
        eta1_out[i] = s[i]
        v1_out[i] = s[7 + i]
        v2_out[i] = s[10 + i]
    for i in range(4):
        q[i] = s[3 + i]
    return rot_from_quat(q, R_out)


def _refresh_cache() -> None:
    """:func:`predict` inlines :func:`auv.kernels.rk4_step`: flush its cache when that file changed."""
    from pathlib import Path

    import auv.kernels
    from auv.kernel_cache import refresh

    refresh([predict], [Path(__file__), Path(auv.kernels.__file__)])


_refresh_cache()
