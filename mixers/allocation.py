"""Control allocation: controlled wrench [X, Z, K, M, N] → per-thruster thrust.

Frames and units: body FRD, SI. The controlled wrench ``w`` (shape (5,)) is
[X N, Z N, K N·m, M N·m, N N·m]; thrusts ``f`` (shape (n,)) are in N, positive along
each thruster's axis, bounded by ``lower_N <= f <= upper_N`` with
``upper_N = limit_scale * max_forward_N`` and ``lower_N = -limit_scale * max_reverse_N``.
``B`` is :func:`mixers.geometry.controlled_matrix` of the thrusters, so the achieved
wrench is ``B @ f``.

Algorithm
---------
1. Unsaturated: ``f = P w`` with ``P = (W B)⁺ W`` precomputed once. When B has full
   row rank (5, as on the paper and BlueROV layouts) this *is* the exact
   minimum-norm solution ``B⁺ w`` (the weights cancel); if ``f`` is inside the box it
   is returned. This path is two small matrix-vector products and no ``np.linalg``.
2. Saturated: the box-constrained weighted least-squares problem::

       minimise ‖W (B f − w)‖²   subject to   lower_N <= f <= upper_N

   is solved by a primal active-set method (bounded-variable least squares,
   Stark & Parker 1995) warm-started from the clipped unconstrained solution.
   Each iteration takes the minimum-norm least-squares step of the free thrusters
   (their weighted pseudo-inverses, one per subset of free thrusters, are all
   precomputed at construction: no factorisation per call), stops at the first
   bound on the way (ratio test) and fixes that thruster there, or, once the free
   subproblem is solved, frees the fixed thruster whose gradient points most into
   the box. It stops at a KKT point or after ``max_iterations`` (default 3n); the
   iterate is always inside the box, and a final clip guards the limits.

Priority
--------
``W = diag(dof_weights) · diag(priority_weight on the primary DOFs, 1 elsewhere)``.
Defaults: primary = (Z, K, M), ``priority_weight = 1e3``, ``dof_weights = 1`` (per
N and N·m). A residual on a primary DOF therefore costs 10⁶ times the same residual
on X or N: depth and attitude are held first and surge/yaw get what remains. When
the primary and secondary DOFs are served by disjoint thrusters (the 2 + 4 layout)
the problem separates and the priority is exact (lexicographic); with shared
(tilted) thrusters it is lexicographic up to a factor 10⁻⁶.

Sway
----
The law commands no sway force (it steers with yaw), and the 2 + 4 layouts cannot make one. Thrusters with a sway
component (the vectored BlueROV2 frames: every horizontal thruster pushes along forward and lateral at once) can,
so the allocation then solves for a sixth row, sway, requested 0 at the primary weight: saturated, it does not
buy surge or yaw with a sway force the law never asked for (measured on bluerov2, before this: a request of
X = 100 N, N = 20 N·m got 8 N of sway). Unsaturated, on a layout symmetric about the x axis, the minimum-norm
solution makes no sway anyway. ``B``, ``P``, ``achieved`` and ``unallocated`` stay the five controlled rows;
``holds_sway`` says whether the sixth row is there (layouts without it allocate exactly as before).

Passive rows
------------
``passive`` names rows (``"K"``, ``"M"``: a vehicle file's ``passive_dofs`` through
:data:`mixers.geometry.PASSIVE_ROW`) the vehicle leaves to its restoring moment: their weight in ``W`` is 0, so
the allocation spends no thrust on them, neither unsaturated (``P``'s column is 0) nor saturated (their
residual costs nothing). ``achieved`` still reports the moment the thrusters make there incidentally (``B f``);
``unallocated`` is 0 there (nothing was asked) and ``feasible`` ignores them, so a passive axis never reads as
saturation.

Non-finite input: zero thrust, ``feasible = False``, ``finite_input = False``,
``achieved = 0`` and ``unallocated`` = the request with non-finite entries set to 0
(so no NaN leaves the mixer).

Trim
----
:func:`trim_thrust_N` is the one definition of a trim (the thrust that holds a
constant body wrench, e.g. :func:`hover_wrench` at a flying start): the
minimum-norm least-squares thrust ``E⁺ τ`` over all six rows of the effectiveness
matrix (columns scaled by per-thruster gains, for a plant whose thrusters differ
from their nominal), clipped to the limits. The controller's flying start
(:mod:`autopilot.loop.thrust`) and the plant's thrusters
(:mod:`hil_plant.physics.thrusters`) both call it. Without saturation and with a
sway row that no thruster reaches (both shipped layouts) it is the allocator's
unsaturated solution ``P w`` of the same wrench, up to rounding (≈ 2e-13 N on the
paper's 120 N hover trim); ``tests/test_thrust_trim.py`` checks that. It is not the
box-constrained optimum when a limit is reached: clipping does not redistribute the
residual (no shipped vehicle saturates at trim).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from mixers.geometry import CONTROLLED_LABELS, PASSIVE_ROW, Thruster, controlled_matrix, effectiveness_matrix

__all__ = [
    "DEFAULT_PRIMARY",
    "DEFAULT_PRIORITY_WEIGHT",
    "FEASIBLE_RTOL",
    "SATURATION_RTOL",
    "AllocationResult",
    "Allocator",
    "hover_wrench",
    "trim_thrust_N",
]

#: Primary (first-served) DOFs: depth holding and attitude.
DEFAULT_PRIMARY: tuple[str, ...] = ("Z", "K", "M")
#: Weight ratio primary : secondary in the least-squares metric (squared: 10⁶).
DEFAULT_PRIORITY_WEIGHT: float = 1e3
#: A thruster within this fraction of its limit counts as saturated.
SATURATION_RTOL: float = 1e-9
#: The request is met when every |unallocated_i| <= FEASIBLE_RTOL · (1 + max|w|).
FEASIBLE_RTOL: float = 1e-9
#: Singular values below this fraction of the largest are treated as zero in the
#: precomputed pseudo-inverses (a subset of thrusters that cannot act on a DOF).
_PINV_RCOND: float = 1e-10
#: Relative tolerance on the KKT gradient test (float noise of W²·B·w).
_GRADIENT_RTOL: float = 1e-13
#: Above this many thrusters the 2**n subset pseudo-inverses are not precomputed.
_MAX_PRECOMPUTED_THRUSTERS: int = 12


class AllocationResult(NamedTuple):
    """Outcome of one allocation (arrays are read-only).

    Attributes
    ----------
    thrust_N : numpy.ndarray, shape (n,)
        Thrust per thruster, N, along its axis; always within the (scaled) limits.
    achieved : numpy.ndarray, shape (5,)
        ``B @ thrust_N``: [X N, Z N, K N·m, M N·m, N N·m], body FRD.
    unallocated : numpy.ndarray, shape (5,)
        ``requested − achieved`` (what the thrusters could not produce); the
        controller uses it to stop integrating/adapting.
    saturated : numpy.ndarray of bool, shape (n,)
        Thruster at its forward or reverse limit (within :data:`SATURATION_RTOL`).
    feasible : bool
        The request was met (within :data:`FEASIBLE_RTOL`).
    finite_input : bool
        False when the request had a non-finite entry (then thrust is zero).
    """

    thrust_N: np.ndarray
    achieved: np.ndarray
    unallocated: np.ndarray
    saturated: np.ndarray
    feasible: bool
    finite_input: bool


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


class Allocator:
    """Allocate a controlled wrench to thrusters within their limits.

    Built once per vehicle; :meth:`allocate` is a pure function of its argument
    (the allocator holds only constant precomputed matrices).

    Parameters
    ----------
    thrusters : sequence of Thruster, length n (1 <= n)
    dof_weights : array_like, shape (5,), optional
        Positive weights of [X, Z, K, M, N] residuals in the saturated solve, per N
        or N·m (default all 1).
    primary : sequence of str, optional
        DOFs served first, labels from ``("X", "Z", "K", "M", "N")``; default
        ``("Z", "K", "M")``. Empty = plain weighted least squares.
    priority_weight : float, optional
        Extra weight (>= 1) on the primary DOFs, default 1e3.
    limit_scale : float, optional
        Factor in (0, 1] on every thrust limit, e.g. 0.3 for a first dive.
    passive : sequence of str, optional
        Rows left to the vehicle (module docstring, Passive rows), labels ``"K"`` and/or ``"M"``; default none.
    max_iterations : int, optional
        Bound on active-set iterations of the saturated solve (default 3n).
    """

    def __init__(self, thrusters: Sequence[Thruster], *, dof_weights: ArrayLike | None = None,
                 primary: Sequence[str] = DEFAULT_PRIMARY,
                 priority_weight: float = DEFAULT_PRIORITY_WEIGHT,
                 limit_scale: float = 1.0, max_iterations: int | None = None,
                 passive: Sequence[str] = ()) -> None:
        thrusters = tuple(thrusters)
        n = len(thrusters)
        if n == 0:
            raise ValueError("Allocator needs at least one thruster")
        if not (isinstance(limit_scale, (int, float)) and 0.0 < limit_scale <= 1.0):
            raise ValueError(f"limit_scale must be in (0, 1], got {limit_scale!r}")
        if not (isinstance(priority_weight, (int, float)) and math.isfinite(priority_weight)
                and priority_weight >= 1.0):
            raise ValueError(f"priority_weight must be a finite number >= 1, got {priority_weight!r}")
        unknown = [p for p in primary if p not in CONTROLLED_LABELS]
        if unknown:
            raise ValueError(f"primary DOFs {unknown} unknown; choose from {CONTROLLED_LABELS}")
        weights = np.ones(5) if dof_weights is None else np.array(dof_weights, dtype=float)
        if weights.shape != (5,) or not np.all(np.isfinite(weights)) or np.any(weights <= 0):
            raise ValueError(f"dof_weights must be 5 finite positive numbers [X, Z, K, M, N], got {dof_weights!r}")
        bad = [p for p in passive if p not in PASSIVE_ROW.values()]
        if bad:
            raise ValueError(f"passive rows {bad} unknown; choose from {tuple(PASSIVE_ROW.values())}")
        for i, label in enumerate(CONTROLLED_LABELS):
            if label in primary:
                weights[i] *= priority_weight
            if label in passive:
                weights[i] = 0.0
        self.passive: tuple[str, ...] = tuple(label for label in CONTROLLED_LABELS if label in passive)
        self._active = _readonly(weights > 0.0)
        self._all_active = bool(self._active.all())
        self.max_iterations = 3 * n if max_iterations is None else int(max_iterations)
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations!r}")

        self.thrusters: tuple[Thruster, ...] = thrusters
        self.names: tuple[str, ...] = tuple(t.name for t in thrusters)
        self.limit_scale = float(limit_scale)
        self.weights = _readonly(weights)
        self.B = _readonly(controlled_matrix(thrusters))
        self.upper_N = _readonly(np.array([limit_scale * t.max_forward_N for t in thrusters]))
        self.lower_N = _readonly(np.array([-limit_scale * t.max_reverse_N for t in thrusters]))
        # The rows solved for: B, and the sway row held at zero when a thruster has a sway component (module
        # docstring, Sway); its weight is the primary one.
        sway = effectiveness_matrix(thrusters)[1]
        self.holds_sway = bool(np.any(sway != 0.0))
        if self.holds_sway:
            self._Bs = np.vstack([self.B, sway])
            self._ws = np.append(weights, float(priority_weight))
        else:
            self._Bs, self._ws = self.B, weights
        # P = (W B)⁺ W: the weighted minimum-norm least-squares inverse (= B⁺ at full row rank); with the sway
        # row, the columns of the five controlled rows of (W B_s)⁺ W_s (the sway request is always 0).
        self.P = _readonly(self._subset_inverse(np.ones(n, dtype=bool))[:, :5].copy())
        self._gradient = self._ws[None, :] ** 2 * self._Bs.T  # Bᵀ W², (n, m)
        self._gradient_scale = _GRADIENT_RTOL * float(self._ws.max()) ** 2 * float(np.abs(self._Bs).max())
        self._thrust_scale = float(np.abs(self.B).max()) * float(np.maximum(self.upper_N, -self.lower_N).sum())
        self._saturation_tol = SATURATION_RTOL * np.maximum(self.upper_N, -self.lower_N)
        # Saturation thresholds (upper − tol, lower + tol) and the limits as floats, for allocate().
        self._upper_sat = self.upper_N - self._saturation_tol
        self._lower_sat = self.lower_N + self._saturation_tol
        self._limits = tuple(zip(self.lower_N.tolist(), self.upper_N.tolist()))
        self._bit_values = 1 << np.arange(n, dtype=np.int64)
        self._subsets: np.ndarray | None = None
        if n <= _MAX_PRECOMPUTED_THRUSTERS:
            masks = np.arange(1 << n)[:, None] & self._bit_values[None, :] != 0
            self._subsets = np.stack([self._subset_inverse(k) for k in masks])  # (2**n, n, m)

    def _subset_inverse(self, free: np.ndarray) -> np.ndarray:
        """(W B_S)⁺ W scattered into an (n, m) array (m = 5, or 6 with the sway row), zero rows for thrusters not
        in S."""
        out = np.zeros(self._Bs.shape[::-1])
        if free.any():
            weighted = self._ws[:, None] * self._Bs[:, free]
            out[free] = np.linalg.pinv(weighted, rcond=_PINV_RCOND) * self._ws[None, :]
        return out

    def _step_matrix(self, free: np.ndarray) -> np.ndarray:
        if self._subsets is not None:
            return self._subsets[int(self._bit_values @ free)]
        return self._subset_inverse(free)

    def allocate(self, wrench: ArrayLike) -> AllocationResult:
        """Allocate one controlled wrench.

        Parameters
        ----------
        wrench : array_like, shape (5,)
            Requested [X N, Z N, K N·m, M N·m, N N·m], body FRD.

        Returns
        -------
        AllocationResult
        """
        w = np.asarray(wrench, dtype=float)
        if w.shape != (5,):
            raise ValueError(f"wrench must have shape (5,) [X, Z, K, M, N], got {w.shape}")
        # The scalar tests run on Python floats (numpy's per-call cost dominates on 5 and n entries).
        wl = w.tolist()
        if not all(map(math.isfinite, wl)):
            return self._fault(w)
        f = self.P @ w
        if any(x < lo or x > hi for x, (lo, hi) in zip(f.tolist(), self._limits)):
            f = self._solve_box(np.append(w, 0.0) if self.holds_sway else w, f)
            np.clip(f, self.lower_N, self.upper_N, out=f)  # final guard: limits are never exceeded
        achieved = self.B @ f
        unallocated = w - achieved if self._all_active else np.where(self._active, w - achieved, 0.0)
        saturated = (f >= self._upper_sat) | (f <= self._lower_sat)
        # max|unallocated| <= tol (False when an entry is NaN, as the array max would give)
        if self._all_active:
            tol = FEASIBLE_RTOL * (1.0 + max(map(abs, wl)))
        else:
            tol = FEASIBLE_RTOL * (1.0 + max(abs(x) for x, a in zip(wl, self._active.tolist()) if a))
        feasible = all(abs(u) <= tol for u in unallocated.tolist())
        return AllocationResult(_readonly(f), _readonly(achieved), _readonly(unallocated),
                                _readonly(saturated), feasible, True)

    def _fault(self, w: np.ndarray) -> AllocationResult:
        n = self.B.shape[1]
        return AllocationResult(_readonly(np.zeros(n)), _readonly(np.zeros(5)),
                                _readonly(np.where(np.isfinite(w), w, 0.0)),
                                _readonly(np.zeros(n, dtype=bool)), False, False)

    def _solve_box(self, w: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Active-set bounded least squares from the unconstrained solution ``f`` (modified).

        ``side`` is +1 for a thruster fixed at its upper limit, -1 at its lower
        limit and 0 for a free one.
        """
        upper, lower, B = self.upper_N, self.lower_N, self._Bs
        side = (f >= upper).astype(float) - (f <= lower)
        np.clip(f, lower, upper, out=f)
        gradient_tol = self._gradient_scale * (1.0 + float(np.abs(w).max()) + self._thrust_scale)
        for _ in range(self.max_iterations):
            step = self._step_matrix(side == 0.0) @ (w - B @ f)  # zero for fixed thrusters
            towards_upper = step > 0.0
            bound = np.where(towards_upper, upper, lower)
            ratio = np.divide(bound - f, step, out=np.full(f.shape, np.inf),
                              where=towards_upper | (step < 0.0))
            t = float(ratio.min())
            if t < 1.0:
                # Move to the first bound met; fix every thruster that reaches a bound there.
                f += max(t, 0.0) * step
                hit = ratio <= t * (1.0 + 1e-12) + 1e-15
                f = np.where(hit, bound, f)
                side = np.where(hit, np.where(towards_upper, 1.0, -1.0), side)
                continue
            f += step
            # KKT test: gradient of ½‖W(Bf − w)‖²; a fixed thruster is freed if moving it
            # back into the box lowers the cost (side · gradient > 0).
            violation = side * (self._gradient @ (B @ f - w))
            j = int(violation.argmax())
            if violation[j] <= gradient_tol:
                break
            side[j] = 0.0
        return f


