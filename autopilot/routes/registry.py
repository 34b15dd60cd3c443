"""The routes by name, ``make_route``, the dry-run wrapper and the demo's plan for a route."""
from __future__ import annotations

from autopilot.routes.ardusub_lua import ArduSubLuaRoute
from autopilot.routes.ardusub_rc import ArduSubRcRoute
from autopilot.routes.ardusub_servo import ArduSubServoRoute
from autopilot.routes.base import CheckContext, Finding, Route
from autopilot.routes.can import CanRoute
from autopilot.routes.hil import HilRoute
from autopilot.routes.px4_actuator import Px4ActuatorRoute

__all__ = ["ROUTES", "ROUTE_NAMES", "make_route", "DryRun", "Route", "Finding", "CheckContext", "demo_plan",
           "DemoPlan"]

ROUTES: dict[str, type[Route]] = {r.name: r for r in (HilRoute, ArduSubRcRoute, ArduSubServoRoute, ArduSubLuaRoute,
                                                       Px4ActuatorRoute, CanRoute)}
ROUTE_NAMES = tuple(ROUTES)


def make_route(name: str, vehicle, target_system: int = 1, target_component: int = 1, system_id: int = 255,
               thrust_scale: float = 1.0) -> Route:
    """The route called ``name`` for ``vehicle``'s thrusters (ValueError on an unknown name)."""
    try:
        cls = ROUTES[name]
    except KeyError:
        raise ValueError(f"unknown output route {name!r} (known: {', '.join(ROUTES)})") from None
    return cls(vehicle.thrusters, target_system, target_component, system_id, thrust_scale)


class DryRun:
    """A route that encodes everything and sends nothing (``--dry-run``).

    :meth:`command` and :meth:`neutral` return no messages; what the wrapped route
    would have sent is counted in ``suppressed`` (messages) so the run log shows it.
    """

    def __init__(self, route: Route):
        self.route = route
        if hasattr(route, "suppress"):  # a route with its own transport (can): keep it off the bus
            route.suppress()
        self.name = f"{route.name} (dry run)"
        self.arms = False
        self.lockstep = False
        self.suppressed = 0
        self.last_suppressed: list = []

    def command(self, u, armed: bool, t_s: float, lockstep: bool = False) -> list:
        self.last_suppressed = self.route.command(u, armed, t_s, lockstep)
        self.suppressed += len(self.last_suppressed)
        return []

    def neutral(self, t_s: float, lockstep: bool = False) -> list:
        self.suppressed += len(self.route.neutral(t_s, lockstep))
        return []

    def __getattr__(self, name):
        return getattr(self.route, name)


class DemoPlan:
    """How ``autopilot demo --output ROUTE`` runs: the plant's extra arguments and the pacing."""

    def __init__(self, route: Route):
        self.route = route
        self.realtime = not route.lockstep
        args = ["--personality", route.personality]
        for k, v in route.vehicle_setup().items():
            args += ["--param", f"{k}={v:g}"]
        self.plant_args = tuple(args)


def demo_plan(name: str, vehicle, system_id: int = 255) -> DemoPlan:
    """The plan of the demo for route ``name`` (the plant's personality, configured for the route and for an
    autopilot speaking as ``system_id``: the demo's own 255; ``autopilot run`` with auto ids is the vehicle's
    system, 1, on every route but ardusub-rc, :mod:`autopilot.gcs.identity`)."""
    return DemoPlan(make_route(name, vehicle, system_id=system_id))
