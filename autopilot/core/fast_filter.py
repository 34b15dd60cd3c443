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
from autopilot.core.kernels.filter import (FS_BIAS, OUT_ETA1, OUT_V1, OUT_V2, filter_params, filter_state,
                                           filter_step)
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
        """:meth:`StateFilter.step`: filter one sample (SI, NED/FRD) and return the estimate (its ``η1, v1, v2``
        are views of one new array, its ``R`` a copy of the input)."""
        # the estimate's R: a float64 C-ordered copy, as the reference's
        R = R.copy() if type(R) is _NDARRAY and R.dtype is _F64 else np.array(R, float, order="C")
        # Arrays go to the kernel as they are (numba types them; the kernel checks the shapes), anything else
        # through numpy as the reference takes it.
        eta1 = eta1 if type(eta1) is _NDARRAY else np.asarray(eta1, float)
        v1 = v1 if type(v1) is _NDARRAY else np.asarray(v1, float)
        v2 = v2 if type(v2) is _NDARRAY else np.asarray(v2, float)
        out = np.empty(9)
        t = self.eta1_time_s
        if accel_ned is None:
            filter_step(self.params, self.state, eta1, R, v1, v2, _NAN if t is None else float(t), False,
                        self._zero3, out)
        else:
            accel_ned = accel_ned if type(accel_ned) is _NDARRAY else np.asarray(accel_ned, float)
            filter_step(self.params, self.state, eta1, R, v1, v2, _NAN if t is None else float(t), True,
                        accel_ned, out)
        return StateEstimate(eta1=out[OUT_ETA1:OUT_ETA1 + 3], R=R, v1=out[OUT_V1:OUT_V1 + 3],
                             v2=out[OUT_V2:OUT_V2 + 3])


_NDARRAY = np.ndarray
_F64 = np.dtype(np.float64)
_NAN = math.nan
