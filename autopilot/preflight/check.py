"""``autopilot check``: preflight report on a vehicle for one output route.

What it does (about ``2 × --listen`` seconds, after the vehicle's first HEARTBEAT:
it waits up to ``max(5, 2 × --listen)`` s for one):

1. listens: the vehicle's HEARTBEAT (type, autopilot, armed, mode), every message
   it streams and at what rate by default, other systems on the link;
2. asks: AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE), the route's parameters
   (PARAM_REQUEST_READ by name, retried), and, unless ``--no-request``, the loop's
   streams at the loop rate (SET_MESSAGE_INTERVAL, as ``run`` will); listens again
   and measures the rates the loop would get;
3. compares the vehicle file with the vehicle (:mod:`autopilot.preflight.vehicle_match`:
   frame and motor count, each thruster output's function and PWM range, the
   flight mode, the HIL plant for ``--output hil``) and says what the outputs do
   on their own once our commands stop: a route whose outputs do not go neutral
   then is NOT READY unless ``--accept-non-neutral-stop``; judges our MAVLink
   identity against the components heard (:mod:`autopilot.preflight.identity_check`:
   a ground station at our own (system, component) is an error naming both);
4. reports: the vehicle, the streams, whether LOCAL_POSITION_NED is there, the
   parameters, and a plain list of findings, each ``error`` (the route cannot
   work), ``unsafe`` (it works, but a fault is not bounded), ``warn``, ``ok``,
   ``info``; with ``--json`` one JSON object.

``autopilot run`` asks the same of the vehicle before its loop, without the
stream measurement (:func:`autopilot.preflight.gate.preflight_gate`).

Exit status: 0 no error, 1 at least one error, 2 bad arguments, 3 the link could
not be opened. The stream-rate requests change the vehicle's rates until it reboots
(``run`` asks for the same).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Callable

from auv.wire import mavlink as codec
from auv.wire.mavlink import MSG_ID, mavlink2
from autopilot.loop.settings import GROUPS, REQUIRED, STREAMS
from autopilot.preflight.identity_check import identity_findings, identity_params
from autopilot.preflight.listen import TYPES, Listener, ParamAsker, Pump
from autopilot.preflight.vehicle_match import ACCEPT_FLAG, compare, match_params, mode_name
from autopilot.routes.registry import make_route
from autopilot.routes.base import ERROR, INFO, OK, UNSAFE, WARN, CheckContext, Finding

__all__ = ["add_check_arguments", "main", "run_check", "CheckReport", "firmware_version", "RATE_MARGIN",
           "vehicle_side", "params_of", "add_accept_argument", "identity_of"]

RATE_MARGIN = 0.9
"""A stream counts as "at the loop rate" from this fraction of it up (measurement over a short window)."""
_AUTOPILOT = {mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot", mavlink2.MAV_AUTOPILOT_PX4: "PX4",
              mavlink2.MAV_AUTOPILOT_GENERIC: "generic"}
_FW_TYPE = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}


def firmware_version(flight_sw_version: int) -> str:
    """AUTOPILOT_VERSION.flight_sw_version → ``"4.5.7 official"`` (major, minor, patch, type bytes)."""
    v = int(flight_sw_version)
    if v == 0:
        return "unknown"
    return f"{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF} {_FW_TYPE.get(v & 0xFF, str(v & 0xFF))}"


def add_check_arguments(p) -> None:
    from autopilot.routes.options import add_can_arguments, add_output_argument, add_signing_arguments

    p.add_argument("--connect", required=True, metavar="URL", help="as for run (e.g. udpin:0.0.0.0:14550)")
    add_output_argument(p)
    from autopilot.gcs.identity import id_arg

    p.add_argument("--system-id", type=id_arg, default=None, metavar="auto|N",
                   help="our MAVLink system id, as run will use it (default auto: the vehicle's, or for ardusub-rc "
                        "the ground station's; docs/ground-station.md)")
    p.add_argument("--component-id", type=id_arg, default=None, metavar="auto|N", help="default auto: 191")
    p.add_argument("--vehicle-system-id", type=int, default=1)
    p.add_argument("--vehicle-component-id", type=int, default=1)
    p.add_argument("--listen", type=float, default=2.0, metavar="S", help="length of each listening window")
    p.add_argument("--no-request", action="store_true", help="do not change the vehicle's stream rates")
    p.add_argument("--delay-ms", type=float, default=20.0, metavar="MS",
                   help="loop delay for the stability report (default 20 ms; autopilot run measures it in flight)")
    add_accept_argument(p)
    add_signing_arguments(p)
    add_can_arguments(p)  # --output can: listen to the ESCs on the bus too (autopilot.preflight.can_bus)


def add_accept_argument(p) -> None:
    """``--accept-non-neutral-stop`` (check and run)."""
    p.add_argument(ACCEPT_FLAG, dest="accept_non_neutral_stop", action="store_true",
                   help="count a route as READY although its outputs do not go neutral on their own when our "
                        "commands stop (ardusub-servo, px4-actuator, ardusub-lua with NNT_FALLBACK 1, ardusub-rc "
                        "with FS_PILOT_INPUT 0): a bench or a tethered vehicle")


@dataclass
class CheckReport:
    route: str
    vehicle: dict = field(default_factory=dict)
    streams_default_hz: dict = field(default_factory=dict)
    streams_hz: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)
    local_position: bool = False
    params: dict = field(default_factory=dict)
    vehicle_timeout_s: float | None = None
    other_systems: list = field(default_factory=list)
    statustext: list = field(default_factory=list)
    signing: dict = field(default_factory=dict)
    can: dict | None = None  # --output can --can CHANNEL: the ESCs heard on the bus (autopilot.preflight.can_bus)
    stability: dict | None = None  # the loops at the assumed delay (stability_report)
    stop: dict | None = None  # what the outputs do once our commands stop (vehicle_match.StopBehaviour)
    identity: dict | None = None  # our (system, component) and why (autopilot.preflight.identity_check)
    findings: list[Finding] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not any(f.level == ERROR for f in self.findings)

    def as_dict(self) -> dict:
        d = {k: v for k, v in vars(self).items() if k != "findings"}
        d["findings"] = [f.as_dict() for f in self.findings]
        d["ok"] = self.ok
        d["errors"] = [f"{f.what}: {f.detail}" for f in self.findings if f.level == ERROR]
        d["unsafe"] = [f"{f.what}: {f.detail}" for f in self.findings if f.level == UNSAFE]
        return d

    def text(self) -> str:
        v = self.vehicle
        lines = [f"autopilot check, output route {self.route}"]
        if v.get("heartbeat"):
            lines.append(f"vehicle: system {v['system']} {v['type']} autopilot {v['autopilot']}, firmware "
                         f"{v.get('firmware', 'unknown')}, {'ARMED' if v['armed'] else 'disarmed'}, mode "
                         f"{v.get('mode', v['custom_mode'])}, heartbeat {v['heartbeat_hz']:.1f} Hz")
        else:
            lines.append("vehicle: no heartbeat")
        lines.append("streams (Hz, default -> requested): " + ", ".join(
            f"{k} {self.streams_default_hz.get(k, 0):.1f}->{self.streams_hz.get(k, 0):.1f}"
            for k in sorted(set(self.streams_default_hz) | set(self.streams_hz))))
        lines.append("inputs: " + ", ".join(f"{g} {i['message'] or 'none'} {i['hz']:.1f} Hz"
                                            for g, i in self.inputs.items()))
        lines.append("parameters: " + ", ".join(f"{k}={_fmt(val)}" for k, val in self.params.items()))
        if self.can is not None:
            lines.append(f"CAN ({self.can['listen_s']:g} s): " + ", ".join(
                f"ESC {e['esc_index']} " + (f"node {e['node']} {e['status_hz']:.0f} Hz" if e["node"] else "silent")
                for e in self.can["escs"]))
        if self.stop is not None:
            lines.append(f"once our commands stop: {self.stop['text']}")
        if self.identity is not None:
            heard = ", ".join(f"({h['system']}, {h['component']}) {h['type']}" for h in self.identity["heard"])
            lines.append(f"we speak as ({self.identity['system']}, {self.identity['component']}); heard: "
                         f"{heard or 'nothing'}")
        for level in (ERROR, UNSAFE, WARN, OK, INFO):
            for f in self.findings:
                if f.level == level:
                    lines.append(f"  {level.upper():6s} {f.what}: {f.detail}")
        n_err = sum(f.level == ERROR for f in self.findings)
        n_unsafe = sum(f.level == UNSAFE for f in self.findings)
        lines.append(f"result: {'READY' if self.ok else 'NOT READY'} ({n_err} error(s), {n_unsafe} unsafe)")
        return "\n".join(lines)


def _fmt(v) -> str:
    return "missing" if v is None else f"{v:g}"


def run_check(link, route, rate_hz: float, listen_s: float = 2.0, request: bool = True,
              clock: Callable[[], float] = time.monotonic, system_id: int = 255, *,
              accept_non_neutral_stop: bool = False, vehicle_file: str = "the vehicle file",
              thruster_names=None, component_id: int = 191,
              requested: tuple[int | None, int | None] | None = None) -> CheckReport:
    """The preflight report (see the module docstring). ``link``: a :class:`~autopilot.io.mavlink_link.Link`;
    ``vehicle_file``: how the findings name the vehicle file; ``thruster_names``: its thrusters' names;
    ``component_id``: ours (with ``system_id``, the ids the link speaks as); ``requested``: the command line's
    (system, component), None entries for automatic (default: the ids in use, taken as explicit)."""
    vs, vc = route.target_system, route.target_component
    L = Listener(vs, vc)
    rep = CheckReport(route=route.name)
    pump = Pump(link, L, clock)

    # 0. wait for the vehicle (a vehicle that is still booting, a link that is slow to come up): the windows
    # below measure rates, and our requests can only reach a udpin peer once it has been heard from
    pump(clock() + max(5.0, 2.0 * listen_s), done=lambda: L.hb is not None)

    # 1. listen
    t0 = clock()
    pump(t0 + listen_s)
    t1 = clock()
    rep.streams_default_hz = {k: round(v, 2) for k, v in L.rates(t0, t1).items()}

    # 2. ask
    names = params_of(route)
    asker = ParamAsker(link, L, names)
    asked_streams = [False]

    def ask_streams() -> None:
        if request and L.hb is not None and not asked_streams[0]:  # late: the vehicle was not heard before
            asked_streams[0] = True
            for name in STREAMS:
                link.send(codec.set_message_interval(vs, vc, MSG_ID[name], 1e6 / rate_hz))

    def ask(now: float) -> None:
        if now - asker.last >= asker.every_s:
            ask_streams()
        asker(now)

    ask_streams()
    t2 = clock()
    settle = min(0.3, listen_s / 4)
    pump(t2 + settle + listen_s, ask)
    t3 = clock()
    rates = L.rates(t2 + settle, t3)
    rep.streams_hz = {k: round(v, 2) for k, v in rates.items()}

    # 3. report
    F = rep.findings
    hb = L.hb
    autopilot = L.autopilot
    if hb is None:
        heard = ", ".join(f"{s} ({t})" for s, t in sorted(L.others.items())) or "nothing"
        F.append(Finding(ERROR, "heartbeat", f"none from system {vs} in {t3 - t0:.1f} s (heard: {heard}); "
                                             "check --connect and --vehicle-system-id"))
    rep.other_systems = [{"system": s, "type": t} for s, t in sorted(L.others.items())]
    for s, t in sorted(L.others.items()):
        if t == "ground station":
            F.append(Finding(WARN, f"system {s}", "another ground station is on the link: it may re-request stream "
                                                  "rates (overriding ours) or send joystick input"))
    rep.statustext = L.statustext[-20:]

    # streams and inputs
    for g in GROUPS:
        best = max(((k, rates.get(k, 0.0)) for k in GROUPS[g]), key=lambda kv: kv[1])
        rep.inputs[g] = {"message": best[0] if best[1] > 0 else None, "hz": round(best[1], 2)}
        if g not in REQUIRED:
            continue
        if best[1] <= 0:
            F.append(Finding(ERROR, f"input {g}", f"no {' / '.join(GROUPS[g])} from the vehicle"))
        elif best[1] < RATE_MARGIN * rate_hz:
            F.append(Finding(ERROR, f"input {g}", f"{best[0]} at {best[1]:.1f} Hz, the loop needs {rate_hz:g} Hz: "
                                                  "stale-input FAILSAFE (raise the stream rate, or run with a lower "
                                                  "--rate / higher --stale-periods)"))
        else:
            F.append(Finding(OK, f"input {g}", f"{best[0]} at {best[1]:.1f} Hz"))
    rep.local_position = "LOCAL_POSITION_NED" in L.streams.times
    if not rep.local_position:
        F.append(Finding(ERROR, "LOCAL_POSITION_NED", "never received: the vehicle needs a position source "
                                                      "(DVL, USBL, visual odometry) and an EKF origin"))
    if "SCALED_IMU2" in rates and "ATTITUDE" not in rates and "HIGHRES_IMU" not in rates:
        F.append(Finding(WARN, "SCALED_IMU2", "may be all zeros on ArduSub: body rates from ATTITUDE or RAW_IMU"))
    if hb is not None and autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        F.append(Finding(INFO, "stream rates", "a ground station (or SRn_ parameters) may re-request rates: "
                                               "re-run check with it connected"))

    # the vehicle, its parameters, the vehicle file
    params = L.decoded(names)
    rep.params = {n: params.get(n) for n in names}
    rep.vehicle_timeout_s = route.vehicle_timeout_s(params)
    if hb is not None:
        rep.vehicle, found, stop = vehicle_side(route, L, params, system_id, accept_non_neutral_stop,
                                                vehicle_file, thruster_names)
        F.extend(found)
        rep.stop = {**stop.as_dict(), "text": stop.text()}
        rep.identity, found = identity_of(route, L, params, (system_id, component_id), requested, found, link)
        F.extend(found)
    F.extend(signing_findings(link, rep))
    return rep


def params_of(route) -> list[str]:
    """Every parameter the preflight reads for ``route``: the route's, the vehicle comparison's, then the identity
    checks' (:func:`autopilot.preflight.identity_check.identity_params`)."""
    return list(dict.fromkeys([*route.params_to_read(), *match_params(route),
                               *identity_params(route.name, route.system_id, route.target_system)]))


