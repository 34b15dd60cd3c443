"""A stand-in for the ArduPilot scripting bindings that ``thrusters.lua`` calls, to run the script itself.

The script runs unchanged under Lua 5.3 (the version ArduPilot embeds) through ``lupa``. The stand-in is
modelled on ArduPilot's scripting sources (``libraries/AP_Scripting``: ``generator/description/bindings.desc``,
``lua_bindings.cpp``, ``docs/docs.lua``, ``modules/MAVLink/mavlink_msgs.lua``, and ``SRV_Channel.cpp``), as
much of them as the script uses:

* ``param:add_table(key, prefix, n)``, ``param:add_param(key, i, name, default)``: the parameter is created
  with its default unless a stored value exists (a value the user set survives a reboot); values are
  ``float`` (AP_Float: rounded to float32). ``Parameter(name)`` raises "No parameter: NAME" for an unknown
  name, ``Parameter:get()`` returns the value.
* ``arming:is_armed()``; ``millis()`` is a boxed uint32 (``:tofloat()``, ``:toint()``).
* ``gcs:send_text(severity, text)`` (severity 0..7), ``gcs:send_named_float(name, value)``.
* ``mavlink:init(queue_len, num_msgids)``: the binding's argument order (``lua_mavlink_init``: the receive
  queue's depth first, then how many message ids may be registered, each 0..25);
  ``mavlink:register_rx_msgid(id)`` raises "no registrations free" past ``num_msgids``;
  ``mavlink:block_command(id)``; ``mavlink:receive_chan()`` pops the oldest queued message as the
  ``mavlink_message_t`` string (ArduSub 4.5 layout, 291 bytes: :func:`message_struct`), its channel and a
  boxed receive time. A message that finds the queue full is dropped (``ObjectBuffer::push``).
* ``SRV_Channels:set_output_pwm_chan_timeout(chan, pwm, timeout_ms)``: ``chan`` 0..NUM_SERVO_CHANNELS−1,
  ``pwm`` and ``timeout_ms`` uint16 (the generated binding's ``get_uint16_t``: an integer, else "number has
  no integer representation", in 0..65535, else "out of range"; either error stops the script). The
  override lasts ``ceil(timeout_ms · 1000 / loop_period_us)`` main-loop calls of ``SRV_Channels::calc_pwm()``
  (:meth:`ScriptVehicle.main_loop`); then the output's function writes it again.
* ``require("MAVLink/mavlink_msgs")``: the decoder module the user copies to the SD card, reduced to what
  the script uses (``get_msgid``, ``decode`` of the 4.5 layout with COMMAND_LONG's fields in wire order,
  from the MAVLink definitions).

Only the motor functions are modelled as an output's own function (SERVOn_FUNCTION 33–40 and 82–85,
ArduSub's AP_Motors6DOF): 1500 µs while disarmed; armed, ``mixer_us`` (default 1500 µs: MANUAL without
pilot input; another value stands for a mode that thrusts on its own, e.g. DEPTH_HOLD holding against
buoyancy). Asking for the output of any other function raises, so a test cannot compare what the stand-in
does not know. The script is
scheduled as ArduPilot does: the chunk runs once, then the function it returns after the delay it
returns (ms); an error stops the script for good (:attr:`ScriptVehicle.error`).
"""
from __future__ import annotations

import struct

import lupa.lua53 as lupa

__all__ = ["ScriptVehicle", "message_struct", "LOOP_PERIOD_US", "MOTOR_FUNCTIONS", "MOTOR_NEUTRAL_US"]

LOOP_PERIOD_US = 2500  #: ArduSub's main loop, 400 Hz (SCHED_LOOP_RATE)
NUM_SERVO_CHANNELS = 16
MOTOR_FUNCTIONS = frozenset([*range(33, 41), *range(82, 86)])  #: k_motor1..8, k_motor9..12
MOTOR_NEUTRAL_US = 1500  #: AP_Motors6DOF's output with no thrust demanded (and while disarmed)
MAVLINK_MESSAGE_T_LEN = 291  #: sizeof(mavlink_message_t), 1-byte sysid, MAVLINK_MAX_PAYLOAD_LEN 255

