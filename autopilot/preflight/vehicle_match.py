"""Does the vehicle file describe the vehicle? The preflight comparison of ``autopilot check`` and ``run``.

Pure (no I/O): :func:`match_params` says which parameters to read for a route,
:func:`compare` turns what the vehicle answered (and its HEARTBEAT) into
findings (:class:`~autopilot.routes.base.Finding`) and the :class:`StopBehaviour`.
What is compared, per firmware:

ArduSub (routes ``ardusub-rc``, ``ardusub-servo``, ``ardusub-lua``)
    * ``FRAME_CONFIG``: the frame's motor count (:data:`ARDUSUB_FRAMES`, from
      AP_Motors6DOF::setup_motors) against the vehicle file's thrusters: an error
      when they differ (a 6-thruster file on an 8-motor BlueROV2 Heavy).
    * ``SERVOn_FUNCTION`` of outputs 1–16: a motor function (33–40, 82–85) on an
      output no thruster of the file uses is an error (ArduSub's mixer drives a
      thruster the controller does not know); a thruster on an output that does
      not answer is an error. ``ardusub-lua``: each thruster's output must carry
      a motor function of the frame (the script's outputs return to it; a
      disabled output would hold the script's last command). ``ardusub-rc`` and
      ``ardusub-servo`` check their own functions (:mod:`autopilot.routes`).
    * ``SERVOn_MIN/MAX/TRIM`` of each thruster output: 1100/1900/1500 µs, the
      range the thrust curves (:mod:`mixers.curves`) are written for; ArduSub does
      not apply them to overrides, passthrough or script outputs, so any other
      value means the ESC is set up for another range than the file's curves.
    * the flight mode (HEARTBEAT custom_mode, ArduSub/mode.h): MANUAL (19), where
      ArduSub's mixer passes pilot input through without its own controllers;
      MOTOR_DETECT (20) spins the motors itself: an error on every route.
PX4 (route ``px4-actuator``)
    * ``CA_ROTOR_COUNT`` against the file's thrusters; ``PWM_MAIN_FUNCn``: a motor
      (101–112) on an output no thruster uses is an error (PX4's allocator drives
      it once we arm); ``PWM_MAIN_MINc/MAXc`` of each thruster output 1100/1900
      (PX4 maps −1..1 onto them: zero is their midpoint).
``hil``
    Only the HIL plant (HEARTBEAT autopilot GENERIC with MAV_MODE_FLAG_HIL_ENABLED,
    :func:`auv.wire.mavlink.vehicle_heartbeat`) or PX4 in HITL consume
    HIL_ACTUATOR_CONTROLS. On anything else the route is an error: ``run`` would
    arm a vehicle that ignores our commands, and its own mixer drives it.

What the vehicle does on its own when our commands stop (:class:`StopBehaviour`):
``hil`` the plant's ESC timeout; ``ardusub-rc`` the pilot-input failsafe
(``FS_PILOT_INPUT`` ≠ 0: RC 1–6 neutral after ``FS_PILOT_TIMEOUT``); ``ardusub-servo``
nothing (the last value holds); ``ardusub-lua`` thrusters.lua after ``NNT_TIMEOUT``:
``NNT_FALLBACK`` 0 holds neutral (the default), 1 hands the outputs back to
ArduSub's mixer (a script without ``NNT_FALLBACK`` does that too); ``px4-actuator``
nothing while armed; ``can`` the ESCs' own timeout. A route whose stop is not
neutral is an error unless the user accepts it (``--accept-non-neutral-stop``:
a bench, a tether), then :data:`~autopilot.routes.base.UNSAFE`.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from auv.wire.mavlink import mavlink2
from autopilot.routes.base import ERROR, INFO, OK, UNSAFE, WARN, Finding
from mixers.curves import PWM_MAX_US, PWM_MIN_US, PWM_NEUTRAL_US

__all__ = ["ARDUSUB_FRAMES", "ARDUSUB_MODES", "ARDUSUB_MANUAL", "ARDUSUB_MOTOR_DETECT", "StopBehaviour",
           "match_params", "compare", "is_hil_plant", "ardusub_motor", "px4_motor", "ACCEPT_FLAG"]

ACCEPT_FLAG = "--accept-non-neutral-stop"
"""The option that lets a route whose outputs do not go neutral on their own count as READY."""
ARDUSUB_FRAMES = {0: ("BLUEROV1", 6), 1: ("VECTORED", 6), 2: ("VECTORED_6DOF", 8), 3: ("VECTORED_6DOF_90DEG", 8),
                  4: ("SIMPLEROV_3", 3), 5: ("SIMPLEROV_4", None), 6: ("SIMPLEROV_5", None), 7: ("CUSTOM", None)}
"""FRAME_CONFIG → (name, motors). SIMPLEROV_4/5 and CUSTOM: the count depends on the ArduSub version (4.x sets up
its five-motor default layout for them): compared through the motor outputs only."""
_FRAME_NOTE = {1: "BlueROV2", 2: "BlueROV2 Heavy"}
ARDUSUB_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 7: "CIRCLE", 9: "SURFACE",
                 16: "POSHOLD", 19: "MANUAL", 20: "MOTOR_DETECT", 21: "SURFTRAK"}
"""ArduSub's HEARTBEAT custom_mode values (ArduSub/mode.h, Mode::Number)."""
ARDUSUB_MANUAL, ARDUSUB_MOTOR_DETECT = 19, 20
_PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
                   8: "RATTITUDE"}
