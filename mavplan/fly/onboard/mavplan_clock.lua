-- mavplan_clock.lua: the plan's clock kept on board an ArduPlane (mavplan, docs/onboard.md).
--
-- Reads its timing table (scripts/mavplan_clock.txt, written by mavplan.fly.onboard.table),
-- measures the aircraft against the plan on the plan's clock, taken from the vehicle's own
-- GPS time (t = GPS time - t0, t0 from the MVP_T0_* parameters), and
--   * releases the hold itself (mission:set_current_cmd) at its pass of the release point
--     that lets it reach q0 at t0 within the airspeed band (a start that needs no link);
--   * trims the airspeed with MAV_CMD_DO_CHANGE_SPEED (speed type 0) by the along-track rule
--     of mavplan.fly.clock.along_track_rule (the same rule; tests/fly/onboard/rule_cases.json).
--
-- Parameters (created here, table MVP_):
--   MVP_ENABLE  0 off, 1 on
--   MVP_MODE    0 standby (measure and report only), 1 lead (release and keep the clock),
--               2 backup (measure; release and keep once the ground is silent for MVP_GCS_S)
--   MVP_T0_WK, MVP_T0_S, MVP_T0_MS  t0 as a GPS instant: week, seconds of week, milliseconds
--   MVP_REL_S   planned release instant relative to t0 (s, < 0); 0: the latest feasible pass
--   MVP_GCS_S   seconds without a ground-station heartbeat after which the ground is silent
-- Reports: NAMED_VALUE_FLOAT MVP_ST (state below), MVP_ERR (along-track error m, + behind),
-- MVP_CMD (airspeed commanded m/s, 0 while only watching), and STATUSTEXTs "MVP: ...".
--
-- Numbers: ArduPilot's Lua uses 32-bit floats and integers, so times are kept as integer
-- milliseconds relative to t0 and only then turned into seconds.