_BINDINGS = r"""
local sim = {now_ms = 0, armed = false, stored = {}, params = {}, tables = {}, texts = {}, named = {},
             blocked = {}, rx = nil, overrides = {}, calls = {}}
_sim = sim

local function f32(v) return (string.unpack("<f", string.pack("<f", v))) end

-- lua_bindings' get_integer(): luaL_checkinteger then a range check (luaL_argerror "out of range")
local function get_integer(v, lo, hi)
  if math.type(v) == nil then error("bad argument (number expected, got " .. type(v) .. ")", 3) end
  local i = math.tointeger(v)
  if i == nil then error("bad argument (number has no integer representation)", 3) end
  if i < lo or i > hi then error("bad argument (out of range)", 3) end
  return i
end
sim.get_integer = get_integer

-- ------------------------------------------------------------------ parameters
param = {}
function param:add_table(key, prefix, n)
  key = get_integer(key, 0, 200); n = get_integer(n, 1, 63)
  if sim.tables[key] ~= nil then return sim.tables[key].prefix == prefix end
  sim.tables[key] = {prefix = prefix, n = n}
  return true
end
function param:add_param(key, idx, name, default)
  key = get_integer(key, 0, 200); idx = get_integer(idx, 1, 63)
  local t = sim.tables[key]
  if t == nil or idx > t.n then return false end
  local full = t.prefix .. name
  local stored = sim.stored[full]
  if stored ~= nil then sim.params[full] = f32(stored) else sim.params[full] = f32(default) end
  return true
end
function param:get(name) return sim.params[name] end

local Parameter_mt = {__index = {}}
function Parameter_mt.__index:get() return sim.params[self.name] end
function Parameter(name)
  if sim.params[name] == nil then error("No parameter: " .. tostring(name), 2) end
  return setmetatable({name = name}, Parameter_mt)
end

-- ------------------------------------------------------------------ vehicle, time, GCS
arming = {}
function arming:is_armed() return sim.armed end

local uint32_mt = {__index = {}}
function uint32_mt.__index:tofloat() return self.v + 0.0 end
function uint32_mt.__index:toint() return self.v end
function millis() return setmetatable({v = sim.now_ms & 0xFFFFFFFF}, uint32_mt) end

gcs = {}
function gcs:send_text(severity, text)
  severity = get_integer(severity, 0, 7)
  sim.texts[#sim.texts + 1] = {t_ms = sim.now_ms, severity = severity, text = text}
end
function gcs:send_named_float(name, value)
  if math.type(value) == nil then error("bad argument (number expected)", 2) end
  sim.named[#sim.named + 1] = {t_ms = sim.now_ms, name = name, value = f32(value)}
end

-- ------------------------------------------------------------------ MAVLink receive
mavlink = {}
function mavlink:init(queue_len, num_msgids)
  queue_len = get_integer(queue_len, 0, 25); num_msgids = get_integer(num_msgids, 0, 25)
  if sim.rx == nil then sim.rx = {queue_len = queue_len, num_msgids = num_msgids, ids = {}, queue = {}} end
end
function mavlink:register_rx_msgid(id)
  id = get_integer(id, 0, (1 << 24) - 1)
  if sim.rx == nil then error("no registrations free", 2) end
  for _, v in ipairs(sim.rx.ids) do if v == id then return false end end
  if #sim.rx.ids >= sim.rx.num_msgids then error("no registrations free", 2) end
  sim.rx.ids[#sim.rx.ids + 1] = id
  return true
end
function mavlink:block_command(id)
  sim.blocked[get_integer(id, 0, 65535)] = true
  return true
end
function mavlink:receive_chan()
  if sim.rx == nil then error("RX not initialized", 2) end
  local item = table.remove(sim.rx.queue, 1)
  if item == nil then return end
  return item.msg, item.chan, setmetatable({v = item.t_ms & 0xFFFFFFFF}, uint32_mt)
end
-- AP_Scripting::handle_message(): a registered id is queued unless the queue is full
function sim.deliver(msg, msgid, chan)
  if sim.rx == nil then return false end
  for _, v in ipairs(sim.rx.ids) do
    if v == msgid then
      if #sim.rx.queue >= sim.rx.queue_len then return false end
      sim.rx.queue[#sim.rx.queue + 1] = {msg = msg, chan = chan, t_ms = sim.now_ms}
      return true
    end
  end
  return false
end

-- ------------------------------------------------------------------ outputs
SRV_Channels = {}
function SRV_Channels:set_output_pwm_chan_timeout(chan, pwm, timeout_ms)
  chan = get_integer(chan, 0, sim.num_servo_channels - 1)
  pwm = get_integer(pwm, 0, 65535)
  timeout_ms = get_integer(timeout_ms, 0, 65535)
  local loops = (timeout_ms * 1000 + sim.loop_period_us - 1) // sim.loop_period_us
  sim.overrides[chan] = {pwm = pwm, loops = math.min(loops, 65535), active = true}
  sim.calls[#sim.calls + 1] = {t_ms = sim.now_ms, chan = chan, pwm = pwm, timeout_ms = timeout_ms}
end
-- SRV_Channels::calc_pwm(), once a main loop: an override holds while its loop count lasts
function sim.calc_pwm()
  for _, o in pairs(sim.overrides) do
    if o.loops == 0 then o.active = false else o.active = true; o.loops = o.loops - 1 end
  end
end
-- the overrides in force on outputs 1..n (false: none), in one call
function sim.overrides_of(n)
  local out = {}
  for chan = 0, n - 1 do
    local o = sim.overrides[chan]
    out[chan + 1] = o ~= nil and o.active and o.pwm
  end
  return table.unpack(out, 1, n)
end

-- ------------------------------------------------------------------ the MAVLink decoder module
local COMMAND_LONG = {id = 76, fields = {
  {"param1", "<f"}, {"param2", "<f"}, {"param3", "<f"}, {"param4", "<f"}, {"param5", "<f"},
  {"param6", "<f"}, {"param7", "<f"}, {"command", "<I2"}, {"target_system", "<B"},
  {"target_component", "<B"}, {"confirmation", "<B"}}}
local known = {COMMAND_LONG = COMMAND_LONG}
package.preload["MAVLink/mavlink_msgs"] = function()
  local M = {}
  function M.get_msgid(name)
    local m = known[name]
    if m == nil then error("Unknown MAVLink message " .. name) end
    return m.id
  end
  function M.decode(message, msg_map)
    local r = {}
    local magic = string.unpack("<B", message, 3)
    if magic == 0xFE then r.protocol_version = 1
    elseif magic == 0xFD then r.protocol_version = 2
    else error("Invalid magic byte") end
    r.payload_length = string.unpack("<B", message, 4)
    r.incompat_flags, r.compat_flags = string.unpack("<BB", message, 5)
    r.seq, r.sysid, r.compid = string.unpack("<BBB", message, 7)
    r.msgid = string.unpack("<I3", message, 10)
    local def = known[msg_map[r.msgid]]  -- the real module requires "MAVLink/mavlink_msg_" .. msg_map[id]
    if def == nil then error("module 'MAVLink/mavlink_msg_" .. tostring(msg_map[r.msgid]) .. "' not found") end
    local offset = 13
    for _, f in ipairs(def.fields) do r[f[1]], offset = string.unpack(f[2], message, offset) end
    return r
  end
  return M
end

-- ------------------------------------------------------------------ the scheduler
-- run one callback as lua_scripts::run_next_script() does: an error ends the script
function sim.run(fn)
  local ok, next_fn, delay = pcall(fn)
  if not ok then return false, tostring(next_fn), nil end
  if next_fn == nil then return true, nil, nil end
  if type(next_fn) ~= "function" or math.type(delay) == nil then
    return false, "script returned a bad callback or delay", nil
  end
  return true, next_fn, delay
end
"""