def identity_of(route, L: Listener, params: dict, ids: tuple[int, int], requested, route_findings, link=None):
    """``(report entry, findings)`` of our identity (:mod:`autopilot.preflight.identity_check`); with ``link``, also
    the messages its address lock dropped (another address claiming the vehicle's system id: a ground station or
    program configured with the vehicle's id, which this check then cannot hear)."""
    ident, found = identity_findings(route.name, L, params, ids, requested, route_findings)
    spoofed = getattr(getattr(link, "stats", None), "spoofed_dropped", 0)
    if spoofed:
        found.append(Finding(WARN, "identity", f"{spoofed} message(s) claimed the vehicle's system id {L.vs} from "
                                               "another address and were dropped: a ground station or program set "
                                               "to the vehicle's id (ours too by default) outside the vehicle's "
                                               "router; give it its own id"))
    entry = None if ident is None else {"system": ident.system_id, "component": ident.component_id,
                                        "reasons": list(ident.reasons), "explicit": ident.explicit,
                                        "heard": [{"system": s, "component": c, "type": TYPES.get(t, f"type {t}")}
                                                  for (s, c), t in sorted(L.components.items())]}
    return entry, found


def vehicle_side(route, L: Listener, params: dict, system_id: int, accept_non_neutral_stop: bool,
                 vehicle_file: str, thruster_names=None):
    """``(vehicle, findings, stop)`` from what ``L`` heard (a HEARTBEAT at least) and the decoded ``params``:
    the vehicle's description, the firmware / route / vehicle-file findings, the
    :class:`~autopilot.preflight.vehicle_match.StopBehaviour`."""
    hb = L.hb
    autopilot = L.autopilot
    span = (L.heartbeats[-1] - L.heartbeats[0]) if len(L.heartbeats) > 1 else 0.0
    v = {"heartbeat": True, "system": L.vs, "type": TYPES.get(hb.type, f"type {hb.type}"),
         "autopilot": _AUTOPILOT.get(hb.autopilot, f"autopilot {hb.autopilot}"),
         "armed": bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
         "hil": bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_HIL_ENABLED),
         "custom_mode": int(hb.custom_mode), "mode": mode_name(autopilot, int(hb.custom_mode)),
         "heartbeat_hz": (len(L.heartbeats) - 1) / span if span > 0 else 0.0}
    F = []
    if L.version is not None:
        v["firmware"] = firmware_version(L.version.flight_sw_version)
    else:
        F.append(Finding(WARN, "AUTOPILOT_VERSION", "no answer to MAV_CMD_REQUEST_MESSAGE"))
    F.extend(_vehicle_findings(route, v, autopilot))
    own = route.check_params(params, CheckContext(system_id=system_id, autopilot=autopilot))
    mine, stop = compare(route, params, autopilot=autopilot, base_mode=int(hb.base_mode),
                         custom_mode=int(hb.custom_mode), vehicle_file=vehicle_file,
                         accept_non_neutral_stop=accept_non_neutral_stop, thruster_names=thruster_names)
    F.extend(_merge(own, mine))
    return v, F, stop


