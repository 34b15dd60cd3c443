"""The safety layer's settings: one entry per failsafe, with its default and where the default comes from.

``None`` turns a failsafe off (``off`` on the command line, :mod:`autopilot.routes.options`).
What each failsafe reads and does is in its module (:mod:`autopilot.safety.battery` …); the
defaults, in short:

* ``heartbeat_timeout_s = 3``: the vehicle's HEARTBEAT (1 Hz) missed three times.
* ``max_tracking_error_m = 2``: ‖η1 − η_d‖ against the commanded reference (the approach blend when
  one is flown, else the path). Measured: UB ‖e1‖ 0.082 m on paper-helix and 0.11 m on
  bluerov-helix (README, the metrics table), about seven times that with a 50 ms command delay
  (docs/first-dive.md, ~0.5 m): 2 m is four times the worst measured case and well inside what a
  tethered vehicle can safely wander; docs/first-dive.md already told users to pass
  ``--max-tracking-error 2`` on a first dive. Against the commanded reference, not the path:
  a run that starts away from the path flies an approach on purpose, and its distance to the path
  is not an error.
* ``battery_min_v = 13.2``: a 4S Li-ion pack (Blue Robotics' BlueROV2 battery: 14.8 V nominal,
  16.8 V full, 12.0 V minimum, "do not discharge below its minimum voltage"; bluerobotics.com/learn/
  battery-info) at 3.3 V per cell, 1.2 V above the minimum: enough left for the pilot to bring the
  vehicle up. ArduSub's own ``BATT_LOW_VOLT`` defaults to 0 (off) on a sub (AP_BattMonitor_Params.cpp:
  ``DEFAULT_LOW_BATTERY_VOLTAGE`` is 10.5 V for copters only), so nothing else watches it by default.
  A 3S pack or a bench supply needs ``--battery-min-v`` (3.3 V × cells) or ``off``.
* ``battery_min_pct = 10``: SYS_STATUS/BATTERY_STATUS ``battery_remaining``. ArduPilot computes it
  from the consumed mAh and ``BATT_CAPACITY`` (default 3300 mAh: set it to the pack's, 18000 for the
  18 Ah BlueROV battery, or this trips early, on the safe side).
* ``battery_debounce_s = 10``: below a threshold that long, continuously (ArduPilot's
  ``BATT_LOW_TIMER`` default, 10 s): a sag under full thrust is not a failsafe.
* ``leak = True``: ArduSub's "Leak Detected" STATUSTEXT.
* ``ekf = True``, ``ekf_max_variance = 0.8``, ``ekf_debounce_s = 2``: the vehicle's EKF_STATUS_REPORT;
  0.8 and 2 s are ArduSub's ``FS_EKF_THRESH`` default and its 2 s rule (ArduSub/failsafe.cpp
  ``failsafe_ekf_check``), whose action ArduSub leaves *disabled* by default (``FS_EKF_ACTION``).
* ``takeover = True``: the pilot (or the vehicle's own failsafe) disarms or changes mode.
* ``fence_half_m = (100, 100, None)``: a box about the point where the loop first engaged,
  ±100 m north and east, not bounded vertically (the depth envelope is). 100 m: a common
  BlueROV tether length; the built-in helices stay within 20 m (bluerov-helix) and 60 m
  (paper-helix) of their start. ``fence_min_ned_m`` / ``fence_max_ned_m``: an absolute box in the
  vehicle's NED frame instead or as well (None: unbounded on that side).
* ``min_depth_m`` / ``max_depth_m = None``: the vehicle file's ``[envelope]`` (the caller fills them
  from it, :func:`autopilot.routes.options.build_live`); unset there, unchecked.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["SafetyConfig"]


def _positive(name: str, v) -> None:
    if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be > 0 or None (off) (got {v!r})")


@dataclass
class SafetyConfig:
    """Attributes (None = that failsafe off; the module docstring gives each default's source)
    ----------
    heartbeat_timeout_s : vehicle HEARTBEAT silence (wall s) before FAILSAFE (missing input).
    max_tracking_error_m : ‖η1 − η_d‖ (m) above which the loop latches FAILSAFE.
    command_sysids : system ids whose commands to the autopilot are obeyed.
    battery_min_v : pack voltage (V) below which, for ``battery_debounce_s``, the loop latches FAILSAFE.
    battery_min_pct : remaining capacity (%) below which, for ``battery_debounce_s``, the same.
    battery_debounce_s : how long (vehicle-message wall s) the battery must stay low before it trips.
    leak : latch FAILSAFE on the vehicle's leak report.
    ekf : FAILSAFE (missing input) while the vehicle's EKF_STATUS_REPORT says its estimate is unusable.
    ekf_max_variance : the EKF's normalised velocity / position variances at or above which (for
        ``ekf_debounce_s``) the estimate is unusable; None = flags only.
    ekf_debounce_s : how long a variance must stay high.
    takeover : latch FAILSAFE when the vehicle is disarmed or changes mode after the loop engaged.
    fence_half_m : (north, east, down) half-widths (m) of a box about the engage point; an entry None
        is unbounded on that axis.
    fence_min_ned_m, fence_max_ned_m : absolute NED box corners (m); an entry None is unbounded.
    min_depth_m, max_depth_m : depth envelope (m, positive down).
    """

    heartbeat_timeout_s: float | None = 3.0
    max_tracking_error_m: float | None = 2.0
    command_sysids: tuple[int, ...] = (255,)
    battery_min_v: float | None = 13.2
    battery_min_pct: float | None = 10.0
    battery_debounce_s: float = 10.0
    leak: bool = True
    ekf: bool = True
    ekf_max_variance: float | None = 0.8
    ekf_debounce_s: float = 2.0
    takeover: bool = True
    fence_half_m: tuple | None = (100.0, 100.0, None)
    fence_min_ned_m: tuple | None = None
    fence_max_ned_m: tuple | None = None
    min_depth_m: float | None = None
    max_depth_m: float | None = None

    def __post_init__(self) -> None:
        for name in ("heartbeat_timeout_s", "max_tracking_error_m", "battery_min_v", "ekf_max_variance",
                     "max_depth_m"):
            _positive(name, getattr(self, name))
        if self.battery_min_pct is not None and not 0 < self.battery_min_pct <= 100:
            raise ValueError(f"battery_min_pct must be in (0, 100] or None (off) (got {self.battery_min_pct!r})")
        for name in ("battery_debounce_s", "ekf_debounce_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0 s (got {v!r})")
        if self.min_depth_m is not None and not math.isfinite(self.min_depth_m):
            raise ValueError(f"min_depth_m must be finite or None (off) (got {self.min_depth_m!r})")
        if self.min_depth_m is not None and self.max_depth_m is not None and not self.min_depth_m < self.max_depth_m:
            raise ValueError(f"min_depth_m ({self.min_depth_m:g}) must be below max_depth_m ({self.max_depth_m:g})")
        for name in ("fence_half_m", "fence_min_ned_m", "fence_max_ned_m"):
            v = getattr(self, name)
            if v is not None:
                v = tuple(None if x is None else float(x) for x in v)
                if len(v) != 3 or any(x is not None and not math.isfinite(x) for x in v):
                    raise ValueError(f"{name} must be 3 finite numbers or None (north, east, down) (got {v!r})")
                setattr(self, name, v)
        if self.fence_half_m is not None and any(x is not None and not x > 0 for x in self.fence_half_m):
            raise ValueError(f"fence_half_m entries must be > 0 or None (got {self.fence_half_m!r})")
        lo, hi = self.fence_min_ned_m, self.fence_max_ned_m
        if lo is not None and hi is not None:
            for axis, a, b in zip("NED", lo, hi):
                if a is not None and b is not None and not a < b:
                    raise ValueError(f"fence_min_ned_m {axis} ({a:g}) must be below fence_max_ned_m ({b:g})")
