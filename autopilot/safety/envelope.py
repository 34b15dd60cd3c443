"""Geofence box and depth envelope: the vehicle outside them → latched neutral.

* Fence about the engage point: ``fence_half_m = (n, e, d)``; the box is centred on the position of
  the first :meth:`EnvelopeFailsafe.pose` call (the first ACTIVE cycle's η1) and kept for the run
  (a FAILSAFE and a recovery do not move it). A None half-width leaves that axis unbounded.
* Absolute fence: ``fence_min_ned_m`` / ``fence_max_ned_m`` in the vehicle's NED frame (the frame of
  LOCAL_POSITION_NED: its EKF origin), each entry None for unbounded.
* Depth envelope ``min_depth_m`` / ``max_depth_m`` (m below the surface; the vehicle file's
  ``[envelope]``): on the depth the caller passes (from pressure, SCALED_PRESSURE); without one, on
  η1's down component, which is the depth when the vehicle's local origin is at the surface (ArduSub
  calibrates its depth sensor at boot, on the surface). The HIL plant's origin is
  ``--depth-at-origin`` (50 m) down: pass the pressure depth there.

Latched: outside the envelope the plan is wrong; recovering on the way back in would fly the
vehicle along the boundary, in and out. The pilot brings it back.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["EnvelopeFailsafe"]

AXES = ("north", "east", "down")


class EnvelopeFailsafe:
    """See the module docstring. ``pose(eta1_ned, depth_m)`` → the fault text the first time, else None."""

    def __init__(self, half_m=None, min_ned_m=None, max_ned_m=None, min_depth_m: float | None = None,
                 max_depth_m: float | None = None):
        self.half_m, self.min_ned_m, self.max_ned_m = half_m, min_ned_m, max_ned_m
        self.min_depth_m, self.max_depth_m = min_depth_m, max_depth_m
        self.origin_ned_m: np.ndarray | None = None
        self.fault: str | None = None

    def pose(self, eta1_ned, depth_m: float | None = None) -> str | None:
        if self.fault is not None:
            return None
        p = np.asarray(eta1_ned, float)
        why = self._outside(p, depth_m)
        if why is not None:
            self.fault = why
        return why

    def _outside(self, p: np.ndarray, depth_m: float | None) -> str | None:
        if not np.isfinite(p).all():
            return "position not finite"
        if self.half_m is not None:
            if self.origin_ned_m is None:
                self.origin_ned_m = p.copy()
            for axis, h, x in zip(AXES, self.half_m, p - self.origin_ned_m):
                if h is not None and abs(x) > h:
                    return f"fence: {axis} {x:+.1f} m from start, limit {h:g} m"
        for axis, lo, hi, x in zip(AXES, self.min_ned_m or (None,) * 3, self.max_ned_m or (None,) * 3, p):
            if lo is not None and x < lo:
                return f"fence: {axis} {x:.1f} m < {lo:g} m"
            if hi is not None and x > hi:
                return f"fence: {axis} {x:.1f} m > {hi:g} m"
        d = float(p[2]) if depth_m is None else float(depth_m)
        if (self.min_depth_m is not None or self.max_depth_m is not None) and not math.isfinite(d):
            return "depth not finite"
        if self.min_depth_m is not None and d < self.min_depth_m:
            return f"depth {d:.2f} m < min {self.min_depth_m:g} m"
        if self.max_depth_m is not None and d > self.max_depth_m:
            return f"depth {d:.2f} m > max {self.max_depth_m:g} m"
        return None