def hover_wrench(net_weight_N: float) -> np.ndarray:
    """The body wrench [X, Y, Z, K, M, N] (N, N·m, body FRD) that holds the net weight at
    level attitude: ``Z = −net_weight_N`` (weight minus buoyancy, N; FRD z is down), the rest 0."""
    return np.array([0.0, 0.0, -net_weight_N, 0.0, 0.0, 0.0])


def trim_thrust_N(thrusters: Sequence[Thruster], body_wrench: ArrayLike,
                  gains: ArrayLike | None = None) -> np.ndarray:
    """Thrust per thruster (N, along each axis) that produces ``body_wrench``: least squares, within limits.

    Parameters
    ----------
    thrusters : sequence of Thruster, length n
    body_wrench : array_like, shape (6,)
        [X N, Y N, Z N, K N·m, M N·m, N N·m], body FRD (e.g. :func:`hover_wrench`).
    gains : array_like, shape (n,), optional
        Per-thruster factor on the force produced (the plant's weak thruster); default 1.

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``clip(pinv(E · diag(gains)) @ body_wrench, −max_reverse_N, max_forward_N)`` with
        ``E`` = :func:`mixers.geometry.effectiveness_matrix` (see the module docstring, Trim).
    """
    thrusters = tuple(thrusters)
    scale = np.ones(len(thrusters)) if gains is None else np.asarray(gains, dtype=float)
    f = np.linalg.pinv(effectiveness_matrix(thrusters) * scale) @ np.asarray(body_wrench, dtype=float)
    lower = -np.array([t.max_reverse_N for t in thrusters])
    upper = np.array([t.max_forward_N for t in thrusters])
    return np.clip(f, lower, upper)
