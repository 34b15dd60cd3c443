"""The preflight's judgement of our MAVLink identity (:mod:`autopilot.gcs.identity`) against the live vehicle.

What ``autopilot check`` and the gate of ``autopilot run`` add to their report, from what they heard
(:class:`~autopilot.preflight.listen.Listener`: every component's HEARTBEAT, the vehicle's parameters):

* ``identity`` (info): the (system, component) we speak as, and why (the firmware functions the scheme rests on);
* the parameter checks the scheme implies (``identity <NAME>``), unless the route already judged that parameter
  (ardusub-rc's ``ground-station id``, ardusub-lua's ``NNT_SYSID``);
* ``identity`` (error) for a component heard at our own (sysid, compid): a ground station (QGroundControl or MAVProxy
  configured with our ids), a second autopilot process, or a link that echoes our messages; (warn) for a ground
  station sharing our system id where the route does not need it (an explicit ``--system-id 255``).

Pure: the listener's record and the parameters are passed in.
"""
from __future__ import annotations

from autopilot.gcs.identity import Identity, collisions, our_identity
from autopilot.routes.base import ERROR, INFO, WARN, Finding

__all__ = ["identity_findings", "identity_params"]


def identity_params(route_name: str, system_id: int, vehicle_sysid: int) -> list[str]:
    """Parameters the identity checks read beyond the route's: on an ArduSub route with a system id other than the
    vehicle's, the ground-station id (whether we share it: :func:`autopilot.gcs.identity.our_identity`) and
    FS_GCS_ENABLE. (SYSID_ENFORCE is not read: 4.7 replaced it by a bit of MAV_OPTIONS; the scheme warns instead.)"""
    if route_name.startswith("ardusub") and system_id != vehicle_sysid:
        return ["SYSID_MYGCS", "MAV_GCS_SYSID", "MAV_GCS_SYSID_HI", "FS_GCS_ENABLE"]
    return []


def identity_findings(route_name: str, listener, params: dict, ids: tuple[int, int],
                      requested: tuple[int | None, int | None] | None = None,
                      route_findings=()) -> tuple[Identity | None, list[Finding]]:
    """``(identity, findings)`` for the ids in use ``ids`` = (system, component) (see the module docstring).

    ``requested``: what the command line asked (None entries: automatic); default ``ids`` themselves, i.e. explicit.
    ``route_findings``: the route's own findings (their ``what`` names the parameters already judged)."""
    req = ids if requested is None else requested
    try:
        ident = our_identity(route_name, listener.vs, listener.autopilot, params, req, listener.vc)
    except ValueError as exc:
        return None, [Finding(ERROR, "identity", str(exc))]
    out = [Finding(INFO, "identity", f"we are system {ident.system_id}, component {ident.component_id}: "
                                     + "; ".join(ident.reasons))]
    if ident.ids != tuple(ids):  # the link was opened with other ids than the scheme gives (auto resolved late)
        out.append(Finding(ERROR, "identity", f"the link speaks as {tuple(ids)}, the scheme says {ident.ids}"))
    judged = {f.what for f in route_findings}
    for c in ident.checks:
        if c.covered_by is not None and c.covered_by in judged:
            continue
        verdict = c.judge(params)
        if verdict is not None:
            out.append(Finding(verdict[0], f"identity {next(n for n in c.names if n in params)}", verdict[1]))
    out.extend(Finding(WARN, "identity", w) for w in ident.warnings)
    heard = getattr(listener, "components", {})
    out.extend(Finding(level, "identity", text) for level, text in collisions(ident, heard, params))
    return ident, out
