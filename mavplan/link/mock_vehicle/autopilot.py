"""The flying side of a mock vehicle: sim clock, arming, modes, commands, telemetry streams, mission execution.

Enabled with ``MockVehicleConfig(fly=True)``.  It drives the kinematic model
of ``flight.py`` and answers at the MAVLink level the way the real firmware
did when we asked it (ArduPlane V4.7.0-dev SITL, PX4 v1.17-dev SIH with the
tuned airframe 10046; see ``mavplan mock-vehicle --help`` and the notes
below).  Everything runs on the vehicle's own *sim clock*: ``speedup`` sim
seconds pass per wall second, counted from this vehicle's boot, and every
``time_boot_ms`` and stream rate is in sim time (as SITL does).

Seen on the real firmware and reproduced here
---------------------------------------------
Heartbeat: MAV_TYPE_FIXED_WING; ArduPilot custom_mode = the Plane mode
number (MANUAL 0, AUTO 10, RTL 11, LOITER 12, TAKEOFF 13, GUIDED 15;
INITIALISING 16 with MAV_STATE_CALIBRATING for its first second), base_mode
MANUAL_INPUT|STABILIZE|CUSTOM (81; +GUIDED 8 in AUTO/RTL/LOITER/GUIDED/
TAKEOFF) plus SAFETY_ARMED 128; PX4 custom_mode = main << 16 | sub << 24
(AUTO 4 with LOITER 3, MISSION 4, RTL 5, TAKEOFF 2, LAND 6), base_mode 29
(+128 armed), MAV_STATE_UNINIT until ~4.4 s after boot.  STANDBY on the
ground, ACTIVE when armed.

Arming: ArduPilot refuses for the first ``arm_delay_s`` (~23 s on SITL) with
MAV_RESULT_FAILED and a CRITICAL "Arm: Gyros inconsistent" (before its GPS
fix: "Arm: GPS 1: Bad fix"); PX4 refuses for ~4.6 s with
TEMPORARILY_REJECTED and "Arming denied: Resolve system health failures
first" (in two 50-character STATUSTEXT chunks, as PX4 sends it).  Disarm in
flight: ArduPilot FAILED, PX4 TEMPORARILY_REJECTED.

DO_CHANGE_SPEED: ArduPilot only in AUTO / GUIDED (else FAILED); speed type
0 inside AIRSPEED_MIN..MAX sets the airspeed ("Set airspeed N m/s"), outside
FAILED, -2 = AIRSPEED_CRUISE; type 1 is accepted and only says "Set
groundspeed N".  COMMAND_LONG and COMMAND_INT alike.  PX4: COMMAND_LONG
ACCEPTED in every mode and for any value (45 m/s flew FW_AIRSPD_MAX 20, 5 m/s
and -1 changed nothing, 12 flew 12); COMMAND_INT answered
MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME (frames 0 and 2 both).
DO_SET_MISSION_CURRENT: ArduPilot ACCEPTED (DENIED out of range); PX4
UNSUPPORTED always (release a hold with MISSION_SET_CURRENT).  NAV_LAND as a
command: ArduPilot UNSUPPORTED, PX4 ACCEPTED ("Landing at current
position").  NAV_RETURN_TO_LAUNCH: both ACCEPTED (PX4 "Returning to
launch").  SET_MESSAGE_INTERVAL, REQUEST_MESSAGE: ACCEPTED.

Streams (sim Hz): ArduPilot starts everything at 1 Hz and
REQUEST_DATA_STREAM sets groups; PX4's GCS link streams at its own rates
(the mock's are lower than PX4's 30-50 Hz position and attitude), no
SYSTEM_TIME unless asked, and never NAV_CONTROLLER_OUTPUT (SET_MESSAGE_INTERVAL
for it is ACCEPTED, yet none came, on the ground or flying a mission).  GPS_RAW_INT fix_type: ArduPilot SITL 6 (RTK fixed)
after ~10 s, PX4 3 after ~1.2 s.  MISSION_CURRENT: mission_state ACTIVE (3)
and mission_mode 1 while the mission runs, NOT_STARTED (2) / mode 0 in other
modes.  PX4 repeats its last MISSION_ITEM_REACHED.

Mission execution: ArduPlane completes a waypoint inside param2 (or
WP_RADIUS) - "Reached waypoint #N dist Dm" - or on crossing the line through
it perpendicular to the leg - "Passed waypoint #N dist Dm" - and announces
each item ("Mission: N WP", "Takeoff complete at 50.29m", "Set airspeed N
m/s").  PX4 switches at max(param2, NAV_ACC_RAD) ("Executing Mission",
"Takeoff detected"), only within NAV_FW_ALT_RAD of the waypoint's height:
inside the switch distance but farther off in height it circles the
waypoint (NAV_LOITER_RAD) until it is, and its heights change at
FW_T_CLMB_R_SP / FW_T_SINK_R_SP (TECS in AUTO).  Take-off: the
aircraft rolls along its heading, lifts off at the minimum airspeed and
climbs to the item's altitude (ArduPilot ignores its latitude / longitude).
Loiters circle the item's radius (ArduPilot LOITER_TIME: WP_LOITER_RAD);
NAV_LOITER_UNLIM never completes.  NAV_LAND glides to the point and touches
down; the vehicle disarms after LAND_DISARMDELAY / COM_DISARM_LAND.

Holds and legs (ArduPilot): ArduPilot's L1 controller ported (``flight.L1Controller``),
legs from the previous waypoint (from the aircraft after a mode change or a
set-current), waypoints completed at the L1 turn distance for the next turn
(``verify_nav_wp``), the SITL plane's measured turn response and EAS->TAS;
held to ArduPlane SITL recordings of 80 m holds (radius within 0.9 m, period
within 0.8 %, equal vehicles in equal wind without phase drift: docs/holds.md).
Home altitude: PX4's SIH_LOC_H0 when given, and ``gps_alt_offset_m``
(``MockVehicleConfig.vehicle_home``).

Modelled without checking on the real firmware: the exact take-off /
landing geometry and texts (ArduPilot "Land complete", PX4 "Landing
detected"), the end of an ArduPilot mission ("Mission complete, changing
mode to RTL", from ArduPlane's source), RTL (fly home at RTL_ALTITUDE /
RTL_RETURN_ALT and circle), GUIDED (circles where it is), manual modes
(hold heading, height and airspeed), NAV_TAKEOFF as a command (TAKEOFF
mode), the
ArduPilot "upload while booting" NO_SPACE (issue 9's observation: answered
NO_SPACE for the first 3 sim seconds), and PX4's "mission finished" quirk from
the SITL notes (the same mission uploaded again after it finished keeps its end
index; arming in AUTO.MISSION then says "Mission finished, landed" and stays).
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from mavplan.link.connection import mavlink  # first: forces MAVLink 2
from mavplan.link.mock_vehicle.failsafe import link_loss_action
from mavplan.link.mock_vehicle.flight import (
    Airframe,
    Demand,
    FlightState,
    L1Controller,
    LocalFrame,
    Wind,
    isa_eas2tas,
    l1_accel,
    leg_accel,
    leg_track,
    loiter_accel,
    step,
    wrap_pi,
)
from mavplan.link.mock_vehicle.params import Params
from mavplan.mission.items import Firmware, MissionItem, deg_to_e7

if TYPE_CHECKING:
    from mavplan.link.mock_vehicle.config import MockVehicleConfig

C = mavlink
_AP, _PX4 = Firmware.ARDUPILOT, Firmware.PX4
#: Vehicle seconds from the ack of a mission uploaded in flight until PX4 flies its current item anew (a
#: NAV_LOITER_TIME's timer starts then): 2.2 s in PX4 v1.17 SIH (mavplan.fly.px4, "a hold that ends on board")
PX4_MISSION_TAKE_S = 2.2

# ArduPlane mode numbers (custom_mode)
AP_MANUAL, AP_CIRCLE, AP_STABILIZE, AP_FBWA, AP_FBWB, AP_CRUISE = 0, 1, 2, 5, 6, 7
AP_AUTO, AP_RTL, AP_LOITER, AP_TAKEOFF, AP_GUIDED, AP_INITIALISING = 10, 11, 12, 13, 15, 16
AP_MODES = {AP_MANUAL: "MANUAL", AP_CIRCLE: "CIRCLE", AP_STABILIZE: "STABILIZE", AP_FBWA: "FBWA",
            AP_FBWB: "FBWB", AP_CRUISE: "CRUISE", AP_AUTO: "AUTO", AP_RTL: "RTL", AP_LOITER: "LOITER",
            AP_TAKEOFF: "TAKEOFF", AP_GUIDED: "GUIDED"}
# PX4: (main, sub)
PX4_AUTO = 4
PX4_TAKEOFF, PX4_LOITER, PX4_MISSION, PX4_RTL, PX4_LAND = 2, 3, 4, 5, 6


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's HEARTBEAT custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


#: Abstract behaviours both firmwares' modes map to.
HOLD, MISSION, RTL, LOITER, TAKEOFF, LAND = "hold", "mission", "rtl", "loiter", "takeoff", "land"

#: Boot timeline in sim seconds (firmware default), measured on the real SITL.
BOOT = {_AP: {"init_s": 0.7, "gps_s": 10.0, "arm_s": 23.0, "storage_s": 3.0},
        _PX4: {"init_s": 4.4, "gps_s": 1.2, "arm_s": 4.6, "storage_s": 0.0}}

#: Telemetry: message name -> default interval in sim seconds (None: off until requested).
AP_STREAMS: dict[str, float | None] = {
    "HEARTBEAT": 1.0, "GLOBAL_POSITION_INT": 1.0, "GPS_RAW_INT": 1.0, "VFR_HUD": 1.0, "ATTITUDE": 1.0,
    "SYS_STATUS": 1.0, "SYSTEM_TIME": 1.0, "MISSION_CURRENT": 1.0, "NAV_CONTROLLER_OUTPUT": 1.0,
    "HOME_POSITION": 5.0, "EXTENDED_SYS_STATE": None,
}
PX4_STREAMS: dict[str, float | None] = {
    "HEARTBEAT": 1.0, "GLOBAL_POSITION_INT": 0.1, "GPS_RAW_INT": 0.25, "VFR_HUD": 0.25, "ATTITUDE": 0.1,
    "SYS_STATUS": 1.0, "SYSTEM_TIME": None, "MISSION_CURRENT": 1.0, "NAV_CONTROLLER_OUTPUT": None,
    "HOME_POSITION": 2.0, "EXTENDED_SYS_STATE": 1.0,
}
#: ArduPilot's REQUEST_DATA_STREAM groups (GCS_MAVLink stream ids) -> messages.
AP_STREAM_GROUPS = {
    C.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "MISSION_CURRENT", "GPS_RAW_INT", "NAV_CONTROLLER_OUTPUT"),
    C.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT",),
    C.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    C.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    C.MAV_DATA_STREAM_EXTRA3: ("SYSTEM_TIME",),
}
_MSG_IDS = {name: getattr(C, f"MAVLINK_MSG_ID_{name}") for name in AP_STREAMS}
_MSG_NAMES = {v: k for k, v in _MSG_IDS.items()}

#: ArduPilot's short names of mission commands ("Mission: 4 WP").
_AP_CMD_NAMES = {
    C.MAV_CMD_NAV_WAYPOINT: "WP", C.MAV_CMD_NAV_LOITER_UNLIM: "LoitUnlim", C.MAV_CMD_NAV_LOITER_TURNS: "LoitTurns",
    C.MAV_CMD_NAV_LOITER_TIME: "LoitTime", C.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL", C.MAV_CMD_NAV_LAND: "Land",
    C.MAV_CMD_NAV_TAKEOFF: "Takeoff", C.MAV_CMD_NAV_LOITER_TO_ALT: "LoitAltitude", C.MAV_CMD_DO_JUMP: "Jump",
    C.MAV_CMD_DO_CHANGE_SPEED: "ChangeSpeed", C.MAV_CMD_DO_LAND_START: "LandStart",
}
_NAV_COMMANDS = {
    C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_LOITER_UNLIM, C.MAV_CMD_NAV_LOITER_TURNS, C.MAV_CMD_NAV_LOITER_TIME,
    C.MAV_CMD_NAV_RETURN_TO_LAUNCH, C.MAV_CMD_NAV_LAND, C.MAV_CMD_NAV_TAKEOFF, C.MAV_CMD_NAV_LOITER_TO_ALT,
}
_RELATIVE_FRAMES = {C.MAV_FRAME_GLOBAL_RELATIVE_ALT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
_DT = 0.05  # physics step, sim seconds

#: ArduPlane SITL's plane airframe, measured on an 80 m NAV_LOITER_UNLIM at 22 m/s in still air
#: (tests/link/mock_vehicle/recordings/arduplane_holds.json): it flew V^2 / R = 23.527^2 / 96.865 =
#: 5.714 m/s^2 of lateral acceleration at a mean bank of 37.97 deg (g tan(bank) = 7.655 m/s^2), and
#: its bank followed the L1 demand to 0.1 deg (38.08 deg demanded): it turns at 0.747 of a coordinated turn.
SITL_PLANE_TURN_RESPONSE = 0.747
#: PX4 SIH's airspeed after a DO_CHANGE_SPEED: a first-order lag of this many seconds (fitted to 16 campaign
#: flights of airframe 10046, rms 0.8 m/s; TECS's FW_T_TAS_TC 5 s).
PX4_AIRSPEED_TAU_S = 5.0
#: Its ground speed over its reported airspeed in still air: 23.527 / 22.002 = 1.069 at 704 m AMSL, of
#: which ISA's EAS2TAS is 1.034; the rest, 1.034, is taken as SITL's airspeed model (any altitude).
SITL_PLANE_AIRSPEED_FACTOR = 1.0693 / isa_eas2tas(704.0)
#: MAV_RESULT 9 (newer common.xml than some pymavlink releases): the command cannot take this frame.
MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME = getattr(C, "MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME", 9)


class SimClock:
    """A vehicle's boot clock: ``speedup`` sim seconds per wall second since its boot (``wall`` is injectable).

    :meth:`set_speedup` changes the pace from now on, as a loaded machine slows a real simulator: the
    clock is piecewise linear in wall time, continuous, and :meth:`at` reads any wall instant of it.
    """

    def __init__(self, speedup: float, offset_s: float = 0.0, wall: Callable[[], float] = time.monotonic):
        if not speedup > 0:
            raise ValueError(f"speedup = {speedup!r}, expected > 0")
        self.speedup = speedup
        self._wall = wall
        self._pieces: list[tuple[float, float, float]] = [(wall(), offset_s, speedup)]  # (wall from, sim then, pace)

    def reboot(self) -> None:
        self._pieces = [(self._wall(), 0.0, self.speedup)]

    def set_speedup(self, speedup: float) -> None:
        """From now on, ``speedup`` sim seconds per wall second."""
        if not speedup > 0:
            raise ValueError(f"speedup = {speedup!r}, expected > 0")
        now = self._wall()
        self._pieces.append((now, self.at(now), speedup))
        self.speedup = speedup

    def at(self, wall_now: float) -> float:
        """Sim seconds since boot at wall time ``wall_now``."""
        piece = self._pieces[0]
        for p in reversed(self._pieces):
            if p[0] <= wall_now:
                piece = p
                break
        wall_from, sim_from, pace = piece
        return sim_from + (wall_now - wall_from) * pace

    def now(self) -> float:
        return self.at(self._wall())

    def boot_ms(self, wall_now: float) -> int:
        return int(self.at(wall_now) * 1000.0) & 0xFFFFFFFF


@dataclass
class FlightSnapshot:
    """The true state of a flying mock (for tests and demos), in SI units and degrees."""

    sim_s: float
    lat: float
    lon: float
    alt_amsl: float
    up: float
    airspeed: float  # equivalent airspeed, as VFR_HUD reports it
    airspeed_target: float
    groundspeed: float
    heading_deg: float
    course_deg: float
    climb: float
    bank_deg: float
    on_ground: bool
    armed: bool
    mode: str
    custom_mode: int
    current_seq: int
    wind_ne: tuple[float, float]
    true_airspeed: float = 0.0


@dataclass
class _Nav:
    """Progress on the current NAV item."""

    seq: int
    start: tuple[float, float]  # leg start (north, east)
    start_up: float
    on_circle_s: float | None = None  # sim time the loiter circle was joined
    turn_angle_deg: float = 90.0  # ArduPlane: the turn at this waypoint onto the next leg (setup_turn_angle)
    turned: float = 0.0  # rad turned on the circle (LOITER_TURNS)
    alt_loiter: bool = False  # PX4: circling a waypoint to reach its height (NAV_FW_ALT_RAD)
    done: bool = False
    item: MissionItem | None = None  # the item as begun (PX4 flies it until it takes a new mission)


@dataclass
class _Stream:
    interval: float | None
    due: float = 0.0


@dataclass
class _Target:
    """Where a mode flies: a circle (loiter / RTL) or a climb (take-off)."""

    center: tuple[float, float]
    up: float
    radius: float
    clockwise: bool = True
    climb_to: float | None = None
    started: bool = False


@dataclass
class Autopilot:
    """The flight side of one mock vehicle; called under the vehicle's lock."""

    config: MockVehicleConfig
    send: Callable[[object], None]
    items: Callable[[], list[MissionItem]]
    get_current: Callable[[], int]
    set_current: Callable[[int], None]
    statustext_log: list[str]
    wall: Callable[[], float] = time.monotonic
    # state (filled in __post_init__)
    firmware: Firmware = field(init=False)
    clock: SimClock = field(init=False)
    params: Params = field(init=False)
    state: FlightState = field(init=False)

    def __post_init__(self) -> None:
        cfg = self.config
        self.firmware = cfg.firmware
        self.clock = SimClock(cfg.speedup, cfg.boot_offset_s, self.wall)
        overrides = dict(cfg.params)
        if self.firmware is _AP:
            wind = cfg.wind or Wind()
            overrides.setdefault("SIM_WIND_SPD", wind.speed)
            overrides.setdefault("SIM_WIND_DIR", wind.direction_deg)
            overrides.setdefault("SIM_WIND_TURB", wind.turbulence)
            overrides.setdefault("SIM_SPEEDUP", cfg.speedup)
            overrides.setdefault("SYSID_THISMAV", cfg.sysid)
        else:
            overrides.setdefault("MAV_SYS_ID", cfg.sysid)
        from mavplan.link.mock_vehicle.params import SCRIPTING_PARAMETERS

        if cfg.lua_script is not None and cfg.scripting:
            overrides.setdefault("SCR_ENABLE", 1.0)  # a vehicle running a script has scripting on

        self.params = Params(self.firmware, overrides, exclude=() if cfg.scripting else SCRIPTING_PARAMETERS)
        self._px4_wind = cfg.wind or Wind()
        lat, lon, alt = cfg.vehicle_home
        if self.firmware is _PX4:
            self.params.set("SIH_LOC_H0", alt - cfg.gps_alt_offset_m)
        self.frame = LocalFrame(lat, lon, alt)
        self.state = FlightState(heading=math.radians(cfg.heading_deg))
        self.boot = dict(BOOT[self.firmware])
        if cfg.arm_delay_s is not None:
            self.boot["arm_s"] = cfg.arm_delay_s
            self.boot["gps_s"] = min(self.boot["gps_s"], cfg.arm_delay_s)
            self.boot["init_s"] = min(self.boot["init_s"], cfg.arm_delay_s)
        self.armed = False
        self.mode = AP_MANUAL if self.firmware is _AP else px4_custom_mode(PX4_AUTO, PX4_LOITER)
        self.airspeed_target = self._cruise()
        self._rng = random.Random(cfg.seed + 7919 * cfg.sysid)
        self._last_wall = self.wall()
        self._sim = 0.0  # sim seconds integrated (physics time, continuous across reboots)
        self._restart_at: float | None = None  # PX4: when a mission taken in flight restarts its current item
        self._nav: _Nav | None = None
        self.l1 = L1Controller()  # ArduPilot's lateral guidance (its state: indecision guard, integrator)
        self._prev_point: tuple[float, float] | None = None  # ArduPlane's prev_WP_loc for the next leg
        self._target: _Target | None = None
        self._jumps: dict[int, int] = {}
        self._last_reached: int | None = None
        self.mission_finished = False
        self._landed_at: float | None = None
        self._texts_sent = 0
        table = AP_STREAMS if self.firmware is _AP else PX4_STREAMS
        self.streams = {name: _Stream(interval) for name, interval in table.items()}
        self._min_interval = cfg.speedup / cfg.max_stream_hz_wall if cfg.max_stream_hz_wall > 0 else 0.0
        self._start_unix = time.time()
        self.last_gcs_wall: float | None = None  # when a ground station's HEARTBEAT last arrived (gcs:last_seen)
        self.script = None  # a ScriptRunner (config.lua_script)
        self._script_wall: float | None = None
        if cfg.lua_script is not None:
            from pathlib import Path

            from mavplan.link.mock_vehicle.lua import AutopilotHost, ScriptRunner

            path = Path(cfg.lua_script)
            self.script = ScriptRunner(path.read_text(encoding="utf-8"), AutopilotHost(self, path.parent), name=path.name)
        self._gcs_heard_sim: float | None = None  # sim s of the last ground-station heartbeat (failsafe.py)
        self._gcs_failsafe = False

    # ------------------------------------------------------------------ derived values

    def _cruise(self) -> float:
        return self.params["AIRSPEED_CRUISE"] if self.firmware is _AP else self.params["FW_AIRSPD_TRIM"]

    def eas2tas(self) -> float:
        """The firmware's own EAS2TAS estimate at the aircraft's altitude (ISA): ArduPlane scales loiter radii by its square."""
        return isa_eas2tas(self.frame.alt0 + self.state.up)

    def airframe(self) -> Airframe:
        p = self.params
        if self.firmware is _AP:
            return Airframe(p["AIRSPEED_MIN"], p["AIRSPEED_MAX"], p["ROLL_LIMIT_DEG"], p["TECS_CLMB_MAX"],
                            p["TECS_SINK_MAX"], turn_response=SITL_PLANE_TURN_RESPONSE,
                            tas_per_eas=self.eas2tas() * SITL_PLANE_AIRSPEED_FACTOR)
        return Airframe(p["FW_AIRSPD_MIN"], p["FW_AIRSPD_MAX"], p["FW_R_LIM"], p["FW_T_CLMB_MAX"], p["FW_T_SINK_MAX"],
                        airspeed_tau_s=PX4_AIRSPEED_TAU_S)

    def wind(self) -> Wind:
        if self.firmware is _AP:
            p = self.params
            return Wind(p["SIM_WIND_SPD"], p["SIM_WIND_DIR"], p["SIM_WIND_TURB"], p["SIM_WIND_T_ALT"])
        return self._px4_wind

    def _l1(self) -> float:
        v = max(self.state.airspeed, 10.0)
        if self.firmware is _AP:
            return self.params["NAVL1_DAMPING"] * self.params["NAVL1_PERIOD"] * v / math.pi
        return 0.75 * self.params["NPFG_PERIOD"] * v / math.pi

    def _loiter_radius(self) -> float:
        return abs(self.params["WP_LOITER_RAD"] if self.firmware is _AP else self.params["NAV_LOITER_RAD"])

    def sim_now(self, wall_now: float | None = None) -> float:
        if wall_now is None:
            wall_now = self._script_wall
        return self.clock.at(self.wall() if wall_now is None else wall_now)

    # ------------------------------------------------------------------ what a Lua script does (mock_vehicle.lua)

    def unix_at(self, sim_s: float) -> float:
        """The vehicle's Unix time (its SYSTEM_TIME clock) at boot time ``sim_s``."""
        return self._start_unix + sim_s

    def gcs_last_seen_ms(self) -> int:
        """Boot ms of the last ground-station HEARTBEAT (0: never), as ArduPilot's ``gcs:last_seen()``."""
        if self.last_gcs_wall is None:
            return 0
        return max(0, int(self.clock.at(self.last_gcs_wall) * 1000.0))

    def script_set_current(self, seq: int) -> bool:
        """``mission:set_current_cmd``: make ``seq`` current (and fly to it in AUTO); False out of range."""
        items = self._mission()
        if not 1 <= seq < len(items):
            return False
        self.set_current(seq)
        self.on_current_changed(seq)
        return True

    def script_command(self, command: int, p1: float, p2: float, p3: float, p4: float) -> int:
        """``gcs:run_command_int``: the commands a script may run here (DO_CHANGE_SPEED), else UNSUPPORTED."""
        if command == C.MAV_CMD_DO_CHANGE_SPEED:
            return self._change_speed_command(int(p1), p2, True)
        return C.MAV_RESULT_UNSUPPORTED

    def named_float(self, name: str, value: float) -> None:
        """NAMED_VALUE_FLOAT (``gcs:send_named_float``), stamped with the boot time."""
        self.send(C.MAVLink_named_value_float_message(self.clock.boot_ms(self.wall()), name.encode("ascii")[:10], value))

    def behaviour(self) -> str:
        m = self.mode
        if self.firmware is _AP:
            return {AP_AUTO: MISSION, AP_RTL: RTL, AP_LOITER: LOITER, AP_CIRCLE: LOITER, AP_GUIDED: LOITER,
                    AP_TAKEOFF: TAKEOFF}.get(m, HOLD)
        main, sub = (m >> 16) & 0xFF, (m >> 24) & 0xFF
        if main != PX4_AUTO:
            return HOLD
        return {PX4_MISSION: MISSION, PX4_RTL: RTL, PX4_LOITER: LOITER, PX4_TAKEOFF: TAKEOFF, PX4_LAND: LAND}.get(sub, LOITER)

    def mode_name(self) -> str:
        if self.firmware is _AP:
            return AP_MODES.get(self.mode, str(self.mode))
        sub = (self.mode >> 24) & 0xFF
        return {PX4_MISSION: "AUTO.MISSION", PX4_RTL: "AUTO.RTL", PX4_LOITER: "AUTO.LOITER",
                PX4_TAKEOFF: "AUTO.TAKEOFF", PX4_LAND: "AUTO.LAND"}.get(sub, f"PX4 {self.mode:#x}")

    def booting(self, wall_now: float) -> bool:
        return self.sim_now(wall_now) < self.boot["init_s"]

    def refuses_upload(self, wall_now: float) -> bool:
        """ArduPilot answers NO_SPACE while its mission storage is not up yet (seen right after SITL starts)."""
        return self.sim_now(wall_now) < self.boot["storage_s"]

    def snapshot(self) -> FlightSnapshot:
        s, wind = self.state, self.wind()
        lat, lon = self.frame.to_lat_lon(s.north, s.east)
        return FlightSnapshot(
            sim_s=self.sim_now(), lat=lat, lon=lon, alt_amsl=self.frame.alt0 + s.up, up=s.up,
            airspeed=s.airspeed / self.airframe().tas_per_eas, airspeed_target=self.airspeed_target,
            groundspeed=s.groundspeed(wind), true_airspeed=s.airspeed,
            heading_deg=math.degrees(s.heading) % 360, course_deg=math.degrees(s.course(wind)) % 360,
            climb=s.climb, bank_deg=math.degrees(s.bank), on_ground=s.on_ground, armed=self.armed,
            mode=self.mode_name(), custom_mode=self.mode, current_seq=self.get_current(),
            wind_ne=wind.velocity_ne(s.up),
        )

    def failsafe(self, text: str) -> None:
        """Fault injection: the firmware leaves its mode on its own (PX4's geofence failsafe: Hold), says ``text``
        and loiters where it is."""
        self.text(text, C.MAV_SEVERITY_CRITICAL)
        self._enter(LOITER)

    # ------------------------------------------------------------------ sending

    def text(self, text: str, severity: int = C.MAV_SEVERITY_INFO) -> None:
        """STATUSTEXT; PX4 splits long texts into 50-character chunks with one id, as the real one does."""
        self.statustext_log.append(text)
        data = text.encode("ascii", "replace")
        if self.firmware is _PX4 and len(data) > 50:
            self._texts_sent = (self._texts_sent + 1) % 65536
            for i in range(0, len(data), 50):
                self.send(C.MAVLink_statustext_message(severity, data[i : i + 50], self._texts_sent, i // 50))
            return
        self.send(C.MAVLink_statustext_message(severity, data[:50]))

    def heartbeat(self, wall_now: float | None = None):
        wall_now = self.wall() if wall_now is None else wall_now
        booting = self.booting(wall_now)
        if self.firmware is _AP:
            custom = AP_INITIALISING if booting else self.mode
            base = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED
            base |= 0 if booting else C.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if self.mode in (AP_AUTO, AP_RTL, AP_LOITER, AP_GUIDED, AP_TAKEOFF, AP_CIRCLE) and not booting:
                base |= C.MAV_MODE_FLAG_GUIDED_ENABLED
            status = C.MAV_STATE_CALIBRATING if booting else C.MAV_STATE_STANDBY
        else:
            custom = self.mode
            base = (C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | C.MAV_MODE_FLAG_AUTO_ENABLED
                    | C.MAV_MODE_FLAG_GUIDED_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED)
            status = C.MAV_STATE_UNINIT if booting else C.MAV_STATE_STANDBY
        if self.armed:
            base |= C.MAV_MODE_FLAG_SAFETY_ARMED
            status = C.MAV_STATE_ACTIVE
        return C.MAVLink_heartbeat_message(C.MAV_TYPE_FIXED_WING, self.firmware.mav_autopilot, base, custom, status, 3)

    def mission_current(self, seq: int, total: int):
        if total == 65535:
            state = C.MISSION_STATE_NO_MISSION
        elif self.mission_finished:
            state = C.MISSION_STATE_COMPLETE
        elif self.behaviour() == MISSION and self.armed:
            state = C.MISSION_STATE_ACTIVE
        else:
            state = C.MISSION_STATE_NOT_STARTED
        # mission_mode: 1 in mission mode; otherwise ArduPilot says 0 (unknown), PX4 2 (suspended), as seen on SITL.
        mode = 1 if self.behaviour() == MISSION else (0 if self.firmware is _AP else 2)
        return C.MAVLink_mission_current_message(seq, total, state, mode)

    def _message(self, name: str, wall_now: float):
        s, wind = self.state, self.wind()
        boot_ms = self.clock.boot_ms(wall_now)
        lat, lon = self.frame.to_lat_lon(s.north, s.east)
        alt_amsl = self.frame.alt0 + s.up
        vn, ve = s.ground_velocity(wind)
        heading_deg = math.degrees(s.heading) % 360.0
        if name == "HEARTBEAT":
            return self.heartbeat(wall_now)
        fixed = self.sim_now(wall_now) >= self.boot["gps_s"]
        if name == "GLOBAL_POSITION_INT":
            # No position before the first GPS fix: latitude / longitude 0.
            return C.MAVLink_global_position_int_message(
                boot_ms, deg_to_e7(lat) if fixed else 0, deg_to_e7(lon) if fixed else 0, int(alt_amsl * 1000), int(s.up * 1000),
                int(vn * 100), int(ve * 100), int(-s.climb * 100), int(heading_deg * 100) % 36000)
        if name == "GPS_RAW_INT":
            fix = 0 if not fixed else (6 if self.firmware is _AP else 3)
            course = math.degrees(s.course(wind)) % 360.0
            return C.MAVLink_gps_raw_int_message(
                int(self.clock.at(wall_now) * 1e6), fix, deg_to_e7(lat) if fixed else 0, deg_to_e7(lon) if fixed else 0,
                int(alt_amsl * 1000),
                121, 200, int(math.hypot(vn, ve) * 100), int(course * 100) % 36000, 10 if fix else 0,
                int(alt_amsl * 1000), 300, 300, 40, 0, 0)
        if name == "VFR_HUD":
            throttle = 0 if s.on_ground and not self.armed else int(min(100, max(0, 30 + 2 * s.airspeed)))
            eas = s.airspeed / self.airframe().tas_per_eas
            return C.MAVLink_vfr_hud_message(eas, math.hypot(vn, ve), int(round(heading_deg)) % 360,
                                             throttle, alt_amsl, s.climb)
        if name == "ATTITUDE":
            pitch = math.asin(max(-1.0, min(1.0, s.climb / s.airspeed))) if s.airspeed > 1 else 0.0
            return C.MAVLink_attitude_message(boot_ms, s.bank, pitch, wrap_pi(s.heading), 0.0, 0.0, s.turn_rate)
        if name == "SYS_STATUS":
            sensors = 0x1361F03F  # gyro, accel, mag, baro, airspeed, GPS, controls, AHRS (as ArduPlane SITL)
            return C.MAVLink_sys_status_message(sensors, sensors, sensors, 100, 12600, 0, 99, 0, 0, 0, 0, 0, 0)
        if name == "SYSTEM_TIME":
            return C.MAVLink_system_time_message(int((self._start_unix + self.clock.at(wall_now)) * 1e6), boot_ms)
        if name == "HOME_POSITION":
            return self.home_position(wall_now)
        if name == "EXTENDED_SYS_STATE":
            landed = C.MAV_LANDED_STATE_ON_GROUND if s.on_ground else C.MAV_LANDED_STATE_IN_AIR
            return C.MAVLink_extended_sys_state_message(C.MAV_VTOL_STATE_UNDEFINED, landed)
        if name == "NAV_CONTROLLER_OUTPUT":
            return self._nav_controller_output()
        return None  # MISSION_CURRENT: the protocol side sends it (it knows the plan)

    def home_position(self, wall_now: float | None = None):
        lat, lon, alt = self.config.vehicle_home
        usec = int(self.clock.at(self.wall() if wall_now is None else wall_now) * 1e6)
        return C.MAVLink_home_position_message(
            deg_to_e7(lat), deg_to_e7(lon), int(alt * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, usec)

    def _nav_controller_output(self):
        s = self.state
        bearing = target = math.degrees(s.heading)
        dist, xtrack, alt_err = 0.0, 0.0, 0.0
        goal = self._goal()
        if goal is not None:
            (n, e), up, leg_start = goal
            target = math.degrees(math.atan2(e - s.east, n - s.north))
            dist = math.hypot(n - s.north, e - s.east)
            alt_err = up - s.up
            if leg_start is not None:
                xtrack = leg_track(s.north, s.east, leg_start, (n, e)).cross
            bearing = target
        return C.MAVLink_nav_controller_output_message(
            math.degrees(s.bank_demand), 0.0, int(round(wrap_pi(math.radians(bearing)) * 180 / math.pi)),
            int(round(wrap_pi(math.radians(target)) * 180 / math.pi)), int(min(dist, 65535)), alt_err,
            self.airspeed_target - s.airspeed / self.airframe().tas_per_eas, xtrack)

    # ------------------------------------------------------------------ time

    def next_deadline(self, wall_now: float) -> float:
        """Wall seconds until a stream is due (the physics catches up on every tick)."""
        sim = self.clock.at(wall_now)
        dues = [st.due for st in self.streams.values() if st.interval is not None]
        step_wall = _DT * 4 / self.clock.speedup  # mission logic at least every 4 physics steps
        if not dues:
            return step_wall
        return max(0.0, min(min(dues) - sim, _DT * 4) / self.clock.speedup)

    def tick(self, wall_now: float, send_mission_current: Callable[[], None]) -> None:
        dt_total = max(0.0, self.clock.at(wall_now) - self.clock.at(self._last_wall))
        self._last_wall = wall_now
        dt_total = min(dt_total, 30.0)  # a stalled thread does not teleport the aircraft
        while dt_total > 1e-9:
            dt = min(_DT, dt_total)
            dt_total -= dt
            self._sim += dt
            if self._restart_at is not None and self._sim >= self._restart_at:
                self._restart_at = None
                if self.behaviour() == MISSION and self.armed and self._nav is not None:
                    self._begin(self.get_current(), announce=False)
            self._fly(dt)
            if self.script is not None:
                self._script_wall = wall_now - dt_total / self.clock.speedup  # the script's "now"
                try:
                    self.script.step()
                finally:
                    self._script_wall = None
            self._check_link_failsafe()
            if dt_total > 1e-9:  # catching up after a stall: each stream still reports at its own rate
                self._send_streams(wall_now - dt_total / self.clock.speedup, send_mission_current)
        self._send_streams(wall_now, send_mission_current)

    def gcs_seen(self, sysid: int, wall_now: float) -> None:
        """Any message from the ground station (system 255, ArduPilot's SYSID_MYGCS) keeps its failsafe off."""
        if sysid != 255:
            return
        self._gcs_heard_sim = self.sim_now(wall_now)
        if self._gcs_failsafe:
            self._gcs_failsafe = False
            self.text("GCS Failsafe Cleared", C.MAV_SEVERITY_WARNING)

    def _check_link_failsafe(self) -> None:
        """The ground-station failsafe (failsafe.py), raised once per silence, airborne and armed only."""
        if self._gcs_failsafe or self._gcs_heard_sim is None or not self.armed or self.state.on_ground:
            return
        action = link_loss_action(self.firmware, self.params, self.behaviour() == MISSION,
                                  self.clock.at(self.wall()) - self._gcs_heard_sim)
        if action is None:
            return
        self._gcs_failsafe = True
        self._enter(action.behaviour)
        self.text(action.text, C.MAV_SEVERITY_WARNING)

    def _send_streams(self, wall_now: float, send_mission_current: Callable[[], None]) -> None:
        """Send every stream due at the sim time of wall time ``wall_now``."""
        sim = self.clock.at(wall_now)
        for name, st in self.streams.items():
            if st.interval is None or sim < st.due:
                continue
            st.due = max(st.due + st.interval, sim + self._min_interval)
            if st.due < sim:
                st.due = sim + st.interval
            if name == "MISSION_CURRENT":
                send_mission_current()
                if self.firmware is _PX4 and self._last_reached is not None:
                    self.send(C.MAVLink_mission_item_reached_message(self._last_reached))
                continue
            if name == "NAV_CONTROLLER_OUTPUT" and self.firmware is _PX4:
                continue  # PX4 SITL accepts the interval but never sends it
            msg = self._message(name, wall_now)
            if msg is not None:
                self.send(msg)

    def streams_only_heartbeat(self) -> None:
        """A silent vehicle (fault injection) sends its heartbeat and nothing else."""
        for name, st in self.streams.items():
            if name != "HEARTBEAT":
                st.interval = None

    def reboot(self) -> None:
        self.clock.reboot()
        for st in self.streams.values():
            st.due = 0.0

    # ------------------------------------------------------------------ message handling

    def handle(self, msg, partner: tuple[int, int], wall_now: float) -> bool:
        """Messages the flight side answers; True when handled."""
        name = msg.get_type()
        if name == "HEARTBEAT":
            if msg.type == C.MAV_TYPE_GCS:
                self.last_gcs_wall = wall_now
            return False
        if name == "SET_MODE":
            if msg.target_system == self.config.sysid:
                self._set_mode_custom(msg.custom_mode, None)
            return True
        if name == "PARAM_REQUEST_READ":
            pname = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            pname = pname.rstrip("\x00")
            if msg.param_index >= 0 and not pname:
                names = self.params.names
                pname = names[msg.param_index] if msg.param_index < len(names) else ""
            if pname in self.params:
                self.send(self.params.message(pname))
            return True
        if name == "PARAM_REQUEST_LIST":
            for pname in self.params.names:
                self.send(self.params.message(pname))
            return True
        if name == "PARAM_SET":
            pname = (msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()).rstrip("\x00")
            if self.params.set(pname, self.params.decode(pname, msg.param_value)):
                self.send(self.params.message(pname))
            return True
        if name == "REQUEST_DATA_STREAM":
            if self.firmware is _AP:
                self._request_data_stream(msg.req_stream_id, msg.req_message_rate, msg.start_stop)
            return True
        return False

    def _request_data_stream(self, stream_id: int, rate_hz: int, start: int) -> None:
        groups = AP_STREAM_GROUPS.values() if stream_id == C.MAV_DATA_STREAM_ALL else [AP_STREAM_GROUPS.get(stream_id, ())]
        for names in groups:
            for name in names:
                st = self.streams[name]
                st.interval = 1.0 / rate_hz if (start and rate_hz > 0) else None
                st.due = 0.0

    def command(self, msg, partner: tuple[int, int], wall_now: float) -> tuple[int, object | None] | None:
        """(MAV_RESULT, reply message) for commands the flight side owns; None: not ours."""
        cmd = msg.command
        is_int = msg.get_type() == "COMMAND_INT"
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        ap = self.firmware is _AP
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p[0] >= 0.5, int(p[1]) == 21196, wall_now), None
        if cmd == C.MAV_CMD_DO_SET_MODE:
            if ap:
                return self._set_mode_custom(int(p[1]), None), None
            return self._set_mode_custom(int(p[1]), int(p[2])), None
        if cmd == C.MAV_CMD_DO_CHANGE_SPEED:
            return self._change_speed_command(int(p[0]), p[1], is_int), None
        if cmd == C.MAV_CMD_DO_SET_MISSION_CURRENT and not ap:
            return C.MAV_RESULT_UNSUPPORTED, None
        if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._enter(RTL)
            return C.MAV_RESULT_ACCEPTED, None
        if cmd == C.MAV_CMD_NAV_LAND:
            if ap:
                return C.MAV_RESULT_UNSUPPORTED, None
            self._enter(LAND)
            self.text("Landing at current position")
            return C.MAV_RESULT_ACCEPTED, None
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            alt = msg.z if is_int else msg.param7
            self._enter(TAKEOFF, climb_to=alt if alt and alt > 0 else None)
            return C.MAV_RESULT_ACCEPTED, None
        if cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _MSG_NAMES.get(int(p[0]))
            if name is None or name not in self.streams:
                return C.MAV_RESULT_FAILED, None
            st = self.streams[name]
            interval_us = p[1]
            default = (AP_STREAMS if ap else PX4_STREAMS)[name]
            st.interval = None if interval_us < 0 else (default if interval_us == 0 else interval_us / 1e6)
            st.due = 0.0
            return C.MAV_RESULT_ACCEPTED, None
        if cmd == C.MAV_CMD_REQUEST_MESSAGE:
            name = _MSG_NAMES.get(int(p[0]))
            if name is None or name == "MISSION_CURRENT":
                return None  # HEARTBEAT / AUTOPILOT_VERSION / MISSION_CURRENT: the protocol side answers
            if name == "NAV_CONTROLLER_OUTPUT" and not ap:
                return C.MAV_RESULT_ACCEPTED, None
            return C.MAV_RESULT_ACCEPTED, self._message(name, wall_now)
        return None

    # ------------------------------------------------------------------ arming, modes, speed

    def _arm(self, arm: bool, force: bool, wall_now: float) -> int:
        ap = self.firmware is _AP
        if not arm:
            if not self.armed:
                return C.MAV_RESULT_ACCEPTED
            if not self.state.on_ground and not force:
                return C.MAV_RESULT_FAILED if ap else C.MAV_RESULT_TEMPORARILY_REJECTED
            self._disarm("Throttle disarmed" if ap else "Disarmed by external command")
            return C.MAV_RESULT_ACCEPTED
        if self.armed:
            return C.MAV_RESULT_ACCEPTED
        sim = self.sim_now(wall_now)
        if sim < self.boot["arm_s"] and not force:
            if ap:
                if sim < self.boot["gps_s"]:
                    self.text("Arm: GPS 1: Bad fix", C.MAV_SEVERITY_CRITICAL)
                self.text("Arm: Gyros inconsistent", C.MAV_SEVERITY_CRITICAL)
                return C.MAV_RESULT_FAILED
            self.text("Arming denied: Resolve system health failures first", C.MAV_SEVERITY_CRITICAL)
            self.text("Preflight Fail: heading estimate not stable", C.MAV_SEVERITY_CRITICAL)
            return C.MAV_RESULT_TEMPORARILY_REJECTED
        self.armed = True
        self._landed_at = None
        self.text("Throttle armed" if ap else "Armed by external command")
        if self.behaviour() == MISSION and self.mission_finished and not ap:
            self.text("Mission finished, landed")  # PX4: clear or change the mission first
            return C.MAV_RESULT_ACCEPTED
        self.mission_finished = False
        if self.behaviour() == MISSION:
            self._start_mission()
        elif self.behaviour() == TAKEOFF:
            self._enter(TAKEOFF)
        return C.MAV_RESULT_ACCEPTED

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.airspeed_target = self._cruise()
        self.text(text)

    def _set_mode_custom(self, main: int, sub: int | None) -> int:
        if self.firmware is _AP:
            if main not in AP_MODES:
                return C.MAV_RESULT_FAILED
            if main == self.mode:
                return C.MAV_RESULT_ACCEPTED
            self.mode = main
        else:
            mode = main if sub is None else px4_custom_mode(main, sub)  # SET_MODE carries PX4's packed custom_mode
            if sub is not None and main == PX4_AUTO and sub not in (PX4_TAKEOFF, PX4_LOITER, PX4_MISSION, PX4_RTL, PX4_LAND):
                return C.MAV_RESULT_FAILED
            if mode == self.mode:
                return C.MAV_RESULT_ACCEPTED
            self.mode = mode
        self._enter_mode()
        return C.MAV_RESULT_ACCEPTED

    def _enter(self, behaviour: str, climb_to: float | None = None) -> None:
        """Switch to the mode that gives ``behaviour``."""
        if self.firmware is _AP:
            self.mode = {RTL: AP_RTL, LOITER: AP_LOITER, TAKEOFF: AP_TAKEOFF, MISSION: AP_AUTO}.get(behaviour, self.mode)
        else:
            sub = {RTL: PX4_RTL, LOITER: PX4_LOITER, TAKEOFF: PX4_TAKEOFF, MISSION: PX4_MISSION, LAND: PX4_LAND}[behaviour]
            self.mode = px4_custom_mode(PX4_AUTO, sub)
        self._enter_mode(climb_to)

    def _enter_mode(self, climb_to: float | None = None) -> None:
        s = self.state
        b = self.behaviour()
        self._target = None
        if b != MISSION:
            self._nav = None
        if b == MISSION:
            if self.firmware is _PX4:
                self.text("Executing Mission")
            if self.armed:
                self._start_mission()
        elif b == RTL:
            up = self.params["RTL_ALTITUDE"] if self.firmware is _AP else self.params["RTL_RETURN_ALT"]
            radius = self.params["RTL_RADIUS"] if self.firmware is _AP else 0.0
            self._target = _Target((0.0, 0.0), up, abs(radius) or self._loiter_radius(), radius >= 0)
            if self.firmware is _PX4:
                self.text("Returning to launch")
                self.text(f"RTL: start return at {up:.0f} m ({up:.0f} m above destination)")
        elif b == LOITER:
            self._target = _Target((s.north, s.east), max(s.up, 0.0), self._loiter_radius())
        elif b == TAKEOFF:
            alt = climb_to or (self.params["TKOFF_ALT"] if self.firmware is _AP else self.params["MIS_TAKEOFF_ALT"])
            self._target = _Target((s.north, s.east), alt, self._loiter_radius(), climb_to=alt)
        elif b == LAND:
            self._target = _Target((s.north, s.east), 0.0, self._loiter_radius())

    def _change_speed_command(self, speed_type: int, speed: float, is_int: bool) -> int:
        if self.firmware is _PX4:
            if is_int:
                return MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME
            self._px4_speed(speed)
            return C.MAV_RESULT_ACCEPTED
        if self.mode not in (AP_AUTO, AP_GUIDED):
            return C.MAV_RESULT_FAILED
        return C.MAV_RESULT_ACCEPTED if self._ap_speed(speed_type, speed) else C.MAV_RESULT_FAILED

    def _ap_speed(self, speed_type: int, speed: float) -> bool:
        """ArduPlane's do_change_speed: True when applied."""
        p = self.params
        if speed_type in (0, 1) and speed == -2:
            self.airspeed_target = p["AIRSPEED_CRUISE"]  # no STATUSTEXT for this one on the SITL
            return True
        if speed_type == 0:
            if p["AIRSPEED_MIN"] <= speed <= p["AIRSPEED_MAX"]:
                self.airspeed_target = speed
                self.text(f"Set airspeed {speed:.0f} m/s")
                return True
            return False
        if speed_type == 1 and speed >= 0:
            self.params.set("MIN_GNDSPD", speed)
            self.text(f"Set groundspeed {speed:.0f}")
            return True
        return False

    def _px4_speed(self, speed: float) -> None:
        """PX4 SITL: above FW_AIRSPD_MAX flies MAX, below FW_AIRSPD_MIN (and -1) changes nothing."""
        p = self.params
        if speed == -2:
            self.airspeed_target = p["FW_AIRSPD_TRIM"]  # MAVLink's "default" (not checked on the SITL)
        elif speed >= p["FW_AIRSPD_MIN"]:
            self.airspeed_target = min(speed, p["FW_AIRSPD_MAX"])

    # ------------------------------------------------------------------ mission

    def _mission(self) -> list[MissionItem]:
        return self.items()

    def on_current_changed(self, seq: int) -> None:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: go there now if the mission is running."""
        self.mission_finished = False
        if self.behaviour() == MISSION and self.armed and not self.state.on_ground:
            self._begin(seq, announce=True)

    def on_plan_changed(self) -> None:
        """A new mission: the current item starts again (PX4: PX4_MISSION_TAKE_S vehicle s after the ack, as measured)."""
        self.mission_finished = False
        self._jumps.clear()
        if self.behaviour() == MISSION and self.armed and self._nav is not None:
            if self.firmware is _PX4:
                self._restart_at = self._sim + PX4_MISSION_TAKE_S  # the old item is flown until then
            else:
                self._begin(self.get_current(), announce=False)

    def _start_mission(self) -> None:
        items = self._mission()
        first = 1 if self.firmware is _AP else 0
        if len(items) <= first:
            return
        seq = max(self.get_current(), first)
        self._begin(seq, announce=True)

    def _begin(self, seq: int, announce: bool, crosstrack: bool = False) -> None:
        """Make ``seq`` the current item: run DO items up to the next NAV item and start it.

        ``crosstrack``: the mission went on from a completed NAV item; ArduPlane's leg then starts at
        that item's point (its prev_WP_loc), else (mode change, set-current) where the aircraft is.
        """
        items = self._mission()
        guard = 0
        while 0 <= seq < len(items) and guard < 1000:
            guard += 1
            item = items[seq]
            if self.firmware is _AP and announce:
                self.text(f"Mission: {seq} {_AP_CMD_NAMES.get(item.command, str(item.command))}")
            if item.command in _NAV_COMMANDS:
                s = self.state
                self.set_current(seq)
                start = (s.north, s.east)
                if self.firmware is _AP and crosstrack and self._prev_point is not None:
                    start = self._prev_point
                self._nav = _Nav(seq, start, s.up, item=item)
                if self.firmware is _AP and item.command == C.MAV_CMD_NAV_WAYPOINT:
                    self._nav.turn_angle_deg = self._turn_angle(items, seq, start)
                if item.command == C.MAV_CMD_NAV_RETURN_TO_LAUNCH and self.firmware is _PX4:
                    self._enter(RTL)
                return
            seq = self._do_item(item, seq)
            announce = True
        self._finish_mission()

    def _do_item(self, item: MissionItem, seq: int) -> int:
        """Run a DO item; the next seq."""
        if item.command == C.MAV_CMD_DO_CHANGE_SPEED:
            if self.firmware is _AP:
                self._ap_speed(int(item.param1), item.param2)
            else:
                self._px4_speed(item.param2)
        elif item.command == C.MAV_CMD_DO_JUMP:
            target, repeat = int(item.param1), int(item.param2)
            done = self._jumps.get(seq, 0)
            if repeat < 0 or done < repeat:
                self._jumps[seq] = done + 1
                return target
        return seq + 1

    def _finish_mission(self) -> None:
        self._nav = None
        self.mission_finished = True
        if self.firmware is _AP:
            self.text("Mission complete, changing mode to RTL")
            self._enter(RTL)
        elif not self.state.on_ground:
            s = self.state
            self._target = _Target((s.north, s.east), s.up, self._loiter_radius())

    def _item_point(self, item: MissionItem) -> tuple[tuple[float, float], float]:
        n, e = self.frame.to_ne(item.x / 1e7, item.y / 1e7)
        up = item.z if item.frame in _RELATIVE_FRAMES else item.z - self.frame.alt0
        return (n, e), up

    def _turn_angle(self, items: list[MissionItem], seq: int, start: tuple[float, float]) -> float:
        """ArduPlane's setup_turn_angle: degrees from this leg's course to the next leg's (90 when unknown)."""
        point, _ = self._item_point(items[seq])
        for nxt in items[seq + 1:]:
            if nxt.command not in _NAV_COMMANDS:
                continue
            if nxt.command == C.MAV_CMD_NAV_RETURN_TO_LAUNCH or (nxt.x == 0 and nxt.y == 0):
                return 90.0
            after, _ = self._item_point(nxt)
            if math.hypot(point[0] - start[0], point[1] - start[1]) < 1e-6:
                return 90.0
            course = math.atan2(point[1] - start[1], point[0] - start[0])
            return math.degrees(wrap_pi(math.atan2(after[1] - point[1], after[0] - point[0]) - course))
        return 90.0

    def _reached(self, item: MissionItem, seq: int, text: str | None) -> None:
        if text and self.firmware is _AP:
            self.text(text)
        self._last_reached = seq
        self.send(C.MAVLink_mission_item_reached_message(seq))
        has_point = item.command in _NAV_COMMANDS and item.command not in (C.MAV_CMD_NAV_TAKEOFF, C.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        self._prev_point = self._item_point(item)[0] if has_point else None
        self._begin(seq + 1, announce=True, crosstrack=True)

    def _goal(self) -> tuple[tuple[float, float], float, tuple[float, float] | None] | None:
        """(point, height, leg start) the vehicle is heading for, for NAV_CONTROLLER_OUTPUT."""
        if self._nav is not None:
            items = self._mission()
            if self._nav.seq < len(items):
                point, up = self._item_point(items[self._nav.seq])
                return point, up, self._nav.start
        if self._target is not None:
            return self._target.center, self._target.up, None
        return None

    # ------------------------------------------------------------------ flying

    def _fly(self, dt: float) -> None:
        s, airframe, wind = self.state, self.airframe(), self.wind()
        demand = self._demand(airframe, wind)
        was_ground = s.on_ground
        step(s, demand, airframe, wind, dt, self._rng)
        if was_ground and not s.on_ground and self.firmware is _PX4:
            self.text("Takeoff detected")
        if not was_ground and s.on_ground:
            self._touchdown()
        if s.on_ground and self.armed and self._landed_at is not None:
            delay = self.params["LAND_DISARMDELAY"] if self.firmware is _AP else self.params["COM_DISARM_LAND"]
            if self._sim - self._landed_at >= delay:
                self._landed_at = None
                self._disarm("Throttle disarmed" if self.firmware is _AP else "Disarmed by auto preflight disarming")

    def _touchdown(self) -> None:
        self._landed_at = self._sim
        if self.firmware is _PX4:
            self.text("Landing detected")
        nav = self._nav
        if nav is not None:
            items = self._mission()
            if nav.seq < len(items) and items[nav.seq].command == C.MAV_CMD_NAV_LAND:
                self._last_reached = nav.seq
                self.send(C.MAVLink_mission_item_reached_message(nav.seq))
                self._nav = None
                self.mission_finished = True
                if self.firmware is _AP:
                    self.text("Land complete")
        self._target = None

    def _demand(self, airframe: Airframe, wind: Wind) -> Demand:
        s = self.state
        v = self.airspeed_target
        if not self.armed:
            return Demand(airspeed=0.0, ground=True) if s.on_ground else Demand(airspeed=v, up=0.0)
        b = self.behaviour()
        if b == MISSION and self._nav is not None:
            return self._mission_demand(airframe, wind)
        if self._target is not None:
            return self._target_demand(self._target, airframe, wind)
        if s.on_ground:
            return Demand(airspeed=0.0, ground=True)
        return Demand(airspeed=v, up=s.up)  # hold: straight and level

    def _sync_l1(self) -> L1Controller:
        """The L1 controller with the parameters as they are now (a PARAM_SET takes effect at once)."""
        p = self.params
        self.l1.period_s = max(p["NAVL1_PERIOD"], 1.0)
        self.l1.damping = p["NAVL1_DAMPING"]
        self.l1.xtrack_i_gain = p["NAVL1_XTRACK_I"]
        return self.l1

    def _circle(self, center: tuple[float, float], radius: float, clockwise: bool, up: float, v: float,
                wind: Wind) -> Demand:
        s = self.state
        if self.firmware is _AP:
            accel = self._sync_l1().loiter((s.north, s.east), s.ground_velocity(wind), center, radius, clockwise,
                                           s.heading, self.eas2tas())
        else:
            accel = loiter_accel(s.north, s.east, center, radius, clockwise, max(s.airspeed, 1.0), s.course(wind), self._l1())
        return Demand(airspeed=v, lateral_accel=accel, up=up)

    def _leg(self, a: tuple[float, float], b: tuple[float, float], wind: Wind) -> float:
        """Lateral acceleration demand along the leg a -> b (ArduPilot: its L1 update_waypoint)."""
        s = self.state
        if self.firmware is _AP:
            return self._sync_l1().waypoint((s.north, s.east), s.ground_velocity(wind), a, b, s.heading, _DT)
        return leg_accel(s.north, s.east, a, b, max(s.airspeed, 1.0), s.course(wind), self._l1())

    def _turn_distance(self, wp_radius: float, turn_angle_deg: float) -> float:
        """ArduPlane's turn_distance: min(WP_RADIUS eas2tas^2, L1 distance), scaled by turn / 90 deg below 90 deg."""
        v = math.hypot(*self.state.ground_velocity(self.wind()))
        distance_90 = min(wp_radius * self.eas2tas() ** 2, self._sync_l1().l1_distance(max(v, 0.1)))
        turn = abs(turn_angle_deg)
        return distance_90 if turn >= 90.0 else distance_90 * turn / 90.0

    def _target_demand(self, t: _Target, airframe: Airframe, wind: Wind) -> Demand:
        s = self.state
        v = self.airspeed_target
        if t.climb_to is not None and s.up < t.climb_to - 1.0:
            return self._takeoff_demand(t.climb_to, None, airframe)
        if t.climb_to is not None and not t.started:
            t.started = True
            if self.firmware is _AP:
                self.text(f"Takeoff complete at {s.up:.2f}m")
            t.center = (s.north, s.east)
        if self.behaviour() == LAND:
            if s.on_ground:
                return Demand(airspeed=0.0, ground=True)
            d = self._circle(t.center, t.radius, t.clockwise, -10.0, airframe.airspeed_min, wind)
            return d
        if s.on_ground:
            return Demand(airspeed=0.0, ground=True)
        return self._circle(t.center, t.radius, t.clockwise, t.up, v, wind)

    def _px4_waypoint(self, item: MissionItem, nav: _Nav, point: tuple[float, float], up: float, radius: float,
                      track, v: float, wind: Wind) -> Demand:
        """A PX4 NAV_WAYPOINT: the leg at the waypoint's height, TECS's AUTO rates FW_T_CLMB_R_SP / FW_T_SINK_R_SP.

        As PX4's fixed-wing mode manager and navigator do: the waypoint is reached within ``radius`` only within
        NAV_FW_ALT_RAD of its height; laterally inside ``radius`` but farther off in height, the vehicle circles
        the waypoint (NAV_LOITER_RAD, clockwise) until the height is within NAV_FW_ALT_RAD (PX4 SIH: the
        campaign's flights of issue 16 did so in the plan's descents, with FW_T_SINK_R_SP 2 m/s).
        """
        p = self.params
        climb, sink = p["FW_T_CLMB_R_SP"], p["FW_T_SINK_R_SP"]
        height_ok = abs(self.state.up - up) <= p["NAV_FW_ALT_RAD"]
        if (track.to_b <= radius or nav.alt_loiter) and not height_ok:
            nav.alt_loiter = True
            circle = self._circle(point, abs(p["NAV_LOITER_RAD"]), p["NAV_LOITER_RAD"] >= 0, up, v, wind)
            return replace(circle, climb_limit=climb, sink_limit=sink)
        if track.to_b <= radius or nav.alt_loiter:
            self._reached(item, nav.seq, None)
        return Demand(airspeed=v, lateral_accel=self._leg(nav.start, point, wind), up=up, climb_limit=climb, sink_limit=sink)

    def _takeoff_demand(self, up: float, toward: tuple[float, float] | None, airframe: Airframe,
                        pitch_deg: float = 15.0) -> Demand:
        s = self.state
        v = max(self.airspeed_target, airframe.airspeed_min)
        accel = 0.0
        if toward is not None and not s.on_ground and s.up > 10.0:
            accel = l1_accel(s.airspeed, s.heading, math.atan2(toward[1] - s.east, toward[0] - s.north), self._l1())
        climb = max(s.airspeed, 1.0) * math.sin(math.radians(max(pitch_deg, 10.0)))
        return Demand(airspeed=v, lateral_accel=accel, up=up + 5.0, climb_limit=min(climb, max(airframe.climb_max, climb)))

    def _mission_demand(self, airframe: Airframe, wind: Wind) -> Demand:
        nav = self._nav
        assert nav is not None
        items = self._mission()
        if nav.seq >= len(items):
            self._finish_mission()
            return Demand(airspeed=self.airspeed_target, up=self.state.up)
        item = nav.item if nav.item is not None else items[nav.seq]
        s = self.state
        v = self.airspeed_target
        point, up = self._item_point(item)
        cmd = item.command
        ap = self.firmware is _AP
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            if s.up >= up - 1.0 and not s.on_ground:
                if ap:
                    self.text(f"Takeoff complete at {s.up:.2f}m")
                self._reached(item, nav.seq, None)
                return Demand(airspeed=v, up=up)
            return self._takeoff_demand(up, None if ap else point, airframe, item.param1 if ap else 15.0)
        if s.on_ground:
            return Demand(airspeed=0.0, ground=True)
        if cmd == C.MAV_CMD_NAV_WAYPOINT:
            track = leg_track(s.north, s.east, nav.start, point)
            if ap:
                radius = item.param2 if item.param2 > 0 else self.params["WP_RADIUS"]
            else:
                radius = max(item.param2, self.params["NAV_ACC_RAD"])
            if ap:  # verify_nav_wp: param2, else (no pass-by) the L1 turn distance for the turn onto the next leg
                if item.param2 > 0:
                    radius = item.param2
                elif item.param3 > 0:
                    radius = 0.0
                else:
                    radius = self._turn_distance(self.params["WP_RADIUS"], nav.turn_angle_deg)
            else:
                radius = max(item.param2, self.params["NAV_ACC_RAD"])
            if not ap:
                return self._px4_waypoint(item, nav, point, up, radius, track, v, wind)
            accel = self._leg(nav.start, point, wind)
            frac = min(1.0, max(0.0, track.along / track.length)) if track.length > 1.0 else 1.0
            target_up = nav.start_up + (up - nav.start_up) * frac
            if track.to_b <= radius:
                self._reached(item, nav.seq, f"Reached waypoint #{nav.seq} dist {track.to_b:.0f}m")
            elif track.length > 1.0 and track.along >= track.length:
                self._reached(item, nav.seq, f"Passed waypoint #{nav.seq} dist {track.to_b:.0f}m")
            return Demand(airspeed=v, lateral_accel=accel, up=target_up)
        if cmd == C.MAV_CMD_NAV_LAND:
            track = leg_track(s.north, s.east, nav.start, point)
            frac = min(1.0, max(0.0, track.along / track.length)) if track.length > 1.0 else 1.0
            target_up = nav.start_up + (up - nav.start_up) * frac
            if track.to_b < 30.0 or frac >= 1.0:
                target_up = up - 5.0  # flare and touch down
            accel = self._leg(nav.start, point, wind)
            return Demand(airspeed=max(airframe.airspeed_min, min(v, airframe.airspeed_min + 4.0)),
                          lateral_accel=accel, up=target_up)
        if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            rtl_up = self.params["RTL_ALTITUDE"] if ap else self.params["RTL_RETURN_ALT"]
            return self._circle((0.0, 0.0), self._loiter_radius(), True, rtl_up, v, wind)
        # loiters
        if cmd == C.MAV_CMD_NAV_LOITER_TO_ALT:
            signed = item.param2
        elif cmd == C.MAV_CMD_NAV_LOITER_TIME and ap:
            signed = math.copysign(self._loiter_radius(), item.param3 if item.param3 else 1.0)
        else:
            signed = item.param3
        radius = abs(signed) if abs(signed) > 1.0 else self._loiter_radius()
        clockwise = signed >= 0
        d = math.hypot(s.north - point[0], s.east - point[1])
        if ap and nav.on_circle_s is None and d > 3.0 * radius:
            # Plane::update_loiter: never on the circle yet and more than 3 radii away: fly the leg to the centre
            demand = Demand(airspeed=v, lateral_accel=self._leg(nav.start, point, wind), up=up)
        else:
            demand = self._circle(point, radius, clockwise, up, v, wind)
        if ap:
            joined = self.l1.on_circle  # the firmware's reached_loiter_target: its 'circle' demand is flown
        else:
            joined = abs(d - radius) < max(10.0, 0.15 * radius)
        if nav.on_circle_s is None and joined:
            nav.on_circle_s = self._sim
        elif nav.on_circle_s is not None:
            nav.turned += abs(s.turn_rate) * _DT
        if cmd == C.MAV_CMD_NAV_LOITER_TIME and nav.on_circle_s is not None and self._sim - nav.on_circle_s >= item.param1:
            self._reached(item, nav.seq, None)
        elif cmd == C.MAV_CMD_NAV_LOITER_TURNS and nav.turned >= 2 * math.pi * max(item.param1, 0.0):
            self._reached(item, nav.seq, None)
        elif cmd == C.MAV_CMD_NAV_LOITER_TO_ALT:
            tolerance = 1.0 if ap else self.params["NAV_FW_ALT_RAD"]
            if nav.on_circle_s is not None and abs(s.up - up) <= tolerance:
                self._reached(item, nav.seq, None)
        return demand
