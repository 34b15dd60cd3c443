"""The output-route interface: normalised thruster commands → the messages one firmware accepts.

A route owns the last step of the loop's output path, the wire format of the
thruster commands. The loop (:mod:`autopilot.loop.runner`) has already turned the
per-thruster thrust (N) into a normalised command ``u`` in [-1, 1] through each
thruster's curve (:mod:`mixers.curves`; ``pwm_us = 1500 + 400 u``). A route:

* clamps ``u`` to the thrust-scale limits (``thrust_scale`` × each thruster's
  limits, through its curve: a second fence behind the allocator's) and to
  [-1, 1]; non-finite entries become 0 (stop);
* encodes it for its firmware (:meth:`Route.encode`), every loop period;
* encodes neutral (:meth:`Route.neutral`), sent on FAILSAFE, on exit and by the
  stall watchdog;
* says what the vehicle must be set to (:meth:`Route.vehicle_setup`,
  :meth:`Route.check_params`) and what bounds the outputs once its messages stop
  (:meth:`Route.vehicle_timeout_s`).

Lockstep (the HIL plant only): every route can fly the HIL plant in lockstep. The
``hil`` route's HIL_ACTUATOR_CONTROLS answers the frame itself; every other route
sends its own messages and then a *sync token*
(:func:`auv.wire.mavlink.encode_lockstep_sync`, a HIL_ACTUATOR_CONTROLS that
is not armed and carries no command) that tells the plant the frame is answered.
The plant's personality then runs its firmware emulation on plant time (as
ArduPilot's SITL does in lockstep). A real vehicle is always realtime.

The MAVLink routes are pure: no sockets, no clock (times are passed in). A route
that owns another transport (``can``: :mod:`autopilot.routes.can`) does its I/O in
:meth:`Route.encode` and reports its health through the loop hooks
:meth:`Route.service`, :meth:`Route.missing`, :meth:`Route.fill_row`,
:meth:`Route.summary` and :meth:`Route.close` (no-ops here).
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar, Sequence

import numpy as np

from auv.wire.mavlink import encode_lockstep_sync
from mixers.curves import curve_of, normalised_to_pwm_us, rounded_pwm_us

__all__ = ["Route", "Finding", "CheckContext", "function_finding", "ERROR", "UNSAFE", "WARN", "OK", "INFO"]

ERROR = "error"  #: the route cannot work: ``autopilot check`` exits non-zero
UNSAFE = "unsafe"  #: it works, but a fault (link loss, a second pilot) is not bounded
WARN = "warn"  #: worth a look before the dive
OK = "ok"
INFO = "info"


@dataclass(frozen=True)
class Finding:
    """One line of a preflight report: ``level`` (:data:`ERROR` … :data:`INFO`), ``what``, ``detail``."""

    level: str
    what: str
    detail: str = ""

    def as_dict(self) -> dict:
        return {"level": self.level, "what": self.what, "detail": self.detail}


@dataclass(frozen=True)
class CheckContext:
    """What a route's parameter check knows besides the parameters.

    Attributes
    ----------
    system_id : our MAVLink system id (the header of everything we send).
    autopilot : HEARTBEAT ``autopilot`` of the vehicle (MAV_AUTOPILOT_*), None if unknown.
    """

    system_id: int
    autopilot: int | None = None


class Route(ABC):
    """One output route (see the module docstring).

    Parameters
    ----------
    thrusters : the vehicle's thrusters (``channel`` = 1-based output channel, curve, limits).
    target_system, target_component : the vehicle's MAVLink ids.
    system_id : ours (some firmware filters on it).
    thrust_scale : fraction (0, 1] of each thruster's limits the route lets through.
    """

    name: ClassVar[str]
    arms: ClassVar[bool] = False  #: the loop arms the vehicle while ACTIVE (and disarms on exit)
    lockstep: ClassVar[bool] = True  #: can fly the HIL plant in lockstep (see the module docstring)
    lockstep_sync: ClassVar[bool] = True  #: in lockstep, end each answer with a sync token
    personality: ClassVar[str]  #: the hil-plant personality that emulates the firmware side
    firmware: ClassVar[str]  #: "ardusub", "px4", or "hil"
    max_thrusters: ClassVar[int] = 16
    max_thrusters_why: ClassVar[str] = ""  #: why, and which route drives more (appended to the error)

    def __init__(self, thrusters: Sequence, target_system: int = 1, target_component: int = 1,
                 system_id: int = 255, thrust_scale: float = 1.0):
        if not 0.0 < thrust_scale <= 1.0:
            raise ValueError(f"thrust_scale must be in (0, 1] (got {thrust_scale})")
        if len(thrusters) > self.max_thrusters:
            raise ValueError(f"route {self.name} drives at most {self.max_thrusters} thrusters "
                             f"(the vehicle has {len(thrusters)})" + (f": {self.max_thrusters_why}"
                                                                      if self.max_thrusters_why else ""))
        self.channels = [int(t.channel) for t in thrusters]
        if len(set(self.channels)) != len(self.channels):
            raise ValueError(f"thruster channels {self.channels} are not distinct")
        self.n = len(self.channels)
        self.target_system, self.target_component = target_system, target_component
        self.system_id = system_id
        self.thrust_scale = float(thrust_scale)
        lo, hi = [], []
        for t in thrusters:
            c = curve_of(t)
            hi.append(float(c.thrust_to_normalised(thrust_scale * t.max_forward_N)) if thrust_scale < 1 else 1.0)
            lo.append(float(c.thrust_to_normalised(-thrust_scale * t.max_reverse_N)) if thrust_scale < 1 else -1.0)
        self.u_lo, self.u_hi = np.array(lo), np.array(hi)
        self.messages_encoded = 0
        self._pwm_residual: np.ndarray | None = None  # pwm_of's rounding error, carried to the next command

    # ------------------------------------------------------------ commands

    def limit(self, u: Sequence[float]) -> np.ndarray:
        """``u`` with non-finite entries → 0, clipped to the thrust-scale limits and [-1, 1]."""
        a = np.asarray(u, float).copy()
        a[~np.isfinite(a)] = 0.0
        return np.clip(a, self.u_lo, self.u_hi)

    def command(self, u: Sequence[float], armed: bool, t_s: float, lockstep: bool = False) -> list:
        """Messages carrying ``u`` (per thruster, vehicle order); ``armed`` = the loop is ACTIVE."""
        return self._finish(self.encode(self.limit(u), armed, t_s, lockstep), t_s, lockstep)

    def neutral(self, t_s: float, lockstep: bool = False) -> list:
        """Messages that put every thruster output at neutral (stop)."""
        return self._finish(self.encode(np.zeros(self.n), False, t_s, lockstep), t_s, lockstep)

    def _finish(self, out: list, t_s: float, lockstep: bool) -> list:
        if lockstep and self.lockstep_sync:
            out = out + [encode_lockstep_sync(t_s, self.sync_count())]
        self.messages_encoded += len(out)
        return out

    def pwm_of(self, u: np.ndarray, armed: bool) -> np.ndarray:
        """Integer PWM (µs) for ``u`` with error feedback: the rounding residual of each thruster is
        carried into its next command, so the PWM averaged over a few periods is ``1500 + 400 u``
        exactly instead of being off by up to ½ µs for as long as ``u`` stays put (first-order
        sigma-delta). Measured: the peak velocity error of paper-helix through ``ardusub-rc`` in
        lockstep goes from 1.4× the unquantised ``hil`` route to within 3 % of it. The residual
        stays within ±½ µs (it is not carried through a clamp), and neutral (``armed`` False)
        resets it and sends exactly 1500. The conversions are :mod:`mixers.curves`'
        (:func:`~mixers.curves.normalised_to_pwm_us`, :func:`~mixers.curves.rounded_pwm_us`);
        the residual is the route's state.
        """
        exact = np.asarray(normalised_to_pwm_us(u), float)
        if not armed or self._pwm_residual is None:
            self._pwm_residual = np.zeros_like(exact)
        if not armed:
            return rounded_pwm_us(exact)
        target = exact + self._pwm_residual
        pwm = rounded_pwm_us(target)
        self._pwm_residual = np.clip(target - pwm, -0.5, 0.5)
        return pwm

    def sync_count(self) -> int:
        """What the lockstep sync token carries (CAN: RawCommand transfers issued; else 0)."""
        return 0

    @abstractmethod
    def encode(self, u: np.ndarray, armed: bool, t_s: float, lockstep: bool) -> list:
        """Messages for the already limited command ``u`` (n,)."""

    # ------------------------------------------------------------ vehicle side

    def vehicle_setup(self) -> dict[str, float]:
        """Parameters to set on the vehicle for this route (name → value); see docs/first-dive.md."""
        return {}

    def params_to_read(self) -> list[str]:
        """Parameters ``autopilot check`` reads for this route."""
        return list(self.vehicle_setup())

    def check_params(self, params: dict[str, float], ctx: CheckContext) -> list[Finding]:
        """Findings on the vehicle's parameters (``params``: what the vehicle answered)."""
        return []

    def vehicle_timeout_s(self, params: dict[str, float]) -> float | None:
        """How long the outputs can stay non-neutral once our messages stop (s); None = unbounded."""
        return None

    # ------------------------------------------------------------ loop hooks (routes with their own transport)

    def service(self, now_s: float) -> None:
        """Once per cycle before the mode update, at the loop clock's ``now_s`` (s): read, reconnect."""

    def missing(self) -> list[str]:
        """What keeps the loop out of ACTIVE on the output side (e.g. ``"CAN link (…)"``); [] when fine."""
        return []

    def fill_row(self, row: dict, now_s: float) -> None:
        """Fill the route's fields of the cycle-log row (CAN: ESC telemetry)."""

    def summary(self) -> dict | None:
        """Counters for the run summary (None: nothing beyond the link's)."""
        return None

    def close(self) -> None:
        """After the final neutral commands: release the route's transport."""

    def describe(self) -> str:
        return (self.__doc__ or self.name).strip().splitlines()[0]


def param_or_none(params: dict, name: str) -> float | None:
    v = params.get(name)
    return None if v is None or not math.isfinite(v) else float(v)


def function_finding(params: dict, name: str, want: int, *, unreadable: str, wrong: str, ok: str) -> Finding:
    """The finding on an output-function parameter ``name`` that must be ``want``: :data:`ERROR` ``unreadable``
    when the vehicle did not answer it, :data:`ERROR` ``is <have>, must be <want><wrong>`` when it differs,
    else :data:`OK` ``<want><ok>``."""
    have = param_or_none(params, name)
    if have is None:
        return Finding(ERROR, name, unreadable)
    if int(have) != want:
        return Finding(ERROR, name, f"is {int(have)}, must be {want}{wrong}")
    return Finding(OK, name, f"{want}{ok}")
