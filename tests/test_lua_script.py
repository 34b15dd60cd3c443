"""thrusters.lua, run itself, against its twin in the plant: same inputs, same outputs, timeouts and rejections.

The script (``autopilot/routes/lua/thrusters.lua``) runs unchanged under Lua 5.3 against the stand-in for
ArduPilot's scripting bindings in :mod:`tests.lua_bindings`; its twin is the ``ardusub`` personality's
emulation (:class:`hil_plant.firmware.ardusub.ArduSubFirmware`). Each case of :data:`CASES` feeds both the
same MAVLink frames (COMMAND_LONG MAV_CMD_USER_2 as the route ``ardusub-lua`` sends it, packed and parsed
as on the wire, so both see the same float32 values) and the same parameter changes and arming on the same
clock, and the test compares, at every main loop of the vehicle (400 Hz), the PWM of outputs 1–12, which
outputs the script ever drove, the NAMED_VALUE_FLOAT ``NNT_RX`` reports, and that the script is still
running. Each case also states what the route's documented semantics give (the outputs at given instants,
the commands applied): an oracle written by hand, so that the two twins cannot agree on a wrong answer.

ArduSub's mixer on the motor outputs is modelled in both twins as a constant while armed (1500 µs while
disarmed); most cases make it thrust (:data:`MIX`, as DEPTH_HOLD does on its own), so that an output the
script holds at neutral and one it handed back to the mixer look different.

Commands and parameter changes arrive at the script's run instants (every 5 ms from boot): the emulation
handles a command when it arrives and the script when it next runs (up to 5 ms later), a latency the
emulation does not model. The script checks no timestamp or sequence number, so there is none to compare;
a command addressed to another system never reaches either twin (ArduPilot's MAVLink routing, the plant's
PersonalityLink).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np
import pytest

from auv.wire.mavlink import Parser, mavlink2, new_codec, pack
from autopilot.routes.ardusub_lua import LUA_COMMAND, SCRIPT_PARAMS, script_text
from autopilot.routes.registry import make_route
from hil_plant.firmware.ardusub import ArduSubFirmware
from hil_plant.firmware.base import PWM_NEUTRAL
from hil_plant.firmware.params import ParamTable
from tests.lua_bindings import LOOP_PERIOD_US, MOTOR_NEUTRAL_US, ScriptVehicle
from tests.test_routes_8 import vehicle_with_channels

OUTPUTS = tuple(range(1, 13))  #: the outputs compared
FUNCTIONS = {**{n: 32 + n for n in range(1, 9)}, **{n: 73 + n for n in range(9, 13)}}
"""SERVOn_FUNCTION: motors 1–8 (33–40) on outputs 1–8, motors 9–12 (82–85) on outputs 9–12."""
RUN_MS = 5  #: the script's period (its RUN_INTERVAL_MS)
REPORT_MS = 1000  #: the first NNT_RX report (1 s after boot)
MIX = 1580  #: ArduSub's mixer while armed in most cases: a mode that thrusts on its own
NAN, INF = math.nan, math.inf
OLD_COMMAND = mavlink2.MAV_CMD_USER_1  #: the layout before this one
# eight slots on outputs 1..8, written out by hand (param_k = 1000 (pwm_a - 1000) + (pwm_b - 1000))
PARAMS8 = (700300.0, 900100.0, 500501.0, 600400.0, NAN, NAN)
OUT8 = 255.0
DRIVEN8 = {1: 1700, 2: 1300, 3: 1900, 4: 1100, 5: 1500, 6: 1501, 7: 1600, 8: 1400}
NEUTRAL8 = dict.fromkeys(DRIVEN8, 1500)
MASK8 = {"NNT_CHMASK": 255.0}


@dataclass(frozen=True)
class Send:
    """One COMMAND_LONG at ``t_ms`` from system ``sysid``: ``params`` = param1..6, ``outputs`` = param7
    (``msg``: a message made elsewhere, sent instead)."""

    t_ms: int
    params: tuple = PARAMS8
    outputs: float = OUT8
    sysid: int = 255
    command: int = LUA_COMMAND
    msg: object = None


@dataclass(frozen=True)
class Case:
    """Inputs (parameters, arming, commands, changes) and the hand-derived outcome.

    ``expect``: (time ms, outputs µs) pairs: the outputs just after that instant's commands and changes are
    handled; an output not listed shows its motor's own value (``mixer_us`` while armed, 1500 disarmed);
    ``applied``: the NNT_RX value at 1 s (commands applied); ``events``: (time ms, name, value), ``name``
    ``"armed"`` or a parameter the user sets then.
    """

    name: str
    sends: tuple
    expect: tuple
    applied: int
    params: dict = field(default_factory=lambda: dict(MASK8))
    armed: bool = True
    events: tuple = ()
    mixer_us: int = MIX
    duration_ms: int = 1100


def _with(i: int, value: float, base=PARAMS8) -> tuple:
    return tuple(value if j == i else v for j, v in enumerate(base))


def held(t_ms: float, outputs: dict, hold_ms: float, after: dict | None = None) -> tuple:
    """``outputs`` from ``t_ms`` for exactly ``hold_ms``, then ``after`` (default: neutral on each)."""
    after = dict.fromkeys(outputs, 1500) if after is None else after
    return ((t_ms, outputs), (t_ms + hold_ms - LOOP_PERIOD_US / 1000, outputs), (t_ms + hold_ms, after))


FB1 = {**MASK8, "NNT_FALLBACK": 1.0}
REFUSED = ((100, {}), (1000, {}))

CASES = [
    # ---------------------------------------------------------------- the slots
    Case("8 outputs; after NNT_TIMEOUT the script holds neutral (the mixer does not get them)", (Send(100),),
         held(100, DRIVEN8, 300) + ((1100, NEUTRAL8),), 1),
    Case("NNT_FALLBACK 1: after NNT_TIMEOUT the outputs go back to the mixer", (Send(100),),
         held(100, DRIVEN8, 300, after={}), 1, params=FB1),
    Case("12 outputs, the last two clamped", (Send(100, (700300.0, 900100.0, 500501.0, 600400.0, 100999.0,
                                                      555444.0), 4095.0),),
         ((100, {**DRIVEN8, 9: 1100, 10: 1900, 11: 1555, 12: 1444}),), 1, params={"NNT_CHMASK": 65535.0}),
    Case("outputs 3, 8 and 12: slots in output order, an odd count", (Send(100, (700300.0, 650999.0, NAN, NAN,
                                                                              NAN, NAN), 4.0 + 128 + 2048),),
         ((100, {3: 1700, 8: 1300, 12: 1650}),), 1, params={"NNT_CHMASK": 65535.0}),
    Case("clamped to 1100..1900", (Send(100, (0.0, 999999.0, NAN, NAN, NAN, NAN), 15.0),),
         ((100, {1: 1100, 2: 1100, 3: 1900, 4: 1900}),), 1),
    Case("a param without a slot is not read", (Send(100, (700300.0, 900100.0, NAN, -INF, 1e20, 0.5), 7.0),),
         ((100, {1: 1700, 2: 1300, 3: 1900}),), 1),
    Case("6 outputs with the default NNT_CHMASK 63", (Send(100, outputs=63.0),),
         ((100, {k: v for k, v in DRIVEN8.items() if k <= 6}),), 1, params={}),
    # ---------------------------------------------------------------- all or nothing
    Case("a slot's param NaN: the whole command refused", (Send(100, _with(3, NAN)),), REFUSED, 0),
    Case("a slot's param +inf: refused", (Send(100, _with(0, INF)),), REFUSED, 0),
    Case("a slot's param beyond 2^63: refused", (Send(100, _with(1, 1e20)),), REFUSED, 0),
    Case("a slot's param not an integer: refused", (Send(100, _with(2, 500500.5)),), REFUSED, 0),
    Case("a slot's param negative: refused", (Send(100, _with(0, -1.0)),), REFUSED, 0),
    Case("a slot's param above 999999: refused", (Send(100, _with(0, 1e6)),), REFUSED, 0),
    Case("an output outside NNT_CHMASK: refused (8 outputs, NNT_CHMASK 63)", (Send(100),), REFUSED, 0,
         params={}),
    Case("NNT_CHMASK beyond 2^63: every command refused", (Send(100),), REFUSED, 0, params={"NNT_CHMASK": 1e20}),
    Case("13 outputs: refused", (Send(100, (500500.0,) * 6, 8191.0),), REFUSED, 0, params={"NNT_CHMASK": 65535.0}),
    Case("param7 NaN: refused", (Send(100, outputs=NAN),), REFUSED, 0),
    Case("param7 +inf: refused", (Send(100, outputs=INF),), REFUSED, 0),
    Case("param7 -inf: refused", (Send(100, outputs=-INF),), REFUSED, 0),
    Case("param7 0: refused", (Send(100, outputs=0.0),), REFUSED, 0),
    Case("param7 65536: refused", (Send(100, outputs=65536.0),), REFUSED, 0, params={"NNT_CHMASK": 65535.0}),
    Case("param7 beyond 2^63: refused", (Send(100, outputs=1e20),), REFUSED, 0),
    Case("param7 not an integer: refused", (Send(100, outputs=OUT8 - 0.4),), REFUSED, 0),
    Case("the older layout (MAV_CMD_USER_1, packed channels): ignored",
         (Send(100, (1700.0, 1300.0, 1900.0, 1100.0, 1500.0, 1501.0), float(0x543210), command=OLD_COMMAND),),
         REFUSED, 0),
    # ---------------------------------------------------------------- who may command
    Case("another system: rejected", (Send(100, sysid=42),), REFUSED, 0),
    Case("NNT_SYSID 42, from 42", (Send(100, sysid=42),), ((100, DRIVEN8),), 1, params={**MASK8, "NNT_SYSID": 42.0}),
    Case("NNT_SYSID not an integer: nobody", (Send(100),), REFUSED, 0, params={**MASK8, "NNT_SYSID": 255.5}),
    Case("NNT_ENABLE 0: rejected", (Send(100),), REFUSED, 0, params={**MASK8, "NNT_ENABLE": 0.0}),
    Case("disarmed, NNT_ARMREQ 1: rejected", (Send(100),), REFUSED, 0, armed=False),
    Case("disarmed, NNT_ARMREQ 0: applied, then neutral", (Send(100),), held(100, DRIVEN8, 300), 1, armed=False,
         params={**MASK8, "NNT_ARMREQ": 0.0}),
    # ---------------------------------------------------------------- the timeout
    Case("NNT_TIMEOUT 0: rejected", (Send(100),), REFUSED, 0, params={**MASK8, "NNT_TIMEOUT": 0.0}),
    Case("NNT_TIMEOUT 0.5 (floors to 0): rejected", (Send(100),), REFUSED, 0, params={**MASK8, "NNT_TIMEOUT": 0.5}),
    Case("NNT_TIMEOUT 65536: rejected", (Send(100),), REFUSED, 0, params={**MASK8, "NNT_TIMEOUT": 65536.0}),
    Case("NNT_TIMEOUT 1.5: to the script's next run, then neutral", (Send(100),), held(100, DRIVEN8, 5), 1,
         params={**MASK8, "NNT_TIMEOUT": 1.5}),
    Case("NNT_TIMEOUT 1.5, NNT_FALLBACK 1: one main loop, then the mixer", (Send(100),),
         held(100, DRIVEN8, 2.5, after={}), 1, params={**FB1, "NNT_TIMEOUT": 1.5}),
    Case("NNT_TIMEOUT 301: to the run at 305 ms, then neutral", (Send(100),), held(100, DRIVEN8, 305), 1,
         params={**MASK8, "NNT_TIMEOUT": 301.0}),
    Case("NNT_TIMEOUT 301, NNT_FALLBACK 1: to the next main loop, then the mixer", (Send(100),),
         held(100, DRIVEN8, 302.5, after={}), 1, params={**FB1, "NNT_TIMEOUT": 301.0}),
    Case("NNT_TIMEOUT 250 from 35 ms, NNT_FALLBACK 1: ends at 285 ms (0.035 + 0.25 > 0.285 in float s)",
         (Send(35),), held(35, DRIVEN8, 250, after={}), 1, params={**FB1, "NNT_TIMEOUT": 250.0}),
    Case("NNT_TIMEOUT 250 from 35 ms: neutral at 285 ms", (Send(35),), held(35, DRIVEN8, 250), 1,
         params={**MASK8, "NNT_TIMEOUT": 250.0}),
    Case("NNT_TIMEOUT 65535: the longest", (Send(100),), ((100, DRIVEN8), (1100, DRIVEN8)), 1,
         params={**MASK8, "NNT_TIMEOUT": 65535.0}),
    Case("a stream, then silence: the last command holds NNT_TIMEOUT, then neutral for good",
         tuple(Send(t, _with(0, 1000.0 * (600 + t // 20) + 300)) for t in range(100, 300, 20)),
         ((100, {**DRIVEN8, 1: 1605}),) + held(280, {**DRIVEN8, 1: 1614}, 300) + ((2000, NEUTRAL8),), 10,
         duration_ms=2100),
    Case("two commands in one script period: the newer wins", (Send(100), Send(100, _with(0, 200300.0))),
         ((100, {**DRIVEN8, 1: 1200}),), 2),
    Case("a new command ends the neutral hold", (Send(100), Send(700, _with(0, 650650.0))),
         held(100, DRIVEN8, 300) + ((700, {**DRIVEN8, 1: 1650, 2: 1650}),), 2),
    # ---------------------------------------------------------------- handing the outputs back
    Case("disarm, NNT_ARMREQ 1: released at once, later commands rejected; re-armed, the mixer has them",
         tuple(Send(t) for t in range(100, 300, 20)), ((100, DRIVEN8), (205, {}), (495, {}), (500, {})), 6,
         events=((205, "armed", False), (500, "armed", True))),
    Case("disarm, NNT_ARMREQ 0: drives on", tuple(Send(t) for t in range(100, 300, 20)),
         held(280, DRIVEN8, 300), 10, params={**MASK8, "NNT_ARMREQ": 0.0}, events=((205, "armed", False),)),
    Case("NNT_FALLBACK set to 1 during the neutral hold: the mixer has them from the next run", (Send(100),),
         held(100, DRIVEN8, 300) + ((595, NEUTRAL8), (600, {})), 1, events=((600, "NNT_FALLBACK", 1.0),)),
    Case("NNT_FALLBACK set to 0 before the timeout: neutral after it", (Send(100),), held(100, DRIVEN8, 300), 1,
         params=FB1, events=((200, "NNT_FALLBACK", 0.0),)),
    Case("NNT_ENABLE set to 0 while driving: released at once", (Send(100),), ((100, DRIVEN8), (200, {})), 1,
         events=((200, "NNT_ENABLE", 0.0),)),
    Case("NNT_TIMEOUT set to 0 while driving: neutral at the next run", (Send(100),),
         ((100, DRIVEN8), (195, DRIVEN8), (200, NEUTRAL8), (1000, NEUTRAL8)), 1,
         events=((200, "NNT_TIMEOUT", 0.0),)),
    Case("the mixer neutral (MANUAL): the same outputs", (Send(100),), held(100, DRIVEN8, 300), 1,
         mixer_us=MOTOR_NEUTRAL_US),
]


# ------------------------------------------------------------------ flying a case on both twins


class _Link:  # the parts of the plant's VehicleLink a firmware uses
    def __init__(self, armed: bool):
        self.armed, self.system_id = armed, 1


@dataclass
class Flight:
    """What each twin did: outputs at every main loop, drives, NNT_RX reports, the script's error."""

    script_pwm: dict = field(default_factory=dict)  # t_us → tuple of OUTPUTS' µs
    emulation_pwm: dict = field(default_factory=dict)
    script_driven: set = field(default_factory=set)
    emulation_driven: set = field(default_factory=set)
    script_reports: list = field(default_factory=list)
    emulation_reports: list = field(default_factory=list)
    script_error: str | None = None
    armed: dict = field(default_factory=dict)  # t_us → armed