_SERVO_OUTPUTS = range(1, 17)
_PX4_OUTPUTS = range(1, 9)
_PWM_MIN, _PWM_MAX, _PWM_TRIM = int(PWM_MIN_US), int(PWM_MAX_US), int(PWM_NEUTRAL_US)


def ardusub_motor(function: float | None) -> int | None:
    """SERVOn_FUNCTION → motor number (33–40 → 1–8, 82–85 → 9–12), else None (SRV_Channel::is_motor)."""
    if function is None:
        return None
    f = int(function)
    if 33 <= f <= 40:
        return f - 32
    if 82 <= f <= 85:
        return f - 73
    return None


def px4_motor(function: float | None) -> int | None:
    """PWM_MAIN_FUNCn → motor number (101–112 → 1–12; output_functions.yaml), else None."""
    if function is None:
        return None
    f = int(function)
    return f - 100 if 101 <= f <= 112 else None


@dataclass
class StopBehaviour:
    """What the thruster outputs do on their own once our commands stop.

    ``after_s``: how long they keep the last command first (None: for ever or unknown); ``outputs``: what
    they do then, in words; ``neutral``: True when that is a stop.
    """

    after_s: float | None
    outputs: str
    neutral: bool

    def as_dict(self) -> dict:
        return asdict(self)

    def text(self) -> str:
        when = "at once" if self.after_s == 0 else ("" if self.after_s is None else f"after {self.after_s:g} s")
        return f"{self.outputs}{' ' + when if when else ''} ({'neutral' if self.neutral else 'NOT neutral'})"


def _v(params: dict, name: str) -> float | None:
    v = params.get(name)
    return None if v is None or not math.isfinite(v) else float(v)


def is_hil_plant(autopilot: int | None, base_mode: int) -> bool:
    """The HIL plant's HEARTBEAT: autopilot GENERIC with MAV_MODE_FLAG_HIL_ENABLED."""
    return autopilot == mavlink2.MAV_AUTOPILOT_GENERIC and bool(base_mode & mavlink2.MAV_MODE_FLAG_HIL_ENABLED)


