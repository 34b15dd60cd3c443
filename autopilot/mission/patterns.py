"""Mission patterns: the paper's helix as a waypoint mission (local NED, m, s).

The paper scenarios keep their analytic helix (:class:`auv.path.Helix`, ``η_d(t)`` with exact derivatives);
this is the same curve flown as a mission: pass-through MAV_CMD_NAV_WAYPOINTs sampled on the helix at equal
times, preceded by a DO_CHANGE_SPEED to the helix's own speed, in MAV_FRAME_LOCAL_NED (z down), with the home
item at the local origin as item 0 (:mod:`autopilot.mission.convert`).

The chords cut inside the circle by the sagitta ``r (1 − cos(π / N))`` for N points a turn: 0.257 m for the
paper's r = 30 m at the default N = 24 (0.114 m at 36, 0.029 m at 72), measured against the analytic helix in
``tests/test_mission_patterns.py``. 24 points a turn keeps a leg (7.9 m, 25 s at the paper's 0.31 m/s) long
against the guidance's acceleration ramps and the error under the default 1 m acceptance radius.
"""
from __future__ import annotations

import math

from auv.path import Helix
from auv.wire.mavlink import mavlink2
from autopilot.mission.items import MissionItem

__all__ = ["helix_mission", "helix_mission_of"]

M = mavlink2
_NAN = float("nan")


def _home() -> MissionItem:
    return MissionItem(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1)


def helix_mission_of(helix: Helix, duration_s: float, points_per_turn: int = 24, acceptance_m: float = 1.0,
                     speed_mps: float | None = None) -> list[MissionItem]:
    """Waypoints on ``helix`` at ``t_k = k·Δt``, ``k = 0..K``, ``Δt = 2π / (ω N)``, up to ``duration_s``
    (the last point at ``duration_s`` if it falls between samples).

    Items: 0 home (local origin), 1 DO_CHANGE_SPEED (``speed_mps``, default the helix's speed), 2.. the
    waypoints (hold 0 s, acceptance ``acceptance_m``, yaw NaN: along the direction of travel).
    """
    if points_per_turn < 3 or not duration_s > 0 or not acceptance_m >= 0:
        raise ValueError("points_per_turn >= 3, duration_s > 0, acceptance_m >= 0")
    speed = helix.speed_mps() if speed_mps is None else float(speed_mps)
    if not speed > 0:
        raise ValueError(f"speed {speed} m/s: > 0")
    dt = 2 * math.pi / (abs(helix.omega_radps) * points_per_turn)
    k_last = int(math.floor(duration_s / dt + 1e-9))
    times = [k * dt for k in range(k_last + 1)]
    if duration_s - times[-1] > 1e-6 * dt:
        times.append(duration_s)
    items = [_home(),
             MissionItem(1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=speed, param3=-1.0)]
    for t in times:
        n, e, d = (float(v) for v in helix(t)[0])
        items.append(MissionItem(len(items), M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT,
                                 param1=0.0, param2=acceptance_m, param3=0.0, param4=_NAN,
                                 x=round(n * 1e4), y=round(e * 1e4), z=d))
    return items


def helix_mission(radius_m: float = 30.0, climb_mps: float = 0.02, turns: float = 1.0, points_per_turn: int = 24,
                  centre_ned_m: tuple[float, float] = (0.0, 0.0), start_depth_m: float = 0.0,
                  speed_mps: float | None = None, direction: int = -1, phase_rad: float = 0.0,
                  acceptance_m: float = 1.0) -> list[MissionItem]:
    """The helix of ``radius_m`` about ``centre_ned_m`` (north, east), starting at ``start_depth_m`` (NED z) and
    rising at ``climb_mps`` (up; negative descends), ``turns`` turns flown at ``speed_mps`` (default: the speed
    that keeps the paper's ω = π/300 rad/s for r = 30 m, i.e. ω = speed / r). ``direction`` −1 is the paper's
    sense (east = −r sin). The defaults are the paper's helix: r = 30 m, 0.02 m/s up, one turn in 600 s."""
    if not (radius_m > 0 and turns > 0 and math.isfinite(climb_mps)):
        raise ValueError("radius_m > 0, turns > 0, climb_mps finite")
    if speed_mps is None:
        omega = math.pi / 300.0
    else:
        horizontal = speed_mps * speed_mps - climb_mps * climb_mps
        if not horizontal > 0:
            raise ValueError(f"speed {speed_mps} m/s must exceed the climb rate {abs(climb_mps)} m/s")
        omega = math.sqrt(horizontal) / radius_m
    helix = Helix(radius_m=radius_m, omega_radps=omega, direction=direction, climb_mps=climb_mps,
                  centre_ned_m=(centre_ned_m[0], centre_ned_m[1], start_depth_m), phase_rad=phase_rad)
    return helix_mission_of(helix, turns * 2 * math.pi / omega, points_per_turn, acceptance_m, speed_mps)