_RANK = {INFO: 0, OK: 1, WARN: 2, UNSAFE: 3, ERROR: 4}


def _merge(own: list[Finding], mine: list[Finding]) -> list[Finding]:
    """The route's findings and the comparison's, where a more severe finding of the comparison on the same
    ``what`` replaces the route's (the route's "HIL vehicle" OK goes when the comparison says it is not one)."""
    worst = {}
    for f in mine:
        worst[f.what] = max(worst.get(f.what, -1), _RANK[f.level])
    if any(f.what == "output route" and f.level == ERROR for f in mine):
        own = [f for f in own if f.what != "HIL vehicle"]
    kept = [f for f in own if _RANK[f.level] >= worst.get(f.what, -1)]
    return kept + mine


def signing_findings(link, rep: CheckReport) -> list[Finding]:
    sig = link.parser.mav.signing if hasattr(link, "parser") else None
    if sig is not None and sig.secret_key is not None:
        rep.signing = {"key": True, "good": sig.goodsig_count, "bad": sig.badsig_count, "rejected": sig.reject_count}
        if sig.goodsig_count == 0:
            return [Finding(ERROR, "signing", f"no validly signed message ({sig.reject_count} rejected): the vehicle "
                                              "does not sign, or with another key")]
        return [Finding(OK, "signing", f"{sig.goodsig_count} signed messages verified")]
    rep.signing = {"key": False}
    return [Finding(INFO, "signing", "link not signed (--signing-key to require it)")]


