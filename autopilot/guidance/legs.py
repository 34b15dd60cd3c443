"""What a mission asks the guidance to do, in the local NED frame and SI units (m, s, rad).

The mission protocol (:mod:`autopilot.mission`) turns the MISSION_ITEM_INTs it received into these, with
global frames converted about the home position; the mission executor (:mod:`autopilot.guidance`) flies them.
Every leg keeps the ``seq`` of the item it came from, so that MISSION_CURRENT and MISSION_ITEM_REACHED
name the ground station's item. Pure data.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Waypoint", "LoiterTime", "ChangeSpeed", "Leg"]


@dataclass(frozen=True)
class Waypoint:
    """MAV_CMD_NAV_WAYPOINT: go to ``pos_ned_m``; reached within ``acceptance_m`` (param2; 0 = the
    vehicle's default); then stay ``hold_s`` (param1); ``yaw_rad`` (param4, NED heading; None = NaN = the
    direction of travel)."""

    seq: int
    pos_ned_m: tuple[float, float, float]
    acceptance_m: float = 0.0
    hold_s: float = 0.0
    yaw_rad: float | None = None


@dataclass(frozen=True)
class LoiterTime:
    """MAV_CMD_NAV_LOITER_TIME: loiter about ``pos_ned_m`` for ``time_s`` (param1) on a circle of
    ``radius_m`` (param3; 0 = the vehicle's default loiter radius)."""

    seq: int
    pos_ned_m: tuple[float, float, float]
    time_s: float
    radius_m: float = 0.0


@dataclass(frozen=True)
class ChangeSpeed:
    """MAV_CMD_DO_CHANGE_SPEED: the speed along the path from here on (param2, m/s). As the MAVLink spec
    says: −2 = back to the vehicle's default, given as None; −1 = no change, which makes no leg."""

    seq: int
    speed_mps: float | None


Leg = Waypoint | LoiterTime | ChangeSpeed
