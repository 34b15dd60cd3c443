"""The safety monitor: every failsafe behind one object the runner talks to. Pure (times passed in).

The runner's side (:mod:`autopilot.loop.runner`):

* :meth:`SafetyMonitor.on_message` for every message from the vehicle's system (HEARTBEAT,
  SYS_STATUS, BATTERY_STATUS, STATUSTEXT, EKF_STATUS_REPORT; others are ignored), with the wall
  time it arrived; it returns texts to announce (a failsafe that tripped, a battery going low,
  the vehicle's EKF going bad or good again);
* :meth:`~SafetyMonitor.missing` each cycle: the recoverable conditions, as missing inputs (the
  vehicle's HEARTBEAT overdue, its EKF unusable);
* :attr:`~SafetyMonitor.latched` each cycle: the latched fault (the first that tripped), or None;
* :meth:`~SafetyMonitor.engage` when the loop goes ACTIVE (starts the pilot-takeover watch),
  :meth:`~SafetyMonitor.tracking` and :meth:`~SafetyMonitor.pose` each ACTIVE cycle;
* :meth:`~SafetyMonitor.hold` / :meth:`~SafetyMonitor.release` for the operator's commands.

Owned here: the vehicle-heartbeat timeout (missing input: the link, not the vehicle, may be what
failed, and it comes back) and the tracking-error bound (latched: re-engaging with a large error
only trips it again). The rest is one module per failsafe family, :mod:`autopilot.safety`.
"""
from __future__ import annotations

import math

from autopilot.safety.battery import BatteryFailsafe
from autopilot.safety.config import SafetyConfig
from autopilot.safety.envelope import EnvelopeFailsafe
from autopilot.safety.estimator import EstimatorFailsafe
from autopilot.safety.leak import LeakFailsafe
from autopilot.safety.takeover import TakeoverFailsafe

__all__ = ["SafetyMonitor"]


