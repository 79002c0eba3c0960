"""ArduPilot Lua scripts on a mock vehicle (and in tests): a fake of the scripting API under ``lupa``.

ArduPlane runs a script by executing its chunk, which returns a function and
a delay (ms); it calls that function after the delay, and so on with what
each call returns.  :class:`ScriptRunner` does the same on a host's clock.
The bindings are the part of ArduPilot's scripting API
(libraries/AP_Scripting/docs/docs.lua) that ``mavplan_clock.lua`` uses, with
ArduPilot's own conventions: ``millis()`` and ``gps:time_week_ms()`` return
``uint32_t`` userdata (``:toint()``, ``:tofloat()``), ``Location`` holds
latitude / longitude in 1e-7 degrees and altitude in cm, its
``get_distance_NE`` is ArduPilot's flat-earth one (``Vector2f`` north, east),
``ahrs:get_velocity_NED`` / ``ahrs:wind_estimate`` return ``Vector3f`` (NED),
``param:add_table`` / ``add_param`` create parameters, ``io.open`` reads the
vehicle's scripts directory.

What the bindings read and do comes from a *host* (:class:`ScriptHost`):
:class:`AutopilotHost` binds them to a flying mock's state
(``MockVehicleConfig(lua_script=...)``); tests bind them to a scripted fake.
Lua 5.3 (ArduPilot's version) when lupa has it, else lupa's default Lua.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from mavplan.link.mock_vehicle.autopilot import Autopilot

#: GPS time started 1980-01-06 00:00:00 UTC (Unix 315964800 s); GPS is ahead of UTC by 18 leap seconds.
GPS_EPOCH_UNIX_S = 315964800
GPS_LEAP_S = 18
WEEK_MS = 604800000
#: How often the mock's GPS delivers a fix (ArduPlane SITL's GPS: 5 Hz), ms.
GPS_PERIOD_MS = 200

PRELUDE = r"""
local host = ...
local U32 = {}
U32.__index = U32
local function u32(v) return setmetatable({v = math.floor(v) % 4294967296}, U32) end
function U32:toint() return math.floor(self.v) end
function U32:tofloat() return self.v + 0.0 end
function uint32_t(v) return u32(v or 0) end
function millis() return u32(host.millis()) end
function micros() return u32(host.millis() * 1000) end

local V2 = {}
V2.__index = V2
local function v2(x, y) return setmetatable({_x = x, _y = y}, V2) end
function V2:x() return self._x end
function V2:y() return self._y end
function V2:length() return math.sqrt(self._x ^ 2 + self._y ^ 2) end
function Vector2f() return v2(0, 0) end

local V3 = {}
V3.__index = V3
local function v3(x, y, z) return setmetatable({_x = x, _y = y, _z = z}, V3) end
function V3:x() return self._x end
function V3:y() return self._y end
function V3:z() return self._z end
function V3:length() return math.sqrt(self._x ^ 2 + self._y ^ 2 + self._z ^ 2) end
function Vector3f() return v3(0, 0, 0) end

-- ArduPilot's Location: lat/lng 1e-7 deg (integers), alt cm; get_distance_NE flat-earth
local SCALE = 0.011131884502145034 -- m per 1e-7 degree of latitude (LOCATION_SCALING_FACTOR)
local L = {}
L.__index = L
local function field(name)
  return function(self, v) if v == nil then return self[name] end self[name] = math.floor(v) end
end
L.lat, L.lng, L.alt = field('_lat'), field('_lng'), field('_alt')
function Location() return setmetatable({_lat = 0, _lng = 0, _alt = 0}, L) end
function L:get_distance_NE(o)
  local lat_mid = (self._lat + o._lat) / 2 * 1e-7
  local scale = math.max(math.cos(math.rad(lat_mid)), 0.01)
  return v2((o._lat - self._lat) * SCALE, (o._lng - self._lng) * SCALE * scale)
end
function L:get_distance(o) return self:get_distance_NE(o):length() end

