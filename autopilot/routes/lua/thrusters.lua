-- thrusters.lua: the vehicle side of nnauv-autopilot's output route "ardusub-lua".
--
-- Install (ArduSub 4.5+ with scripting):
--   1. SCR_ENABLE = 1, reboot.
--   2. Copy this file to APM/scripts/ on the autopilot's SD card, and the MAVLink
--      decoder modules of your firmware version (ardupilot/libraries/AP_Scripting/
--      modules/MAVLink/mavlink_msgs.lua and mavlink_msg_COMMAND_LONG.lua) to
--      APM/scripts/modules/MAVLink/. Reboot: the NNT_* parameters appear.
--   3. NNT_SYSID = the autopilot's --system-id, NNT_CHMASK = bitmask of the thruster
--      outputs (bit 0 = output 1), NNT_TIMEOUT = output timeout (ms).
--
-- Message (one per control period, not acknowledged): COMMAND_LONG with
--   command = MAV_CMD_USER_1 (31010)
--   param1..param6 = PWM (us) of slots 1..6 (NaN = slot unused)
--   param7 = output channel of each slot, packed 4 bits a slot: sum((ch_i - 1) * 16^(i-1))
--
-- Each accepted slot drives its output with set_output_pwm_chan_timeout(ch - 1, pwm,
-- NNT_TIMEOUT): when the commands stop, the output returns to its own function
-- (SERVOn_FUNCTION) after NNT_TIMEOUT ms. A command is used only if it comes from
-- system NNT_SYSID, NNT_ENABLE = 1, the vehicle is armed (when NNT_ARMREQ = 1),
-- NNT_TIMEOUT is 1..65535 ms, NNT_CHMASK 0..65535 and param7 an integer 0..16^6 - 1;
-- a slot is used only if its PWM is finite (NaN or +-inf: unused) and its output is
-- in NNT_CHMASK; PWM is clamped to 1100..1900 us. With NNT_ARMREQ = 1 a disarm
-- releases every output at the next run (5 ms; back to its function), not after
-- NNT_TIMEOUT.
-- Once a second the script sends NAMED_VALUE_FLOAT "NNT_RX" = commands applied.
--
-- Every check comes before the arithmetic it guards: in Lua a number without an
-- integer representation in a shift, or an argument outside the binding's uint16,
-- is an error, and an error stops the script until the next reboot.
--
-- The same semantics are emulated by hil_plant/firmware/ardusub.py (personality ardusub),
-- tests/test_lua_script.py runs this script against it,
-- and checked by autopilot check --output ardusub-lua.

local mavlink_msgs = require("MAVLink/mavlink_msgs")

local COMMAND_LONG_ID = mavlink_msgs.get_msgid("COMMAND_LONG")
local msg_map = {}
msg_map[COMMAND_LONG_ID] = "COMMAND_LONG"

local MAV_CMD_USER_1 = 31010
local PWM_MIN = 1100
local PWM_MAX = 1900
local PWM_NEUTRAL = 1500
local UINT16_MAX = 65535 -- the binding's limit for the timeout (ms)
local CHMASK_MAX = 0xFFFF -- 16 outputs
local LAYOUT_MAX = 0xFFFFFF -- six 4-bit slots
local RUN_INTERVAL_MS = 5
local MAX_PER_RUN = 10

-- parameters (defaults as SCRIPT_PARAMS in autopilot/routes/ardusub_lua.py)
local PARAM_TABLE_KEY = 87
assert(param:add_table(PARAM_TABLE_KEY, "NNT_", 5), "thrusters.lua: could not add the NNT_ parameter table")
assert(param:add_param(PARAM_TABLE_KEY, 1, "ENABLE", 1), "thrusters.lua: NNT_ENABLE")
assert(param:add_param(PARAM_TABLE_KEY, 2, "TIMEOUT", 300), "thrusters.lua: NNT_TIMEOUT")
assert(param:add_param(PARAM_TABLE_KEY, 3, "SYSID", 255), "thrusters.lua: NNT_SYSID")
assert(param:add_param(PARAM_TABLE_KEY, 4, "CHMASK", 63), "thrusters.lua: NNT_CHMASK")
assert(param:add_param(PARAM_TABLE_KEY, 5, "ARMREQ", 1), "thrusters.lua: NNT_ARMREQ")

local NNT_ENABLE = Parameter("NNT_ENABLE")
local NNT_TIMEOUT = Parameter("NNT_TIMEOUT")
local NNT_SYSID = Parameter("NNT_SYSID")
local NNT_CHMASK = Parameter("NNT_CHMASK")
local NNT_ARMREQ = Parameter("NNT_ARMREQ")

mavlink:init(MAX_PER_RUN, 1) -- (queue length, number of message ids): the binding's order
mavlink:register_rx_msgid(COMMAND_LONG_ID)
mavlink:block_command(MAV_CMD_USER_1) -- ours: no "unsupported" ack from the firmware

local applied = 0
local last_report_ms = 0
local held = {} -- outputs driven since the last release (channel, 1-based)

local function finite(x)
  return x == x and x ~= math.huge and x ~= -math.huge
end

local function apply(cmd)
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
  local packed = math.tointeger(cmd.param7) -- nil for NaN, +-inf and a fraction
  if not (timeout >= 1 and timeout < UINT16_MAX + 1 and mask >= 0 and mask < CHMASK_MAX + 1) then
    return
  end
  if packed == nil or packed < 0 or packed > LAYOUT_MAX then
    return
  end
  local timeout_ms = math.floor(timeout)
  mask = math.floor(mask)
  local pwms = {cmd.param1, cmd.param2, cmd.param3, cmd.param4, cmd.param5, cmd.param6}
  for i = 1, 6 do
    local pwm = pwms[i]
    if finite(pwm) then -- NaN: slot unused; +-inf: not a PWM, unused too
      local ch = ((packed >> (4 * (i - 1))) & 0xF) + 1
      if ((mask >> (ch - 1)) & 1) == 1 then
        pwm = math.floor(math.max(PWM_MIN, math.min(PWM_MAX, pwm)) + 0.5)
        SRV_Channels:set_output_pwm_chan_timeout(ch - 1, pwm, timeout_ms)
        held[ch] = true
      end
    end
  end
  applied = applied + 1
end

-- a timeout of 0 ends the override at the next main loop; neutral for the one loop in between
local function release()
  for ch in pairs(held) do
    SRV_Channels:set_output_pwm_chan_timeout(ch - 1, PWM_NEUTRAL, 0)
  end
  held = {}
end

function update()
  if NNT_ARMREQ:get() == 1 and not arming:is_armed() and next(held) ~= nil then
    release()
  end
  for _ = 1, MAX_PER_RUN do -- drain the queue in arrival order: the newest command wins
    local msg, _chan = mavlink:receive_chan()
    if msg == nil then
      break
    end
    local cmd = mavlink_msgs.decode(msg, msg_map)
    if cmd ~= nil and cmd.msgid == COMMAND_LONG_ID and cmd.command == MAV_CMD_USER_1 then
      apply(cmd)
    end
  end
  local now_ms = millis():tofloat()
  if now_ms - last_report_ms >= 1000 then
    last_report_ms = now_ms
    gcs:send_named_float("NNT_RX", applied)
  end
  return update, RUN_INTERVAL_MS
end

gcs:send_text(6, "thrusters.lua ready")
return update()
