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
-- system NNT_SYSID, NNT_ENABLE = 1, the vehicle is armed (when NNT_ARMREQ = 1), and
-- only for outputs in NNT_CHMASK; PWM is clamped to 1100..1900 us.
-- Once a second the script sends NAMED_VALUE_FLOAT "NNT_RX" = commands applied.
--
-- The same semantics are emulated by hil_plant/firmware/ardusub.py (personality ardusub)
-- and checked by autopilot check --output ardusub-lua.

local mavlink_msgs = require("MAVLink/mavlink_msgs")

local COMMAND_LONG_ID = mavlink_msgs.get_msgid("COMMAND_LONG")
local msg_map = {}
msg_map[COMMAND_LONG_ID] = "COMMAND_LONG"

local MAV_CMD_USER_1 = 31010
local PWM_MIN = 1100
local PWM_MAX = 1900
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

mavlink:init(1, MAX_PER_RUN)
mavlink:register_rx_msgid(COMMAND_LONG_ID)
mavlink:block_command(MAV_CMD_USER_1) -- ours: no "unsupported" ack from the firmware

local applied = 0
local last_report_ms = 0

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
  local timeout_ms = math.floor(NNT_TIMEOUT:get())
  if timeout_ms <= 0 or cmd.param7 ~= cmd.param7 then
    return
  end
  local packed = math.floor(cmd.param7 + 0.5)
  local mask = math.floor(NNT_CHMASK:get())
  local pwms = {cmd.param1, cmd.param2, cmd.param3, cmd.param4, cmd.param5, cmd.param6}
  for i = 1, 6 do
    local pwm = pwms[i]
    if pwm == pwm then -- NaN: slot unused
      local ch = ((packed >> (4 * (i - 1))) & 0xF) + 1
      if ((mask >> (ch - 1)) & 1) == 1 then
        pwm = math.floor(math.max(PWM_MIN, math.min(PWM_MAX, pwm)) + 0.5)
        SRV_Channels:set_output_pwm_chan_timeout(ch - 1, pwm, timeout_ms)
      end
    end
  end
  applied = applied + 1
end

function update()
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