def match_params(route) -> list[str]:
    """The parameters :func:`compare` reads for ``route`` (besides the route's own)."""
    ch = route.channels
    if route.firmware == "ardusub":
        names = ["FRAME_CONFIG", *(f"SERVO{n}_FUNCTION" for n in _SERVO_OUTPUTS)]
        for c in ch:
            names += [f"SERVO{c}_MIN", f"SERVO{c}_MAX", f"SERVO{c}_TRIM"]
        if route.name == "ardusub-lua":
            names += ["NNT_TIMEOUT", "NNT_FALLBACK", "MOT_PWM_MIN", "MOT_PWM_MAX"]
        return names
    if route.firmware == "px4":
        names = ["CA_ROTOR_COUNT", *(f"PWM_MAIN_FUNC{n}" for n in _PX4_OUTPUTS)]
        for c in ch:
            names += [f"PWM_MAIN_MIN{c}", f"PWM_MAIN_MAX{c}", f"PWM_MAIN_DIS{c}"]
        return names
    return []


def mode_name(autopilot: int | None, custom_mode: int) -> str:
    if autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return f"{custom_mode} ({ARDUSUB_MODES.get(custom_mode, 'unknown')})"
    if autopilot == mavlink2.MAV_AUTOPILOT_PX4:
        main = custom_mode >> 16 & 0xFF
        return f"{custom_mode} (main mode {main} {_PX4_MAIN_MODES.get(main, 'unknown')})"
    return str(custom_mode)


def compare(route, params: dict, *, autopilot: int | None, base_mode: int, custom_mode: int,
            vehicle_file: str = "the vehicle file", accept_non_neutral_stop: bool = False,
            thruster_names=None) -> tuple[list[Finding], StopBehaviour]:
    """Findings on vehicle file vs vehicle for ``route`` (see the module docstring) and the stop behaviour.

    ``params``: what the vehicle answered (name → value, integers decoded); ``autopilot``, ``base_mode``,
    ``custom_mode``: its HEARTBEAT; ``vehicle_file``: how to name the file in the findings;
    ``thruster_names``: the thrusters' names (vehicle-file order) for the findings.
    """
    names = list(thruster_names) if thruster_names is not None else [f"thruster {i + 1}" for i in range(route.n)]
    F: list[Finding] = []
    if route.firmware == "ardusub" and autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
        F += _ardusub(route, params, custom_mode, vehicle_file, names)
    elif route.firmware == "px4" and autopilot == mavlink2.MAV_AUTOPILOT_PX4:
        F += _px4(route, params, custom_mode, vehicle_file, names)
    elif route.firmware == "hil":
        F += _hil(params, autopilot, base_mode)
    stop = stop_behaviour(route, params, autopilot, base_mode)
    wrong_fw = (route.firmware == "ardusub" and autopilot != mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA) or (
        route.firmware == "px4" and autopilot != mavlink2.MAV_AUTOPILOT_PX4)
    if wrong_fw or any(f.what == "output route" and f.level == ERROR for f in F):
        F.append(Finding(INFO, "on link loss", stop.text()))  # the route itself is the error
    elif stop.neutral:
        F.append(Finding(OK, "on link loss", stop.text()))
    elif accept_non_neutral_stop:
        F.append(Finding(UNSAFE, "on link loss", f"{stop.text()}: accepted ({ACCEPT_FLAG})"))
    else:
        F.append(Finding(ERROR, "on link loss",
                         f"{stop.text()}: READY only when the outputs go neutral on their own"
                         f"{_stop_fix(route)}, or with {ACCEPT_FLAG} (a bench, a tether)"))
    return F, stop


def _stop_fix(route) -> str:
    return {"ardusub-rc": " (set FS_PILOT_INPUT = 2)",
            "ardusub-lua": " (set NNT_FALLBACK = 0, with a thrusters.lua that has it)",
            "ardusub-servo": " (use --output ardusub-lua)",
            "px4-actuator": ""}.get(route.name, "")