def _vehicle_findings(route, v: dict, autopilot: int | None) -> list[Finding]:
    out = []
    fw = route.firmware
    if fw == "ardusub" and autopilot != mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        out.append(Finding(ERROR, "firmware", f"route {route.name} needs ArduSub, the vehicle is {v['autopilot']}"))
    elif fw == "px4" and autopilot != mavlink2.MAV_AUTOPILOT_PX4:
        out.append(Finding(ERROR, "firmware", f"route {route.name} needs PX4, the vehicle is {v['autopilot']}"))
    else:
        out.append(Finding(OK, "firmware", f"{v['autopilot']} {v.get('firmware', '')}".strip()))
    if fw in ("ardusub", "px4") and v["type"] != "submarine":
        out.append(Finding(WARN, "vehicle type", f"{v['type']}, not a submarine"))
    if v["armed"]:
        out.append(Finding(WARN, "armed", "the vehicle is armed now"))
    return out


def _check_can(args, veh, rep: CheckReport) -> None:
    """Listen on ``--can`` for the ESCs (nothing is sent); findings into ``rep``."""
    from autopilot.preflight.can_bus import check_can_bus
    from autopilot.io.can_output import CanThrusterOutput
    from auv.wire.can_transport import CanLinkError

    try:
        out = CanThrusterOutput.from_channel(args.can, veh.thrusters, node_id=args.can_node_id)
    except (CanLinkError, ValueError) as exc:
        rep.findings.append(Finding(ERROR, "CAN bus", f"--can {args.can}: {exc}"))
        return
    try:
        rep.can, found = check_can_bus(out, args.listen)
        rep.findings.extend(found)
    finally:
        out._shutdown_bus()  # not close(): that would announce a NodeStatus, and check sends nothing