def message_struct(frame: bytes) -> bytes:
    """The ``mavlink_message_t`` of a MAVLink 2 frame, as ``mavlink:receive_chan()`` hands it to a script.

    Parameters
    ----------
    frame : bytes
        One MAVLink 2 frame as on the wire (``0xFD``, len, incompat, compat, seq, sysid, compid, msgid (3),
        the payload without its trailing zeros, the CRC).

    Returns
    -------
    bytes
        291 bytes: checksum (uint16), magic, len, incompat and compat flags, seq, sysid, compid, msgid (3),
        the payload zero-filled to 264 bytes (as the parser leaves it), ``ck`` (2) and the signature (13).
    """
    if frame[0] != 0xFD or frame[2] != 0:
        raise ValueError("an unsigned MAVLink 2 frame expected")
    n = frame[1]
    crc = frame[10 + n:12 + n]
    out = crc + frame[:10] + frame[10:10 + n].ljust(264, b"\0") + crc + bytes(13)
    assert len(out) == MAVLINK_MESSAGE_T_LEN
    return out


class ScriptVehicle:
    """A vehicle that runs one script with the stand-in bindings, on a simulated clock.

    Parameters
    ----------
    script : str
        The script's text (run unchanged).
    stored_params : dict
        Parameter values stored on the vehicle (``add_param`` keeps them instead of its default).
    functions : dict
        SERVOn_FUNCTION by output ``n`` (1-based) for every output whose value a test reads.
    armed : bool
        ``arming:is_armed()``.
    mixer_us : int
        What ArduSub's mixer puts on the motor outputs while armed (µs).

    Notes
    -----
    Each main loop (:meth:`main_loop`, every :data:`LOOP_PERIOD_US`) runs the script's callback if it is
    due, then ``calc_pwm()``: a script that sets an output in a loop's time slot drives it from that loop.
    """

    def __init__(self, script: str, stored_params: dict[str, float], functions: dict[int, int],
                 armed: bool = False, mixer_us: int = MOTOR_NEUTRAL_US):
        self.lua = lupa.LuaRuntime(unpack_returned_tuples=True)
        self.lua.execute(_BINDINGS)
        self.sim = self.lua.globals()._sim
        self.sim.num_servo_channels = NUM_SERVO_CHANNELS
        self.sim.loop_period_us = LOOP_PERIOD_US
        for name, value in stored_params.items():
            self.sim.stored[name] = float(value)
        self.functions = dict(functions)
        self.mixer_us = int(mixer_us)
        self.armed = armed
        self.now_us = 0
        self.error: str | None = None
        chunk = self.lua.globals().load(script, "@thrusters.lua", "t")
        if chunk is None:
            raise SyntaxError("thrusters.lua does not compile")
        self._next_fn, self._next_ms = None, None
        self._run(chunk)

    # ------------------------------------------------------------ the vehicle's side

    @property
    def armed(self) -> bool:
        return bool(self.sim.armed)

    @armed.setter
    def armed(self, value: bool) -> None:
        self.sim.armed = bool(value)

    @property
    def now_ms(self) -> int:
        return self.now_us // 1000

    def deliver(self, frame: bytes, chan: int = 0) -> bool:
        """A MAVLink 2 frame arrives on channel ``chan``: queued for the script if its id is registered and
        the queue has room (False: not queued)."""
        msgid = int.from_bytes(frame[7:10], "little")
        return bool(self.sim.deliver(message_struct(frame), msgid, chan))

    def main_loop(self) -> None:
        """One main loop at :attr:`now_us`: the script if due, then ``SRV_Channels::calc_pwm()``."""
        self.sim.now_ms = self.now_ms
        if self._next_fn is not None and self.now_ms >= self._next_ms:
            self._run(self._next_fn)
        self.sim.calc_pwm()

    def step(self) -> None:
        """Advance the clock by one main loop and run it."""
        self.now_us += LOOP_PERIOD_US
        self.main_loop()

    def outputs_us(self, n: int) -> tuple[int, ...]:
        """The PWM (µs) on outputs 1..``n``: the script's override while it holds, else the output function's."""
        out = self.sim.overrides_of(n)
        out = out if isinstance(out, tuple) else (out,)
        return tuple(int(o) if o is not False else self._function_us(ch) for ch, o in enumerate(out, 1))

    def _function_us(self, ch: int) -> int:
        f = self.functions[ch]
        if f not in MOTOR_FUNCTIONS:
            raise NotImplementedError(f"SERVO{ch}_FUNCTION {f}: only the motor functions are modelled")
        return self.mixer_us if self.armed else MOTOR_NEUTRAL_US

    # ------------------------------------------------------------ what the script did

    def param(self, name: str) -> float | None:
        return self.sim.params[name]

    def set_param(self, name: str, value: float) -> None:
        """The user sets an existing parameter (as from a ground station; float32 as AP_Float stores it)."""
        if self.sim.params[name] is None:
            raise KeyError(name)
        self.sim.params[name] = struct.unpack("<f", struct.pack("<f", float(value)))[0]

    def named_floats(self) -> list[tuple[int, str, float]]:
        """``gcs:send_named_float`` calls: (time ms, name, value)."""
        return [(int(r.t_ms), str(r.name), float(r.value)) for r in self.sim.named.values()]

    def texts(self) -> list[tuple[int, str]]:
        return [(int(r.severity), str(r.text)) for r in self.sim.texts.values()]

    def calls(self) -> list[tuple[int, int, int, int]]:
        """``set_output_pwm_chan_timeout`` calls: (time ms, output 1-based, pwm µs, timeout ms)."""
        return [(int(c.t_ms), int(c.chan) + 1, int(c.pwm), int(c.timeout_ms)) for c in self.sim.calls.values()]

    def blocked(self) -> set[int]:
        return {int(k) for k in self.sim.blocked.keys()}

    def rx_config(self) -> tuple[int, int, list[int]]:
        """``mavlink:init`` and registrations: (queue length, id slots, registered ids)."""
        rx = self.sim.rx
        return int(rx.queue_len), int(rx.num_msgids), [int(v) for v in rx.ids.values()]

    # ------------------------------------------------------------ scheduling

    def _run(self, fn) -> None:
        self.sim.now_ms = self.now_ms
        ok, next_fn, delay = self.sim.run(fn)
        if not ok:
            self.error = str(next_fn)
            self._next_fn = None
            return
        if next_fn is None:
            self._next_fn = None
            return
        self._next_fn, self._next_ms = next_fn, self.now_ms + int(delay)
