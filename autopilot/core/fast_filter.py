"""The compiled state filter behind :class:`~autopilot.core.estimator.StateFilter`'s interface.

:class:`FastStateFilter` runs :func:`autopilot.core.kernels.filter.filter_step` (numba) on the parameter and
state arrays of a reference filter it builds (layouts in :mod:`autopilot.core.kernels.filter`). A configuration
the kernel does not implement raises :class:`NotImplementedError` at construction (the caller falls back to
:class:`StateFilter`); :func:`unsupported` says why beforehand.

This module imports numba (through the kernels): the live loop imports it only when the compiled engine is
chosen.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.core.estimator import FilterConfig, StateFilter
from autopilot.core.kernels.filter import FS_BIAS, filter_params, filter_state, filter_step
from autopilot.core.kernels.filter import unsupported as _unsupported
from autopilot.core.types import StateEstimate


def unsupported(cfg: FilterConfig) -> str | None:
    """Why :class:`FastStateFilter` cannot run ``cfg`` (None when it can)."""
    return _unsupported(cfg)


class FastStateFilter:
    """:class:`~autopilot.core.estimator.StateFilter` compiled: the same constructor, attributes and
    :meth:`step`.

    Parameters
    ----------
    cfg : FilterConfig
    dt : float
        Control period (s).

    Raises
    ------
    NotImplementedError
        When the compiled filter does not implement ``cfg`` (:func:`unsupported`).

    Attributes
    ----------
    eta1_time_s : float or None
        As :attr:`StateFilter.eta1_time_s`.
    params, state : float64 arrays
        The kernel's ``fp`` and ``fs`` (:mod:`autopilot.core.kernels.filter`); ``state`` changes in place.
    """

    def __init__(self, cfg: FilterConfig, dt: float):
        why = _unsupported(cfg)
        if why is not None:
            raise NotImplementedError(why)
        self._init_from(StateFilter(cfg, dt))

    @classmethod
    def from_reference(cls, sf: StateFilter) -> "FastStateFilter":
        """The compiled filter in the state ``sf`` is in now (fresh or mid-run); ``sf`` is not changed."""
        why = _unsupported(sf.cfg)
        if why is not None:
            raise NotImplementedError(why)
        self = cls.__new__(cls)
        self._init_from(sf)
        return self

    def _init_from(self, sf: StateFilter) -> None:
        self.cfg = sf.cfg
        self.dt = sf.dt
        self.eta1_time_s = sf.eta1_time_s
        self.params = filter_params(sf)
        self.state = filter_state(sf)
        self._zero3 = np.zeros(3)

    @property
    def accel_bias_body(self) -> np.ndarray:
        """The learnt body-frame acceleration bias (m/s²), as :attr:`StateFilter.accel_bias_body` (a copy)."""
        return np.array(self.state[FS_BIAS:FS_BIAS + 3])

    @accel_bias_body.setter
    def accel_bias_body(self, value) -> None:
        self.state[FS_BIAS:FS_BIAS + 3] = np.asarray(value, float)

    def step(self, eta1: np.ndarray, R: np.ndarray, v1: np.ndarray, v2: np.ndarray,
             accel_ned: np.ndarray | None = None) -> StateEstimate:
        """:meth:`StateFilter.step`: filter one sample (SI, NED/FRD) and return the estimate."""
        R = np.array(R, float, order="C")  # the estimate's (a copy, as the reference's)
        if R.shape != (3, 3):
            raise ValueError(f"R must be 3 x 3, got shape {R.shape}")
        eta1_out, v1_out, v2_out = np.empty(3), np.empty(3), np.empty(3)
        t = self.eta1_time_s
        has_accel = accel_ned is not None
        filter_step(self.params, self.state, _vec3(eta1), R, _vec3(v1), _vec3(v2),
                    math.nan if t is None else float(t), has_accel,
                    _vec3(accel_ned) if has_accel else self._zero3, eta1_out, v1_out, v2_out)
        return StateEstimate(eta1=eta1_out, R=R, v1=v1_out, v2=v2_out)


def _vec3(a) -> np.ndarray:
    """``a`` as a contiguous float64 (3,) array (no copy when it is one)."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (3,) and a.flags.c_contiguous:
        return a
    out = np.ascontiguousarray(a, dtype=float)
    if out.shape != (3,):
        raise ValueError(f"expected a 3-vector, got shape {out.shape}")
    return out