def stop_behaviour(route, params: dict, autopilot: int | None, base_mode: int) -> StopBehaviour:
    name = route.name
    if name == "hil":
        if is_hil_plant(autopilot, base_mode):
            return StopBehaviour(route.vehicle_timeout_s(params), "the HIL plant stops the thrusters", True)
        if autopilot == mavlink2.MAV_AUTOPILOT_PX4 and _v(params, "SYS_HITL") == 1:
            return StopBehaviour(None, "PX4 in HITL: simulated thrusters only", True)
        return StopBehaviour(None, "not the HIL plant: the vehicle's own mixer drives its thrusters", False)
    if name == "ardusub-rc":
        fs, t = _v(params, "FS_PILOT_INPUT"), _v(params, "FS_PILOT_TIMEOUT")
        if fs:
            return StopBehaviour(t, f"RC 1-6 neutral (pilot-input failsafe, FS_PILOT_INPUT {int(fs)}"
                                    f"{': and disarm' if int(fs) == 2 else ''})", True)
        return StopBehaviour(None, "the last RC override holds (FS_PILOT_INPUT 0)", False)
    if name == "ardusub-servo":
        return StopBehaviour(None, "the last DO_SET_SERVO value holds (no timeout)", False)
    if name == "ardusub-lua":
        tmo = _v(params, "NNT_TIMEOUT")
        after = None if tmo is None or tmo <= 0 else tmo / 1000.0
        fb = _v(params, "NNT_FALLBACK")
        if fb == 0:
            return StopBehaviour(after, "thrusters.lua holds neutral 1500 µs (NNT_FALLBACK 0)", True)
        why = "NNT_FALLBACK 1" if fb is not None else "this thrusters.lua has no NNT_FALLBACK: an older script"
        return StopBehaviour(after, f"the outputs return to their SERVOn_FUNCTION, ArduSub's mixer ({why})", False)
    if name == "px4-actuator":
        return StopBehaviour(None, "the last Actuator Set value holds while armed (no timeout)", False)
    t = route.vehicle_timeout_s(params)
    return StopBehaviour(t, "the ESCs stop the thrusters", t is not None)


# ------------------------------------------------------------------ ArduSub


def _frame(params: dict) -> tuple[int | None, str, int | None]:
    fc = _v(params, "FRAME_CONFIG")
    if fc is None:
        return None, "unknown", None
    name, motors = ARDUSUB_FRAMES.get(int(fc), (f"frame {int(fc)}", None))
    note = _FRAME_NOTE.get(int(fc))
    return int(fc), f"{int(fc)} ({name}{', ' + note if note else ''})", motors


