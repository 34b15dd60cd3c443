"""thrusters.lua, run itself, against its twin in the plant: same inputs, same outputs, timeouts and rejections.

The script (``autopilot/routes/lua/thrusters.lua``) runs unchanged under Lua 5.3 against the stand-in for
ArduPilot's scripting bindings in :mod:`tests.lua_bindings`; its twin is the ``ardusub`` personality's
emulation (:class:`hil_plant.firmware.ardusub.ArduSubFirmware`). Each case of :data:`CASES` feeds both the
same MAVLink frames (COMMAND_LONG MAV_CMD_USER_1 as the route ``ardusub-lua`` sends it, packed and parsed
as on the wire, so both see the same float32 values) on the same clock, and the test compares, at every
main loop of the vehicle (400 Hz), the PWM of outputs 1–12, which outputs the script ever drove, the
NAMED_VALUE_FLOAT ``NNT_RX`` reports, and that the script is still running. Each case also states what the
route's documented semantics give (outputs after the first command, commands applied, how long the
outputs hold): an oracle written by hand, so that the two twins cannot agree on a wrong answer.

Commands arrive at the script's run instants (every 5 ms from boot): the emulation handles a command when
it arrives and the script when it next runs (up to 5 ms later), a latency the emulation does not model.
The script checks no timestamp or sequence number, so there is none to compare; a command addressed to
another system never reaches either twin (ArduPilot's MAVLink routing, the plant's PersonalityLink).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from auv.config import load_vehicle
from auv.wire.mavlink import Parser, mavlink2, new_codec, pack
from autopilot.routes.ardusub_lua import LUA_COMMAND, SCRIPT_PARAMS, pack_channels, script_text
from autopilot.routes.registry import make_route
from hil_plant.firmware.ardusub import ArduSubFirmware
from hil_plant.firmware.params import ParamTable
from tests.lua_bindings import LOOP_PERIOD_US, MOTOR_NEUTRAL_US, ScriptVehicle

OUTPUTS = tuple(range(1, 13))  #: the outputs compared
FUNCTIONS = {**{n: 32 + n for n in range(1, 9)}, **{n: 73 + n for n in range(9, 13)}}
"""SERVOn_FUNCTION: motors 1–8 (33–40) on outputs 1–8, motors 9–12 (82–85) on outputs 9–12."""
RUN_MS = 5  #: the script's period (its RUN_INTERVAL_MS)
REPORT_MS = 1000  #: the first NNT_RX report (1 s after boot)
LAYOUT = pack_channels([1, 2, 3, 4, 5, 6])
PWM = (1700.0, 1300.0, 1900.0, 1100.0, 1500.0, 1501.0)
DRIVEN = dict(zip(range(1, 7), (1700, 1300, 1900, 1100, 1500, 1501)))
NAN, INF = math.nan, math.inf
VEH = load_vehicle("paper")
U = np.array([0.5, -0.5, 0.25, -0.25, 0.1, -0.1])  #: thruster commands (normalised) for the route's own message


@dataclass(frozen=True)
class Send:
    """One COMMAND_LONG at ``t_ms`` from system ``sysid``: ``pwm`` = param1..6, ``layout`` = param7
    (``msg``: a message made elsewhere, sent instead)."""

    t_ms: int
    pwm: tuple = PWM
    layout: float = LAYOUT
    sysid: int = 255
    command: int = LUA_COMMAND
    msg: object = None


@dataclass(frozen=True)
class Case:
    """Inputs (parameters, arming, commands) and the hand-derived outcome.

    ``first``: outputs (µs) just after the first command is handled (outputs not listed: neutral);
    ``applied``: the NNT_RX value at 1 s (commands applied); ``hold_ms``: the last command's outputs
    hold exactly this long, then every output is back to its motor's neutral (checked when set);
    ``disarm_ms``: the vehicle disarms then (at a script run instant).
    """

    name: str
    sends: tuple
    first: dict
    applied: int
    params: dict = field(default_factory=dict)
    armed: bool = True
    hold_ms: float | None = None
    disarm_ms: int | None = None
    duration_ms: int = 1100


def _with(i: int, value: float, base=PWM) -> tuple:
    return tuple(value if j == i else v for j, v in enumerate(base))


CASES = [
    # ---------------------------------------------------------------- the command's values
    Case("normal", (Send(100),), DRIVEN, 1, hold_ms=300),
    Case("out of range: clamped to 1100..1900, rounded half up",
         (Send(100, (2500.0, 500.0, 1900.4, 1099.6, 1500.5, 1499.5)),),
         {1: 1900, 2: 1100, 3: 1900, 4: 1100, 5: 1501, 6: 1500}, 1, hold_ms=300),
    Case("huge finite values clamp", (Send(100, _with(0, 3e38, _with(1, -3e38))),),
         {**DRIVEN, 1: 1900, 2: 1100}, 1),
    Case("NaN slot: unused", (Send(100, _with(1, NAN)),), {k: v for k, v in DRIVEN.items() if k != 2}, 1),
    Case("+inf slot: unused", (Send(100, _with(0, INF)),), {k: v for k, v in DRIVEN.items() if k != 1}, 1),
    Case("-inf slot: unused", (Send(100, _with(3, -INF)),), {k: v for k, v in DRIVEN.items() if k != 4}, 1),
    Case("all slots NaN: applied, drives nothing", (Send(100, (NAN,) * 6),), {}, 1),
    # ---------------------------------------------------------------- the layout (param7)
    Case("layout NaN: rejected", (Send(100, layout=NAN),), {}, 0),
    Case("layout +inf: rejected", (Send(100, layout=INF),), {}, 0),
    Case("layout -inf: rejected", (Send(100, layout=-INF),), {}, 0),
    Case("layout beyond 2^63: rejected", (Send(100, layout=1e20),), {}, 0),
    Case("layout beyond 24 bits: rejected", (Send(100, layout=float(1 << 24)),), {}, 0),
    Case("layout negative: rejected", (Send(100, layout=-1.0),), {}, 0),
    Case("layout not an integer: rejected", (Send(100, layout=LAYOUT + 0.5),), {}, 0),
    Case("two slots on one output: the later slot wins", (Send(100, layout=pack_channels([1, 1, 2, 3, 4, 5])),),
         {1: 1300, 2: 1900, 3: 1100, 4: 1500, 5: 1501}, 1),
    Case("slot on an output outside NNT_CHMASK: skipped", (Send(100, layout=pack_channels([9, 2, 3, 4, 5, 6])),),
         {k: v for k, v in DRIVEN.items() if k != 1}, 1),
    Case("NNT_CHMASK without output 1", (Send(100),), {k: v for k, v in DRIVEN.items() if k != 1}, 1,
         params={"NNT_CHMASK": float(0b111110)}),
    Case("NNT_CHMASK 16 outputs, slots on outputs 7..12",
         (Send(100, layout=pack_channels([7, 8, 9, 10, 11, 12])),), dict(zip(range(7, 13), DRIVEN.values())), 1,
         params={"NNT_CHMASK": 65535.0}),
    Case("NNT_CHMASK beyond 2^63: rejected", (Send(100),), {}, 0, params={"NNT_CHMASK": 1e20}),
    # ---------------------------------------------------------------- who may command
    Case("another command (MAV_CMD_USER_2): ignored", (Send(100, command=LUA_COMMAND + 1),), {}, 0),
    Case("another system: rejected", (Send(100, sysid=42),), {}, 0),
    Case("NNT_SYSID 42, from 42", (Send(100, sysid=42),), DRIVEN, 1, params={"NNT_SYSID": 42.0}),
    Case("NNT_SYSID not an integer: nobody", (Send(100),), {}, 0, params={"NNT_SYSID": 255.5}),
    Case("NNT_ENABLE 0: rejected", (Send(100),), {}, 0, params={"NNT_ENABLE": 0.0}),
    Case("disarmed, NNT_ARMREQ 1: rejected", (Send(100),), {}, 0, armed=False),
    Case("disarmed, NNT_ARMREQ 0: applied", (Send(100),), DRIVEN, 1, armed=False, params={"NNT_ARMREQ": 0.0}),
    # ---------------------------------------------------------------- the timeout
    Case("NNT_TIMEOUT 0: rejected", (Send(100),), {}, 0, params={"NNT_TIMEOUT": 0.0}),
    Case("NNT_TIMEOUT 0.5 (floors to 0): rejected", (Send(100),), {}, 0, params={"NNT_TIMEOUT": 0.5}),
    Case("NNT_TIMEOUT 1.5: one main loop", (Send(100),), DRIVEN, 1, params={"NNT_TIMEOUT": 1.5}, hold_ms=2.5),
    Case("NNT_TIMEOUT 301: to the next main loop", (Send(100),), DRIVEN, 1, params={"NNT_TIMEOUT": 301.0},
         hold_ms=302.5),
    Case("NNT_TIMEOUT 250 from 35 ms: ends at 285 ms (0.035 + 0.25 > 0.285 in float s)", (Send(35),), DRIVEN, 1,
         params={"NNT_TIMEOUT": 250.0}, hold_ms=250),
    Case("NNT_TIMEOUT 65535: the longest", (Send(100),), DRIVEN, 1, params={"NNT_TIMEOUT": 65535.0}),
    Case("NNT_TIMEOUT 65536: rejected", (Send(100),), {}, 0, params={"NNT_TIMEOUT": 65536.0}),
    Case("a stream, then silence: the last command holds NNT_TIMEOUT",
         tuple(Send(t, _with(0, 1600.0 + t)) for t in range(100, 300, 20)), DRIVEN, 10, hold_ms=300),
    Case("two commands in one script period: the newer wins", (Send(100), Send(100, _with(0, 1200.0))),
         {**DRIVEN, 1: 1200}, 2),
    Case("disarm, NNT_ARMREQ 1: neutral at once, later commands rejected",
         tuple(Send(t) for t in range(100, 300, 20)), DRIVEN, 6, disarm_ms=205),
    Case("disarm, NNT_ARMREQ 0: drives on", tuple(Send(t) for t in range(100, 300, 20)), DRIVEN, 10,
         params={"NNT_ARMREQ": 0.0}, disarm_ms=205, hold_ms=300),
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


def frame(s: Send) -> bytes:
    m = s.msg or mavlink2.MAVLink_command_long_message(1, 1, s.command, 0, *s.pwm, s.layout)
    return pack(new_codec(s.sysid, 191), m)


def fly(case: Case, script: str | None = None) -> Flight:
    """Run ``case`` on the script (``script``: its text, default the shipped one) and on the emulation."""
    nnt = {k: v for k, v in case.params.items() if k.startswith("NNT_")}
    vehicle = ScriptVehicle(script if script is not None else script_text(), nnt, FUNCTIONS, armed=case.armed)
    clock = [0.0]
    params = ParamTable("ardusub", {"SCR_ENABLE": 1.0, **{f"SERVO{n}_FUNCTION": float(f)
                                                           for n, f in FUNCTIONS.items()}, **case.params})
    fw = ArduSubFirmware(params, _Link(case.armed), lambda: clock[0], lambda s: None)
    sends = sorted(case.sends, key=lambda s: s.t_ms)
    assert all(s.t_ms % RUN_MS == 0 for s in sends), "commands arrive at the script's run instants"
    out = Flight()
    for k in range(case.duration_ms * 1000 // LOOP_PERIOD_US + 1):
        t_us = k * LOOP_PERIOD_US
        t_s = t_us / 1e6
        clock[0] = t_s
        vehicle.now_us = t_us
        if case.disarm_ms is not None and t_us == case.disarm_ms * 1000:
            vehicle.armed = fw.link.armed = False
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


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_script_and_emulation_agree(case):
    f = fly(case)
    assert disagreements(f) == []
    # the hand-derived outcome (both twins agree, so the script's side stands for both)
    t0 = min(s.t_ms for s in case.sends) * 1000
    expected = tuple(case.first.get(ch, MOTOR_NEUTRAL_US) for ch in OUTPUTS)
    assert f.script_pwm[t0] == expected
    assert f.script_reports[0] == (REPORT_MS, float(case.applied))
    if case.hold_ms is not None:  # the last command's outputs hold hold_ms, then every output is its motor's
        t_last = max(s.t_ms for s in case.sends) * 1000
        end = t_last + round(case.hold_ms * 1000)
        assert f.script_pwm[end - LOOP_PERIOD_US] == f.script_pwm[t_last]
        assert f.script_pwm[end] == (MOTOR_NEUTRAL_US,) * len(OUTPUTS)
    if case.disarm_ms is not None and case.params.get("NNT_ARMREQ", 1.0) == 1:
        assert all(v == (MOTOR_NEUTRAL_US,) * len(OUTPUTS) for t, v in f.script_pwm.items()
                   if t >= case.disarm_ms * 1000)


def _case(name: str) -> Case:
    (case,) = [c for c in CASES if c.name.startswith(name)]
    return case


def test_the_routes_own_command_drives_both_twins_alike():
    route = make_route("ardusub-lua", VEH)
    (m,) = route.command(U, True, 0.0)
    first = dict(zip(route.channels, (int(v) for v in route.pwm_of(U, True))))
    case = Case("the route's command", (Send(100, msg=m),), first, 1, hold_ms=300)
    f = fly(case)
    assert disagreements(f) == []
    assert f.script_pwm[100_000] == tuple(first.get(ch, MOTOR_NEUTRAL_US) for ch in OUTPUTS)
    assert set(first.values()) != {MOTOR_NEUTRAL_US}  # the command moves the thrusters


def test_script_starts_as_on_the_vehicle():
    v = ScriptVehicle(script_text(), {}, FUNCTIONS)
    assert v.error is None and v.texts() == [(6, "thrusters.lua ready")]
    assert {name: v.param(name) for name in SCRIPT_PARAMS} == SCRIPT_PARAMS  # its defaults are the route's
    assert v.blocked() == {LUA_COMMAND}  # ArduSub sends no "unsupported" COMMAND_ACK for it
    assert v.rx_config() == (10, 1, [mavlink2.MAVLINK_MSG_ID_COMMAND_LONG])  # 10 queued, COMMAND_LONG only
    stored = ScriptVehicle(script_text(), {"NNT_TIMEOUT": 500.0}, FUNCTIONS)
    assert stored.param("NNT_TIMEOUT") == 500.0  # a value the user saved survives the script's add_param


# ------------------------------------------------------------------ the test can fail

MUTANTS = [  # (what the script had or could have, the case that shows it, what shows)
    (("if finite(pwm) then", "if pwm == pwm then"), "+inf slot", "outputs differ"),
    (("if finite(pwm) then", "if pwm == pwm then"), "-inf slot", "outputs differ"),
    (("mavlink:init(MAX_PER_RUN, 1)", "mavlink:init(1, MAX_PER_RUN)"), "two commands", "outputs differ"),
    (("math.tointeger(cmd.param7)", "math.floor(cmd.param7 + 0.5)"), "layout not an integer", "outputs differ"),
    (("timeout < UINT16_MAX + 1", "timeout < math.huge"), "NNT_TIMEOUT 65536", "the script stopped"),
    (("mask < CHMASK_MAX + 1", "mask < math.huge"), "NNT_CHMASK beyond", "the script stopped"),
    (("    release()\n", ""), "disarm, NNT_ARMREQ 1", "outputs differ"),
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
    problems = disagreements(fly(_case("NNT_TIMEOUT 250")))
    assert problems and problems[0].startswith("outputs differ at 1 main loops, first at 285.0 ms")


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
