"""Estimator failsafe: the vehicle's EKF says its estimate is unusable → FAILSAFE while it does (missing input).

ArduPilot's EKF_STATUS_REPORT (ardupilotmega dialect; ArduSub streams it with EXTRA3) carries
``flags`` (EKF_STATUS_FLAGS) and normalised innovation variances (1 = at the innovation gate).
The law flies LOCAL_POSITION_NED and the attitude, so the estimate is unusable when

* a flag the loop flies on is clear: ``EKF_ATTITUDE``, ``EKF_VELOCITY_HORIZ``, ``EKF_VELOCITY_VERT``,
  ``EKF_POS_HORIZ_REL`` (the local position: a DVL or an external source), ``EKF_POS_VERT_ABS`` (depth);
* or ``EKF_CONST_POS_MODE`` (no position source: the EKF holds a constant position, which the law
  would read as a vehicle at rest wherever it drifts) or ``EKF_UNINITIALIZED`` is set;
* or, with ``ekf_max_variance``, the velocity, horizontal or vertical position variance has been at or
  above it for ``ekf_debounce_s`` (ArduSub's own check, ArduSub/failsafe.cpp ``failsafe_ekf_check``:
  velocity and compass variance ≥ ``FS_EKF_THRESH`` = 0.8 for 2 s; its action, ``FS_EKF_ACTION``,
  is disabled by default). The compass variance is left out: near a steel hull or a pier it is
  often high while the DVL's position stays good.

Recoverable (a missing input, as a stale sensor): the vehicle itself is fine, the measurement is
not, and it may come back (a DVL regaining bottom lock over a drop-off). Once the flags and
variances are good again, the mode machine waits ``recover_cycles`` good cycles; if the estimate
jumped while it was bad (an EKF reset), the tracking-error bound catches the jump and latches.

No EKF_STATUS_REPORT (PX4, the HIL plant by default): nothing is checked. A report that stops
leaves the last verdict in place (bad stays bad).
"""
from __future__ import annotations

from auv.wire.mavlink import mavlink2

__all__ = ["EstimatorFailsafe", "REQUIRED_FLAGS", "BAD_FLAGS"]

REQUIRED_FLAGS = (mavlink2.EKF_ATTITUDE | mavlink2.EKF_VELOCITY_HORIZ | mavlink2.EKF_VELOCITY_VERT
                  | mavlink2.EKF_POS_HORIZ_REL | mavlink2.EKF_POS_VERT_ABS)
BAD_FLAGS = mavlink2.EKF_CONST_POS_MODE | mavlink2.EKF_UNINITIALIZED


def _flag_names(bits: int) -> list[str]:
    names = mavlink2.enums["EKF_STATUS_FLAGS"]
    return [names[b].name.removeprefix("EKF_") for b in sorted(names)
            if b != mavlink2.EKF_STATUS_FLAGS_ENUM_END and b & bits]


class EstimatorFailsafe:
    """See the module docstring. ``on_message(m, wall_s)`` → a text when the verdict changes; ``missing()``."""

    def __init__(self, enabled: bool = True, max_variance: float | None = 0.8, debounce_s: float = 2.0):
        self.enabled, self.max_variance, self.debounce_s = enabled, max_variance, debounce_s
        self.seen = False
        self._flags_why: str | None = None
        self._var_since_s: float | None = None
        self._var_why: str | None = None
        self._bad: str | None = None  # the current verdict (what missing() reports)

    def on_message(self, m, wall_s: float) -> str | None:
        if not self.enabled or m.get_type() != "EKF_STATUS_REPORT":
            return None
        self.seen = True
        flags = int(m.flags)
        lacking, set_bad = REQUIRED_FLAGS & ~flags, BAD_FLAGS & flags
        parts = [f"no {n}" for n in _flag_names(lacking)] + _flag_names(set_bad)
        self._flags_why = ", ".join(parts) if parts else None
        high = None
        if self.max_variance is not None:
            for name in ("velocity_variance", "pos_horiz_variance", "pos_vert_variance"):
                v = float(getattr(m, name))
                if not v < self.max_variance:  # NaN counts as high
                    high = f"{name.removesuffix('_variance')} variance {v:.2f} >= {self.max_variance:g}"
                    break
        if high is None:
            self._var_since_s = None
            self._var_why = None
        else:
            if self._var_since_s is None:
                self._var_since_s = wall_s
            self._var_why = high if wall_s - self._var_since_s >= self.debounce_s - 1e-9 else None
        why = self._flags_why or self._var_why
        was, self._bad = self._bad, why
        if why is not None and was is None:
            return f"vehicle EKF unusable: {why}"
        if why is None and was is not None:
            return "vehicle EKF healthy again"
        return None

    def missing(self) -> list[str]:
        return [f"vehicle EKF ({self._bad})"] if self._bad is not None else []
