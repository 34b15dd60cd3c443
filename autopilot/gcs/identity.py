"""Who the autopilot is on the MAVLink link: its (system id, component id), per output route, and what that implies.

The scheme (docs/ground-station.md has the long form, with the firmware source each line rests on):

* **Default: the vehicle's system id, component 191** (MAV_COMP_ID_ONBOARD_COMPUTER). A MAVLink component is a
  (sysid, compid) pair; a companion computer belongs to its vehicle's system (https://mavlink.io/en/guide/routing.html).
  Then a ground station at its usual ids (QGroundControl 255/190, MAVProxy 255/230: ``mavproxy.py --source-component``
  default) never collides with us, and
  - ArduPilot accepts every packet from its own system, also with the ground-station-only option set
    (``GCS_MAVLINK::accept_packet``: ``msg.sysid == mavlink_system.sysid`` → true, before the
    ``SYSID_ENFORCE`` / ``MAV_OPTIONS`` bit 0 test); it drops only its own (sysid, compid) as a loop
    (``MAVLink_routing::check_and_forward``). So COMMAND_LONG DO_SET_SERVO, the Lua script's MAV_CMD_USER_2 and
    arming reach it from (sysid, 191);
  - ArduPilot counts only the ground station's system id (``GCS::sysid_is_gcs``: ``SYSID_MYGCS``, from 4.7
    ``MAV_GCS_SYSID``..``MAV_GCS_SYSID_HI``) as "the GCS was seen" (``GCS_MAVLINK::handle_heartbeat``): our
    heartbeat does not keep ArduSub's ground-station failsafe (``FS_GCS_ENABLE``, ``Sub::failsafe_gcs_check``)
    alive when the real ground station is gone;
  - PX4 takes a command from anyone but itself (``MavlinkReceiver::handle_message_command_both`` ignores only its
    own sysid *and* compid); it counts a HEARTBEAT of MAV_TYPE_ONBOARD_CONTROLLER from its own system as the
    mission computer's (``COM_OBC_LOSS_T``: "Connection to mission computer lost" when we stop), and only
    MAV_TYPE_GCS as the ground station's (``COM_DL_LOSS_T``, ``NAV_DLL_ACT``);
  - QGroundControl creates vehicles only from component 1 heartbeats (``MultiVehicleManager::_vehicleHeartbeatInfo``),
    so it shows us as a component of the vehicle, not as a second vehicle.
* **ardusub-rc: the ground station's system id, component 191.** ArduSub takes RC_CHANNELS_OVERRIDE only from a
  ground-station id (``GCS_MAVLINK::handle_rc_channels_override``: ``if (!gcs().sysid_is_gcs(msg.sysid)) return;``,
  silently). So we speak as that system (``SYSID_MYGCS`` / ``MAV_GCS_SYSID`` as read, 255 by default) with our own
  component, 191: the ground station keeps its component (190, 230) and both are accepted. The price, said by the
  check: our heartbeats and overrides refresh ArduSub's ground-station timer (``sysid_mygcs_seen``), so
  ``FS_GCS_ENABLE`` does not see the ground station's loss while we run (our own loss is the pilot-input failsafe's,
  ``FS_PILOT_INPUT``, :mod:`autopilot.routes.ardusub_rc`).
* **Explicit ids** (``--system-id``/``--component-id``) are honoured; what they break is in ``reasons`` and the
  checks. The vehicle's own (sysid, compid) is refused: ArduPilot and PX4 drop it as their own echo.

:func:`our_identity` is the decision (pure: parameters and heartbeats are passed in);
:func:`collisions` judges the heartbeats heard on the link against it. The preflight
(:mod:`autopilot.preflight.identity_check`) turns both into findings.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from auv.wire.mavlink import mavlink2

__all__ = ["id_arg", "Identity", "ParamCheck", "our_identity", "collisions", "gcs_sysid_of", "ONBOARD_COMPONENT",
           "DEFAULT_GCS_SYSID", "ROUTE_FIRMWARE", "ERROR", "WARN", "INFO", "OK"]

ONBOARD_COMPONENT = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  #: 191, our component id by default
DEFAULT_GCS_SYSID = 255  #: ArduPilot's SYSID_MYGCS default, QGroundControl's and MAVProxy's own system id
ERROR, WARN, INFO, OK = "error", "warn", "info", "ok"  # the preflight's levels (autopilot.routes.base)

ROUTE_FIRMWARE = {"hil": "hil", "ardusub-rc": "ardusub", "ardusub-servo": "ardusub", "ardusub-lua": "ardusub",
                  "px4-actuator": "px4", "can": "any"}
"""The output routes (autopilot/routes/registry.py) and the firmware whose acceptance rules decide our id."""


@dataclass(frozen=True)
class ParamCheck:
    """A vehicle parameter the scheme needs or should mention.

    ``names``: the parameter under its names, newest first (``MAV_GCS_SYSID`` in 4.7+, ``SYSID_MYGCS`` before);
    ``kind``: ``"gcs_id"`` (the ground-station id, or range with ``MAV_GCS_SYSID_HI``, must contain ``value``),
    ``"equals"`` (must be ``value``), ``"nonzero"`` (``level`` applies when it is set, i.e. not 0);
    ``level``: the finding when it does not hold; ``why``, ``fix``: one line each; ``covered_by``: the ``what`` of
    the route's own finding that already judges this parameter (the preflight then does not repeat it).
    """

    names: tuple[str, ...]
    kind: str
    value: int | None
    level: str
    why: str
    fix: str
    covered_by: str | None = None

    def judge(self, params: dict) -> tuple[str, str] | None:
        """``(level, text)`` on ``params`` (name → value as the vehicle answered), None when the vehicle has none of
        ``names`` (e.g. not ArduPilot)."""
        name = next((n for n in self.names if _finite(params.get(n))), None)
        if name is None:
            return None
        have = int(params[name])
        if self.kind == "gcs_id":
            hi = params.get("MAV_GCS_SYSID_HI") if name == "MAV_GCS_SYSID" else None
            hi = int(hi) if _finite(hi) and int(hi) > have else have
            holds = have <= self.value <= hi
            shown = f"{name} {have}" + (f"..{hi}" if hi > have else "")
        elif self.kind == "equals":
            holds, shown = have == self.value, f"{name} {have}"
        elif self.kind == "nonzero":
            holds, shown = have == 0, f"{name} {have}"
        else:
            raise ValueError(f"unknown check kind {self.kind!r}")
        if holds:
            return OK, f"{shown}: {self.why}" if self.kind == "nonzero" else f"{shown} (as the scheme needs)"
        return self.level, f"{shown}: {self.why}; {self.fix}"


@dataclass(frozen=True)
class Identity:
    """Our MAVLink ids and why: ``system_id``, ``component_id``; ``reasons`` (one line each, with the firmware
    function they rest on); ``checks`` (:class:`ParamCheck`); ``shares_gcs_sysid``: we speak as the ground station's
    system; ``needs_gcs_sysid``: the route needs that (ardusub-rc), so a ground station at that system id with
    another component is expected; ``explicit``: the
    ids came from the command line; ``warnings``: what the ids risk that no parameter read can tell (one line each)."""

    system_id: int
    component_id: int
    reasons: tuple[str, ...]
    checks: tuple[ParamCheck, ...] = ()
    shares_gcs_sysid: bool = False
    explicit: bool = False
    warnings: tuple[str, ...] = ()
    needs_gcs_sysid: bool = False

    @property
    def ids(self) -> tuple[int, int]:
        return self.system_id, self.component_id


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def gcs_sysid_of(params: dict | None) -> int | None:
    """The vehicle's ground-station system id from its parameters (``MAV_GCS_SYSID`` 4.7+, else ``SYSID_MYGCS``);
    None when neither was read."""
    for n in ("MAV_GCS_SYSID", "SYSID_MYGCS"):
        if params and _finite(params.get(n)):
            return int(params[n])
    return None


def _valid_id(what: str, v: int, lo: int) -> int:
    v = int(v)
    if not lo <= v <= 255:
        raise ValueError(f"{what} {v} out of range {lo}..255")
    return v


def our_identity(route: str, vehicle_sysid: int, vehicle_autopilot: int | None = None, params: dict | None = None,
                 requested: tuple[int | None, int | None] | None = None, vehicle_component: int = 1) -> Identity:
    """Our (system id, component id) for output ``route`` on the vehicle ``vehicle_sysid`` (see the module docstring).

    ``vehicle_autopilot``: the vehicle HEARTBEAT's ``autopilot`` (MAV_AUTOPILOT_*), None before it was heard;
    ``params``: what the vehicle answered (name → value), None before the preflight read them (ardusub-rc then takes
    the default ground-station id, 255); ``requested``: ``(system_id, component_id)`` from the command line, each None
    for "auto". Raises ValueError on an unknown route, ids out of range, or the vehicle's own (sysid, compid).
    """
    if route not in ROUTE_FIRMWARE:
        raise ValueError(f"unknown output route {route!r} (known: {', '.join(ROUTE_FIRMWARE)})")
    vs = _valid_id("vehicle system id", vehicle_sysid, 1)
    req_s, req_c = requested if requested is not None else (None, None)
    fw = ROUTE_FIRMWARE[route]
    ap = vehicle_autopilot
    ardupilot = ap == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA or (ap is None and fw == "ardusub")
    px4 = ap == mavlink2.MAV_AUTOPILOT_PX4 or (ap is None and fw == "px4")
    comp = ONBOARD_COMPONENT if req_c is None else _valid_id("component id", req_c, 1)
    reasons: list[str] = []
    warnings: list[str] = []
    checks: list[ParamCheck] = []
    shares = False
    if route == "ardusub-rc":
        gcs = gcs_sysid_of(params)
        auto_s = DEFAULT_GCS_SYSID if gcs is None else gcs
        sysid = auto_s if req_s is None else _valid_id("system id", req_s, 1)
        shares = True
        reasons.append(f"ardusub-rc: ArduSub takes RC_CHANNELS_OVERRIDE only from its ground-station id "
                       f"(GCS_MAVLINK::handle_rc_channels_override, GCS::sysid_is_gcs): system {sysid}"
                       + ("" if gcs is None else " (read from the vehicle)"))
        reasons.append(f"component {comp}: the ground station keeps its own component (QGroundControl 190, "
                       "MAVProxy 230), so both are the ground station's system and neither is mistaken for the other")
        checks.append(ParamCheck(("MAV_GCS_SYSID", "SYSID_MYGCS"), "gcs_id", sysid, ERROR,
                                 "ArduSub drops RC_CHANNELS_OVERRIDE from any other system, silently",
                                 f"set SYSID_MYGCS (MAV_GCS_SYSID from 4.7) to {sysid}, or run with --system-id "
                                 "matching it", covered_by="ground-station id"))
        checks.append(ParamCheck(("FS_GCS_ENABLE",), "nonzero", None, WARN,
                                 "our heartbeats and overrides count as the ground station's "
                                 "(GCS_MAVLINK::sysid_mygcs_seen), so ArduSub's ground-station failsafe does not see "
                                 "the ground station's loss while the autopilot runs",
                                 "rely on the ground station's own link watch, or use ardusub-lua (no shared id)"))
    else:
        sysid = vs if req_s is None else _valid_id("system id", req_s, 1)
        if req_s is None:
            reasons.append(f"system {vs}: the vehicle's own, so we are a component of the vehicle "
                           "(MAVLink routing: a companion computer shares its vehicle's system id)")
        reasons.append(f"component {comp}" + (" (MAV_COMP_ID_ONBOARD_COMPUTER)" if comp == ONBOARD_COMPONENT else "")
                       + ": a ground station (QGroundControl 255/190, MAVProxy 255/230) never collides with it")
        if ardupilot:
            reasons.append("ArduPilot accepts every packet of its own system, also with SYSID_ENFORCE / MAV_OPTIONS "
                           "bit 0 (GCS_MAVLINK::accept_packet), and drops only its own (sysid, compid) "
                           "(MAVLink_routing::check_and_forward)" if sysid == vs else
                           "not the vehicle's system: with SYSID_ENFORCE = 1 (MAV_OPTIONS bit 0 from 4.7) ArduPilot "
                           "accepts us only if we are its ground station (GCS_MAVLINK::accept_packet)")
            if sysid == vs:
                reasons.append("ArduSub's ground-station failsafe keeps watching the ground station: only its id "
                               "refreshes it (GCS_MAVLINK::handle_heartbeat, GCS::sysid_is_gcs)")
        if px4:
            reasons.append("PX4 takes commands from any component but its own (MavlinkReceiver::"
                           "handle_message_command_both)" + ("; it counts our ONBOARD_CONTROLLER heartbeat as the "
                                                             "mission computer's (COM_OBC_LOSS_T)" if sysid == vs else ""))
        if route == "ardusub-lua":
            checks.append(ParamCheck(("NNT_SYSID",), "equals", sysid, ERROR,
                                     "thrusters.lua applies a command only from system NNT_SYSID",
                                     f"set NNT_SYSID to {sysid}", covered_by="NNT_SYSID"))
        if ardupilot and sysid != vs:
            read = gcs_sysid_of(params)
            gcs = DEFAULT_GCS_SYSID if read is None else read  # not read yet: ArduPilot's default
            if gcs == sysid:
                shares = True
                reasons.append(f"system {sysid} is the vehicle's ground-station id: ArduSub counts our heartbeat as "
                               "the ground station's (FS_GCS_ENABLE then misses its loss)")
            if gcs != sysid:  # neither the vehicle's system nor its ground station: the enforce option drops us
                warnings.append(f"system {sysid} is neither the vehicle's ({vs}) nor its ground station's"
                                f" ({gcs}{'' if read is not None else ', the default'}): with SYSID_ENFORCE 1 (MAV_OPTIONS bit 0 from "
                                "4.7) ArduPilot drops every packet of ours (GCS_MAVLINK::accept_packet); run with the "
                                f"automatic id (system {vs})")
    if (sysid, comp) == (vs, int(vehicle_component)):
        raise ValueError(f"({sysid}, {comp}) is the vehicle's own id: ArduPilot and PX4 drop it as their own echo "
                         f"(choose another --component-id, e.g. {ONBOARD_COMPONENT})")
    explicit = req_s is not None or req_c is not None
    if explicit:
        reasons.append("ids given on the command line" + ("" if (sysid, comp) != _auto_ids(route, vs, params)
                                                          else " (the same as the automatic choice)"))
    return Identity(sysid, comp, tuple(reasons), tuple(checks), shares, explicit, tuple(warnings),
                    route == "ardusub-rc")


def _auto_ids(route: str, vs: int, params: dict | None) -> tuple[int, int]:
    if route == "ardusub-rc":
        g = gcs_sysid_of(params)
        return (DEFAULT_GCS_SYSID if g is None else g), ONBOARD_COMPONENT
    return vs, ONBOARD_COMPONENT


def collisions(ident: Identity, heard: dict[tuple[int, int], int], params: dict | None = None
               ) -> list[tuple[str, str]]:
    """``(level, text)`` for the components heard on the link against ``ident``.

    ``heard``: (sysid, compid) → HEARTBEAT ``type`` (MAV_TYPE_*) of every component heard, the vehicle's included.
    A component at our own (sysid, compid): :data:`ERROR` (a ground station, another onboard program, or a link
    that echoes our messages back: replies and commands would be misrouted). A ground station sharing our system id
    with another component: :data:`INFO` when the route needs it (ardusub-rc), else :data:`WARN` (ArduSub then takes
    our heartbeat for the ground station's). A ground station elsewhere: :data:`OK`.
    """
    out: list[tuple[str, str]] = []
    me = ident.ids
    for (s, c), t in sorted(heard.items()):
        what = "a ground station" if t == mavlink2.MAV_TYPE_GCS else f"a component of type {t}"
        if (s, c) == me:
            out.append((ERROR, f"{what} speaks as ({s}, {c}), our own id: the vehicle cannot tell us apart and our "
                               "replies go to both (or the link echoes our messages back); give it another id, or run "
                               f"with --component-id {_free_component(heard, s)}"))
        elif t == mavlink2.MAV_TYPE_GCS and s == me[0]:
            fs = (params or {}).get("FS_GCS_ENABLE")
            masked = "" if not _finite(fs) or int(fs) == 0 else " (FS_GCS_ENABLE is set: see its finding)"
            if ident.needs_gcs_sysid:
                out.append((INFO, f"ground station ({s}, {c}) shares our system id {s}, as the route needs; "
                                  f"components {c} and {me[1]} differ{masked}"))
            else:
                out.append((WARN, f"ground station ({s}, {c}) shares our system id {s}, which the route does not need: "
                                  "ArduPilot takes our heartbeat for the ground station's (FS_GCS_ENABLE then misses "
                                  "its loss); run with the automatic id (the vehicle's system)"))
        elif t == mavlink2.MAV_TYPE_GCS:
            out.append((OK, f"ground station ({s}, {c}) on the link; we are ({me[0]}, {me[1]}): no collision"))
    return out


def _free_component(heard: dict, sysid: int) -> int:
    used = {c for (s, c) in heard if s == sysid}
    return next(c for c in (ONBOARD_COMPONENT, 192, 193, *range(194, 256)) if c not in used)


def id_arg(text: str) -> int | None:
    """A command line's ``--system-id`` / ``--component-id``: ``auto`` → None (decided by :func:`our_identity`),
    else an id in 1..255 (argparse shows the ValueError's text)."""
    import argparse

    if text == "auto":
        return None
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an id 1-255, got {text!r}") from None
    if not 1 <= v <= 255:
        raise argparse.ArgumentTypeError(f"{v} is outside 1-255")
    return v
