"""Our MAVLink component as a ground station sees it: one object between the operator and the law.

It takes every message addressed to our (system id, component id) (:mod:`autopilot.gcs.identity`), answers it,
and acts on it between control cycles:

* **modes and targets** (:mod:`autopilot.gcs.commands`): SET_MODE / MAV_CMD_DO_SET_MODE → HOLD, GUIDED, AUTO of
  the guidance (:mod:`autopilot.guidance.modes`); SET_POSITION_TARGET_LOCAL_NED and MAV_CMD_DO_REPOSITION → a
  GUIDED go-to, re-planned from the current reference state. The first such request on a run that flies another
  reference (the scenario's path, the hold loiter) hands the law over to the guidance from the current reference
  (:meth:`autopilot.pipeline.ControlPipeline.use_guidance`: no jump in η_d or η̇_d). A request the guidance cannot
  do (no mission loaded, not engaged yet, a speed out of range) is acknowledged with MAV_RESULT_DENIED or
  MAV_RESULT_TEMPORARILY_REJECTED and the reason, also as STATUSTEXT;
* **missions** (:mod:`autopilot.mission.protocol`): upload, download, clear, set current; an accepted upload
  while in AUTO restarts the mission from its first item, a clear in AUTO holds; MISSION_CURRENT on every change
  and at 1 Hz, MISSION_ITEM_REACHED for each waypoint the vehicle reached (the guidance's ``reached`` events);
* **parameters** (:mod:`autopilot.params`): list, read, set (validated, the stability check at the loop delay
  the gains are set for), applied at the start of the next cycle with a ramp;
* **the operator's commands** (:class:`autopilot.safety.operator.OperatorGate`: disarm = hold, arm = release,
  flight termination): returned to the runner, which owns the loop's mode;
* **requests**: AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE 148, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES).

And it sends, at low rates (:mod:`autopilot.gcs.telemetry`): our HEARTBEAT with the guidance mode as
``custom_mode`` (the runner's 1 Hz heartbeat), POSITION_TARGET_LOCAL_NED (the reference), NAMED_VALUE_FLOAT (‖e1‖,
the NN weight norms).

Broadcasts: a message addressed to component 0 of our system is ours only when it came on our own endpoint
(``--gcs``, ``via_gcs``); on the vehicle's link it is the flight controller's (we share its system id).

Deterministic: time is passed in (``now_s`` the loop clock, ``t`` the reference time); the same messages at the
same cycles give the same replies and the same reference, which is what replay needs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from auv.wire import mavlink as codec
from auv.wire.mavlink import mavlink2
from autopilot.gcs import commands
from autopilot.gcs.telemetry import CustomMode, Telemetry, TelemetrySample, autopilot_version, heartbeat, \
    weight_norms_of
from autopilot.guidance.modes import Guidance, Mode
from autopilot.mission.protocol import MISSION_MESSAGES, MissionServer, item_reached

__all__ = ["GroundStationComponent", "Handled", "MODE_OF", "CUSTOM_OF"]

MODE_OF = {CustomMode.HOLD: Mode.HOLD, CustomMode.GUIDED: Mode.GUIDED, CustomMode.AUTO: Mode.AUTO}
CUSTOM_OF = {v: k for k, v in MODE_OF.items()}
PARAM_MESSAGES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
COMMAND_MESSAGES = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED"})
"""What :func:`autopilot.gcs.commands.parse` reads."""
MISSION_CURRENT_PERIOD_S = 1.0
_SEV = mavlink2


@dataclass
class Handled:
    """What one message produced: ``replies`` to send back on the link it came on, ``texts`` (severity, text)
    for STATUSTEXT and the console, ``operator`` an :class:`~autopilot.safety.operator.OperatorAction` for the
    runner (hold, release, terminate) or None, ``events`` for the event log."""

    replies: list = field(default_factory=list)
    texts: list = field(default_factory=list)
    operator: object | None = None
    events: list = field(default_factory=list)


class GroundStationComponent:
    """See the module docstring.

    Parameters
    ----------
    ours : (system id, component id).
    allowed_sysids : systems whose mode changes, targets, mission uploads and parameter sets are obeyed.
    pipeline : the :class:`~autopilot.pipeline.ControlPipeline` (its guidance is switched in on the first request).
    guidance : the :class:`~autopilot.guidance.modes.Guidance` the requests drive.
    missions : :class:`~autopilot.mission.protocol.MissionServer` or None (no mission protocol).
    params : ``(ParamStore, ParamServer)`` or None.
    operator : :class:`~autopilot.safety.operator.OperatorGate` or None.
    home : :class:`autopilot.mission.convert.Home` or None (global frames refused).
    version : our software version (AUTOPILOT_VERSION).
    telemetry : :class:`~autopilot.gcs.telemetry.Telemetry` (its heartbeat is sent by the runner's housekeeping).
    auto_on_engage : start the loaded mission (AUTO) as soon as the guidance is engaged (``demo --mission``).
    vehicle_system : the vehicle's system id: without ``home``, its HOME_POSITION (or else GPS_GLOBAL_ORIGIN) is the
        home of the global frames from when it is heard (ArduSub sends GPS_GLOBAL_ORIGIN when its EKF origin is set,
        HOME_POSITION on request and when home changes). A ``--home`` given is never replaced.
    """

    def __init__(self, ours, allowed_sysids, pipeline, guidance: Guidance, missions: MissionServer | None = None,
                 params=None, operator=None, home=None, version: str = "0", telemetry: Telemetry | None = None,
                 auto_on_engage: bool = False, vehicle_system: int | None = None):
        self.ours = (int(ours[0]), int(ours[1]))
        self.allowed = frozenset(int(s) for s in allowed_sysids)
        self.pipeline, self.guidance, self.missions = pipeline, guidance, missions
        self.store, self.param_server = params if params is not None else (None, None)
        self.operator, self.home, self.version = operator, home, version
        self.telemetry = telemetry or Telemetry(heartbeat_hz=0.0)
        self.auto_pending = bool(auto_on_engage)
        self.timing = None  # the runner's LoopTimingTracker (set by the runner): the delay the gains are set for
        self.vehicle_system = vehicle_system  # whose HOME_POSITION / GPS_GLOBAL_ORIGIN sets home (no --home given)
        self.home_given = home is not None
        self._home_from: str | None = None  # the message type the vehicle's home came from
        self.counters: dict = {}
        self.t_last: float | None = None  # the reference time of the last cycle (commands apply from it)
        self._mission_seq: int | None = None
        self._next_mc_s = -math.inf
        self._terminating = False
        self._out: list = []  # messages made between ticks (guidance events), sent at the next tick
        self._unsupported_said: set = set()  # commands refused as unsupported, announced once each

    # ------------------------------------------------------------------ what mode we announce

    @property
    def custom_mode(self) -> CustomMode:
        if self.pipeline.guidance is self.guidance:
            return CUSTOM_OF[self.guidance.mode]
        return CustomMode.HOLD if self.pipeline.reference in ("hold", "station") else CustomMode.PATH

    def heartbeat(self, loop_mode) -> object:
        """Our HEARTBEAT for the loop's mode (:class:`autopilot.loop.state.Mode`)."""
        return heartbeat(self.custom_mode, loop_mode.name, self._terminating)

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    # ------------------------------------------------------------------ input

    def _addressed(self, m, via_gcs: bool) -> bool:
        ts, tc = getattr(m, "target_system", None), getattr(m, "target_component", None)
        if ts != self.ours[0] and not (via_gcs and ts == 0):
            return False
        return tc == self.ours[1] or (via_gcs and tc == 0)

    def handle(self, m, now_s: float, via_gcs: bool = False) -> Handled | None:
        """The component's answer to ``m``, or None when ``m`` is not for us (the runner goes on with it)."""
        kind = m.get_type()
        if kind in ("HOME_POSITION", "GPS_GLOBAL_ORIGIN"):
            self._vehicle_home(m)
            return None  # the runner goes on with it (the vehicle's message)
        if kind in MISSION_MESSAGES:
            if self.missions is None or not self._addressed(m, via_gcs):
                return None
            h = Handled(self.missions.handle(m, now_s))
            self._mission_events(h)
            self._count("mission_messages")
            return h
        if kind in PARAM_MESSAGES:
            if self.param_server is None or not self._addressed(m, via_gcs):
                return None
            return self._param(m, now_s)
        if kind == "COMMAND_LONG" and self.operator is not None and m.command in commands.OPERATOR_COMMANDS:
            if not self.operator.addressed_to_us(m, accept_broadcast=via_gcs):
                return None
            ack, action = self.operator.handle(m)
            return Handled([ack], operator=action)
        if kind not in COMMAND_MESSAGES:  # the vehicle's sensor stream: nothing for us (and no reference evaluated)
            return None
        pose = self._pose()
        parsed = commands.parse(m, self.ours, self.allowed, pose=pose, home=self.home, accept_broadcast=via_gcs)
        if parsed is None:
            return None
        self._count("commands")
        return self._act(m, parsed)

    def _vehicle_home(self, m) -> None:
        """The vehicle's home (module docstring of the parameter ``vehicle_system``): HOME_POSITION wins over the
        origin; the stored mission's legs are recomputed about it when they can be (kept as they were if not)."""
        if self.home_given or self.vehicle_system is None or m.get_srcSystem() != self.vehicle_system:
            return
        if m.get_type() == "GPS_GLOBAL_ORIGIN" and self._home_from == "HOME_POSITION":
            return
        from autopilot.mission.convert import MissionRefused, home_from_message, to_legs

        try:
            home = home_from_message(m)
        except (ValueError, AttributeError):
            return
        if home == self.home:
            return
        self.home, self._home_from = home, m.get_type()
        self._count("home_updates")
        if self.missions is not None:
            self.missions.set_home(home)
            if self.missions.items:
                try:
                    self.missions.legs = tuple(to_legs(self.missions.items, home,
                                                       item0_is_home=self.missions.item0_is_home,
                                                       max_range_m=self.missions.max_range_m))
                except MissionRefused:
                    pass

    def _pose(self) -> commands.Pose | None:
        t = self.t_last
        if t is None or not math.isfinite(t):
            return None
        p, v, _ = self.pipeline.ref(t)
        if not np.isfinite(p).all():
            return None
        yaw = math.atan2(float(v[1]), float(v[0])) if math.hypot(float(v[0]), float(v[1])) > 1e-6 else 0.0
        return commands.Pose(tuple(float(x) for x in p), yaw)

    def _refusal(self, m, parsed, result: int, reason: str) -> Handled:
        src = m.get_srcSystem()
        replies = []
        if parsed.ack is not None:
            replies.append(codec.command_ack(parsed.ack.command, result, src, m.get_srcComponent()))
        self._count("refused")
        return Handled(replies, [(_SEV.MAV_SEVERITY_WARNING, reason)], events=[f"refused: {reason}"])

    def _act(self, m, parsed) -> Handled:
        a = parsed.action
        if isinstance(a, commands.Refused):
            self._count("refused")
            if a.result == mavlink2.MAV_RESULT_UNSUPPORTED and parsed.ack is not None:
                # a ground station's periodic request we do not serve (MAVProxy's GET_HOME_POSITION every few
                # seconds): acked every time, said once
                cmd = parsed.ack.command
                if cmd in self._unsupported_said:
                    return Handled([parsed.ack])
                self._unsupported_said.add(cmd)
            return Handled([parsed.ack] if parsed.ack is not None else [],
                           [(_SEV.MAV_SEVERITY_WARNING, parsed.text)] if parsed.text else [],
                           events=[f"refused: {parsed.text}"])
        if isinstance(a, commands.RequestMessage):
            out = [parsed.ack] if parsed.ack is not None else []
            if a.msg_id == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                out.append(autopilot_version(self.version))
            return Handled(out)
        t = self.t_last
        if t is None or not math.isfinite(t) or not self.pipeline.engaged:
            return self._refusal(m, parsed, mavlink2.MAV_RESULT_TEMPORARILY_REJECTED,
                                 "not engaged yet: the loop has no position (wait for ACTIVE)")
        g = self.guidance
        event_texts: list[str] = []
        try:
            if isinstance(a, commands.SetMode):
                mode = MODE_OF.get(CustomMode(a.mode))
                if mode is None:
                    return self._refusal(m, parsed, mavlink2.MAV_RESULT_DENIED,
                                         f"mode {CustomMode(a.mode).name} is the scenario's path: not a mode to switch to")
                has_mission = g.mission is not None or (self.missions is not None and bool(self.missions.legs))
                if mode is Mode.AUTO and not has_mission:  # refused before anything changes (no take-over)
                    return self._refusal(m, parsed, mavlink2.MAV_RESULT_DENIED, "AUTO: no mission loaded")
                self._take_over(t)
                if (mode is Mode.AUTO and g.mode is not Mode.AUTO and self.missions is not None
                        and (g.mission is not None or self.missions.legs)):
                    # start or resume here, not through set_mode: their ``current`` events are the ground
                    # station's MISSION_CURRENT (set_mode drops them)
                    started = g.start_mission(t, self.missions.legs) if g.mission is None else g.resume(t)
                    event_texts = self._on_guidance_events(started)
                    reason = None
                else:
                    reason = g.set_mode(t, mode.value)
                if reason is not None:
                    return self._refusal(m, parsed, mavlink2.MAV_RESULT_DENIED, f"{mode.value}: {reason}")
                text = f"mode {mode.value} from system {a.sysid}"
            elif isinstance(a, commands.GoTo):
                if not a.change_mode and not (self.pipeline.guidance is g and g.mode is Mode.GUIDED):
                    return self._refusal(m, parsed, mavlink2.MAV_RESULT_DENIED,
                                         "reposition without the change-mode flag needs GUIDED")
                sp = a.speed_mps
                if sp is not None and not (math.isfinite(sp) and 0.0 < sp <= g.limits.max_speed_mps):
                    return self._refusal(m, parsed, mavlink2.MAV_RESULT_DENIED,  # before anything changes
                                         f"speed {sp:g} m/s outside (0, {g.limits.max_speed_mps:g}]")
                self._take_over(t)
                g.goto(t, a.target_ned, yaw=a.yaw_rad, speed=sp)
                x, y, z = a.target_ned
                text = f"GUIDED to N {x:.1f} E {y:.1f} D {z:.1f} m from system {a.sysid}"
                if parsed.text:
                    text += f" ({parsed.text})"
            else:  # pragma: no cover - parse returns only the actions above
                return self._refusal(m, parsed, mavlink2.MAV_RESULT_UNSUPPORTED, f"unknown action {a!r}")
        except (ValueError, RuntimeError) as exc:
            return self._refusal(m, parsed, mavlink2.MAV_RESULT_DENIED, str(exc))
        self._count("accepted")
        return Handled([parsed.ack] if parsed.ack is not None else [],
                       [(_SEV.MAV_SEVERITY_INFO, x) for x in (text, *event_texts)], events=[text])

    def _take_over(self, t: float) -> None:
        """The law tracks the guidance from now on (from the current reference; a no-op once it does)."""
        self.pipeline.use_guidance(self.guidance, t)

    def _param(self, m, now_s: float) -> Handled:
        from autopilot.params.store import context_of

        # the stability check at the delay the gains are set for now: the timing tracker's applied decision (replay
        # applies the same decisions at the same cycles), else what the pipeline was built for
        applied = getattr(self.timing, "applied", None) or getattr(self.pipeline, "assumed_delay", (0.0, 0.0))
        ctx = context_of(self.pipeline, self.pipeline.engaged, *applied[:2])
        reply = self.param_server.handle(m, now_s, ctx)
        h = Handled(list(reply.messages))
        for src, name, asked, res in reply.sets:
            if res.accepted:
                h.events.append(f"parameter {name} = {res.value:g} from system {src} (applied next cycle)")
            else:
                h.events.append(f"parameter {name} = {asked!r} from system {src} refused: {res.reason}")
        self._count("param_messages")
        return h

    def _mission_events(self, h: Handled) -> None:
        g, t = self.guidance, self.t_last
        for ev in self.missions.pop_events():
            kind = ev[0]
            if kind == "mission_replaced":
                h.events.append(f"mission of {ev[1]} items accepted")
                h.texts.append((_SEV.MAV_SEVERITY_INFO, f"mission: {ev[1]} items"))
                if self.pipeline.guidance is g and g.mode is Mode.AUTO and t is not None:
                    started = g.start_mission(t, self.missions.legs)
                    h.texts.append((_SEV.MAV_SEVERITY_INFO, "AUTO: the new mission from its first item"))
                    h.texts.extend((_SEV.MAV_SEVERITY_INFO, x) for x in self._on_guidance_events(started))
                elif g.mission is not None:
                    g.mission = None  # the next AUTO flies the new one
            elif kind == "cleared":
                h.events.append("mission cleared")
                if self.pipeline.guidance is g and g.mode is Mode.AUTO and t is not None:
                    g.hold(t)
                    h.texts.append((_SEV.MAV_SEVERITY_NOTICE, "mission cleared: HOLD"))
                g.mission = None
            elif kind == "set_current":
                seq = int(ev[1])
                try:
                    if g.mission is None and self.missions.legs:
                        from autopilot.guidance.executor import MissionExecutor

                        g.mission = MissionExecutor(self.missions.legs, g.limits)
                    if g.mission is not None and t is not None:
                        g.set_current(t, seq)
                    self._mission_seq = seq
                    h.replies.append(self.missions.mission_current(seq))
                except (ValueError, RuntimeError) as exc:
                    h.texts.append((_SEV.MAV_SEVERITY_WARNING, f"set current {seq}: {exc}"))
            elif kind == "upload_failed":
                h.events.append(f"mission upload failed at item {ev[1]}: {ev[3]}")
                h.texts.append((_SEV.MAV_SEVERITY_WARNING, f"mission upload failed: {ev[3]}"))

    # ------------------------------------------------------------------ the cycle

    def before_step(self, t: float, safety=None) -> list:
        """At the start of a cycle (reference time ``t``): parameter changes take effect (ramped); the mission
        of ``demo --mission`` starts once the guidance is engaged. Returns the records of applied parameters."""
        records = []
        if self.store is not None and math.isfinite(t):
            records = self.store.apply(self.pipeline, safety, t)
            if records and self.param_server is not None:
                self._out.extend(self.param_server.announce(records))
        g = self.guidance
        if (self.auto_pending and self.pipeline.engaged and math.isfinite(t)
                and self.missions is not None and self.missions.legs):
            self.auto_pending = False
            self._take_over(t)
            self._on_guidance_events(g.start_mission(t, self.missions.legs))
        return records

    def after_step(self, t: float, out=None) -> list[str]:
        """After the law's step: the guidance's events (waypoints reached, mission done) as MISSION_* messages
        and texts; returns the texts for the runner to announce."""
        self.t_last = t
        ev = self.pipeline.guidance_events
        if not ev:
            return []
        self.pipeline.guidance_events = []
        return self._on_guidance_events(ev)

    def _on_guidance_events(self, events) -> list[str]:
        texts = []
        for e in events:
            kind = e[0]
            if kind == "current":
                self._mission_seq = int(e[1])
                if self.missions is not None:
                    self._out.append(self.missions.mission_current(int(e[1])))
            elif kind == "reached":
                self._out.append(item_reached(int(e[1])))
                texts.append(f"reached waypoint {int(e[1])}")
            elif kind == "done":
                texts.append(f"mission complete at item {int(e[1])}: HOLD")
                if self.missions is not None:
                    self._out.append(self.missions.mission_current(int(e[1]), mavlink2.MISSION_STATE_COMPLETE))
            elif kind == "arrived":
                x, y, z = e[1]
                texts.append(f"GUIDED: arrived at N {x:.1f} E {y:.1f} D {z:.1f} m")
        return texts

    def tick(self, now_s: float, t: float, loop_mode, out=None) -> list:
        """What to send this cycle: retries of the protocols, streamed parameters, messages made since the last
        tick, MISSION_CURRENT at 1 Hz, the reference and the NN norms at their rates."""
        msgs = self._out
        self._out = []
        if self.missions is not None:
            msgs.extend(self.missions.tick(now_s))
            if self._mission_seq is not None and now_s >= self._next_mc_s:
                self._next_mc_s = now_s + MISSION_CURRENT_PERIOD_S
                msgs.append(self.missions.mission_current(self._mission_seq))
        if self.param_server is not None:
            msgs.extend(self.param_server.tick(now_s))
        if not self.telemetry.pending(now_s):  # most cycles: nothing due, no sample built
            return msgs
        ref = None
        e1 = math.nan
        norms: tuple = ()
        if out is not None and out.fault is None and out.diag is not None:
            r = out.ref
            if np.isfinite(r.eta_d).all() and np.isfinite(r.deta_d).all() and np.isfinite(r.ddeta_d).all():
                ref = (r.eta_d, r.deta_d, r.ddeta_d)
            e1 = float(np.linalg.norm(out.diag.e1))
            norms = weight_norms_of(out.diag)
        sample = TelemetrySample(self.custom_mode, loop_mode.name, ref, e1, norms, self._terminating)
        msgs.extend(self.telemetry.messages(now_s, sample))
        return msgs

    def terminating(self) -> None:
        self._terminating = True

    def summary(self) -> dict:
        g = self.guidance
        return {"mode": self.custom_mode.name, "guidance_engaged": self.pipeline.guidance is g,
                "mission_items": len(self.missions.items) if self.missions is not None else 0,
                "mission_seq": self._mission_seq, **self.counters}