param = {}
local tables = {}
function param:add_table(key, prefix, n)
  assert(math.type(key) == 'integer' and key >= 0 and key <= 200, 'param:add_table: bad key')
  assert(n >= 1 and n <= 63, 'param:add_table: bad size')
  assert(#prefix <= 15, 'param:add_table: prefix too long')
  tables[key] = {prefix = prefix, n = n}
  return true
end
function param:add_param(key, idx, name, default)
  local t = assert(tables[key], 'param:add_param before param:add_table')
  assert(idx >= 1 and idx <= t.n, 'param:add_param: index out of range')
  assert(#(t.prefix .. name) <= 16, 'param:add_param: name too long: ' .. t.prefix .. name)
  return host.add_param(t.prefix .. name, default)
end
function param:get(name) return host.get_param(name) end
function param:set(name, v) return host.set_param(name, v) end

gps = {}
function gps:time_week(i) local w = host.gps_time() if w == nil then return 0 end return math.floor(w) end
function gps:time_week_ms(i) local w, ms = host.gps_time() if w == nil then return u32(0) end return u32(ms) end
function gps:last_fix_time_ms(i) local w, _, at = host.gps_time() if w == nil then return u32(0) end return u32(at) end

ahrs = {}
function ahrs:get_location()
  local lat, lng, alt = host.location()
  if lat == nil then return nil end
  local l = Location()
  l:lat(lat) l:lng(lng) l:alt(alt)
  return l
end
function ahrs:get_velocity_NED() local n, e, d = host.velocity_ned() if n == nil then return nil end return v3(n, e, d) end
function ahrs:wind_estimate() local n, e, d = host.wind_ned() if n == nil then return v3(0, 0, 0) end return v3(n, e, d) end
function ahrs:airspeed_estimate() return host.airspeed() end

mission = {}
function mission:get_current_nav_index() return math.floor(host.nav_index()) end
function mission:set_current_cmd(seq) return host.set_current(seq) end

gcs = {}
function gcs:send_text(sev, text) host.send_text(sev, text) end
function gcs:send_named_float(name, value) host.send_named_float(name, value) end
function gcs:last_seen() return u32(host.gcs_last_seen_ms()) end
function gcs:run_command_int(cmd, args)
  return host.run_command_int(cmd, args.p1 or 0, args.p2 or 0, args.p3 or 0, args.p4 or 0)
end

io = {}
local F = {}
F.__index = F
function F:read(fmt)
  self.i = self.i + 1
  return self.lines[self.i]
end
function F:close() end
function io.open(path, mode)
  local text = host.read_file(path)
  if text == nil then return nil, path .. ': No such file or directory' end
  local lines = {}
  for line in (text .. '\n'):gmatch('(.-)\r?\n') do lines[#lines + 1] = line end
  if lines[#lines] == '' then lines[#lines] = nil end
  return setmetatable({lines = lines, i = 0}, F)
end
"""


class ScriptHost(Protocol):
    """What the fake scripting API reads and does (units as ArduPilot's: ms, 1e-7 deg, cm, m/s NED)."""

    def millis(self) -> int: ...
    def gps_time(self) -> tuple[int, int, int] | None: ...  # week, week ms of the last fix, millis() of that fix
    def location(self) -> tuple[int, int, int] | None: ...
    def velocity_ned(self) -> tuple[float, float, float] | None: ...
    def wind_ned(self) -> tuple[float, float, float] | None: ...
    def airspeed(self) -> float | None: ...
    def nav_index(self) -> int: ...
    def set_current(self, seq: int) -> bool: ...
    def run_command_int(self, command: int, p1: float, p2: float, p3: float, p4: float) -> int: ...
    def gcs_last_seen_ms(self) -> int: ...
    def send_text(self, severity: int, text: str) -> None: ...
    def send_named_float(self, name: str, value: float) -> None: ...
    def add_param(self, name: str, default: float) -> bool: ...
    def get_param(self, name: str) -> float | None: ...
    def set_param(self, name: str, value: float) -> bool: ...
    def read_file(self, path: str) -> str | None: ...


def lua_runtime():
    """A lupa LuaRuntime: Lua 5.3 (ArduPilot's) when this lupa has it, else its default."""
    for name in ("lupa.lua53", "lupa.lua54", "lupa"):
        try:
            mod: Any = importlib.import_module(name)
        except ImportError:
            continue
        return mod.LuaRuntime(unpack_returned_tuples=True)
    raise RuntimeError("the mock vehicle's Lua scripts need lupa (pip install lupa)")


class ScriptRunner:
    """Run one ArduPilot Lua script on ``host``'s clock, as ArduPilot's scheduler does.

    ``export``: a Lua table the script may fill (``MAVPLAN_EXPORT``) for tests.
    Errors stop the script, as on the vehicle; the message is in :attr:`error`.
    """

    def __init__(self, source: str, host: ScriptHost, *, name: str = "script.lua"):
        self.lua = lua_runtime()
        self.host = host
        self.name = name
        self.lua.execute("MAVPLAN_EXPORT = {}")
        self.lua.eval("function(src, host) return load(src, '=prelude')(host) end")(PRELUDE, host)
        chunk = self.lua.eval("function(src, name) local f, err = load(src, '@' .. name) if f == nil then error(err) end return f end")
        self._chunk = chunk(source, name)
        self._call = self.lua.eval("function(f) local r = table.pack(pcall(f)) return r[1], r[2], r[3] end")
        self._fn: Any = None
        self._due_ms: float | None = None
        self.error: str | None = None
        self.calls = 0

    @property
    def export(self):
        return self.lua.globals().MAVPLAN_EXPORT

    def step(self) -> None:
        """Run the script if it is due at ``host.millis()`` (the first call runs the chunk)."""
        if self.error is not None:
            return
        now = self.host.millis()
        if self._due_ms is not None and now < self._due_ms:
            return
        target = self._chunk if self._fn is None else self._fn
        ok, fn, delay = self._call(target)
        self.calls += 1
        if not ok:
            self.error = str(fn)
            self.host.send_text(3, f"Lua: {self.name}: {fn}")
            return
        if fn is None:
            self.error = "finished"
            return
        self._fn = fn
        self._due_ms = now + float(delay or 0)


def gps_week_ms_of_unix(unix_s: float) -> tuple[int, int]:
    """(GPS week, milliseconds of the week) at Unix time ``unix_s``."""
    total = int(math.floor((unix_s - GPS_EPOCH_UNIX_S + GPS_LEAP_S) * 1000.0))
    week, ms = divmod(total, WEEK_MS)
    return week, ms


class AutopilotHost:
    """The scripting API bound to a flying mock (:class:`~mavplan.link.mock_vehicle.autopilot.Autopilot`).

    GPS time is the mock's SYSTEM_TIME clock (Unix at the mock's start plus
    its sim seconds), delivered as 5 Hz fixes; the scripts directory is the
    script's own directory (``scripts/NAME`` reads ``<that dir>/NAME``).
    """

    def __init__(self, autopilot: Autopilot, scripts_dir: Path):
        self.ap = autopilot
        self.scripts_dir = Path(scripts_dir)

    def millis(self) -> int:
        return int(self.ap.sim_now() * 1000.0)

    def gps_time(self) -> tuple[int, int, int] | None:
        ap = self.ap
        sim = ap.sim_now()
        if sim < ap.boot["gps_s"]:
            return None
        now_ms = int(sim * 1000.0)
        age = now_ms % GPS_PERIOD_MS
        week, ms = gps_week_ms_of_unix(ap.unix_at(sim - age / 1000.0))
        return week, ms, now_ms - age

    def location(self) -> tuple[int, int, int] | None:
        ap = self.ap
        if ap.sim_now() < ap.boot["gps_s"]:
            return None
        s = ap.state
        lat, lon = ap.frame.to_lat_lon(s.north, s.east)
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((ap.frame.alt0 + s.up) * 100))

    def velocity_ned(self) -> tuple[float, float, float]:
        s = self.ap.state
        vn, ve = s.ground_velocity(self.ap.wind())
        return vn, ve, -s.climb

    def wind_ned(self) -> tuple[float, float, float]:
        wn, we = self.ap.wind().velocity_ne(self.ap.state.up)
        return wn, we, 0.0

    def airspeed(self) -> float | None:
        return float(self.ap.state.airspeed)

    def nav_index(self) -> int:
        return int(self.ap.get_current())

    def set_current(self, seq: int) -> bool:
        return self.ap.script_set_current(int(seq))

    def run_command_int(self, command: int, p1: float, p2: float, p3: float, p4: float) -> int:
        return self.ap.script_command(int(command), float(p1), float(p2), float(p3), float(p4))

    def gcs_last_seen_ms(self) -> int:
        return self.ap.gcs_last_seen_ms()

    def send_text(self, severity: int, text: str) -> None:
        self.ap.text(str(text), int(severity))

    def send_named_float(self, name: str, value: float) -> None:
        self.ap.named_float(str(name), float(value))

    def add_param(self, name: str, default: float) -> bool:
        return self.ap.params.add(str(name), float(default))

    def get_param(self, name: str) -> float | None:
        name = str(name)
        return self.ap.params[name] if name in self.ap.params else None

    def set_param(self, name: str, value: float) -> bool:
        return self.ap.params.set(str(name), float(value))

    def read_file(self, path: str) -> str | None:
        path = str(path)
        for prefix in ("scripts/", "APM/scripts/", "/APM/scripts/"):
            if path.startswith(prefix):
                f = self.scripts_dir / path[len(prefix):]
                return f.read_text(encoding="utf-8") if f.is_file() else None
        return None


class VirtualFsHost(AutopilotHost):
    """:class:`AutopilotHost` whose scripts directory is a mock's MAVFTP filesystem (``folder`` in ``fs``, a
    :class:`~mavplan.link.mock_vehicle.ftp.VirtualFs`): scripts put there with MAVFTP read their files from it."""

    def __init__(self, autopilot: Autopilot, fs: Any, folder: str):
        super().__init__(autopilot, Path(folder))
        self.fs = fs
        self.folder = folder.rstrip("/")

    def read_file(self, path: str) -> str | None:
        path = str(path)
        for prefix in ("scripts/", "APM/scripts/", "/APM/scripts/"):
            if path.startswith(prefix):
                data = self.fs.files.get(f"{self.folder}/{path[len(prefix):]}")
                return data.decode("utf-8") if data is not None else None
        return None