def _ardusub(route, params: dict, custom_mode: int, vfile: str, names: list[str]) -> list[Finding]:
    out = []
    n = route.n
    fc, frame, motors = _frame(params)
    if fc is None:
        out.append(Finding(WARN, "FRAME_CONFIG", "not readable: the frame is not compared with the vehicle file"))
    elif motors is None:
        out.append(Finding(INFO, "FRAME_CONFIG", f"{frame}: its motor count depends on the ArduSub version; "
                                                 "compared through the motor outputs only"))
    elif motors != n:
        out.append(Finding(ERROR, "FRAME_CONFIG",
                           f"{frame} has {motors} motors, {vfile} has {n} thrusters: the vehicle file does not "
                           f"describe this vehicle (give the vehicle's own file with all {motors} thrusters, or "
                           f"set FRAME_CONFIG to the frame the vehicle has)"))
    else:
        out.append(Finding(OK, "FRAME_CONFIG", f"{frame}: {motors} motors, {n} thrusters in {vfile}"))
    thruster_of = {c: i for i, c in enumerate(route.channels)}
    functions = {k: _v(params, f"SERVO{k}_FUNCTION") for k in _SERVO_OUTPUTS}
    motor_outputs = [k for k, f in functions.items() if ardusub_motor(f) is not None]
    for k in motor_outputs:
        if k not in thruster_of:
            m = ardusub_motor(functions[k])
            out.append(Finding(ERROR, f"SERVO{k}_FUNCTION",
                               f"is {int(functions[k])} (Motor {m}): ArduSub's mixer drives output {k}, and no "
                               f"thruster of {vfile} is on it (its channels: {list(route.channels)}): add that "
                               f"thruster to the vehicle file, or set SERVO{k}_FUNCTION = 0 if nothing is connected"))
    for i, c in enumerate(route.channels):
        f = functions.get(c) if c in functions else _v(params, f"SERVO{c}_FUNCTION")
        if f is None:
            out.append(Finding(ERROR, f"SERVO{c}_FUNCTION", f"not readable: {names[i]} (channel {c} in {vfile}) is on "
                                                            "an output this board does not have?"))
            continue
        if route.name == "ardusub-lua":
            m = ardusub_motor(f)
            want = 33 + i if motors is None or i < motors else None
            if m is None and not 51 <= int(f) <= 66:  # RCIN passthrough: the route's own finding (unsafe)
                fix = f"set SERVO{c}_FUNCTION = {want} (Motor {i + 1})" if want else "put it on a motor output"
                out.append(Finding(ERROR, f"SERVO{c}_FUNCTION",
                                   f"is {int(f)}, not a motor: {names[i]} (output {c}) returns to this function "
                                   f"after NNT_TIMEOUT or a disarm (0 holds the script's last command); {fix}"))
            elif m is not None and motors is not None and m > motors:
                out.append(Finding(ERROR, f"SERVO{c}_FUNCTION",
                                   f"is {int(f)} (Motor {m}), not a motor of FRAME_CONFIG {frame} (Motor 1-{motors}): "
                                   f"ArduSub never drives it; set SERVO{c}_FUNCTION = 33..{32 + motors}"))
        lo, hi, trim = (_v(params, f"SERVO{c}_{k}") for k in ("MIN", "MAX", "TRIM"))
        if lo is None or hi is None or trim is None:
            out.append(Finding(WARN, f"SERVO{c}_MIN/MAX/TRIM", "not readable: the PWM range is not compared"))
        elif (lo, hi, trim) != (_PWM_MIN, _PWM_MAX, _PWM_TRIM):
            out.append(Finding(ERROR, f"SERVO{c}_MIN/MAX/TRIM",
                               f"{lo:g}/{hi:g}/{trim:g} µs on {names[i]}'s output: the thrust curves of {vfile} "
                               f"are for {_PWM_MIN}/{_PWM_MAX} µs with stop at {_PWM_TRIM} µs, and the route sends "
                               f"that range (ArduSub does not apply SERVOn_MIN/MAX/TRIM to it): set "
                               f"SERVO{c}_MIN = {_PWM_MIN}, SERVO{c}_MAX = {_PWM_MAX}, SERVO{c}_TRIM = {_PWM_TRIM} "
                               "if the ESC is calibrated so, else the vehicle file's curves are not this ESC's"))
        else:
            out.append(Finding(OK, f"SERVO{c}_MIN/MAX/TRIM", f"{_PWM_MIN}/{_PWM_MAX}/{_PWM_TRIM} µs"))
    if route.name == "ardusub-lua" and _v(params, "NNT_FALLBACK") != 0:
        lo, hi = _v(params, "MOT_PWM_MIN"), _v(params, "MOT_PWM_MAX")
        if lo is not None and hi is not None and (lo, hi) != (_PWM_MIN, _PWM_MAX):
            out.append(Finding(WARN, "MOT_PWM_MIN/MAX", f"{lo:g}/{hi:g} µs: ArduSub's mixer, which gets the outputs "
                                                        "back, scales its commands to them"))
    mode = ARDUSUB_MODES.get(custom_mode, "unknown")
    shown = f"{custom_mode} ({mode})"
    if custom_mode == ARDUSUB_MOTOR_DETECT:
        out.append(Finding(ERROR, "flight mode", f"{shown}: ArduSub spins the motors itself to detect their "
                                                 "direction; switch to MANUAL (19)"))
    elif custom_mode != ARDUSUB_MANUAL:
        live = route.name == "ardusub-lua" or any(k not in thruster_of for k in motor_outputs)
        out.append(Finding(ERROR if live else WARN, "flight mode",
                           f"{shown}, not MANUAL (19): ArduSub's own controllers drive its motor outputs"
                           + (" (our thruster outputs return to them)" if route.name == "ardusub-lua" else "")
                           + "; switch to MANUAL"))
    else:
        out.append(Finding(OK, "flight mode", f"{shown}: ArduSub's controllers off"))
    return out


