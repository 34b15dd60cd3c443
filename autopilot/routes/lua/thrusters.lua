-- thrusters.lua: the vehicle side of nnauv-autopilot's output route "ardusub-lua".
--
-- Install (ArduSub 4.5+ with scripting):
--   1. SCR_ENABLE = 1, reboot.
--   2. Copy this file to APM/scripts/ on the autopilot's SD card, and the MAVLink
--      decoder modules of your firmware version (ardupilot/libraries/AP_Scripting/
--      modules/MAVLink/mavlink_msgs.lua and mavlink_msg_COMMAND_LONG.lua) to
--      APM/scripts/modules/MAVLink/. Reboot: the NNT_* parameters appear.
--   3. NNT_SYSID = the autopilot's --system-id, NNT_CHMASK = bitmask of the thruster
--      outputs (bit 0 = output 1), NNT_TIMEOUT = output timeout (ms), NNT_FALLBACK = 0.
--
-- Message (one per control period, not acknowledged): COMMAND_LONG with
--   command = MAV_CMD_USER_2 (31011; MAV_CMD_USER_1, the older layout, is ignored)
--   param7 = the outputs driven, a bitmask (bit c-1 = output c), 1..65535; its set bits
--            in ascending output order are slots 1..n, n <= 12
--   param1..param6 = two slots each: param_k = 1000 * (pwm_(2k-1) - 1000) + (pwm_(2k) - 1000),
--            an integer 0..999999 (500500: two slots at 1500 us)
--
-- A command is applied whole or not at all: it is used only if it comes from system
-- NNT_SYSID, NNT_ENABLE = 1, the vehicle is armed (when NNT_ARMREQ = 1), NNT_TIMEOUT is
-- 1..65535 ms, NNT_CHMASK 0..65535, param7 an integer 1..65535 naming at most 12 outputs,
-- all in NNT_CHMASK, and every param that carries a slot an integer 0..999999. Each slot's
-- PWM (1000 + its three digits) is clamped to 1100..1900 us and drives its output with
-- set_output_pwm_chan_timeout(ch - 1, pwm, t).
--
-- When the commands stop, each output holds its last command until the first run at
-- least NNT_TIMEOUT ms after it, then:
--   NNT_FALLBACK = 0 (default): the script holds it at neutral (1500 us), renewing the
--     hold every run, until the next command, a disarm (NNT_ARMREQ = 1) or NNT_ENABLE ~= 1.
--     The command's own override lasts NNT_TIMEOUT + GUARD_MS, so that ArduSub's mixer
--     never gets the output in between; in STABILIZE or DEPTH_HOLD it would thrust.
--   NNT_FALLBACK = 1: the output returns to its own function (SERVOn_FUNCTION; the motor
--     functions: ArduSub's mixer): the override lasts NNT_TIMEOUT.
-- With NNT_ARMREQ = 1 a disarm releases every output at the next run (5 ms; back to its
-- function, which for a motor is neutral while disarmed), and so does NNT_ENABLE ~= 1.
-- Once a second the script sends NAMED_VALUE_FLOAT "NNT_RX" = commands applied.
--
-- Every check comes before the arithmetic it guards: in Lua a number without an
-- integer representation in a shift, or an argument outside the binding's uint16,
-- is an error, and an error stops the script until the next reboot (its overrides then
-- end within GUARD_MS or NEUTRAL_HOLD_MS and the outputs return to their functions).
--
-- The same semantics are emulated by hil_plant/firmware/ardusub.py (personality ardusub),
-- tests/test_lua_script.py runs this script against it,
-- and checked by autopilot check --output ardusub-lua.

local mavlink_msgs = require("MAVLink/mavlink_msgs")

local COMMAND_LONG_ID = mavlink_msgs.get_msgid("COMMAND_LONG")
local msg_map = {}
msg_map[COMMAND_LONG_ID] = "COMMAND_LONG"

local MAV_CMD_USER_2 = 31011
local PWM_MIN = 1100
local PWM_MAX = 1900
local PWM_NEUTRAL = 1500
local UINT16_MAX = 65535 -- the binding's limit for the timeout (ms)
local CHMASK_MAX = 0xFFFF -- 16 outputs
local MAX_SLOTS = 12 -- six params of two slots
local PAIR_MAX = 999999
local NUM_OUTPUTS = 16
local RUN_INTERVAL_MS = 5
local MAX_PER_RUN = 10
local GUARD_MS = 50 -- NNT_FALLBACK 0: a command's override outlasts NNT_TIMEOUT by this
local NEUTRAL_HOLD_MS = 50 -- each neutral hold lasts this long; renewed every run

-- parameters (defaults as SCRIPT_PARAMS in autopilot/routes/ardusub_lua.py)
local PARAM_TABLE_KEY = 87
assert(param:add_table(PARAM_TABLE_KEY, "NNT_", 6), "thrusters.lua: could not add the NNT_ parameter table")
assert(param:add_param(PARAM_TABLE_KEY, 1, "ENABLE", 1), "thrusters.lua: NNT_ENABLE")
assert(param:add_param(PARAM_TABLE_KEY, 2, "TIMEOUT", 300), "thrusters.lua: NNT_TIMEOUT")
assert(param:add_param(PARAM_TABLE_KEY, 3, "SYSID", 255), "thrusters.lua: NNT_SYSID")
assert(param:add_param(PARAM_TABLE_KEY, 4, "CHMASK", 63), "thrusters.lua: NNT_CHMASK")
assert(param:add_param(PARAM_TABLE_KEY, 5, "ARMREQ", 1), "thrusters.lua: NNT_ARMREQ")
assert(param:add_param(PARAM_TABLE_KEY, 6, "FALLBACK", 0), "thrusters.lua: NNT_FALLBACK")

local NNT_ENABLE = Parameter("NNT_ENABLE")
local NNT_TIMEOUT = Parameter("NNT_TIMEOUT")
local NNT_SYSID = Parameter("NNT_SYSID")
local NNT_CHMASK = Parameter("NNT_CHMASK")
local NNT_ARMREQ = Parameter("NNT_ARMREQ")
local NNT_FALLBACK = Parameter("NNT_FALLBACK")

mavlink:init(MAX_PER_RUN, 1) -- (queue length, number of message ids): the binding's order
mavlink:register_rx_msgid(COMMAND_LONG_ID)
mavlink:block_command(MAV_CMD_USER_2) -- ours: no "unsupported" ack from the firmware

local applied = 0
local last_report_ms = 0
local held = {} -- output (1-based) -> time (ms) of the command that last drove it, since its release

local function timeout_ok(timeout)
  return timeout >= 1 and timeout < UINT16_MAX + 1
end

-- the command's slots as {output, pwm}, or nil: the whole command is refused
local function slots_of(cmd, mask)
  local outputs = math.tointeger(cmd.param7) -- nil for NaN, +-inf and a fraction
  if outputs == nil or outputs < 1 or outputs > CHMASK_MAX then
    return nil
  end
  if (outputs & ~mask) ~= 0 then -- an output outside NNT_CHMASK
    return nil
  end
  local params = {cmd.param1, cmd.param2, cmd.param3, cmd.param4, cmd.param5, cmd.param6}
  local slots = {}
  for ch = 1, NUM_OUTPUTS do
    if ((outputs >> (ch - 1)) & 1) == 1 then
      local k = #slots + 1
      if k > MAX_SLOTS then
        return nil
      end
      local pair = math.tointeger(params[(k + 1) // 2])
      if pair == nil or pair < 0 or pair > PAIR_MAX then
        return nil
      end
      local offset = pair % 1000
      if k % 2 == 1 then
        offset = pair // 1000
      end
      slots[k] = {ch, math.max(PWM_MIN, math.min(PWM_MAX, 1000 + offset))}
    end
  end
  return slots
end

local function apply(cmd, now_ms)
  if NNT_ENABLE:get() ~= 1 then
    return
  end
  if cmd.sysid ~= NNT_SYSID:get() then
    return
  end
  if NNT_ARMREQ:get() == 1 and not arming:is_armed() then
    return
  end
  local timeout = NNT_TIMEOUT:get()
  local mask = NNT_CHMASK:get()
  if not (timeout_ok(timeout) and mask >= 0 and mask < CHMASK_MAX + 1) then
    return
  end
  local slots = slots_of(cmd, math.floor(mask))
  if slots == nil then
    return
  end
  local hold_ms = math.floor(timeout)
  if NNT_FALLBACK:get() ~= 1 then
    hold_ms = math.min(hold_ms + GUARD_MS, UINT16_MAX)
  end
  for _, slot in ipairs(slots) do
    SRV_Channels:set_output_pwm_chan_timeout(slot[1] - 1, slot[2], hold_ms)
    held[slot[1]] = now_ms
  end
  applied = applied + 1
end

-- a timeout of 0 ends the override at the next main loop; neutral for the one loop in between
local function release(ch)
  SRV_Channels:set_output_pwm_chan_timeout(ch - 1, PWM_NEUTRAL, 0)
  held[ch] = nil
end

local function release_all()
  for ch in pairs(held) do
    release(ch)
  end
end

-- outputs whose last command is NNT_TIMEOUT old: neutral, or back to their function with NNT_FALLBACK 1
local function expire(now_ms)
  local timeout = NNT_TIMEOUT:get()
  local ok = timeout_ok(timeout) -- a timeout the script refuses: every output is stale
  local fallback = NNT_FALLBACK:get() == 1
  for ch, t_ms in pairs(held) do
    if not ok or now_ms - t_ms >= math.floor(timeout) then
      if fallback then
        release(ch)
      else
        SRV_Channels:set_output_pwm_chan_timeout(ch - 1, PWM_NEUTRAL, NEUTRAL_HOLD_MS)
      end
    end
  end
end

function update()
  local now_ms = millis():tofloat()
  if next(held) ~= nil and (NNT_ENABLE:get() ~= 1 or (NNT_ARMREQ:get() == 1 and not arming:is_armed())) then
    release_all()
  end
  for _ = 1, MAX_PER_RUN do -- drain the queue in arrival order: the newest command wins
    local msg, _chan = mavlink:receive_chan()
    if msg == nil then
      break
    end
    local cmd = mavlink_msgs.decode(msg, msg_map)
    if cmd ~= nil and cmd.msgid == COMMAND_LONG_ID and cmd.command == MAV_CMD_USER_2 then
      apply(cmd, now_ms)
    end
  end
  expire(now_ms)
  if now_ms - last_report_ms >= 1000 then
    last_report_ms = now_ms
    gcs:send_named_float("NNT_RX", applied)
  end
  return update, RUN_INTERVAL_MS
end

gcs:send_text(6, "thrusters.lua ready")
return update()