def stability_report(sc, veh, controller: str, rate_hz: float, delay_s: float) -> tuple[dict, list[Finding]]:
    """Every loop of the law at a loop delay of ``delay_s`` (± half of it), with the configured gains and with the
    gain schedule's (:mod:`autopilot.core.stability`, :mod:`autopilot.core.schedule`); the predictor at
    ``delay_s`` if the scenario measures it (``delay_compensation_s = auto``), else at the scenario's value."""
    from autopilot.core.stability import analyse
    from autopilot.pipeline import ControlPipeline

    pipe = ControlPipeline(veh, sc, controller, 1.0 / rate_hz, loop_delay_s=delay_s, loop_delay_spread_s=0.5 * delay_s,
                           check_gains=True)
    res = pipe.schedule_result
    if res is None:
        return {}, [Finding(INFO, "stability", f"controller {controller}: no analysis (NN laws only)")]
    req = pipe.schedule_request(delay_s, 0.5 * delay_s)
    nominal = analyse(req.gains, req.timing, req.filter, req.command_filter)
    out = {"delay_s": delay_s, "spread_s": 0.5 * delay_s, "predictor_s": req.timing.predictor_s,
           "configured": [vars(r) for r in nominal], "schedule": {"k2": res.k2, "k3": res.k3, "met": res.met},
           "scheduled": [vars(r) for r in res.reports]}
    F = []
    for r in nominal:
        level = OK if r.stable and r.gain_margin >= 2.0 else (WARN if r.stable else ERROR)
        F.append(Finding(level if sc.gain_schedule == "off" else (INFO if level != OK else OK), f"loop {r.loop}",
                         f"radius {r.radius:.3f}, gain margin {r.gain_margin:.2f} ({r.gain}), delay margin "
                         f"{1e3 * r.delay_margin_s:.1f} ms at {1e3 * delay_s:.1f} ms with the configured gains"))
    c = pipe.law.cfg
    F.append(Finding(OK if res.met else WARN, "gain schedule",
                     f"{'flies' if sc.gain_schedule == 'auto' else 'would fly'} λ3 {c.lambda3:g} × {res.k3:.2f}, "
                     f"λ2 {c.lambda2:g} × {res.k2:.2f} for {1e3 * delay_s:.1f} ± {0.5e3 * delay_s:.1f} ms "
                     f"(a gain margin of 2{'' if res.met else ': not met, ' + res.reason})"))
    return out, F


