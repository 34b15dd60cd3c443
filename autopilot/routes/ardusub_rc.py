"""``ardusub-rc``: RC_CHANNELS_OVERRIDE into RC-input passthrough outputs (ArduSub).

Message (every loop period): RC_CHANNELS_OVERRIDE to the vehicle, thruster ``i``
(vehicle file order) → RC channel ``i + 1`` (1..6) = ``1500 + 400 u`` µs, rounded,
clamped to 1100–1900 µs (ArduSub does not clamp a passthrough); channels 7–8
UINT16_MAX (ignore), 9–18 zero (ignore). Neutral: 1500 µs on channels 1–6.

Vehicle side (ArduSub; verified against ArduPilot's GCS_Common.cpp, ArduSub
failsafe.cpp):

* ``SERVO<ch>_FUNCTION = 51 + i`` (RCIN1..RCIN6) on thruster ``i``'s output ``ch``:
  the override goes straight to that output, not gated by arming.
* ``SYSID_MYGCS`` (``MAV_GCS_SYSID`` from 4.7) = our ``--system-id``: ArduSub drops
  overrides from any other system, silently.
* ``FS_PILOT_INPUT`` = 1 or 2 and ``FS_PILOT_TIMEOUT`` ≤ 3 s: the overrides count as
  pilot input; when they stop, the pilot-input failsafe writes neutral to RC 1–6 (and
  disarms with 2). That is this route's only vehicle-side timeout. Hence **six
  thrusters at most** (a vehicle with more is refused, naming ``ardusub-lua``, which
  drives up to 12): nothing neutralises RCIN7+ after a link loss. From ArduPilot's
  source: ``Sub::failsafe_pilot_input_check()`` (ArduSub/failsafe.cpp)
  acts once and calls ``set_neutral_controls()`` (ArduSub/joystick.cpp), which sets
  only the six mapped pilot channels (``channel_roll/pitch/yaw/throttle/forward/
  lateral->set_radio_in(trim)``; older releases ``RC_Channels::set_override(i, 1500)``
  for ``i < 6``). ``RC_OVERRIDE_TIME`` does not clear a value either:
  ``RC_Channel::has_override()`` only stops applying the override after it, and
  ``RC_Channels::read_input()`` returns before any ``RC_Channel::update()`` when there
  is neither new receiver input nor a new override, and ``update()`` itself leaves
  ``radio_in`` untouched without a receiver (``has_had_rc_receiver()`` false). So
  the last override *sticks* on every channel, and on RC 7+ for ever; the
  passthrough output follows ``radio_in``, armed or not (``SRV_Channel::output_ch()``;
  only Plane's advanced failsafe calls ``disable_passthrough``). ``FS_GCS_ENABLE``
  disarms or changes mode, which does not gate a passthrough either.
* No joystick: a ground station sending MANUAL_CONTROL rewrites override channels
  1–11 (its neutral stick is a thrust command here).
"""
from __future__ import annotations

import numpy as np

from auv.wire.mavlink import mavlink2
from autopilot.routes.base import (ERROR, INFO, OK, UNSAFE, WARN, CheckContext, Finding, Route, function_finding,
                                   param_or_none)

__all__ = ["ArduSubRcRoute", "gcs_sysid_finding"]

UINT16_MAX = 65535
RCIN1 = 51  #: SERVOn_FUNCTION of "RCIN1" (RC input 1 passthrough); RCIN16 = 66


def gcs_sysid_finding(params: dict, system_id: int, what: str) -> Finding:
    """Whether ``system_id`` is ArduSub's ground station (SYSID_MYGCS, or MAV_GCS_SYSID[_HI] in 4.7+)."""
    if "MAV_GCS_SYSID" in params:
        lo = int(params["MAV_GCS_SYSID"])
        hi = int(params.get("MAV_GCS_SYSID_HI", lo) or lo)
        ok, shown = lo <= system_id <= max(lo, hi), f"MAV_GCS_SYSID {lo}" + (f"..{hi}" if hi > lo else "")
    elif "SYSID_MYGCS" in params:
        ok, shown = int(params["SYSID_MYGCS"]) == system_id, f"SYSID_MYGCS {int(params['SYSID_MYGCS'])}"
    else:
        return Finding(ERROR, "ground-station id", "SYSID_MYGCS / MAV_GCS_SYSID not readable")
    if ok:
        return Finding(OK, "ground-station id", f"our system id {system_id} matches {shown}")
    return Finding(ERROR, "ground-station id",
                   f"our system id {system_id} != {shown}: ArduSub ignores {what} from us "
                   f"(run with --system-id matching it, or set the parameter to {system_id})")


