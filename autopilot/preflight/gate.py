"""The preflight gate of ``autopilot run``: would ``autopilot check`` say NOT READY? Then do not start.

:func:`preflight_gate` runs on the link ``run`` has already opened, before its
loop: it waits for the vehicle's HEARTBEAT, reads the parameters ``check`` reads
(the route's and :mod:`autopilot.preflight.vehicle_match`'s) and judges them as
``check`` does (:func:`autopilot.preflight.check.vehicle_side`): firmware and
route, the vehicle file against the vehicle, what the outputs do once our
commands stop, our MAVLink identity (:mod:`autopilot.preflight.identity_check`:
a ground station or another program at our ids is an error), signing. It does
not measure stream rates (the loop requests them and goes to FAILSAFE on a
stale input), and it sends only our HEARTBEAT,
PARAM_REQUEST_READ and a request for AUTOPILOT_VERSION: nothing that moves the
vehicle, nothing that changes it. It takes the first HEARTBEAT (the HIL plant:
no more; it needs no parameter) and the parameters' answers; names the vehicle
does not answer (ArduPilot stays silent on unknown names) cost about 0.5 s.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

from autopilot.preflight.check import CheckReport, identity_of, params_of, signing_findings, vehicle_side
from autopilot.preflight.listen import Listener, ParamAsker, Pump
from autopilot.preflight.vehicle_match import is_hil_plant
from autopilot.routes.base import ERROR, Finding

__all__ = ["Readiness", "preflight_gate", "SKIP_FLAG"]

SKIP_FLAG = "--skip-preflight"
"""The ``run`` option that starts the loop although the gate says NOT READY (a bench)."""


@dataclass
class Readiness:
    """The gate's verdict: ``ready`` (no error), ``is_hil_plant`` (the vehicle's HEARTBEAT is the HIL plant's),
    ``reasons`` (each error as ``what: detail``), ``report`` (the :class:`~autopilot.preflight.check.CheckReport`
    without stream rates), ``elapsed_s`` (how long the gate took)."""

    ready: bool
    is_hil_plant: bool
    reasons: list[str] = field(default_factory=list)
    report: CheckReport | None = None
    elapsed_s: float = 0.0

    def text(self) -> str:
        """What ``run`` prints when it refuses: the verdict and each reason."""
        head = "preflight: READY" if self.ready else "preflight: NOT READY"
        lines = [head] + [f"  {r}" for r in self.reasons]
        if not self.ready:
            lines.append(f"  (autopilot check --output {self.report.route if self.report else '...'} gives the "
                         f"whole report; {SKIP_FLAG} starts anyway, on a bench)")
        return "\n".join(lines)


def preflight_gate(link, route, vehicle_file: str = "the vehicle file", *, accept_non_neutral_stop: bool = False,
                   timeout_s: float | None = 5.0, system_id: int = 255, thruster_names=None, retries: int = 8,
                   component_id: int = 191, requested: tuple[int | None, int | None] | None = None,
                   quiet_s: float = 0.5,
                   clock: Callable[[], float] = time.monotonic,
                   stop: Callable[[], bool] | None = None, heard: list | None = None) -> Readiness:
    """Readiness of ``route`` (a :class:`~autopilot.routes.base.Route`, or ``run``'s dry-run wrapper of one) on
    the vehicle behind ``link`` (see the module docstring).

    ``timeout_s``: how long to wait for the vehicle's first HEARTBEAT (none: NOT READY; None: as long as it takes,
    as the loop would: ``run`` started before the vehicle or the plant); ``retries``: requests
    per parameter before it counts as not answered; ``vehicle_file``, ``thruster_names``: how the findings name
    the vehicle file and its thrusters; ``component_id``, ``requested``: our ids in use and as asked (the identity
    check: :mod:`autopilot.preflight.identity_check`); ``stop``: polled while waiting (True: give up, NOT READY);
    ``heard``: messages read before (``run``'s wait for the vehicle): the vehicle's last HEARTBEAT among them is the
    one the gate would wait for (up to a second at ArduSub's 1 Hz), so it does not wait again.
    Names not
    answered are asked again every 0.25 s, at most ``retries`` times; the gate stops asking once every name is
    answered, or after two rounds when no new answer came for ``quiet_s`` (ArduPilot does not answer a name it
    does not have).
    """
    route = getattr(route, "route", route)  # DryRun wraps the route
    t0 = clock()
    L = Listener(route.target_system, route.target_component)
    pump = Pump(link, L, clock)
    for m in reversed(heard or ()):
        if L.know_heartbeat(m):
            break
    stopped = stop or (lambda: False)
    pump(t0 + (math.inf if timeout_s is None else timeout_s), done=lambda: L.hb is not None or stopped())
    rep = CheckReport(route=route.name)
    if L.hb is None and stopped():
        rep.findings.append(Finding(ERROR, "preflight", "stopped before the vehicle was heard"))
        return _verdict(rep, False, clock() - t0)
    if L.hb is None:
        heard = ", ".join(f"{s} ({t})" for s, t in sorted(L.others.items())) or "nothing"
        rep.findings.append(Finding(ERROR, "heartbeat", f"none from system {route.target_system} in {timeout_s:g} s "
                                                        f"(heard: {heard}); check --connect and --vehicle-system-id"))
        return _verdict(rep, False, clock() - t0)
    plant = is_hil_plant(L.autopilot, int(L.hb.base_mode))
    names = [] if plant else params_of(route)  # the HIL plant (px4-hil) needs no parameter
    asker = ParamAsker(link, L, names, every_s=0.25)
    last = [clock(), len(L.params)]

    def settled() -> bool:  # all answered, or two rounds asked and no new answer for quiet_s
        if len(L.params) != last[1]:
            last[:] = [clock(), len(L.params)]
        return asker.rounds > 0 and (not asker.missing() or (asker.rounds >= 2 and clock() - last[0] >= quiet_s))

    pump(clock() + (retries + 0.5) * asker.every_s + quiet_s, asker, done=settled)
    if L.version is None and not plant:  # asked with the parameters: give it the time of one more answer
        pump(clock() + 0.2, done=lambda: L.version is not None)
    params = L.decoded(names)
    rep.params = {n: params.get(n) for n in names}
    rep.vehicle_timeout_s = route.vehicle_timeout_s(params)
    rep.vehicle, found, stop = vehicle_side(route, L, params, system_id, accept_non_neutral_stop, vehicle_file,
                                            thruster_names)
    rep.stop = {**stop.as_dict(), "text": stop.text()}
    rep.findings.extend(found)
    rep.identity, found = identity_of(route, L, params, (system_id, component_id), requested, found, link)
    rep.findings.extend(found)
    rep.findings.extend(signing_findings(link, rep))
    rep.statustext = L.statustext[-20:]
    return _verdict(rep, plant, clock() - t0)


def _verdict(rep: CheckReport, hil: bool, elapsed_s: float) -> Readiness:
    reasons = [f"{f.what}: {f.detail}" for f in rep.findings if f.level == ERROR]
    return Readiness(ready=not reasons, is_hil_plant=hil, reasons=reasons, report=rep, elapsed_s=elapsed_s)