def vehicle_label(args, sc) -> str:
    """How the findings name the vehicle file: ``vehicle file NAME`` (``--vehicle`` or the scenario's)."""
    return f"vehicle file {args.vehicle or sc.vehicle}"


def main(args, console: Callable[[str], None]) -> int:
    """``autopilot check`` (arguments from :func:`add_check_arguments` and the common ones)."""
    from auv.config import load_scenario, load_vehicle
    from autopilot.io.mavlink_link import LinkError, MavlinkLink
    from auv.wire.signing import SigningError, enable_on_link, load_key

    sc = load_scenario(args.scenario)
    veh = load_vehicle(args.vehicle or sc.vehicle)
    rate = float(args.rate or sc.rate_hz)
    if not args.listen > 0:
        console("error: --listen must be > 0")
        return 2
    from autopilot.gcs.identity import our_identity

    requested = (args.system_id, args.component_id)
    try:  # the ids run would use (auto unless given), judged below against the vehicle's parameters and heartbeats
        ident = our_identity(args.output, args.vehicle_system_id, None, None, requested, args.vehicle_component_id)
        args.system_id, args.component_id = ident.ids
        route = make_route(args.output, veh, args.vehicle_system_id, args.vehicle_component_id, args.system_id)
    except ValueError as exc:
        console(f"error: {exc}")
        return 2
    try:
        link = MavlinkLink(args.connect, args.system_id, args.component_id, peer_system=args.vehicle_system_id)
    except LinkError as exc:
        console(f"error: {exc}")
        return 3
    try:
        if args.signing_key:
            enable_on_link(link, load_key(args.signing_key), link_id=1, allow_unsigned=args.allow_unsigned)
        rep = run_check(link, route, rate, args.listen, not args.no_request, system_id=args.system_id,
                        accept_non_neutral_stop=args.accept_non_neutral_stop, vehicle_file=vehicle_label(args, sc),
                        thruster_names=[t.name for t in veh.thrusters], component_id=args.component_id,
                        requested=requested)
        if route.name == "can" and getattr(args, "can", None):
            _check_can(args, veh, rep)
    except SigningError as exc:
        console(f"error: {exc}")
        return 2
    except LinkError as exc:
        console(f"error: {exc}")
        return 3
    finally:
        link.close()
    rep.stability, found = stability_report(sc, veh, args.controller, rate, args.delay_ms / 1e3)
    rep.findings.extend(found)
    if args.json:
        print(json.dumps(rep.as_dict(), default=lambda o: None if isinstance(o, float) and math.isnan(o) else str(o)))
    else:
        print(rep.text())
    return 0 if rep.ok else 1