local VERSION = 'v1'
local PARAM_KEY = 86
local PREFIX = 'MVP_'
local PERIOD_MS = 100
local REPORT_EVERY = 10 -- updates between NAMED_VALUE_FLOAT reports (1 s)
local MAV_CMD_DO_CHANGE_SPEED = 178
local SEV_WARNING, SEV_INFO = 4, 6
local WEEK_MS = 604800000
local TABLE_PATHS = {'scripts/mavplan_clock.txt', 'APM/scripts/mavplan_clock.txt', '/APM/scripts/mavplan_clock.txt'}
local RELEASE_LATENCY_S = 1.0 -- release this long before the release point (the firmware's reaction)
local HOLD_WINDOW_S = 40.0 -- angular-rate window on the hold
local HOLD_SETTLED_S = 25.0 -- on the circle this long, the hold is measured (the ground's hold_settle_boot_s)
local RATIO_TAU_S = 10.0
local WIND_TAU_S = 20.0
local T0_AHEAD_MAX_S = 3600.0 -- a t0 further than this from now is no flight's (e.g. MVP_T0_* half set)

-- states (MVP_ST)
local ST_OFF, ST_WAIT, ST_HOLD, ST_LEAD_IN, ST_TIMED, ST_DONE, ST_FAILED = 0, 1, 2, 3, 4, 5, 6

local M = {} -- the applet's functions (exported to tests through the global MAVPLAN_EXPORT, if set)

-- ------------------------------------------------------------------ parameters

local PARAMS = {{'ENABLE', 0}, {'MODE', 0}, {'T0_WK', 0}, {'T0_S', 0}, {'T0_MS', 0}, {'REL_S', 0}, {'GCS_S', 5}}
assert(param:add_table(PARAM_KEY, PREFIX, #PARAMS), 'MVP: could not add the MVP_ parameter table')
for i, p in ipairs(PARAMS) do
  assert(param:add_param(PARAM_KEY, i, p[1], p[2]), 'MVP: could not add MVP_' .. p[1])
end

local function par(name)
  return param:get(PREFIX .. name) or 0
end

local function num(x) -- a number from a number or a uint32_t userdata
  if type(x) == 'number' then return x end
  return x:tofloat()
end

local function int(x)
  if type(x) == 'number' then return math.floor(x) end
  return x:toint()
end

-- (a STATUSTEXT carries 50 characters: the texts are kept shorter)
local function say(text, severity)
  gcs:send_text(severity or SEV_INFO, 'MVP: ' .. text)
end

-- ------------------------------------------------------------------ the rule (shared with mavplan.fly.clock)

-- The along-track rule: wanted ground speed, the airspeed (clipped, not rounded), and whether the
-- integral of the error may grow.  lim: tau_s, integral_s, v_min, v_max, airspeed_min, airspeed_max.
-- course {e, n, u} unit, wind {e, n} (m/s toward), still_ratio: the wind triangle when all are given.
function M.rule(error_m, integral_m_s, v_ff, ratio, lim, course, wind, still_ratio)
  local raw = v_ff + (error_m + integral_m_s / lim.integral_s) / lim.tau_s
  local wanted = math.min(math.max(raw, lim.v_min), lim.v_max)
  local air
  if course ~= nil and wind ~= nil and still_ratio ~= nil and still_ratio > 0 then
    local de = wanted * course[1] - wind[1]
    local dn = wanted * course[2] - wind[2]
    local du = wanted * course[3]
    air = math.sqrt(de * de + dn * dn + du * du) / still_ratio
  else
    if not (ratio > 0) then ratio = 1.0 end
    air = wanted / ratio
  end
  local clipped = math.min(math.max(air, lim.airspeed_min), lim.airspeed_max)
  local integrate = wanted == raw and lim.airspeed_min < clipped and clipped < lim.airspeed_max
  return wanted, clipped, integrate
end

-- ------------------------------------------------------------------ the table

local function words(line)
  local out = {}
  for w in line:gmatch('%S+') do out[#out + 1] = w end
  return out
end

local REQUIRED = {'origin', 'slot', 'hold', 'release', 'release_point', 'lead_in', 'last_timed', 'band',
                  'plan_speeds', 'airspeed', 'gains', 'still_ratio', 'end_airspeed'}

function M.new_table()
  return {kv = {}, rows = {}, items = {}, uav = '?', first = true, ended = false}
end

-- Add one line of the table to T; returns nil, reason on a bad line.
function M.parse_line(T, line)
  local w = words(line)
  local k = w[1]
  if T.first then
    if k ~= 'mavplan-clock' or tonumber(w[2]) ~= 1 then return nil, 'not a mavplan-clock 1 table' end
    T.first = false
  elseif k == 'p' then
    T.rows[#T.rows + 1] = {tonumber(w[2]), tonumber(w[3]), tonumber(w[4])}
  elseif k == 'item' then
    T.items[#T.items + 1] = {tonumber(w[2]), tonumber(w[3])}
  elseif k == 'uav' then
    T.uav = w[2] or '?'
  elseif k == 'end' then
    T.ended = true
  elseif k ~= nil and k:sub(1, 1) ~= '#' then
    local v = {}
    for i = 2, #w do v[#v + 1] = tonumber(w[i]) end
    T.kv[k] = v
  end
  return true
end

-- After the last line: T, or nil, reason.
function M.finish_table(T)
  if T.first then return nil, 'empty table' end
  if not T.ended then return nil, 'table cut short' end
  for _, k in ipairs(REQUIRED) do
    if T.kv[k] == nil then return nil, 'table has no ' .. k end
  end
  if #T.rows < 2 then return nil, 'table has < 2 rows' end
  return T
end

-- Parse the table's text lines (an iterator of lines); returns the table or nil, reason.
function M.parse_table(lines)
  local T = M.new_table()
  for line in lines do
    local ok, why = M.parse_line(T, line)
    if not ok then return nil, why end
  end
  return M.finish_table(T)
end

local function read_file_lines()
  for _, path in ipairs(TABLE_PATHS) do
    local f = io.open(path, 'r')
    if f then
      local lines = {}
      while true do
        local line = f:read('*l')
        if line == nil then break end
        lines[#lines + 1] = line
      end
      f:close()
      return lines, path
    end
  end
  return nil
end

-- ------------------------------------------------------------------ the plan in ArduPilot's local frame

local P = nil -- the plan (M.load)

local function round(x) -- (an integer as it is: a 32-bit float cannot hold every 1e-7 degree)
  if math.type(x) == 'integer' then return x end
  return math.floor(x + 0.5)
end

local function location(lat_e7, lon_e7, up_m, origin_alt_m)
  local l = Location()
  l:lat(round(lat_e7))
  l:lng(round(lon_e7))
  l:alt(math.floor((origin_alt_m + up_m) * 100 + 0.5))
  return l
end

-- {e, n, u} of a table position relative to the origin (ArduPilot's flat-earth metres)
local function enu_of(origin, origin_alt, lat_e7, lon_e7, up_m)
  local ne = origin:get_distance_NE(location(lat_e7, lon_e7, up_m, origin_alt))
  return {ne:y(), ne:x(), up_m}
end

-- The plan from a parsed table T, its trajectory rows still to convert (M.load_rows).
function M.load_header(T)
  local kv = T.kv
  local oalt = kv.origin[3]
  local origin = location(kv.origin[1], kv.origin[2], 0, oalt)
  local p = {uav = T.uav, origin = origin, origin_alt = oalt, slot = kv.slot[1], items = T.items}
  p.q, p.cum, p.aint = {}, {0.0}, {0.0}
  p.n = #T.rows - 1 -- slots
  p.horizon = p.n * p.slot
  p.hold_seq = kv.hold[1]
  p.hold_c = enu_of(origin, oalt, kv.hold[2], kv.hold[3], kv.hold[4])
  p.hold_r = kv.hold[5]
  p.release_seq = kv.release[1]
  p.rel_pt = enu_of(origin, oalt, kv.release_point[1], kv.release_point[2], kv.release_point[3])
  p.a = enu_of(origin, oalt, kv.lead_in[1], kv.lead_in[2], kv.lead_in[3])
  p.lead_in_m = kv.lead_in[4]
  p.last_timed = kv.last_timed[1]
  p.band = {kv.band[1], kv.band[2]}
  p.plan_speeds = {kv.plan_speeds[1], kv.plan_speeds[2]}
  p.air = {kv.airspeed[1], kv.airspeed[2]}
  local g = kv.gains
  p.tau_s, p.lead_s, p.integral_s, p.smooth_s, p.min_change, p.refresh_s = g[1], g[2], g[3], g[4], g[5], g[6]
  p.still_ratio = kv.still_ratio[1]
  p.end_airspeed = kv.end_airspeed[1]
  return p
end

-- Convert rows i .. j of T into the plan (ENU, cumulative arc length and its integral); a few per update,
-- since ArduPilot stops a script that runs too many instructions at once.
function M.load_rows(p, T, i, j)
  for k = i, math.min(j, #T.rows) do
    local r = T.rows[k]
    p.q[k] = enu_of(p.origin, p.origin_alt, r[1], r[2], r[3])
    if k > 1 then
      local a, b = p.q[k - 1], p.q[k]
      local seg = math.sqrt((b[1] - a[1]) ^ 2 + (b[2] - a[2]) ^ 2 + (b[3] - a[3]) ^ 2)
      p.cum[k] = p.cum[k - 1] + seg
      p.aint[k] = p.aint[k - 1] + p.slot * (p.cum[k - 1] + seg / 2)
    end
  end
  return j >= #T.rows
end

-- The whole plan at once (tests).
function M.load(T)
  local p = M.load_header(T)
  M.load_rows(p, T, 1, #T.rows)
  return p
end

local function clamp(x, lo, hi) return math.min(math.max(x, lo), hi) end

function M.arc_at(p, t)
  local x = clamp(t / p.slot, 0, p.n)
  local i = math.min(math.floor(x), p.n - 1)
  local f = x - i
  return p.cum[i + 1] + f * (p.cum[i + 2] - p.cum[i + 1])
end

local function slot_of(p, t)
  return math.floor(clamp(math.floor(t / p.slot), 0, p.n - 1))
end

function M.speed_at(p, t)
  local k = slot_of(p, t)
  return (p.cum[k + 2] - p.cum[k + 1]) / p.slot
end

function M.course_at(p, t)
  local k = slot_of(p, t)
  local a, b = p.q[k + 1], p.q[k + 2]
  local d = {b[1] - a[1], b[2] - a[2], b[3] - a[3]}
  local l = math.sqrt(d[1] ^ 2 + d[2] ^ 2 + d[3] ^ 2)
  if l <= 0 then return {1, 0, 0} end
  return {d[1] / l, d[2] / l, d[3] / l}
end

function M.position_at(p, t)
  local x = clamp(t / p.slot, 0, p.n)
  local i = math.min(math.floor(x), p.n - 1)
  local f = x - i
  local a, b = p.q[i + 1], p.q[i + 2]
  return {a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]), a[3] + f * (b[3] - a[3])}
end

-- int_0^t s_plan (m s): exact for the piecewise-linear arc (0 before 0, L after T)
function M.arc_integral(p, t)
  if t <= 0 then return 0.0 end
  if t >= p.horizon then return p.aint[p.n + 1] + p.cum[p.n + 1] * (t - p.horizon) end
  local k = math.floor(t / p.slot)
  local f = t / p.slot - k
  local seg = p.cum[k + 2] - p.cum[k + 1]
  return p.aint[k + 1] + p.slot * (p.cum[k + 1] * f + seg * f * f / 2)
end

local function window(p, t)
  return math.max(0.0, math.min(p.smooth_s, 2.0 * t, 2.0 * (p.horizon - t)))
end

local function ref_arc(p, t)
  local w = window(p, t)
  if w < 1e-6 then return M.arc_at(p, clamp(t, 0, p.horizon)) end
  return (M.arc_integral(p, t + w / 2) - M.arc_integral(p, t - w / 2)) / w
end

-- (arc m, speed m/s) of the plan the keeper follows at t >= 0: the planned arc averaged over smooth_s
function M.reference(p, t)
  if p.smooth_s <= 0 then return M.arc_at(p, t), M.speed_at(p, t) end
  local h = 0.25
  return ref_arc(p, t), math.max(0.0, (ref_arc(p, t + h) - ref_arc(p, t - h)) / (2 * h))
end

-- (arc m, distance m) of the planned polyline's point nearest to pos, searched within 30 s of t
function M.locate(p, pos, t_hint)
  local lo = math.floor(clamp(math.floor((t_hint - 30.0) / p.slot), 0, p.n - 1))
  local hi = math.floor(clamp(math.floor((t_hint + 30.0) / p.slot), 0, p.n - 1))
  local best_d, best_s = math.huge, 0.0
  for k = lo, hi do
    local a, b = p.q[k + 1], p.q[k + 2]
    local d1, d2, d3 = b[1] - a[1], b[2] - a[2], b[3] - a[3]
    local ll = math.max(d1 * d1 + d2 * d2 + d3 * d3, 1e-12)
    local f = clamp(((pos[1] - a[1]) * d1 + (pos[2] - a[2]) * d2 + (pos[3] - a[3]) * d3) / ll, 0, 1)
    local e1, e2, e3 = a[1] + f * d1 - pos[1], a[2] + f * d2 - pos[2], a[3] + f * d3 - pos[3]
    local dist = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    if dist < best_d then best_d, best_s = dist, p.cum[k + 1] + f * math.sqrt(ll) end
  end
  return best_s, best_d
end

-- ------------------------------------------------------------------ the lead-in's virtual plan

local function dist3(a, b)
  return math.sqrt((a[1] - b[1]) ^ 2 + (a[2] - b[2]) ^ 2 + (a[3] - b[3]) ^ 2)
end

-- constant speed, then a ramp to the first slot's speed over the last ramp_s, reaching q0 at t0
function M.set_lead_in(k, t_release, distance_m, ramp_s)
  local T = -t_release
  if not (T > 0) then return end
  local v0 = M.speed_at(k.p, 0.0)
  local tr = math.min(ramp_s or 10.0, T / 2)
  local v_a = (distance_m - v0 * tr / 2) / (T - tr / 2)
  k.lead = {T, tr, v_a, v0}
end

-- (distance still to fly m, speed m/s) of the virtual lead-in plan at t <= 0
function M.lead_remaining(k, t)
  local v0 = M.speed_at(k.p, 0.0)
  if k.lead == nil then return -v0 * t, v0 end
  local tr, v_a = k.lead[2], k.lead[3]
  local u = -t
  if u <= tr then return v0 * u - (v0 - v_a) * u * u / (2 * tr), v0 - (v0 - v_a) * u / tr end
  return v0 * tr - (v0 - v_a) * tr / 2 + v_a * (u - tr), v_a
end

function M.remaining_lead_in_m(p, pos, past_a)
  local q0 = p.q[1]
  if not past_a then return dist3(p.a, pos) + p.lead_in_m end
  local l = math.max(dist3(q0, p.a), 1e-9)
  return ((q0[1] - pos[1]) * (q0[1] - p.a[1]) + (q0[2] - pos[2]) * (q0[2] - p.a[2]) + (q0[3] - pos[3]) * (q0[3] - p.a[3])) / l
end

-- ------------------------------------------------------------------ the keeper (as mavplan.fly.clock.ClockKeeper)

function M.new_keeper(p, airspeed_min, airspeed_max)
  return {p = p, integral = 0.0, last_t = nil, lead = nil, last_sent = nil, ratio = nil, ratio_t = nil,
          wind = nil, wind_t = nil,
          lim = {tau_s = p.tau_s, integral_s = p.integral_s, v_min = p.band[1], v_max = p.band[2],
                 airspeed_min = airspeed_min, airspeed_max = airspeed_max}}
end

local function ema(value, t_last, x, t, tau)
  if value == nil or t_last == nil then return x end
  local a = 1.0 - math.exp(-math.max(0.0, t - t_last) / tau)
  return value + a * (x - value)
end

function M.add_ratio(k, boot_s, ground, air)
  if air == nil or not (air > 3.0) then return end
  k.ratio = ema(k.ratio, k.ratio_t, ground / air, boot_s, RATIO_TAU_S)
  k.ratio_t = boot_s
end

function M.add_wind(k, boot_s, we, wn)
  if we == nil then return end
  if k.wind == nil then k.wind = {we, wn} else
    k.wind = {ema(k.wind[1], k.wind_t, we, boot_s, WIND_TAU_S), ema(k.wind[2], k.wind_t, wn, boot_s, WIND_TAU_S)}
  end
  k.wind_t = boot_s
end

-- along-track error (m, + behind) of position pos at plan time t (ClockKeeper.measure)
function M.measure(k, t, pos, past_a)
  local p = k.p
  if t < 0 then
    return -M.lead_remaining(k, t) + M.remaining_lead_in_m(p, pos, past_a)
  end
  local s_uav = M.locate(p, pos, t)
  return M.arc_at(p, t) - s_uav
end

-- The airspeed to command now, or nil (ClockKeeper.update); also returns the along-track error.
function M.update(k, boot_s, t, pos, ground, air, past_a, vel_ne)
  local p = k.p
  M.add_ratio(k, boot_s, ground, air)
  local err = M.measure(k, t, pos, past_a)
  local ahead = t + p.lead_s
  local v_ff
  if ahead >= 0 then
    local _, v = M.reference(p, ahead)
    v_ff = v
  else
    local _, v = M.lead_remaining(k, ahead)
    v_ff = v
  end
  local e = err
  if t >= 0 and p.smooth_s > 0 then e = e + (M.reference(p, t) - M.arc_at(p, t)) end
  local dt = 0.0
  if k.last_t ~= nil then dt = clamp(boot_s - k.last_t, 0.0, 2.0) end
  k.last_t = boot_s
  local course = nil
  if t >= 0 then
    course = M.course_at(p, t + 1.0)
  elseif vel_ne ~= nil then
    local n = math.sqrt(vel_ne[1] ^ 2 + vel_ne[2] ^ 2)
    if n >= 3.0 then course = {vel_ne[2] / n, vel_ne[1] / n, 0.0} end
  end
  local still = nil
  if p.still_ratio > 0 then still = p.still_ratio end
  local wanted, airspeed, integrate = M.rule(e, k.integral, v_ff, k.ratio or 1.0, k.lim, course, k.wind, still)
  if integrate then k.integral = k.integral + e * dt end
  local cmd = math.floor(airspeed * 10 + 0.5) / 10
  if k.last_sent ~= nil then
    if math.abs(cmd - k.last_sent[2]) < p.min_change and boot_s - k.last_sent[1] < p.refresh_s then
      return nil, err, wanted
    end
  end
  k.last_sent = {boot_s, cmd}
  return cmd, err, wanted
end

-- ------------------------------------------------------------------ the release (the hold's own pass)

-- Angle (rad, counter-clockwise from east) of pos around the hold centre, and the radius.
local function polar(p, pos)
  local de, dn = pos[1] - p.hold_c[1], pos[2] - p.hold_c[2]
  return math.atan(dn, de), math.sqrt(de * de + dn * dn)
end

local TWO_PI = 2 * math.pi

function M.new_tracker()
  return {samples = {}, first = 1, count = 0, unwrap = nil, last = nil}
end

function M.track(tr, boot_s, angle, radius)
  if tr.last ~= nil then
    local da = (angle - tr.last + math.pi) % TWO_PI - math.pi
    tr.unwrap = tr.unwrap + da
  else
    tr.unwrap = angle
  end
  tr.last = angle
  tr.count = tr.count + 1 -- (no '#': the table has holes below first)
  tr.samples[tr.count] = {boot_s, tr.unwrap, radius}
  while tr.samples[tr.first][1] < boot_s - HOLD_WINDOW_S do
    tr.samples[tr.first] = nil
    tr.first = tr.first + 1
  end
end

-- (omega rad/s, mean radius m, span s) of the hold as flown
function M.hold_rate(tr)
  local a, b = tr.samples[tr.first], tr.samples[tr.count]
  if a == nil or b == nil or b[1] <= a[1] then return 0.0, 0.0, 0.0 end
  local r = 0.0
  for i = tr.first, tr.count do r = r + tr.samples[i][3] end
  return (b[2] - a[2]) / (b[1] - a[1]), r / (tr.count - tr.first + 1), b[1] - a[1]
end

-- The release decision at plan time t_pass (< 0) of a pass of the release point:
-- 'now' (release at this pass) or 'wait'.  d_m: release point -> q0 as flown; period_s: one circle;
-- v_lo..v_hi: the lead-in's feasible average ground speeds; rel_s: MVP_REL_S (0: latest feasible pass).
function M.release_decision(t_pass, d_m, period_s, v_lo, v_hi, rel_s)
  local left = -t_pass
  if left <= 0 then return 'now' end
  local v = d_m / left
  if rel_s < 0 then
    if t_pass >= rel_s - period_s / 2 then return 'now' end
    return 'wait'
  end
  if v > v_hi then return 'now' end -- already late: go at once
  local left_next = left - period_s
  local v_next = math.huge
  if left_next > 0 then v_next = d_m / left_next end
  if v < v_lo then -- too early; unless the next pass is even further off the band, wait for it
    if v_next > v_hi and (v_next - v_hi) / v_hi > (v_lo - v) / v_lo then return 'now' end
    return 'wait'
  end
  if v_next > v_hi then return 'now' end -- the latest feasible pass
  return 'wait'
end

-- ------------------------------------------------------------------ the applet

local S = {state = ST_OFF, keeping = false, err = 0.0, cmd = 0.0, n = 0, loaded = false, failed = nil,
           tracker = nil, last_eval_boot = -1e9, released = false, lead_set = false, keeper = nil,
           ground_silent = false, done = false, prev_to_pass = nil}

-- plan time now (s since t0) from the GPS clock, or nil without GPS time or t0
function M.plan_time_s()
  local t0w = math.floor(par('T0_WK') + 0.5)
  if t0w <= 0 then return nil end
  local week = gps:time_week(0)
  if week == nil or week <= 0 then return nil end
  if math.abs(week - t0w) > 1 then return nil end
  local wk_ms = int(gps:time_week_ms(0))
  local age_ms = int(millis()) - int(gps:last_fix_time_ms(0))
  local t0_ms = math.floor(par('T0_S') + 0.5) * 1000 + math.floor(par('T0_MS') + 0.5)
  local t = ((week - t0w) * WEEK_MS + (wk_ms - t0_ms) + age_ms) / 1000.0
  if t < -T0_AHEAD_MAX_S or (P ~= nil and t > P.horizon + T0_AHEAD_MAX_S) then return nil end -- not this flight's t0
  return t
end

local function position(p)
  local loc = ahrs:get_location()
  if loc == nil then return nil end
  local ne = p.origin:get_distance_NE(loc)
  return {ne:y(), ne:x(), loc:alt() / 100.0 - p.origin_alt}
end

local function ground_silent_s()
  local seen = int(gcs:last_seen())
  return (int(millis()) - seen) / 1000.0
end

local function change_speed(v)
  local result = gcs:run_command_int(MAV_CMD_DO_CHANGE_SPEED, {p1 = 0, p2 = v, p3 = -1})
  return result
end

local LINES_PER_STEP, ROWS_PER_STEP = 25, 15

-- One step of loading the table (a few lines or rows per update): the plan when done,
-- nil while loading, false, reason on failure.
function M.load_step(L)
  if L.lines == nil then
    L.lines, L.path = read_file_lines()
    if L.lines == nil then return false, 'no scripts/mavplan_clock.txt' end
    L.i, L.T = 0, M.new_table()
    return nil
  end
  if L.p == nil then
    for _ = 1, LINES_PER_STEP do
      L.i = L.i + 1
      local line = L.lines[L.i]
      if line == nil then
        local T, why = M.finish_table(L.T)
        if T == nil then return false, why end
        L.p, L.row = M.load_header(T), 1
        return nil
      end
      local ok, why = M.parse_line(L.T, line)
      if not ok then return false, why end
    end
    return nil
  end
  local done = M.load_rows(L.p, L.T, L.row, L.row + ROWS_PER_STEP - 1)
  L.row = L.row + ROWS_PER_STEP
  if done then return L.p end
  return nil
end

local function set_state(st, text)
  if st ~= S.state then
    S.state = st
    if text then say(text) end
  end
end

local function report()
  gcs:send_named_float('MVP_ST', S.state)
  gcs:send_named_float('MVP_ERR', S.err)
  gcs:send_named_float('MVP_CMD', S.keeping and S.cmd or 0)
end

-- one step of the applet (every PERIOD_MS)
function M.step()
  S.n = S.n + 1
  if par('ENABLE') < 0.5 then
    S.state = ST_OFF
    if S.n % (5 * REPORT_EVERY) == 0 then report() end
    return
  end
  if not S.loaded then
    S.loader = S.loader or {}
    local plan, why = M.load_step(S.loader)
    if plan == nil then
      if S.n % REPORT_EVERY == 0 then report() end
      return
    end
    S.loaded, S.loader = true, nil
    if plan == false then
      S.failed = why
      say('v1: not running: ' .. why, SEV_WARNING)
    else
      P = plan
      local amin = math.max(P.air[1], param:get('AIRSPEED_MIN') or P.air[1])
      local amax = math.min(P.air[2], param:get('AIRSPEED_MAX') or P.air[2])
      S.keeper = M.new_keeper(P, amin, amax)
      S.tracker = M.new_tracker()
      say(string.format('%s: %s, %d rows, T %.0f s, air %.0f-%.0f', VERSION, P.uav, P.n + 1, P.horizon, amin, amax))
    end
  end
  if S.failed then
    S.state = ST_FAILED
    if S.n % REPORT_EVERY == 0 then report() end
    return
  end
  local p, k = P, S.keeper
  local boot_s = num(millis()) / 1000.0
  local mode = math.floor(par('MODE') + 0.5)
  local silent = ground_silent_s() >= math.max(par('GCS_S'), 1.0)
  if silent ~= S.ground_silent then
    S.ground_silent = silent
    if mode == 2 then
      say(silent and 'ground silent: keeping the clock on board' or 'ground heard again: watching')
    end
  end
  local in_charge = mode == 1 or (mode == 2 and silent)
  local t = M.plan_time_s()
  local pos = position(p)
  local nav = mission:get_current_nav_index()
  local vel = ahrs:get_velocity_NED()
  local ground, vel_ne = 0.0, nil
  if vel ~= nil then
    ground = vel:length()
    vel_ne = {vel:x(), vel:y()}
  end
  local air = ahrs:airspeed_estimate()
  local w = ahrs:wind_estimate()
  if w ~= nil then M.add_wind(k, boot_s, w:y(), w:x()) end
  local angle, radius = nil, nil
  if pos ~= nil and nav == p.hold_seq then -- the hold is tracked from the start, with or without t0
    angle, radius = polar(p, pos)
    local near = math.abs(radius - p.hold_r) < 0.35 * math.max(p.hold_r, radius) and math.abs(pos[3] - p.hold_c[3]) < 10
    local _, _, span = M.hold_rate(S.tracker)
    -- a hold measured for HOLD_SETTLED_S keeps its samples through an excursion off the band (the height sags
    -- at a hold airspeed step, a gust), as the ground's does once it holds: dropping it there left too little
    -- measured by the planned pass, which was skipped (SITL, 5 m/s wind: released one circle late)
    if near or span >= HOLD_SETTLED_S then
      M.track(S.tracker, boot_s, angle, radius)
      M.add_ratio(k, boot_s, ground, air)
    else
      S.tracker = M.new_tracker()
    end
  end
  if t == nil or pos == nil then
    set_state(ST_WAIT)
    if S.n % REPORT_EVERY == 0 then report() end
    return
  end
  if S.state == ST_WAIT or S.state == ST_OFF then S.state = ST_HOLD end
  if S.state == ST_HOLD then
    if nav > p.hold_seq then -- released (by the ground, or by us)
      S.released = true
      set_state(ST_LEAD_IN, string.format('lead-in at t %.1f s', t))
    elseif nav == p.hold_seq then
      local omega, r_flown, span = M.hold_rate(S.tracker)
      local period = omega ~= 0 and TWO_PI / math.abs(omega) or math.huge
      if in_charge and omega ~= 0 and span >= math.min(1.1 * period, HOLD_WINDOW_S - 2) then
        local theta_r = math.atan(p.rel_pt[2] - p.hold_c[2], p.rel_pt[1] - p.hold_c[1])
        local sign = omega > 0 and 1 or -1
        local delta = ((theta_r - angle) * sign) % TWO_PI
        local to_pass = delta / math.abs(omega)
        -- a pass is due within the firmware's reaction time, or was just flown past between two updates
        -- (a busy simulator ran the script less often than once per RELEASE_LATENCY_S: a pass was skipped
        -- in SITL and the release came one circle late); then it is judged as the pass it was, a moment ago
        local crossed = S.prev_to_pass ~= nil and to_pass > S.prev_to_pass + period / 2
        S.prev_to_pass = to_pass
        if crossed then to_pass = to_pass - period end
        if (to_pass <= RELEASE_LATENCY_S or crossed) and boot_s - S.last_eval_boot > period / 2 then
          S.last_eval_boot = boot_s
          local at = {p.hold_c[1] + r_flown * math.cos(theta_r), p.hold_c[2] + r_flown * math.sin(theta_r), p.hold_c[3]}
          local d = dist3(p.a, at) + p.lead_in_m
          local ratio = k.ratio or 1.0
          local v_hi = math.min(p.plan_speeds[2], k.lim.airspeed_max * ratio) - 1.5
          local v_lo = math.max(p.plan_speeds[1], k.lim.airspeed_min * ratio) + 1.5
          local t_pass = t + to_pass
          if M.release_decision(t_pass, d, period, v_lo, v_hi, par('REL_S')) == 'now' then
            local ok = mission:set_current_cmd(p.release_seq)
            S.released = ok
            say(string.format('release at t %.1f s: %s %.0f m %.1f m/s', t_pass, ok and 'ok' or 'REFUSED', d,
                              d / math.max(-t_pass, 0.1)))
            if ok then set_state(ST_LEAD_IN) end
          else
            say(string.format('pass at t %.1f s: wait (%.1f m/s)', t_pass, d / math.max(-t_pass, 0.1)))
          end
        end
      end
    end
  end
  if S.state == ST_LEAD_IN or S.state == ST_TIMED then
    local past_a = nav > p.release_seq
    if not S.lead_set and t < 0 then
      S.lead_set = true
      M.set_lead_in(k, t, M.remaining_lead_in_m(p, pos, past_a))
    end
    if t >= 0 and S.state == ST_LEAD_IN then set_state(ST_TIMED, 'timed: t0 passed') end
    if in_charge and not S.keeping then
      k.last_sent = nil -- taking over: the first command goes out at once
    end
    S.keeping = in_charge
    local cmd, err = nil, nil
    if in_charge then
      cmd, err = M.update(k, boot_s, t, pos, ground, air, past_a, vel_ne)
    else
      M.add_ratio(k, boot_s, ground, air)
      err = M.measure(k, t, pos, past_a)
    end
    S.err = err
    if cmd ~= nil then
      S.cmd = cmd
      change_speed(cmd)
    end
    if t >= p.horizon and (nav > p.last_timed or t >= p.horizon + 30.0) then
      if in_charge and p.end_airspeed > 0 then change_speed(p.end_airspeed) end
      S.keeping = false
      set_state(ST_DONE, string.format('done at t %.1f s', t))
    end
  end
  if S.n % REPORT_EVERY == 0 then report() end
end

local function update()
  local ok, why = pcall(M.step)
  if not ok then
    say('error: ' .. tostring(why), SEV_WARNING)
    return update, 1000
  end
  return update, PERIOD_MS
end

M.state = S
M.ST = {OFF = ST_OFF, WAIT = ST_WAIT, HOLD = ST_HOLD, LEAD_IN = ST_LEAD_IN, TIMED = ST_TIMED, DONE = ST_DONE,
        FAILED = ST_FAILED}
if type(MAVPLAN_EXPORT) == 'table' then
  for name, f in pairs(M) do MAVPLAN_EXPORT[name] = f end
end

return update, 1000