class SafetyMonitor:
    """See the module docstring.

    Parameters
    ----------
    cfg : :class:`SafetyConfig` (default: every failsafe at its default).
    vehicle_component : the vehicle autopilot's component id: HEARTBEATs of other components (a camera,
        a gimbal) are not the vehicle's; None = any.
    """

    def __init__(self, cfg: SafetyConfig | None = None, vehicle_component: int | None = None):
        self.cfg = c = cfg or SafetyConfig()
        self.vehicle_component = vehicle_component
        self.last_heartbeat_s: float | None = None
        self.battery = BatteryFailsafe(c.battery_min_v, c.battery_min_pct, c.battery_debounce_s)
        self.leak = LeakFailsafe(c.leak)
        self.estimator = EstimatorFailsafe(c.ekf, c.ekf_max_variance, c.ekf_debounce_s)
        self.takeover = TakeoverFailsafe(c.takeover)
        self.envelope = EnvelopeFailsafe(c.fence_half_m, c.fence_min_ned_m, c.fence_max_ned_m, c.min_depth_m,
                                         c.max_depth_m)
        self.held: str | None = None  # the operator's hold
        self.tracking_fault: str | None = None
        self._trips: list[str] = []  # slots in the order they tripped

    def reconfigure(self, cfg: SafetyConfig) -> None:
        """Every failsafe's settings from ``cfg`` from now on (a live parameter change, :mod:`autopilot.params`).

        What each failsafe has seen stays (the newest battery readings and how long they have been low, the
        EKF's state, the takeover watch, the fence's origin, every latched fault): a threshold that the state
        already crosses trips at the next message or pose that checks it, as if it had been set at the start.
        ``command_sysids`` is not a failsafe setting and is not changed here (who may command us is fixed for
        the run). ``cfg`` has been validated by :class:`SafetyConfig` (its ``__post_init__``).
        """
        self.cfg = c = cfg
        b = self.battery
        b.min_v, b.min_pct, b.debounce_s = c.battery_min_v, c.battery_min_pct, c.battery_debounce_s
        self.leak.enabled = c.leak
        e = self.estimator
        e.enabled, e.max_variance, e.debounce_s = c.ekf, c.ekf_max_variance, c.ekf_debounce_s
        self.takeover.enabled = c.takeover
        v = self.envelope
        v.half_m, v.min_ned_m, v.max_ned_m = c.fence_half_m, c.fence_min_ned_m, c.fence_max_ned_m
        v.min_depth_m, v.max_depth_m = c.min_depth_m, c.max_depth_m

    # ------------------------------------------------------------ latched faults

    def _slots(self) -> dict[str, str | None]:
        return {"hold": self.held, "tracking": self.tracking_fault, "battery": self.battery.fault,
                "leak": self.leak.fault, "takeover": self.takeover.fault, "envelope": self.envelope.fault}

    @property
    def latched(self) -> str | None:
        """The latched fault: the first that tripped and is still latched, or None."""
        slots = self._slots()
        for s in self._trips:
            if slots[s] is not None:
                return slots[s]
        return None

    def _trip(self, slot: str) -> None:
        if slot not in self._trips:
            self._trips.append(slot)

    def hold(self, reason: str) -> None:
        self.held = reason
        self._trip("hold")

    def release(self) -> str | None:
        """The operator's release: clears the hold and every latched failsafe but the leak (a leak does not
        heal: restart the run). A condition that still holds trips again (the battery after its debounce, the
        fence at the next pose, the takeover watch at the next engage). Returns what is still latched, or None."""
        self.held = self.tracking_fault = None
        self.battery.fault, self.battery.low_since_s = None, None
        self.takeover.release()
        self.envelope.fault = None
        self._trips = [s for s in self._trips if self._slots()[s] is not None]
        return self.latched

    # ------------------------------------------------------------ the vehicle's messages

    def on_heartbeat(self, wall_s: float) -> None:
        """The vehicle's HEARTBEAT arrived (kept for callers that filter it themselves; :meth:`on_message` does)."""
        self.last_heartbeat_s = wall_s

    def on_message(self, m, wall_s: float) -> list[str]:
        """One message from the vehicle's system, arrived at wall time ``wall_s``; texts to announce."""
        kind = m.get_type()
        out: list[str] = []
        if kind == "HEARTBEAT":
            if self.vehicle_component is not None and m.get_srcComponent() != self.vehicle_component:
                return out
            self.on_heartbeat(wall_s)
            fault = self.takeover.on_heartbeat(m)
            if fault is not None:
                self._trip("takeover")
                out.append(f"{fault}: autopilot stops commanding")
        elif kind in ("SYS_STATUS", "BATTERY_STATUS"):
            fault, warning = self.battery.on_message(m, wall_s)
            if fault is not None:
                self._trip("battery")
                out.append(f"battery failsafe: {fault}")
            if warning is not None:
                out.append(warning)
        elif kind == "STATUSTEXT":
            fault = self.leak.on_message(m)
            if fault is not None:
                self._trip("leak")
                out.append(f"leak failsafe: {fault}")
        elif kind == "EKF_STATUS_REPORT":
            text = self.estimator.on_message(m, wall_s)
            if text is not None:
                out.append(text)
        return out

    def missing(self, wall_s: float) -> list[str]:
        """The recoverable conditions now: ``"vehicle heartbeat"`` while it is overdue (or never came), the
        vehicle's EKF while it is unusable."""
        out = []
        lim = self.cfg.heartbeat_timeout_s
        if lim is not None and (self.last_heartbeat_s is None or wall_s - self.last_heartbeat_s > lim):
            out.append("vehicle heartbeat")
        return out + self.estimator.missing()

    # ------------------------------------------------------------ the loop's state

    def engage(self) -> None:
        """The loop went ACTIVE: from now on a disarm or a mode change is the pilot's (see
        :mod:`autopilot.safety.takeover`). Call at every transition to ACTIVE; only the first after a release counts."""
        self.takeover.engage()

    def tracking(self, err_m: float) -> str | None:
        """Latch a fault if the position error is beyond the bound (or not finite); the fault text or None."""
        lim = self.cfg.max_tracking_error_m
        if lim is not None and self.tracking_fault is None and not (math.isfinite(err_m) and err_m <= lim):
            self.tracking_fault = f"tracking error {err_m:.2f} m > {lim:g} m (latched)"
            self._trip("tracking")
            return self.tracking_fault
        return None

    def pose(self, eta1_ned, depth_m: float | None = None) -> str | None:
        """Fence and depth envelope (:mod:`autopilot.safety.envelope`) at the measured position η1 (NED, m) and
        depth (m, from pressure; None: η1's down component); the fault text when it trips, else None."""
        fault = self.envelope.pose(eta1_ned, depth_m)
        if fault is not None:
            self._trip("envelope")
        return fault
