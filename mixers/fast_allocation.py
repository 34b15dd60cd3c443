"""The compiled allocator behind :class:`~mixers.allocation.Allocator`'s interface.

:class:`FastAllocator` runs :func:`mixers.kernels.allocate` (numba) on the parameter array of a reference
allocator it builds (layout in :mod:`mixers.kernels`) and returns the same
:class:`~mixers.allocation.AllocationResult`. An allocator the kernel does not represent (more than
:data:`mixers.kernels.MAX_THRUSTERS` thrusters) raises :class:`NotImplementedError` at construction (the
caller falls back to :class:`Allocator`).

This module imports numba (through the kernels); :mod:`mixers` itself does not.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from mixers.allocation import AllocationResult, Allocator
from mixers.geometry import Thruster
from mixers.kernels import allocate, allocator_params, unsupported


class FastAllocator:
    """:class:`~mixers.allocation.Allocator` compiled: the same constructor arguments, the public attributes
    (``B``, ``P``, ``weights``, ``lower_N``, ``upper_N``, ``names``, ``thrusters``, ``limit_scale``,
    ``max_iterations``, ``holds_sway``, ``passive``) and :meth:`allocate`.

    Raises
    ------
    NotImplementedError
        When the kernel does not represent the allocator (:func:`mixers.kernels.unsupported`).

    Attributes
    ----------
    reference : Allocator
        The allocator the parameters were built from.
    params : float64 array
        The kernel's ``alp`` (:mod:`mixers.kernels`).
    """

    def __init__(self, thrusters: Sequence[Thruster], **kwargs) -> None:
        self._init_from(Allocator(thrusters, **kwargs))

    @classmethod
    def from_allocator(cls, alloc: Allocator) -> "FastAllocator":
        """The compiled form of a constructed reference allocator."""
        self = cls.__new__(cls)
        self._init_from(alloc)
        return self

    def _init_from(self, alloc: Allocator) -> None:
        why = unsupported(alloc)
        if why is not None:
            raise NotImplementedError(why)
        self.reference = alloc
        self.params = allocator_params(alloc)
        for name in ("B", "P", "weights", "lower_N", "upper_N", "names", "thrusters", "limit_scale",
                     "max_iterations", "holds_sway", "passive"):
            setattr(self, name, getattr(alloc, name))
        self._n = alloc.B.shape[1]

    def allocate(self, wrench: ArrayLike) -> AllocationResult:
        """:meth:`Allocator.allocate`: one controlled wrench [X, Z, K, M, N] (N, N·m, body FRD). The result's
        float arrays are read-only views of one new array."""
        w = wrench
        if not (type(w) is np.ndarray and w.dtype == _F64 and w.shape == (5,) and w.flags.c_contiguous):
            w = np.ascontiguousarray(wrench, dtype=float)
            if w.shape != (5,):
                raise ValueError(f"wrench must have shape (5,) [X, Z, K, M, N], got {w.shape}")
        n = self._n
        out = np.empty(n + 10)
        saturated = np.empty(n, np.bool_)
        feasible, finite = allocate(self.params, w, out, saturated)
        out.flags.writeable = False
        saturated.flags.writeable = False
        return AllocationResult(out[:n], out[n:n + 5], out[n + 5:], saturated, feasible, finite)


_F64 = np.dtype(np.float64)