def frame(s: Send) -> bytes:
    m = s.msg or mavlink2.MAVLink_command_long_message(1, 1, s.command, 0, *s.params, s.outputs)
    return pack(new_codec(s.sysid, 191), m)


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def fly(case: Case, script: str | None = None) -> Flight:
    """Run ``case`` on the script (``script``: its text, default the shipped one) and on the emulation."""
    nnt = {k: v for k, v in case.params.items() if k.startswith("NNT_")}
    vehicle = ScriptVehicle(script if script is not None else script_text(), nnt, FUNCTIONS, armed=case.armed,
                            mixer_us=case.mixer_us)
    clock = [0.0]
    params = ParamTable("ardusub", {"SCR_ENABLE": 1.0, **{f"SERVO{n}_FUNCTION": float(f)
                                                           for n, f in FUNCTIONS.items()}, **case.params})
    fw = ArduSubFirmware(params, _Link(case.armed), lambda: clock[0], lambda s: None)
    fw.mixer_pwm = lambda ch, now_s: case.mixer_us if fw.armed else PWM_NEUTRAL
    sends = sorted(case.sends, key=lambda s: s.t_ms)
    events = sorted(case.events)
    assert all(s.t_ms % RUN_MS == 0 for s in sends), "commands arrive at the script's run instants"
    assert all(e[0] % RUN_MS == 0 for e in events), "changes happen at the script's run instants"
    out = Flight()
    for k in range(case.duration_ms * 1000 // LOOP_PERIOD_US + 1):
        t_us = k * LOOP_PERIOD_US
        t_s = t_us / 1e6
        clock[0] = t_s
        vehicle.now_us = t_us
        while events and events[0][0] * 1000 == t_us:
            _, name, value = events.pop(0)
            if name == "armed":
                vehicle.armed = fw.link.armed = bool(value)
            else:
                vehicle.set_param(name, value)
                fw.params.values[name] = _f32(value)
        while sends and sends[0].t_ms * 1000 == t_us:
            buf = frame(sends.pop(0))
            vehicle.deliver(buf)
            for m in Parser().feed(buf):
                fw.handle(m, t_s)
        vehicle.main_loop()
        if t_us % (RUN_MS * 1000) == 0:
            out.emulation_reports += [(t_us // 1000, m.value) for m in fw.tick(t_s)
                                      if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "NNT_RX"]
        out.script_pwm[t_us] = vehicle.outputs_us(len(OUTPUTS))
        out.emulation_pwm[t_us] = tuple(fw.pwm_of(ch, t_s) for ch in OUTPUTS)
        out.emulation_driven |= set(fw.lua)
        out.armed[t_us] = vehicle.armed
    out.script_driven = {ch for _, ch, pwm, timeout_ms in vehicle.calls() if timeout_ms > 0}
    out.script_reports = [(t, v) for t, name, v in vehicle.named_floats() if name == "NNT_RX"]
    out.script_error = vehicle.error
    return out


def disagreements(f: Flight) -> list[str]:
    """Where the twins differ, in words (empty: they agree)."""
    out = []
    if f.script_error is not None:
        out.append(f"the script stopped: {f.script_error}")
    diff = [t for t in f.script_pwm if f.script_pwm[t] != f.emulation_pwm[t]]
    if diff:
        t = diff[0]
        out.append(f"outputs differ at {len(diff)} main loops, first at {t / 1000} ms: "
                   f"script {f.script_pwm[t]}, emulation {f.emulation_pwm[t]}")
    if f.script_driven != f.emulation_driven:
        out.append(f"outputs driven: script {sorted(f.script_driven)}, emulation {sorted(f.emulation_driven)}")
    if f.script_reports != f.emulation_reports:
        out.append(f"NNT_RX: script {f.script_reports}, emulation {f.emulation_reports}")
    return out


def expected(case: Case, f: Flight, t_us: int, outputs: dict) -> tuple:
    rest = case.mixer_us if f.armed[t_us] else MOTOR_NEUTRAL_US
    return tuple(outputs.get(ch, rest) for ch in OUTPUTS)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_script_and_emulation_agree(case):
    f = fly(case)
    assert disagreements(f) == []
    # the hand-derived outcome (both twins agree, so the script's side stands for both)
    for t_ms, outputs in case.expect:
        t_us = round(t_ms * 1000)
        assert f.script_pwm[t_us] == expected(case, f, t_us, outputs), f"at {t_ms} ms"
    assert f.script_reports[0] == (REPORT_MS, float(case.applied))


def _case(name: str) -> Case:
    (case,) = [c for c in CASES if c.name.startswith(name)]
    return case


@pytest.mark.parametrize("channels", [(1, 2, 3, 4, 5, 6, 7, 8), (8, 7, 1, 2, 3, 4, 5, 6)])
def test_the_routes_own_command_drives_both_twins_alike(channels):
    """An 8-thruster vehicle, its thrusters in output order or not: output ``c`` shows the PWM of the thruster
    whose ``channel`` is ``c``, ``1500 + 400 u`` (written out by hand)."""
    route = make_route("ardusub-lua", vehicle_with_channels(channels))
    u = np.array([0.5, -0.5, 0.25, -0.25, 0.1, -0.1, 0.75, -0.75])
    pwm = (1700, 1300, 1600, 1400, 1540, 1460, 1800, 1200)
    (m,) = route.command(u, True, 0.0)
    first = dict(zip(channels, pwm))
    case = Case("the route's command", (Send(100, msg=m),), held(100, first, 300), 1)
    f = fly(case)
    assert disagreements(f) == []
    assert f.script_pwm[100_000] == expected(case, f, 100_000, first)
    (n,) = route.neutral(0.0)
    f = fly(Case("the route's neutral", (Send(100, msg=n),), ((100, NEUTRAL8),), 1))
    assert disagreements(f) == [] and f.script_pwm[100_000] == expected(case, f, 100_000, NEUTRAL8)


def test_script_starts_as_on_the_vehicle():
    v = ScriptVehicle(script_text(), {}, FUNCTIONS)
    assert v.error is None and v.texts() == [(6, "thrusters.lua ready")]
    assert {name: v.param(name) for name in SCRIPT_PARAMS} == SCRIPT_PARAMS  # its defaults are the route's
    assert SCRIPT_PARAMS["NNT_FALLBACK"] == 0.0  # neutral after the timeout unless the user says otherwise
    assert v.blocked() == {LUA_COMMAND}  # ArduSub sends no "unsupported" COMMAND_ACK for it
    assert v.rx_config() == (10, 1, [mavlink2.MAVLINK_MSG_ID_COMMAND_LONG])  # 10 queued, COMMAND_LONG only
    stored = ScriptVehicle(script_text(), {"NNT_TIMEOUT": 500.0}, FUNCTIONS)
    assert stored.param("NNT_TIMEOUT") == 500.0  # a value the user saved survives the script's add_param


def test_neutral_hold_is_renewed_every_run_and_the_command_outlasts_the_timeout():
    """What bounds the outputs if the script itself stopped: each override it asks for is short. The command
    (handled at the run at 5 ms) asks for NNT_TIMEOUT + 50 ms, so that the mixer never has the outputs before
    the script's neutral; from the run 300 ms after it, each run renews a 50 ms neutral hold."""
    v = ScriptVehicle(script_text(), {"NNT_CHMASK": 255.0}, FUNCTIONS, armed=True, mixer_us=MIX)
    v.deliver(frame(Send(0)))
    for _ in range(500 * 1000 // LOOP_PERIOD_US):
        v.step()
    calls = v.calls()
    assert [c for c in calls if c[3] == 350] == [(5, ch, pwm, 350) for ch, pwm in DRIVEN8.items()]
    holds = [c for c in calls if c[3] == 50]
    assert len(holds) + 8 == len(calls) and {c[2] for c in holds} == {1500}
    assert sorted((t, ch) for t, ch, _, _ in holds) == [(t, ch) for t in range(305, 501, 5) for ch in DRIVEN8]
    assert v.outputs_us(8) == (1500,) * 8


# ------------------------------------------------------------------ the test can fail

MUTANTS = [  # (what the script had or could have, the case that shows it, what shows)
    (("local fallback = NNT_FALLBACK:get() == 1", "local fallback = true"), "8 outputs; after",
     "outputs differ"),  # hazard 6: handing back to ArduSub's mixer after the timeout
    (("    hold_ms = math.min(hold_ms + GUARD_MS, UINT16_MAX)\n", ""), "NNT_TIMEOUT 301: to the run",
     "outputs differ"),  # the mixer would have the outputs between the override's end and the next run
    (("mavlink:init(MAX_PER_RUN, 1)", "mavlink:init(1, MAX_PER_RUN)"), "two commands", "outputs differ"),
    (("math.tointeger(cmd.param7)", "math.floor(cmd.param7 + 0.5)"), "param7 not an integer", "outputs differ"),
    (("local pair = math.tointeger(params[(k + 1) // 2])", "local pair = 500500"), "a slot's param NaN",
     "outputs differ"),  # all or nothing
    (("if (outputs & ~mask) ~= 0 then", "if false then"), "an output outside NNT_CHMASK", "outputs differ"),
    (("timeout < UINT16_MAX + 1", "timeout < math.huge"), "NNT_TIMEOUT 65536", "outputs differ"),
    (("mask < CHMASK_MAX + 1", "mask < math.huge"), "NNT_CHMASK beyond", "the script stopped"),
    (("    release_all()\n", ""), "disarm, NNT_ARMREQ 1", "outputs differ"),
]


@pytest.mark.parametrize("mutation, name, shows", MUTANTS, ids=[f"{m[1]}: {m[0][1]!r}" for m in MUTANTS])
def test_a_script_that_differs_is_caught(mutation, name, shows):
    old, new = mutation
    text = script_text()
    assert text.count(old) == 1
    problems = disagreements(fly(_case(name), text.replace(old, new)))
    assert any(p.startswith(shows) for p in problems), problems


def test_an_emulation_that_differs_is_caught(monkeypatch):
    def expiry_in_float_seconds(self, ch, now_s):  # what the emulation had: now < set + timeout
        lua = self.lua.get(ch)
        return lua[0] if lua is not None and now_s < lua[1] + lua[2] / 1000.0 else None

    monkeypatch.setattr(ArduSubFirmware, "_lua_pwm", expiry_in_float_seconds)
    problems = disagreements(fly(_case("NNT_TIMEOUT 250 from 35 ms, NNT_FALLBACK 1")))
    assert problems and problems[0].startswith("outputs differ at 1 main loops, first at 285.0 ms")


def test_an_emulation_that_hands_back_to_the_mixer_is_caught(monkeypatch):
    monkeypatch.setattr(ArduSubFirmware, "_lua_pwm", lambda self, ch, now_s: None if now_s >= 0.4 or ch not in
                        self.lua else self.lua[ch][0])
    problems = disagreements(fly(_case("8 outputs; after")))
    assert problems and problems[0].startswith("outputs differ") and "first at 400.0 ms" in problems[0]


# ------------------------------------------------------------------ the stand-in raises where ArduPilot does

@pytest.mark.parametrize("chunk, error", [
    ("SRV_Channels:set_output_pwm_chan_timeout(0, 1500, 65536)", "out of range"),  # uint16 timeout
    ("SRV_Channels:set_output_pwm_chan_timeout(0, 1500, math.huge)", "no integer representation"),
    ("SRV_Channels:set_output_pwm_chan_timeout(0, 1500.5, 10)", "no integer representation"),
    ("SRV_Channels:set_output_pwm_chan_timeout(16, 1500, 10)", "out of range"),  # NUM_SERVO_CHANNELS 16
    ("mavlink:init(10, 1) mavlink:register_rx_msgid(76) mavlink:register_rx_msgid(77)", "no registrations free"),
    ("Parameter('NNT_NONE')", "No parameter: NNT_NONE"),
    ("local mask = math.floor(1e20) return mask >> 1", "no integer representation"),  # Lua 5.3 itself
])
def test_stand_in_raises_where_ardupilot_does(chunk, error):
    v = ScriptVehicle(chunk, {}, FUNCTIONS)
    assert v.error is not None and error in v.error


def test_stand_in_override_lasts_its_main_loops():
    v = ScriptVehicle("SRV_Channels:set_output_pwm_chan_timeout(0, 1700, 300)", {}, FUNCTIONS)
    v.main_loop()
    held = [v.outputs_us(1)[0]]
    for _ in range(120):
        v.step()
        held.append(v.outputs_us(1)[0])
    # ceil(300 ms / 2.5 ms) = 120 loops from t = 0, then the motor's neutral at 300 ms
    assert held == [1700] * 120 + [MOTOR_NEUTRAL_US]
