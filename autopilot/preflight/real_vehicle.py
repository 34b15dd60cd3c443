"""Safe defaults on a real vehicle: what ``autopilot run`` refuses, and what it chooses, once it knows who answered.

A *simulation* is a vehicle whose HEARTBEAT sets ``MAV_MODE_FLAG_HIL_ENABLED`` (the HIL plant, PX4 in
HITL), or one the user declares with ``--vehicle-is-simulated`` (ArduSub SITL, the plant's ``ardusub``
personality). Everything else is a **real vehicle**, and on it ``run``:

* requires ``--vehicle`` (the default is the paper's 481 N vehicle with ±250 N thrusters: on a BlueROV
  its heave thrusters would go to full scale), ``--output`` (``hil`` is refused: ArduSub ignores
  HIL_ACTUATOR_CONTROLS and its own mixer would drive the vehicle we armed) and ``--duration``
  (seconds of wall time, or ``inf`` said explicitly);
* tracks a reference anchored where and when the loop engaged, never the vehicle's boot time or local
  origin: by default it **holds where it is** (``--reference hold``: a slow 1 m circle through the pose it
  finds, :mod:`autopilot.guidance.station` says why not a point); ``--reference station`` holds the point
  (and spins); ``--reference path-at-engage`` flies the scenario's path moved to start there;
  ``--reference scenario`` (the path about the local origin) is refused;
* counts the reference time from the first ACTIVE cycle and ``--duration`` on the wall clock;
* keeps the tracking-error bound on (``--max-tracking-error``, 2 m by default: ``autopilot.safety.config``;
  ``off`` is refused). On a simulation it is off unless given: there one studies what the law does (the
  paper vehicle, 481 N heavy, sinks once neutral: a latched bound turned paper-helix's real-time 1 m into
  a 59 m "divergence" in tools/bench_realtime.py).

On a simulation the HIL plant's behaviour is unchanged: the scenario's path on the plant's clock.
"""
from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Decision", "decide", "REAL_MAX_TRACKING_ERROR_M", "NOT_GIVEN"]

REAL_MAX_TRACKING_ERROR_M = 2.0
"""The tracking bound on a real vehicle when none is given (m): ``autopilot.safety.config``'s default."""
NOT_GIVEN = -1.0
"""``args.max_tracking_error`` when the option was not given (``autopilot.cli``'s sentinel)."""

@dataclass
class Decision:
    """What ``run`` does with this vehicle: ``errors`` (refuse, exit 2, each naming the option and the fix)
    or the settings to fly with."""

    simulated: bool
    errors: list[str] = field(default_factory=list)
    reference: str = "scenario"
    ref_origin: str = "vehicle"
    duration_clock: str = "reference"
    max_tracking_error_m: float | None = None
    notes: list[str] = field(default_factory=list)


def decide(hello, args, default_vehicle: str = "the scenario's") -> Decision:
    """The decision for the vehicle that said ``hello`` (:class:`autopilot.io.vehicle_hello.VehicleHello`) and
    the parsed ``run`` options (``vehicle``, ``output``, ``duration``, ``reference``, ``ref_origin``,
    ``max_tracking_error``, ``vehicle_is_simulated``; None = not given)."""
    simulated = hello.simulated or bool(getattr(args, "vehicle_is_simulated", False))
    ref = getattr(args, "reference", None)
    origin = getattr(args, "ref_origin", None)
    tracking = getattr(args, "max_tracking_error", NOT_GIVEN)
    if simulated:
        d = Decision(True, reference=ref or "scenario", ref_origin=origin or "vehicle",
                     max_tracking_error_m=None if tracking == NOT_GIVEN else tracking)
        if d.reference == "path-at-engage":
            d.ref_origin = "start"
        if not hello.simulated:
            d.notes.append(f"{hello.describe()} treated as a simulation (--vehicle-is-simulated)")
        return d
    who = hello.describe()
    d = Decision(False, reference=ref or "hold", ref_origin="start", duration_clock="wall",
                 max_tracking_error_m=REAL_MAX_TRACKING_ERROR_M if tracking == NOT_GIVEN else tracking)
    e = d.errors
    if d.max_tracking_error_m is None:
        e.append("--max-tracking-error off on a real vehicle: refused (a law that has lost the vehicle must "
                 "latch neutral); give a bound in metres")
    if getattr(args, "vehicle", None) is None:
        e.append(f"{who} is a real vehicle: --vehicle is required, the file of this vehicle (the default would "
                 f"be the scenario's, {default_vehicle!r}, which knows nothing of it: the paper's vehicle, for "
                 f"one, has a 481 N net weight and ±250 N thrusters)")
    out = getattr(args, "output", None)
    if out is None:
        e.append(f"{who} is a real vehicle: --output is required (ardusub-lua or ardusub-rc for ArduSub, "
                 f"px4-actuator for PX4, can for DroneCAN ESCs; see docs/first-dive.md)")
    elif out == "hil":
        e.append(f"--output hil on {who}: refused. A real autopilot ignores HIL_ACTUATOR_CONTROLS, and the "
                 f"vehicle we armed would be driven by its own mixer; use ardusub-lua, ardusub-rc, "
                 f"px4-actuator or can (docs/first-dive.md)")
    if getattr(args, "duration", None) is None:
        e.append(f"{who} is a real vehicle: --duration S is required (wall seconds, or --duration inf to run "
                 f"until stopped)")
    if d.reference == "scenario":
        e.append("--reference scenario on a real vehicle: refused (the scenario's path is about the local "
                 "origin, e.g. a helix climbing from wherever the EKF origin is); use --reference hold (the "
                 "default) or --reference path-at-engage (the path moved to start where the loop engages)")
    if origin == "vehicle":
        e.append("--ref-origin vehicle on a real vehicle: refused (the vehicle's clock since boot); the "
                 "reference time counts from the first ACTIVE cycle")
    if getattr(args, "lockstep", False):
        e.append(f"--lockstep needs the HIL plant; {who} does not step on our commands")
    return d