class ArduSubRcRoute(Route):
    """RC_CHANNELS_OVERRIDE on RC 1–6 into SERVOn_FUNCTION = RCIN1..6 outputs (ArduSub)."""

    name = "ardusub-rc"
    arms = False
    personality = "ardusub"
    firmware = "ardusub"
    max_thrusters = 6
    max_thrusters_why = ("after a link loss ArduSub's pilot-input failsafe neutralises RC 1-6 only and an RC "
                         "override on RC 7+ keeps its last value for ever (autopilot/routes/ardusub_rc.py); "
                         "use --output ardusub-lua (up to 12 thrusters, neutral after NNT_TIMEOUT)")

    def encode(self, u: np.ndarray, armed: bool, t_s: float, lockstep: bool) -> list:
        ch = [UINT16_MAX] * 8 + [0] * 10
        for i, pwm in enumerate(self.pwm_of(u, armed)):
            ch[i] = int(pwm)
        return [mavlink2.MAVLink_rc_channels_override_message(self.target_system, self.target_component, *ch)]

    def vehicle_setup(self) -> dict[str, float]:
        d = {f"SERVO{c}_FUNCTION": float(RCIN1 + i) for i, c in enumerate(self.channels)}
        d.update({"SYSID_MYGCS": float(self.system_id), "FS_PILOT_INPUT": 2.0, "FS_PILOT_TIMEOUT": 1.0,
                  "RC_OVERRIDE_TIME": 3.0})
        return d

    def params_to_read(self) -> list[str]:
        return [*self.vehicle_setup(), "MAV_GCS_SYSID", "MAV_GCS_SYSID_HI", "FS_GCS_ENABLE", "MOT_PWM_MIN",
                "MOT_PWM_MAX"]

    def check_params(self, params: dict, ctx: CheckContext) -> list[Finding]:
        out = []
        for i, c in enumerate(self.channels):
            out.append(function_finding(params, f"SERVO{c}_FUNCTION", RCIN1 + i,
                                        unreadable=f"not readable: output {c} does not exist on this board?",
                                        wrong=f" (RCIN{i + 1}): the override of RC {i + 1} does not reach output "
                                              f"{c} (thruster {i + 1})",
                                        ok=f" (RCIN{i + 1})"))
        out.append(gcs_sysid_finding(params, ctx.system_id, "RC_CHANNELS_OVERRIDE"))
        rot = param_or_none(params, "RC_OVERRIDE_TIME")
        if rot is not None and rot == 0:
            out.append(Finding(ERROR, "RC_OVERRIDE_TIME", "is 0: overrides are disabled"))
        elif rot is not None:
            out.append(Finding(INFO, "RC_OVERRIDE_TIME", f"{rot:g} s; after it the last override sticks (no receiver)"))
        fs, fst = param_or_none(params, "FS_PILOT_INPUT"), param_or_none(params, "FS_PILOT_TIMEOUT")
        if fs is None or fs == 0:
            out.append(Finding(UNSAFE, "FS_PILOT_INPUT", f"is {'missing' if fs is None else int(fs)}: if our link drops, the thrusters hold their "
                                                         "last command for ever (set 2: neutral and disarm)"))
        else:
            out.append(Finding(OK, "FS_PILOT_INPUT", f"{int(fs)}: neutral on RC 1-6 after FS_PILOT_TIMEOUT "
                                                     f"{fst if fst is not None else '?'} s without overrides"))
            if fst is not None and fst > 3.0:
                out.append(Finding(UNSAFE, "FS_PILOT_TIMEOUT", f"{fst:g} s: thrusters run that long after a link loss"))
        gcs = param_or_none(params, "FS_GCS_ENABLE")
        if gcs is not None:
            out.append(Finding(INFO, "FS_GCS_ENABLE", f"{int(gcs)} (keyed on heartbeats from the ground-station id)"))
        lo, hi = param_or_none(params, "MOT_PWM_MIN"), param_or_none(params, "MOT_PWM_MAX")
        if lo is not None and hi is not None:
            out.append(Finding(INFO, "MOT_PWM_MIN/MAX", f"{lo:g}/{hi:g} µs: not applied to passthrough outputs; "
                                                        "the autopilot clamps to 1100-1900 µs itself"))
        out.append(Finding(WARN, "joystick", "a ground station sending MANUAL_CONTROL rewrites RC 1-11: "
                                             "disable its joystick for the run"))
        return out

    def vehicle_timeout_s(self, params: dict) -> float | None:
        fs = param_or_none(params, "FS_PILOT_INPUT")
        if not fs:
            return None
        return param_or_none(params, "FS_PILOT_TIMEOUT")