# ------------------------------------------------------------------ PX4


def _px4(route, params: dict, custom_mode: int, vfile: str, names: list[str]) -> list[Finding]:
    out = []
    n = route.n
    rotors = _v(params, "CA_ROTOR_COUNT")
    if rotors is None:
        out.append(Finding(INFO, "CA_ROTOR_COUNT", "not readable: compared through the motor outputs only"))
    elif int(rotors) != n:
        out.append(Finding(ERROR, "CA_ROTOR_COUNT",
                           f"is {int(rotors)}, {vfile} has {n} thrusters: the vehicle file does not describe this "
                           f"vehicle (give the vehicle's own file, or set CA_ROTOR_COUNT = {n})"))
    else:
        out.append(Finding(OK, "CA_ROTOR_COUNT", f"{n} rotors, {n} thrusters in {vfile}"))
    thruster_of = {c: i for i, c in enumerate(route.channels)}
    for k in _PX4_OUTPUTS:
        m = px4_motor(_v(params, f"PWM_MAIN_FUNC{k}"))
        if m is not None and k not in thruster_of:
            out.append(Finding(ERROR, f"PWM_MAIN_FUNC{k}",
                               f"is {100 + m} (Motor {m}): PX4's control allocator drives output {k} once we arm, "
                               f"and no thruster of {vfile} is on it: add that thruster to the vehicle file, or set "
                               f"PWM_MAIN_FUNC{k} = 0 if nothing is connected"))
    for i, c in enumerate(route.channels):
        lo, hi = _v(params, f"PWM_MAIN_MIN{c}"), _v(params, f"PWM_MAIN_MAX{c}")
        if lo is None or hi is None:
            continue  # the route reports the output as not readable
        if (lo, hi) != (_PWM_MIN, _PWM_MAX):
            out.append(Finding(ERROR, f"PWM_MAIN_MIN/MAX{c}",
                               f"{lo:g}/{hi:g} µs on {names[i]}'s output: PX4 maps -1..1 onto them, so stop is "
                               f"{(lo + hi) / 2:g} µs and full thrust {hi:g} µs, but the thrust curves of {vfile} "
                               f"are for {_PWM_MIN}/{_PWM_MAX} µs: set PWM_MAIN_MIN{c} = {_PWM_MIN}, "
                               f"PWM_MAIN_MAX{c} = {_PWM_MAX}"))
    main = custom_mode >> 16 & 0xFF
    out.append(Finding(INFO, "flight mode", f"{custom_mode} (main mode {main} {_PX4_MAIN_MODES.get(main, 'unknown')}): "
                                            "Actuator Set outputs do not depend on it"))
    return out


# ------------------------------------------------------------------ hil


def _hil(params: dict, autopilot: int | None, base_mode: int) -> list[Finding]:
    if is_hil_plant(autopilot, base_mode):
        return [Finding(OK, "output route", "hil on the HIL plant (HEARTBEAT autopilot GENERIC, HIL flag)")]
    if autopilot == mavlink2.MAV_AUTOPILOT_PX4:
        return []  # the route's own check: SYS_HITL
    who = {mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot (ArduSub)"}.get(autopilot, f"autopilot {autopilot}")
    use = "--output ardusub-lua (or ardusub-rc)" if autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA else \
        "the route of its firmware (autopilot check --help)"
    return [Finding(ERROR, "output route",
                    f"--output hil, but the vehicle is {who}, not the HIL plant (its HEARTBEAT has no HIL flag): it "
                    f"ignores HIL_ACTUATOR_CONTROLS, and run would arm it, so its own mixer drives an armed vehicle; "
                    f"use {use}")]
