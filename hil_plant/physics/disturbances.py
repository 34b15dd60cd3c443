"""Unmodelled terms and external disturbances (paper Table 2), mapped to NED/FRD.

The paper's frames are z-up; its table is evaluated as
``d_ours(v, t) = F · d_paper(F v, t)`` with ``F = diag(1, −1, −1)`` applied to v1
and v2 (docs/design.md §2). ``scale`` multiplies every term (for smaller vehicles).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def table2_paper_frame(v1: np.ndarray, v2: np.ndarray, t: float, w1: float = 0.05, w2: float = 0.03):
    """Table 2 exactly as printed, in the paper's (z-up) frame.

    Returns
    -------
    d1 : (3,) array (N);  d2 : (3,) array (N·m)
    """
    v11, v12, v13 = float(v1[0]), float(v1[1]), float(v1[2])
    v21, v22, v23 = float(v2[0]), float(v2[1]), float(v2[2])
    c1, s1 = math.cos(w1 * t), math.sin(w1 * t)
    c2, s2 = math.cos(w2 * t), math.sin(w2 * t)
    d1 = np.array(
        [
            10.0 * (v11 + v11 * v12 + 2.0 * v12 * v13) + 5.0 * (c1 + s2),
            10.0 * (v11 * v12 + v12 + 2.0 * v13) + 10.0 * s1 * c2,
            10.0 * (2.0 * v12 * v13 + v11 * v12 * v13) + 2.0 * c1 + 8.0 * s1,
        ]
    )
    d2 = np.array(
        [
            5.0 * (v11 * v23 + v11 * v21 + v21 * v22 + 2.0 * v13 * v23) + 5.0 * c2 + 2.5 * s1,
            5.0 * (2.0 * v11 * v12 * v21 + v12 * v22 + v13 * v23) + 5.0 * s2 * c1 + 2.5 * s2,
            5.0 * (2.0 * v11 * v22 + v12 * v21 + v13 * v23) + 7.5 * s2 + 2.5 * c1,
        ]
    )
    return d1, d2


_F = np.array([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Table2Disturbance:
    """Callable ``d(v1, v2, t) -> (d1, d2)`` in body FRD, Table 2 through the frame map F.

    ``d_ours(v, t) = F · d_paper(F v, t)`` with ``F = diag(1, −1, −1)``, written out
    component-wise here (the plant calls this four times per RK4 step).

    Attributes
    ----------
    scale : float
        Multiplier on every term (1 = the paper's magnitudes).
    """

    scale: float = 1.0

    def __post_init__(self) -> None:
        # (t, cos 0.05t, sin 0.05t, cos 0.03t, sin 0.03t) of the last call: an RK4 step asks
        # twice at its mid time, and the simulator's log once more at the step's start.
        object.__setattr__(self, "_trig", (math.nan, 0.0, 0.0, 0.0, 0.0))

    def __call__(self, v1, v2, t: float):
        d = self.forces(float(v1[0]), float(v1[1]), float(v1[2]), float(v2[0]), float(v2[1]), float(v2[2]), t)
        return d[0:3], d[3:6]

    def forces(self, u: float, v: float, w: float, p: float, q: float, r: float, t: float):
        """``(d1x, d1y, d1z, d2x, d2y, d2z)`` from the body velocities as plain floats (the plant's
        hot path: no conversions, no containers)."""
        # F v: flip the y and z components.
        v11, v12, v13 = u, -v, -w
        v21, v22, v23 = p, -q, -r
        tc = self._trig
        if tc[0] == t:
            _, c1, s1, c2, s2 = tc
        else:
            c1, s1 = math.cos(0.05 * t), math.sin(0.05 * t)
            c2, s2 = math.cos(0.03 * t), math.sin(0.03 * t)
            object.__setattr__(self, "_trig", (t, c1, s1, c2, s2))
        k = self.scale
        return (
            k * (10.0 * (v11 + v11 * v12 + 2.0 * v12 * v13) + 5.0 * (c1 + s2)),
            -k * (10.0 * (v11 * v12 + v12 + 2.0 * v13) + 10.0 * s1 * c2),
            -k * (10.0 * (2.0 * v12 * v13 + v11 * v12 * v13) + 2.0 * c1 + 8.0 * s1),
            k * (5.0 * (v11 * v23 + v11 * v21 + v21 * v22 + 2.0 * v13 * v23) + 5.0 * c2 + 2.5 * s1),
            -k * (5.0 * (2.0 * v11 * v12 * v21 + v12 * v22 + v13 * v23) + 5.0 * s2 * c1 + 2.5 * s2),
            -k * (5.0 * (2.0 * v11 * v22 + v12 * v21 + v13 * v23) + 7.5 * s2 + 2.5 * c1),
        )
