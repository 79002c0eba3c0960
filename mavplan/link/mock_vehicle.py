"""A mock fixed-wing vehicle: the vehicle side of the MAVLink mission protocol on a real socket.

It is a real MAVLink 2 peer on loopback (pymavlink framing, optional signing),
not a function call: a ground station talks to it exactly as it would talk to
ArduPlane or PX4 SITL, and the tests can then look at what the vehicle *really*
stored.  There is no flight physics.

Public API (stable; other modules and tests build on it)
=========================================================

``MockVehicleConfig``  what one vehicle is: ``sysid``, ``firmware``
    (``Firmware.ARDUPILOT`` / ``Firmware.PX4``), link (``host``, ``port``,
    ``mode``, ``transport``), ``home``, ``max_items``, ``signing_key``, fault
    injection (``faults_in``, ``faults_out``, ``seed``, ``reject``,
    ``reboot_at``, ``reboot_s``, ``silent``) and timing overrides
    (``retry_s``, ``timeout_s``, ``heartbeat_interval_s``).
``MockFleet(configs, share_port=False, on_event=None)``  context manager that
    runs the vehicles in background threads::

        with MockFleet([MockVehicleConfig(sysid=1, firmware=Firmware.PX4)]) as fleet:
            url = fleet.urls[0]                # e.g. "udpout:127.0.0.1:40123"
            ...                                # a GCS connects to url
            items = fleet.vehicles[0].items()  # what is stored on the vehicle

    ``fleet.urls[i]`` is the URL a ground station opens for vehicle ``i``;
    ``fleet.vehicle(sysid)``, ``fleet.url(sysid)`` look one up by system id.
``MockVehicle`` (obtained from the fleet; thread-safe getters):
    ``items(mission_type)`` the plan as a download would return it (ArduPilot:
    seq 0 is the current home), ``current_seq``, ``home``, ``plan_id(type)``, ``rebooting``,
    ``transfers()`` / ``wait_transfer(...)`` completed transfers as
    ``TransferRecord``, ``statustexts()``, ``reboots``, ``rejected_signatures``,
    ``fault_log()``.
``LinkFaults(loss, duplicate, reorder, delay_s)``  faults of one direction.
``Rejection(result, seq=None, mission_type=None, times=None)``  answer an
    upload with a given MAV_MISSION_RESULT on MISSION_COUNT (``seq=None``) or
    on item ``seq``.
``FaultInjector``  the seeded decision maker behind ``LinkFaults`` (public so
    tests can check reproducibility).
``serve(fleet, duration_s=None)``  run a fleet until the time is up or Ctrl-C
    (``mavplan mock-vehicle``).
``ardupilot_mission_item``, ``ardupilot_fence_item``, ``ardupilot_rally_item``,
``px4_item``  the firmware item models: ``item -> (MAV_MISSION_RESULT, item as
    read back)``, usable without a socket.
``MockVehicle.wait_for(predicate)``, ``upload_in_progress()``: for tests that
    must wait for the vehicle thread without sleeping.

Who sends first (``LinkMode``)
------------------------------
* ``LISTEN`` (default): the vehicle binds ``host:port`` (``port=0``: the OS
  picks a free one) like SITL's TCP 5760 or a ``udpin`` serial port; the GCS
  connects with ``udpout:HOST:PORT`` (UDP) or ``tcp:HOST:PORT`` (TCP).  Over
  UDP the vehicle learns the GCS address from the first packet it receives, so
  the GCS must send something first (its HEARTBEAT, or the MISSION_COUNT).
  Every message goes to every GCS address heard (pymavlink's UDP server), so a
  GCS must look at ``target_system`` as real ones do.
* ``CONNECT``: the vehicle sends to a GCS that listens on ``host:port``, like
  ArduPilot ``--serial0 udpclient:127.0.0.1:14550`` or PX4 SITL sending to
  14550/14540; the GCS opens ``udpin:HOST:PORT``.  With ``port=0`` the mock
  picks a free port for the GCS.  UDP only.

Firmware conventions modelled (sources in /work/shared/MAVLINK.md 1, 2, 7, 9)
-----------------------------------------------------------------------------
ArduPilot (ArduPlane): requests items with the float MISSION_REQUEST and accepts
MISSION_ITEM_INT (or MISSION_ITEM, with a statustext) answers; mission seq 0 is
home and reads back as the vehicle's home; uploads are not atomic (MISSION_COUNT
truncates the stored mission, items are stored as they arrive; the fence is the
exception, written on completion, as AP's MissionItemProtocol_Fence does); an
item with the wrong seq gets a MISSION_ACK(INVALID_SEQUENCE) while the transfer
continues; re-request after 1 s, cancel with OPERATION_CANCELLED after 8 s
without an item; more than ``max_items`` (default 700) -> NO_SPACE; a second GCS
during an upload -> DENIED; read-back normalises (frame 5/6 -> 0/3, DO items in
frame 0 with x=y=z=0, autocontinue 1, altitude truncated to whole cm, WP
param2/param3 to whole metres 0..255, LOITER/TAKEOFF/LAND params to integers);
NaN params rejected (INVALID_PARAMn) except param4 of WAYPOINT/LAND/TAKEOFF; fence
and rally need MAVLink 2.  Commands: the AP_Mission list (AP checks the
command list at upload, not whether Plane flies it).  MISSION_CLEAR_ALL with
MAV_MISSION_TYPE_ALL is answered UNSUPPORTED (AP has no protocol handler for
type 255; PX4 clears all three plans).  After a clear, ArduPilot's mission
still holds home at seq 0 (count 1).

PX4: requests with MISSION_REQUEST_INT (float MISSION_REQUEST after the GCS
used the float messages); uploads are atomic (the new plan replaces the old one
only after the last item); positional commands only in frames 0/3 (and 5/6 with
MISSION_ITEM_INT), non-positional commands (DO_CHANGE_SPEED, DO_LAND_START,
NAV_DELAY, DO_JUMP, RTL ...) only in frame 2 (a command in the other kind of
frame -> UNSUPPORTED; any other frame -> UNSUPPORTED_FRAME); no
NAV_LOITER_TURNS (UNSUPPORTED); fence/rally commands inside mission_type 0 and
fence polygons with fewer than 3 vertices -> ERROR; an out-of-order item is
ignored; a re-sent last item after completion is re-ACKed ACCEPTED; a re-sent
MISSION_COUNT while waiting for item 0 re-requests item 0; another GCS during a
transfer -> ERROR; 250 ms re-request, 5 s protocol timeout; ``max_items``
default 65534 (SITL; 500 on NuttX boards).  PX4 itself does not range-check
latitude/longitude at upload (its navigator's feasibility check rejects such
a mission later); the mock reports it at upload as INVALID_PARAM5_X/6_Y so that
the error is visible (``MockVehicleConfig.check_coordinates``).  Read-back: WP
param3 lost, yaw (param4) wrapped to 0..360, frame 5/6 (or 0/3 in float mode).

Both firmwares: set-current by MISSION_SET_CURRENT or MAV_CMD_DO_SET_MISSION_CURRENT
(COMMAND_LONG/INT, ACCEPTED or DENIED), answered by MISSION_CURRENT; MAV_CMD_REQUEST_MESSAGE
for HEARTBEAT (sent at once, so a ground station need not wait for the 1 Hz beat),
HOME_POSITION and AUTOPILOT_VERSION; other commands are acked UNSUPPORTED.

Code read for this: PX4-Autopilot ``src/modules/mavlink/mavlink_mission.cpp``
(parse/format_mavlink_mission_item, handle_mission_*), ArduPilot
``libraries/GCS_MAVLink/MissionItemProtocol.cpp`` and
``libraries/AP_Mission/AP_Mission.cpp`` (sanity_check_params,
mavlink_int_to_mission_cmd).

Not modelled: MAVLink 1 framing of outgoing messages, opaque_id (pymavlink
2.4.50 has no such field), partial lists, terrain frames on PX4, ArduPilot's
byte packing of commands other than those in ``ardupilot_mission_item`` (kept
as sent), flight.
"""

from __future__ import annotations

import heapq
import math
import random
import select
import socket
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from enum import Enum

from mavplan.link.connection import mavlink, open_connection  # first: forces MAVLink 2
from mavplan.mission.items import GLOBAL_FRAMES, Firmware, MissionItem, MissionType, deg_to_e7

__all__ = [
    "SITL_HOME",
    "serve",
    "ardupilot_mission_item",
    "ardupilot_fence_item",
    "ardupilot_rally_item",
    "px4_item",
    "LinkMode",
    "Transport",
    "LinkFaults",
    "Rejection",
    "MockVehicleConfig",
    "TransferRecord",
    "FaultInjector",
    "MockVehicle",
    "MockFleet",
    "mission_result_name",
    "parse_mission_result",
]

#: ArduPlane SITL's default home (CMAC, Canberra): lat, lon in degrees, altitude in m AMSL.
SITL_HOME: tuple[float, float, float] = (-35.363261, 149.165230, 584.0)

#: Component id the mock speaks from (MAV_COMP_ID_AUTOPILOT1).
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1

_MISSION_TYPES = (
    mavlink.MAV_MISSION_TYPE_MISSION,
    mavlink.MAV_MISSION_TYPE_FENCE,
    mavlink.MAV_MISSION_TYPE_RALLY,
)
_UINT16_MAX = 65535


class LinkMode(str, Enum):
    """Who sends first: the vehicle listens (``listen``) or sends to a listening GCS (``connect``)."""

    LISTEN = "listen"
    CONNECT = "connect"


class Transport(str, Enum):
    UDP = "udp"
    TCP = "tcp"


@dataclass(frozen=True)
class LinkFaults:
    """Faults applied to every MAVLink message going one way.

    ``loss``, ``duplicate`` and ``reorder`` are probabilities per message;
    ``delay_s`` delays every message by that many seconds; a reordered message
    is held back a further ``reorder_hold_s`` so the messages after it overtake.
    """

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_s: float = 0.0
    reorder_hold_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"LinkFaults.{name} = {value!r}, expected a probability in [0, 1]")
        if self.delay_s < 0 or self.reorder_hold_s < 0:
            raise ValueError("LinkFaults delays must be >= 0 s")

    @property
    def active(self) -> bool:
        return bool(self.loss or self.duplicate or self.reorder or self.delay_s)


@dataclass(frozen=True)
class Rejection:
    """Answer uploads with ``result`` (a MAV_MISSION_RESULT).

    ``seq=None`` rejects the MISSION_COUNT; otherwise the item with that seq.
    ``mission_type=None`` applies to every plan type; ``times=None`` to every
    upload, else only to the first ``times`` uploads it matches.
    """

    result: int
    seq: int | None = None
    mission_type: int | None = None
    times: int | None = None


@dataclass(frozen=True)
class MockVehicleConfig:
    """One mock vehicle.  Defaults: ArduPilot, sysid 1, listening on a free UDP port of 127.0.0.1."""

    sysid: int = 1
    firmware: Firmware = Firmware.ARDUPILOT
    port: int = 0
    host: str = "127.0.0.1"
    mode: LinkMode = LinkMode.LISTEN
    transport: Transport = Transport.UDP
    home: tuple[float, float, float] = SITL_HOME
    max_items: int | None = None  # None: 700 (ArduPilot), 65534 (PX4 SITL)
    signing_key: bytes | None = None
    faults_in: LinkFaults = LinkFaults()  # GCS -> vehicle
    faults_out: LinkFaults = LinkFaults()  # vehicle -> GCS
    seed: int = 0
    reject: Rejection | None = None
    reboot_at: int | None = None  # reboot when this upload item seq arrives (once)
    reboot_s: float = 2.0  # silence after a reboot, seconds
    silent: bool = False  # heartbeats only, never answers
    heartbeat_interval_s: float = 1.0
    mission_current_interval_s: float = 1.0
    retry_s: float | None = None  # item re-request interval; None: 1.0 (AP), 0.25 (PX4)
    timeout_s: float | None = None  # upload abandoned after this silence; None: 8.0 (AP), 5.0 (PX4)
    check_coordinates: bool = True  # PX4: report lat/lon out of range at upload (see module doc)

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"sysid = {self.sysid!r}, expected 1..255")
        object.__setattr__(self, "firmware", Firmware(self.firmware))
        object.__setattr__(self, "mode", LinkMode(self.mode))
        object.__setattr__(self, "transport", Transport(self.transport))
        if self.mode is LinkMode.CONNECT and self.transport is Transport.TCP:
            raise ValueError("connect mode is UDP only (the vehicle sends to a GCS listening with udpin)")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError("signing_key must be 32 bytes")

    @property
    def item_limit(self) -> int:
        if self.max_items is not None:
            return self.max_items
        return 700 if self.firmware is Firmware.ARDUPILOT else 65534

    @property
    def retry_interval_s(self) -> float:
        if self.retry_s is not None:
            return self.retry_s
        return 1.0 if self.firmware is Firmware.ARDUPILOT else 0.25

    @property
    def transfer_timeout_s(self) -> float:
        if self.timeout_s is not None:
            return self.timeout_s
        return 8.0 if self.firmware is Firmware.ARDUPILOT else 5.0


@dataclass(frozen=True)
class TransferRecord:
    """One finished mission-protocol operation, as the vehicle saw it.

    ``direction`` is ``upload``, ``download`` or ``clear``; ``result`` a
    MAV_MISSION_RESULT (for a download: the GCS's final ACK); ``partner`` the
    GCS (sysid, compid); times are ``time.monotonic()`` seconds.
    """

    sysid: int
    direction: str
    mission_type: int
    result: int
    count: int
    partner: tuple[int, int]
    started: float
    finished: float
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.result == mavlink.MAV_MISSION_ACCEPTED

    def __str__(self) -> str:
        kind = {0: "mission", 1: "fence", 2: "rally", 255: "all"}.get(self.mission_type, str(self.mission_type))
        text = (
            f"sysid {self.sysid}: {self.direction} {kind} {self.count} items "
            f"from {self.partner[0]}/{self.partner[1]}: {mission_result_name(self.result)} "
            f"in {self.finished - self.started:.3f} s"
        )
        return text + (f" ({self.detail})" if self.detail else "")


def mission_result_name(result: int) -> str:
    """``ACCEPTED``, ``NO_SPACE`` ... for a MAV_MISSION_RESULT value."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name.replace("MAV_MISSION_", "") if entry else str(result)


def parse_mission_result(text: str) -> int:
    """``NO_SPACE``, ``MAV_MISSION_NO_SPACE`` or ``4`` -> 4.  Raises ValueError otherwise."""
    text = text.strip().upper()
    results = {v: e.name for v, e in mavlink.enums["MAV_MISSION_RESULT"].items() if not e.name.endswith("ENUM_END")}
    if text.isdigit() and int(text) in results:
        return int(text)
    name = text if text.startswith("MAV_MISSION_") else "MAV_MISSION_" + text
    for value, known in results.items():
        if known == name:
            return value
    raise ValueError(text)


# --------------------------------------------------------------------------- faults


class FaultInjector:
    """Seeded per-message decisions: drop, duplicate, reorder, delay.

    ``decide(name)`` returns the delays (seconds from now) at which copies of
    the message are released: ``[]`` drops it, two entries duplicate it.  The
    same seed and the same message sequence give the same decisions.
    """

    def __init__(self, faults: LinkFaults, seed: int):
        self.faults = faults
        self._rng = random.Random(seed)
        self.log: list[tuple[str, str]] = []  # (message name, action)

    def decide(self, name: str) -> list[float]:
        f = self.faults
        if not f.active:
            return [0.0]
        # Always draw the same number of random values so one decision does not shift the next.
        r_loss, r_dup, r_reorder = self._rng.random(), self._rng.random(), self._rng.random()
        if r_loss < f.loss:
            self.log.append((name, "drop"))
            return []
        first = f.delay_s + (f.reorder_hold_s if r_reorder < f.reorder else 0.0)
        copies = [first]
        action = "reorder" if r_reorder < f.reorder else ("delay" if f.delay_s else "pass")
        if r_dup < f.duplicate:
            copies.append(f.delay_s)
            action += "+duplicate"
        self.log.append((name, action))
        return copies


# --------------------------------------------------------------------------- float helpers


def _f32(value: float) -> float:
    """``value`` rounded to IEEE single precision, as a MAVLink float field or a C float holds it."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _c_int(value: float, bits: int, signed: bool = False) -> int:
    """C's float -> integer conversion on x86 SITL: truncate toward zero, keep the low ``bits``."""
    raw = int(math.trunc(value)) & ((1 << bits) - 1)
    if signed and raw >= 1 << (bits - 1):
        raw -= 1 << bits
    return raw


def _cmd(*names: str) -> frozenset[int]:
    """MAV_CMD values by name, skipping names this pymavlink does not know."""
    return frozenset(getattr(mavlink, n) for n in names if hasattr(mavlink, n))


# --------------------------------------------------------------------------- ArduPilot items

#: Commands AP_Mission::mavlink_int_to_mission_cmd converts (anything else: UNSUPPORTED).
_AP_COMMANDS = _cmd(
    "MAV_CMD_NAV_WAYPOINT", "MAV_CMD_NAV_LOITER_UNLIM", "MAV_CMD_NAV_LOITER_TURNS",
    "MAV_CMD_NAV_LOITER_TIME", "MAV_CMD_NAV_RETURN_TO_LAUNCH", "MAV_CMD_NAV_LAND",
    "MAV_CMD_NAV_TAKEOFF", "MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT", "MAV_CMD_NAV_LOITER_TO_ALT",
    "MAV_CMD_NAV_SPLINE_WAYPOINT", "MAV_CMD_NAV_GUIDED_ENABLE", "MAV_CMD_NAV_DELAY",
    "MAV_CMD_CONDITION_DELAY", "MAV_CMD_CONDITION_DISTANCE", "MAV_CMD_CONDITION_YAW",
    "MAV_CMD_DO_SET_MODE", "MAV_CMD_DO_JUMP", "MAV_CMD_DO_CHANGE_SPEED", "MAV_CMD_DO_SET_HOME",
    "MAV_CMD_DO_SET_RELAY", "MAV_CMD_DO_REPEAT_RELAY", "MAV_CMD_DO_SET_SERVO",
    "MAV_CMD_DO_REPEAT_SERVO", "MAV_CMD_DO_LAND_START", "MAV_CMD_DO_GO_AROUND",
    "MAV_CMD_DO_SET_ROI", "MAV_CMD_DO_DIGICAM_CONFIGURE", "MAV_CMD_DO_DIGICAM_CONTROL",
    "MAV_CMD_DO_MOUNT_CONTROL", "MAV_CMD_DO_SET_CAM_TRIGG_DIST", "MAV_CMD_DO_FENCE_ENABLE",
    "MAV_CMD_DO_PARACHUTE", "MAV_CMD_DO_INVERTED_FLIGHT", "MAV_CMD_DO_GRIPPER",
    "MAV_CMD_DO_GUIDED_LIMITS", "MAV_CMD_DO_AUTOTUNE_ENABLE", "MAV_CMD_NAV_ALTITUDE_WAIT",
    "MAV_CMD_NAV_VTOL_TAKEOFF", "MAV_CMD_NAV_VTOL_LAND", "MAV_CMD_DO_VTOL_TRANSITION",
    "MAV_CMD_DO_SET_REVERSE", "MAV_CMD_DO_ENGINE_CONTROL", "MAV_CMD_NAV_PAYLOAD_PLACE",
    "MAV_CMD_NAV_SET_YAW_SPEED", "MAV_CMD_DO_WINCH", "MAV_CMD_DO_SET_RESUME_REPEAT_DIST",
    "MAV_CMD_DO_SPRAYER", "MAV_CMD_DO_SEND_SCRIPT_MESSAGE", "MAV_CMD_DO_AUX_FUNCTION",
    "MAV_CMD_DO_RETURN_PATH_START", "MAV_CMD_DO_SET_ROI_LOCATION", "MAV_CMD_DO_SET_ROI_NONE",
    "MAV_CMD_IMAGE_START_CAPTURE", "MAV_CMD_IMAGE_STOP_CAPTURE", "MAV_CMD_VIDEO_START_CAPTURE",
    "MAV_CMD_VIDEO_STOP_CAPTURE", "MAV_CMD_SET_CAMERA_ZOOM", "MAV_CMD_SET_CAMERA_FOCUS",
    "MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW", "MAV_CMD_JUMP_TAG", "MAV_CMD_DO_JUMP_TAG",
    "MAV_CMD_NAV_SCRIPT_TIME", "MAV_CMD_NAV_ATTITUDE_TIME",
)
#: Commands stored with a location (lat/lon/alt checked, frame converted).
_AP_LOCATION_COMMANDS = _cmd(
    "MAV_CMD_NAV_WAYPOINT", "MAV_CMD_NAV_LOITER_UNLIM", "MAV_CMD_NAV_LOITER_TURNS",
    "MAV_CMD_NAV_LOITER_TIME", "MAV_CMD_NAV_LAND", "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT", "MAV_CMD_NAV_LOITER_TO_ALT", "MAV_CMD_NAV_SPLINE_WAYPOINT",
    "MAV_CMD_DO_SET_HOME", "MAV_CMD_DO_LAND_START", "MAV_CMD_DO_GO_AROUND", "MAV_CMD_DO_SET_ROI",
    "MAV_CMD_NAV_VTOL_TAKEOFF", "MAV_CMD_NAV_VTOL_LAND", "MAV_CMD_NAV_PAYLOAD_PLACE",
    "MAV_CMD_DO_SET_ROI_LOCATION", "MAV_CMD_DO_RETURN_PATH_START",
)
#: Commands whose param4 may be NaN (AP_Mission::sanity_check_params); VTOL_LAND also param3.
_AP_NAN_PARAM4_OK = _cmd(
    "MAV_CMD_NAV_WAYPOINT", "MAV_CMD_NAV_LAND", "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_VTOL_TAKEOFF", "MAV_CMD_NAV_VTOL_LAND",
)
_AP_LOCATION_ALT_MAX_M = 83000.0
_AP_ABSOLUTE_FRAMES = {mavlink.MAV_FRAME_MISSION, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT}
_AP_RELATIVE_FRAMES = {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
_AP_TERRAIN_FRAMES = {mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}

_FENCE_POLYGONS = _cmd("MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION", "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION")
_FENCE_CIRCLES = _cmd("MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION", "MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION")
_FENCE_COMMANDS = _FENCE_POLYGONS | _FENCE_CIRCLES | _cmd("MAV_CMD_NAV_FENCE_RETURN_POINT")
_RALLY_COMMANDS = _cmd("MAV_CMD_NAV_RALLY_POINT")

_R = mavlink  # short alias for MAV_MISSION_* result codes below
_INVALID_PARAM = (
    _R.MAV_MISSION_INVALID_PARAM1, _R.MAV_MISSION_INVALID_PARAM2,
    _R.MAV_MISSION_INVALID_PARAM3, _R.MAV_MISSION_INVALID_PARAM4,
)


def _check_lat_lon(item: MissionItem) -> int:
    if not -900_000_000 <= item.x <= 900_000_000:
        return _R.MAV_MISSION_INVALID_PARAM5_X
    if not -1_800_000_000 <= item.y <= 1_800_000_000:
        return _R.MAV_MISSION_INVALID_PARAM6_Y
    return _R.MAV_MISSION_ACCEPTED


def _ap_alt_frame(frame: int) -> int | None:
    """The frame an ArduPilot location reads back with, or None if AP rejects the frame."""
    if frame in _AP_ABSOLUTE_FRAMES:
        return mavlink.MAV_FRAME_GLOBAL
    if frame in _AP_RELATIVE_FRAMES:
        return mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    if frame in _AP_TERRAIN_FRAMES:
        return mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT
    return None


def ardupilot_mission_item(item: MissionItem) -> tuple[int, MissionItem | None]:
    """Store ``item`` as ArduPlane's AP_Mission would; return (result, item as read back)."""
    cmd = item.command
    params = list(item.params)
    nan_ok = {3} if cmd in _AP_NAN_PARAM4_OK else set()
    if cmd == mavlink.MAV_CMD_NAV_VTOL_LAND:
        nan_ok.add(2)
    for i, value in enumerate(params):
        if math.isinf(value) or (math.isnan(value) and i not in nan_ok):
            return _INVALID_PARAM[i], None
    if cmd == 0:
        return _R.MAV_MISSION_INVALID, None
    if cmd not in _AP_COMMANDS:
        return _R.MAV_MISSION_UNSUPPORTED, None

    p1, p2, p3, p4 = params
    out = [0.0, 0.0, 0.0, 0.0]
    C = mavlink
    if cmd == C.MAV_CMD_NAV_WAYPOINT:
        acceptance = min(0xFF, _c_int(p2, 16))
        pass_by = min(0xFF, _c_int(p3, 16))
        out[1], out[2] = float(acceptance), float(pass_by)
    elif cmd == C.MAV_CMD_NAV_LOITER_UNLIM:
        out[2] = math.copysign(_c_int(abs(p3), 16), -1.0 if p3 < 0 else 1.0)
    elif cmd == C.MAV_CMD_NAV_LOITER_TURNS:
        turns = _c_int(p1, 16) & 0xFF
        radius = _c_int(abs(p3), 16) & 0xFF  # shares p1's 16 bits with the turns
        out[0] = float(turns)
        out[2] = -float(radius) if p3 < 0 else float(radius)
        out[3] = 1.0 if p4 > 0 else 0.0
    elif cmd == C.MAV_CMD_NAV_LOITER_TIME:
        out[0] = float(_c_int(p1, 16))
        out[2] = -1.0 if p3 < 0 else 1.0  # only the direction is kept; radius is WP_LOITER_RAD
        out[3] = 1.0 if p4 > 0 else 0.0
    elif cmd in (C.MAV_CMD_NAV_LAND, C.MAV_CMD_NAV_TAKEOFF, C.MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT):
        out[0] = float(_c_int(p1, 16))
    elif cmd == C.MAV_CMD_NAV_LOITER_TO_ALT:
        radius = _c_int(abs(p2), 16)
        out[1] = -float(radius) if p2 < 0 else float(radius)
        out[3] = 1.0 if p4 > 0 else 0.0
    elif cmd == C.MAV_CMD_NAV_DELAY:
        out[0] = _f32(p1)
        out[1], out[2], out[3] = (float(_c_int(v, 8, signed=True)) for v in (p2, p3, p4))
    elif cmd == C.MAV_CMD_DO_JUMP:
        out[0] = float(_c_int(p1, 16))
        out[1] = float(_c_int(p2, 16, signed=True))
    elif cmd == C.MAV_CMD_DO_CHANGE_SPEED:
        out[0] = float(_c_int(p1, 8))
        out[1], out[2] = _f32(p2), _f32(p3)
    elif cmd in (C.MAV_CMD_NAV_RETURN_TO_LAUNCH, C.MAV_CMD_DO_LAND_START):
        pass
    else:  # other commands: kept as sent (their packing is not modelled)
        out = [_f32(v) for v in params]

    if cmd in _AP_LOCATION_COMMANDS:
        result = _check_lat_lon(item)
        if result != _R.MAV_MISSION_ACCEPTED:
            return result, None
        if math.isnan(item.z) or abs(item.z) >= _AP_LOCATION_ALT_MAX_M:
            return _R.MAV_MISSION_INVALID_PARAM7, None
        frame = _ap_alt_frame(item.frame)
        if frame is None:
            return _R.MAV_MISSION_UNSUPPORTED_FRAME, None
        alt_cm = math.trunc(_f32(_f32(item.z) * 100.0))
        x, y, z = item.x, item.y, _f32(alt_cm / 100.0)
    else:
        frame, x, y, z = mavlink.MAV_FRAME_GLOBAL, 0, 0, 0.0
    stored = MissionItem(
        seq=item.seq, frame=frame, command=cmd, current=0, autocontinue=1,
        param1=out[0], param2=out[1], param3=out[2], param4=out[3], x=x, y=y, z=z,
        mission_type=mavlink.MAV_MISSION_TYPE_MISSION,
    )
    return _R.MAV_MISSION_ACCEPTED, stored


def ardupilot_fence_item(item: MissionItem) -> tuple[int, MissionItem | None]:
    """A fence item as AC_PolyFence_loader keeps it (vertex count in a byte, radius a float)."""
    if item.command not in _FENCE_COMMANDS:
        return _R.MAV_MISSION_UNSUPPORTED, None
    if item.frame not in GLOBAL_FRAMES:
        return _R.MAV_MISSION_UNSUPPORTED_FRAME, None
    result = _check_lat_lon(item)
    if result != _R.MAV_MISSION_ACCEPTED:
        return result, None
    if item.command in _FENCE_POLYGONS:
        param1 = float(_c_int(item.param1, 8))
    elif item.command in _FENCE_CIRCLES:
        param1 = _f32(item.param1)
    else:
        param1 = 0.0
    return _R.MAV_MISSION_ACCEPTED, MissionItem(
        seq=item.seq, frame=mavlink.MAV_FRAME_GLOBAL, command=item.command, autocontinue=1,
        param1=param1, x=item.x, y=item.y, z=0.0, mission_type=mavlink.MAV_MISSION_TYPE_FENCE,
    )


def ardupilot_rally_item(item: MissionItem) -> tuple[int, MissionItem | None]:
    """A rally point as AP_Rally keeps it (altitude in whole metres, int16)."""
    if item.command not in _RALLY_COMMANDS:
        return _R.MAV_MISSION_UNSUPPORTED, None
    frame = _ap_alt_frame(item.frame)
    if frame is None:
        return _R.MAV_MISSION_UNSUPPORTED_FRAME, None
    result = _check_lat_lon(item)
    if result != _R.MAV_MISSION_ACCEPTED:
        return result, None
    if math.isnan(item.z):
        return _R.MAV_MISSION_INVALID_PARAM7, None
    return _R.MAV_MISSION_ACCEPTED, MissionItem(
        seq=item.seq, frame=frame, command=item.command, autocontinue=1,
        x=item.x, y=item.y, z=float(_c_int(item.z, 16, signed=True)),
        mission_type=mavlink.MAV_MISSION_TYPE_RALLY,
    )


def ardupilot_fence_complete(items: list[MissionItem]) -> int:
    """AP writes the fence only if every polygon is whole: N consecutive vertices saying N >= 3."""
    i = 0
    while i < len(items):
        item = items[i]
        if item.command in _FENCE_POLYGONS:
            n = int(item.param1)
            block = items[i : i + n]
            if n < 3 or len(block) < n or any(b.command != item.command or int(b.param1) != n for b in block):
                return _R.MAV_MISSION_ERROR
            i += n
        else:
            i += 1
    return _R.MAV_MISSION_ACCEPTED


# --------------------------------------------------------------------------- PX4 items

#: Commands PX4's parse_mavlink_mission_item accepts in a global (positional) frame.
_PX4_POSITIONAL = _cmd(
    "MAV_CMD_NAV_WAYPOINT", "MAV_CMD_NAV_LOITER_UNLIM", "MAV_CMD_NAV_LOITER_TIME",
    "MAV_CMD_NAV_LAND", "MAV_CMD_NAV_TAKEOFF", "MAV_CMD_NAV_LOITER_TO_ALT", "MAV_CMD_NAV_ROI",
    "MAV_CMD_DO_SET_ROI", "MAV_CMD_DO_SET_ROI_LOCATION", "MAV_CMD_NAV_VTOL_TAKEOFF",
    "MAV_CMD_NAV_VTOL_LAND", "MAV_CMD_CONDITION_GATE", "MAV_CMD_NAV_FENCE_RETURN_POINT",
    "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION", "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
    "MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION", "MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION",
    "MAV_CMD_NAV_RALLY_POINT", "MAV_CMD_COMPONENT_ARM_DISARM", "MAV_CMD_DO_AUTOTUNE_ENABLE",
)
#: Commands PX4 accepts only with MAV_FRAME_MISSION (no coordinates).
_PX4_NON_POSITIONAL = _cmd(
    "MAV_CMD_DO_JUMP", "MAV_CMD_NAV_ROI", "MAV_CMD_DO_SET_ROI", "MAV_CMD_DO_WINCH", "MAV_CMD_DO_GRIPPER",
    "MAV_CMD_DO_CHANGE_SPEED", "MAV_CMD_DO_SET_HOME", "MAV_CMD_DO_LAND_START", "MAV_CMD_DO_TRIGGER_CONTROL",
    "MAV_CMD_DO_DIGICAM_CONTROL", "MAV_CMD_DO_MOUNT_CONFIGURE", "MAV_CMD_DO_MOUNT_CONTROL",
    "MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW", "MAV_CMD_SET_CAMERA_FOCUS", "MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE",
    "MAV_CMD_IMAGE_START_CAPTURE", "MAV_CMD_IMAGE_STOP_CAPTURE", "MAV_CMD_VIDEO_START_CAPTURE",
    "MAV_CMD_VIDEO_STOP_CAPTURE", "MAV_CMD_DO_CONTROL_VIDEO", "MAV_CMD_DO_SET_CAM_TRIGG_DIST",
    "MAV_CMD_OBLIQUE_SURVEY", "MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL", "MAV_CMD_SET_CAMERA_MODE",
    "MAV_CMD_SET_CAMERA_SOURCE", "MAV_CMD_DO_VTOL_TRANSITION", "MAV_CMD_NAV_DELAY",
    "MAV_CMD_NAV_RETURN_TO_LAUNCH", "MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET", "MAV_CMD_DO_SET_ROI_NONE",
    "MAV_CMD_CONDITION_DELAY", "MAV_CMD_CONDITION_DISTANCE", "MAV_CMD_DO_SET_ACTUATOR",
    "MAV_CMD_DO_AUTOTUNE_ENABLE", "MAV_CMD_COMPONENT_ARM_DISARM",
)
_PX4_FLOAT_FRAMES = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT}
_PX4_INT_FRAMES = {mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
_PX4_RELATIVE_FRAMES = {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


def _px4_yaw_deg(param4: float) -> float:
    """PX4 stores yaw as wrap_2pi(radians(param4)) in a float; it reads back in degrees 0..360."""
    if math.isnan(param4):
        return param4
    return _f32(math.degrees(_f32(math.radians(param4) % (2.0 * math.pi))))


def px4_item(item: MissionItem, mission_type: int, int_mode: bool) -> tuple[int, MissionItem | None]:
    """Store ``item`` as PX4's mavlink_mission.cpp would; return (result, item as read back in int mode).

    ``int_mode`` is True when the item came as MISSION_ITEM_INT.
    """
    C = mavlink
    cmd = item.command
    frame = item.frame
    p1, p2, p3, p4 = (_f32(v) for v in item.params)
    out = [0.0, 0.0, 0.0, 0.0]
    if frame in _PX4_FLOAT_FRAMES or (int_mode and frame in _PX4_INT_FRAMES):
        if cmd not in _PX4_POSITIONAL:
            return _R.MAV_MISSION_UNSUPPORTED, None
        if cmd in (C.MAV_CMD_NAV_ROI, C.MAV_CMD_DO_SET_ROI) and int(p1) not in (
            C.MAV_ROI_LOCATION, C.MAV_ROI_NONE
        ):
            return _R.MAV_MISSION_INVALID_PARAM1, None
        relative = frame in _PX4_RELATIVE_FRAMES
        if mission_type == C.MAV_MISSION_TYPE_FENCE:
            relative = False  # fence points are re-read without the relative flag
        if cmd == C.MAV_CMD_NAV_WAYPOINT:
            out = [p1, p2, 0.0, _px4_yaw_deg(p4)]
        elif cmd == C.MAV_CMD_NAV_LOITER_UNLIM:
            out = [0.0, 0.0, p3, _px4_yaw_deg(p4)]
        elif cmd == C.MAV_CMD_NAV_LOITER_TIME:
            out = [p1, 1.0 if p2 > 0 else 0.0, p3, 1.0 if p4 > 0 else 0.0]
        elif cmd == C.MAV_CMD_NAV_LAND:
            out = [0.0, p2, 0.0, _px4_yaw_deg(p4)]
        elif cmd in (C.MAV_CMD_NAV_TAKEOFF, C.MAV_CMD_NAV_VTOL_TAKEOFF, C.MAV_CMD_NAV_VTOL_LAND):
            out = [0.0, 0.0, 0.0, _px4_yaw_deg(p4)]
        elif cmd == C.MAV_CMD_NAV_LOITER_TO_ALT:
            out = [1.0 if p1 > 0 else 0.0, p2, 0.0, 1.0 if p4 > 0 else 0.0]
        elif cmd in _FENCE_POLYGONS:
            out[0] = float(_c_int(p1 + 0.5, 16))
        elif cmd in _FENCE_CIRCLES:
            out[0] = p1
        stored_frame = C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT if relative else C.MAV_FRAME_GLOBAL_INT
        x, y, z = item.x, item.y, _f32(item.z)
    elif frame == C.MAV_FRAME_MISSION:
        if cmd not in _PX4_NON_POSITIONAL:
            return _R.MAV_MISSION_UNSUPPORTED, None
        if cmd in (C.MAV_CMD_NAV_ROI, C.MAV_CMD_DO_SET_ROI) and int(p1) not in (
            C.MAV_ROI_NONE, C.MAV_ROI_WPNEXT, C.MAV_ROI_WPINDEX
        ):
            return _R.MAV_MISSION_INVALID_PARAM1, None
        out = [p1, p2, p3, p4]
        if cmd == C.MAV_CMD_DO_JUMP:
            out[0], out[1] = float(_c_int(p1, 16)), float(_c_int(p2, 16))
        stored_frame, x, y, z = C.MAV_FRAME_MISSION, item.x, item.y, _f32(item.z)
    else:
        return _R.MAV_MISSION_UNSUPPORTED_FRAME, None

    stored = MissionItem(
        seq=item.seq, frame=stored_frame, command=cmd, current=0, autocontinue=item.autocontinue,
        param1=out[0], param2=out[1], param3=out[2], param4=out[3], x=x, y=y, z=z,
        mission_type=mission_type,
    )
    return _R.MAV_MISSION_ACCEPTED, stored


def px4_check_for_type(item: MissionItem, mission_type: int) -> int:
    """PX4's per-plan checks after parsing: no fence/rally commands in a mission, polygons >= 3 vertices."""
    if mission_type == mavlink.MAV_MISSION_TYPE_MISSION and item.command in (_FENCE_POLYGONS | _FENCE_CIRCLES | _RALLY_COMMANDS):
        return _R.MAV_MISSION_ERROR
    if mission_type == mavlink.MAV_MISSION_TYPE_FENCE and item.command in _FENCE_POLYGONS and item.param1 < 3:
        return _R.MAV_MISSION_ERROR
    return _R.MAV_MISSION_ACCEPTED


def _plan_crc(items: Iterable[MissionItem]) -> int:
    """A plan id that changes with the plan (PX4 uses a CRC32 of the items; we do the same)."""
    crc = 0
    for it in items:
        crc = zlib.crc32(
            struct.pack("<BHB4fiif", it.frame & 0xFF, it.command, it.autocontinue,
                        *(_f32(p) if not math.isnan(p) else float("nan") for p in it.params),
                        it.x, it.y, _f32(it.z)),
            crc,
        )
    return crc


# --------------------------------------------------------------------------- the vehicle


@dataclass
class _Upload:
    """A MISSION_COUNT -> items -> ACK transfer in progress (vehicle side)."""

    partner: tuple[int, int]
    mission_type: int
    count: int
    started: float
    next_seq: int = 0
    last_recv: float = 0.0
    last_request: float = 0.0
    buffer: list[MissionItem] = field(default_factory=list)  # atomic uploads only
    current_seq: int = -1
    int_mode: bool = True


@dataclass
class _Download:
    partner: tuple[int, int]
    mission_type: int
    count: int
    started: float
    next_seq: int = 0
    last_recv: float = 0.0


@dataclass
class _Completed:
    """The last finished upload (PX4 re-ACKs a re-sent last item)."""

    partner: tuple[int, int]
    mission_type: int
    count: int


Sender = Callable[[int, object], None]  # (sysid, pymavlink message) -> None


class MockVehicle:
    """The mission-protocol state machine of one vehicle (one system id).

    The endpoint thread calls ``handle`` for each message addressed to it and
    ``tick`` periodically; tests read the getters from any thread.
    """

    def __init__(self, config: MockVehicleConfig, send: Sender, on_event: Callable[[str], None] | None = None):
        self.config = config
        self.sysid = config.sysid
        self.firmware = config.firmware
        self._send_raw = send
        self._on_event = on_event
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._plans: dict[int, list[MissionItem]] = {t: [] for t in _MISSION_TYPES}
        self._home = config.home
        if self.firmware is Firmware.ARDUPILOT:
            self._plans[mavlink.MAV_MISSION_TYPE_MISSION] = [self._home_item()]
        self._current_seq = 0
        self._upload: _Upload | None = None
        self._download: _Download | None = None
        self._completed: _Completed | None = None
        self._px4_int_mode = True
        self._transfers: list[TransferRecord] = []
        self._statustexts: list[str] = []
        self._rejections_used = 0
        self._reboots = 0
        self._rebooting_until: float | None = None
        self._last_heartbeat = -math.inf
        self._last_mission_current = -math.inf
        self._boot_time = time.monotonic()
        self.url = ""  # set by the fleet
        self.rejected_signatures = 0  # set by the endpoint
        self._fault_logs: list[list[tuple[str, str]]] = []  # set by the endpoint

    # ------------------------------------------------------------------ getters (thread-safe)

    def items(self, mission_type: int = MissionType.MISSION) -> list[MissionItem]:
        """The stored plan of ``mission_type`` as a download returns it (int form, seq from 0)."""
        with self._lock:
            return [self._read_item(int(mission_type), seq) for seq in range(self._count(int(mission_type)))]

    @property
    def current_seq(self) -> int:
        with self._lock:
            return self._current_seq

    @property
    def home(self) -> tuple[float, float, float]:
        return self._home

    @property
    def reboots(self) -> int:
        with self._lock:
            return self._reboots

    @property
    def rebooting(self) -> bool:
        """True while a reboot (fault injection) keeps the vehicle silent."""
        with self._lock:
            return self._rebooting_until is not None

    def plan_id(self, mission_type: int = MissionType.MISSION) -> int:
        """The plan's identity (CRC32 of its items; 0 = no plan); changes whenever the plan does."""
        with self._lock:
            items = self._plans[int(mission_type)]
            if self.firmware is Firmware.ARDUPILOT and int(mission_type) == mavlink.MAV_MISSION_TYPE_MISSION:
                items = items[1:]  # home is not part of the plan
            return _plan_crc(items) if items else 0

    def transfers(self) -> list[TransferRecord]:
        with self._lock:
            return list(self._transfers)

    def statustexts(self) -> list[str]:
        with self._lock:
            return list(self._statustexts)

    def fault_log(self) -> list[tuple[str, str]]:
        """Fault decisions on this vehicle's link, inbound then outbound: (message name, action)."""
        with self._lock:
            return [entry for log in self._fault_logs for entry in list(log)]

    def upload_in_progress(self) -> bool:
        with self._lock:
            return self._upload is not None

    def wait_transfer(
        self,
        direction: str = "upload",
        mission_type: int | None = None,
        *,
        after: int = 0,
        timeout: float = 5.0,
    ) -> TransferRecord:
        """Block until a transfer of ``direction`` (and type) is recorded at index >= ``after``.

        Raises TimeoutError.  ``after`` is ``len(vehicle.transfers())`` taken
        before starting the operation.
        """
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for record in self._transfers[after:]:
                    if record.direction == direction and (mission_type is None or record.mission_type == mission_type):
                        return record
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"no {direction} transfer recorded on sysid {self.sysid} within {timeout} s")
                self._changed.wait(remaining)

    def wait_for(self, predicate: Callable[[MockVehicle], bool], timeout: float = 5.0) -> None:
        """Block until ``predicate(self)`` holds (checked on every state change); raises TimeoutError."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not predicate(self):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"condition not met on sysid {self.sysid} within {timeout} s")
                self._changed.wait(remaining)

    # ------------------------------------------------------------------ plan storage

    def _home_item(self) -> MissionItem:
        lat, lon, alt = self._home
        return MissionItem(
            seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_WAYPOINT, autocontinue=1,
            x=deg_to_e7(lat), y=deg_to_e7(lon), z=_f32(alt),
        )

    def _count(self, mission_type: int) -> int:
        return len(self._plans.get(mission_type, []))

    def _read_item(self, mission_type: int, seq: int) -> MissionItem:
        if self.firmware is Firmware.ARDUPILOT and mission_type == mavlink.MAV_MISSION_TYPE_MISSION and seq == 0:
            item = self._home_item()  # AP: index 0 always reads back as the current home
        else:
            item = self._plans[mission_type][seq]
        current = 1 if (self.firmware is Firmware.PX4 and mission_type == 0 and seq == self._current_seq) else 0
        return replace(item, seq=seq, current=current, mission_type=mission_type)

    def _set_plan(self, mission_type: int, items: list[MissionItem]) -> None:
        self._plans[mission_type] = items

    def _mission_total(self) -> int:
        """MISSION_CURRENT.total: items excluding ArduPilot's home; UINT16_MAX when there is none."""
        n = self._count(mavlink.MAV_MISSION_TYPE_MISSION)
        if self.firmware is Firmware.ARDUPILOT:
            n -= 1
        return n if n > 0 else _UINT16_MAX

    # ------------------------------------------------------------------ sending

    def _send(self, msg) -> None:
        self._send_raw(self.sysid, msg)

    def _ack(self, partner: tuple[int, int], result: int, mission_type: int) -> None:
        self._send(mavlink.MAVLink_mission_ack_message(partner[0], partner[1], result, mission_type))

    def _statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        self._statustexts.append(text)
        self._send(mavlink.MAVLink_statustext_message(severity, text.encode("ascii")[:50]))

    def _request(self, up: _Upload, now: float) -> None:
        up.last_request = now
        if self.firmware is Firmware.ARDUPILOT or not up.int_mode:
            msg = mavlink.MAVLink_mission_request_message(up.partner[0], up.partner[1], up.next_seq, up.mission_type)
        else:
            msg = mavlink.MAVLink_mission_request_int_message(up.partner[0], up.partner[1], up.next_seq, up.mission_type)
        self._send(msg)

    def _send_item(self, partner: tuple[int, int], mission_type: int, seq: int, as_int: bool) -> None:
        item = self._read_item(mission_type, seq)
        if as_int:
            self._send(mavlink.MAVLink_mission_item_int_message(
                partner[0], partner[1], seq, item.frame, item.command, item.current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z, mission_type))
            return
        frame = {mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(item.frame, item.frame)
        if item.frame in GLOBAL_FRAMES:
            x, y = item.x / 1e7, item.y / 1e7
        else:
            x, y = float(item.x), float(item.y)
        self._send(mavlink.MAVLink_mission_item_message(
            partner[0], partner[1], seq, frame, item.command, item.current, item.autocontinue,
            item.param1, item.param2, item.param3, item.param4, x, y, item.z, mission_type))

    def _send_mission_current(self) -> None:
        total = self._mission_total()
        state = mavlink.MISSION_STATE_NO_MISSION if total == _UINT16_MAX else mavlink.MISSION_STATE_NOT_STARTED
        self._send(mavlink.MAVLink_mission_current_message(self._current_seq, total, state, 0))

    def _send_heartbeat(self) -> None:
        self._send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING, self.firmware.mav_autopilot,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink.MAV_STATE_STANDBY, 3))

    def _record(self, direction: str, mission_type: int, result: int, count: int,
                partner: tuple[int, int], started: float, now: float, detail: str = "") -> None:
        record = TransferRecord(self.sysid, direction, mission_type, result, count, partner, started, now, detail)
        self._transfers.append(record)
        self._changed.notify_all()
        if self._on_event is not None:
            self._on_event(str(record))

    # ------------------------------------------------------------------ entry points (endpoint thread)

    def handle(self, msg, now: float, mavlink2: bool = True) -> None:
        """Process one message addressed to this vehicle (or broadcast)."""
        with self._lock:
            if self.config.silent or self._rebooting_until is not None:
                return
            name = msg.get_type()
            partner = (msg.get_srcSystem(), msg.get_srcComponent())
            handler = {
                "MISSION_COUNT": self._on_count,
                "MISSION_ITEM_INT": self._on_item,
                "MISSION_ITEM": self._on_item,
                "MISSION_REQUEST_LIST": self._on_request_list,
                "MISSION_REQUEST_INT": self._on_request,
                "MISSION_REQUEST": self._on_request,
                "MISSION_ACK": self._on_ack,
                "MISSION_CLEAR_ALL": self._on_clear_all,
                "MISSION_SET_CURRENT": self._on_set_current,
                "COMMAND_LONG": self._on_command,
                "COMMAND_INT": self._on_command,
            }.get(name)
            if handler is not None:
                handler(msg, partner, now, mavlink2)
                self._changed.notify_all()

    def tick(self, now: float) -> None:
        """Timers: heartbeat, MISSION_CURRENT, re-requests, timeouts, end of a reboot."""
        with self._lock:
            if self._rebooting_until is not None:
                if now < self._rebooting_until:
                    return
                self._rebooting_until = None
                self._boot_time = now
                self._last_heartbeat = -math.inf
                self._changed.notify_all()
            if now - self._last_heartbeat >= self.config.heartbeat_interval_s:
                self._last_heartbeat = now
                self._send_heartbeat()
            if self.config.silent:
                return
            if now - self._last_mission_current >= self.config.mission_current_interval_s:
                self._last_mission_current = now
                self._send_mission_current()
            self._tick_upload(now)
            self._tick_download(now)

    def next_deadline(self, now: float) -> float:
        """Seconds until ``tick`` has something to do (for the endpoint's select timeout)."""
        with self._lock:
            times = [self._last_heartbeat + self.config.heartbeat_interval_s,
                     self._last_mission_current + self.config.mission_current_interval_s]
            if self._rebooting_until is not None:
                times = [self._rebooting_until]
            elif self._upload is not None:
                times.append(self._upload.last_request + self.config.retry_interval_s)
                times.append(self._upload.last_recv + self.config.transfer_timeout_s)
            return max(0.0, min(times) - now)

    # ------------------------------------------------------------------ upload

    def _reject_now(self, mission_type: int, seq: int | None) -> int | None:
        rej = self.config.reject
        if rej is None or rej.seq != seq:
            return None
        if rej.mission_type is not None and rej.mission_type != mission_type:
            return None
        if rej.times is not None and self._rejections_used >= rej.times:
            return None
        self._rejections_used += 1
        return rej.result

    def _refuse_mission_type(self, mission_type: int, partner, mavlink2: bool) -> bool:
        """Answer a transfer of a plan type this firmware cannot take now; True when refused.

        An unknown type is UNSUPPORTED (ArduPilot) or INVALID (PX4); ArduPilot
        moves fence and rally only over MAVLink 2 (AP-MIP ``mavlink2_requirement_met``).
        """
        ap = self.firmware is Firmware.ARDUPILOT
        if mission_type not in _MISSION_TYPES:
            self._ack(partner, _R.MAV_MISSION_UNSUPPORTED if ap else _R.MAV_MISSION_INVALID, mission_type)
            return True
        if ap and mission_type != mavlink.MAV_MISSION_TYPE_MISSION and not mavlink2:
            self._statustext("Need mavlink2 for item transfer")
            self._ack(partner, _R.MAV_MISSION_UNSUPPORTED, mission_type)
            return True
        return False

    def _on_count(self, msg, partner, now, mavlink2) -> None:
        mt = msg.mission_type
        ap = self.firmware is Firmware.ARDUPILOT
        if self._refuse_mission_type(mt, partner, mavlink2):
            return
        up = self._upload
        if up is not None:
            if partner != up.partner:
                self._ack(partner, _R.MAV_MISSION_DENIED if ap else _R.MAV_MISSION_ERROR, mt)
                return
            if not ap:
                up.last_recv = now
                if up.next_seq == 0:  # our request for item 0 was lost: ask again
                    self._request(up, now)
                else:
                    self._statustext("WPM: REJ. CMD: Busy")
                    self._ack(partner, _R.MAV_MISSION_ERROR, up.mission_type)
                return
            self._upload = None  # ArduPilot lets the same GCS restart its upload
        if not ap and self._download is not None:
            self._statustext("WPM: IGN MISSION_COUNT: Busy")
            self._ack(partner, _R.MAV_MISSION_ERROR, mt)
            return
        rejected = self._reject_now(mt, None)
        if rejected is not None:
            self._ack(partner, rejected, mt)
            self._record("upload", mt, rejected, msg.count, partner, now, now, "rejected on MISSION_COUNT (fault injection)")
            return
        if msg.count > self.config.item_limit:
            if ap:
                self._statustext(f"Only {self.config.item_limit} items are supported")
            self._ack(partner, _R.MAV_MISSION_NO_SPACE, mt)
            self._record("upload", mt, _R.MAV_MISSION_NO_SPACE, msg.count, partner, now, now)
            return
        if msg.count == 0:
            self._clear(mt)
            self._ack(partner, _R.MAV_MISSION_ACCEPTED, mt)
            self._record("upload", mt, _R.MAV_MISSION_ACCEPTED, 0, partner, now, now)
            return
        if ap and mt != mavlink.MAV_MISSION_TYPE_FENCE:
            # Not atomic: the stored plan is cut to the new length now; items replace slots as they come.
            self._set_plan(mt, self._plans[mt][: msg.count])
        self._upload = _Upload(partner, mt, msg.count, started=now, last_recv=now, int_mode=self._px4_int_mode)
        self._completed = None
        self._request(self._upload, now)

    def _wire_item(self, msg) -> tuple[MissionItem, bool]:
        """A received MISSION_ITEM(_INT) as a MissionItem in int form, and whether it was _INT."""
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        if is_int:
            x, y = msg.x, msg.y
        elif msg.frame in GLOBAL_FRAMES:
            x, y = deg_to_e7(msg.x), deg_to_e7(msg.y)
        else:
            x, y = int(msg.x), int(msg.y)
        item = MissionItem(
            seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
            autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2, param3=msg.param3,
            param4=msg.param4, x=x, y=y, z=msg.z, mission_type=msg.mission_type,
        )
        return item, is_int

    def _on_item(self, msg, partner, now, mavlink2) -> None:
        ap = self.firmware is Firmware.ARDUPILOT
        up = self._upload
        if up is None:
            done = self._completed
            if not ap:
                if done is not None and partner == done.partner and msg.seq == done.count - 1:
                    self._ack(partner, _R.MAV_MISSION_ACCEPTED, done.mission_type)  # our final ACK was lost
                else:
                    self._statustext("IGN MISSION_ITEM: No transfer")
                    self._ack(partner, _R.MAV_MISSION_ERROR, msg.mission_type)
            return  # ArduPilot: no transfer, item ignored
        item, is_int = self._wire_item(msg)
        if ap:
            if item.seq != up.next_seq:
                self._ack(partner, _R.MAV_MISSION_INVALID_SEQUENCE, up.mission_type)  # and carry on
                return
            if partner != up.partner:
                self._ack(partner, _R.MAV_MISSION_DENIED, up.mission_type)
                return
            if not is_int:
                self._statustext("got MISSION_ITEM; GCS should send MISSION_ITEM_INT")
        else:
            if partner != up.partner:
                self._statustext("REJ. MIS ITEM: partner id mismatch")
                return
            if item.mission_type != up.mission_type:
                self._ack(partner, _R.MAV_MISSION_ERROR, up.mission_type)
                return
            up.last_recv = now
            if item.seq != up.next_seq:
                return  # PX4 ignores it; the retry timer asks again
            up.int_mode = is_int
            self._px4_int_mode = is_int

        if self.config.reboot_at is not None and item.seq == self.config.reboot_at and self._reboots == 0:
            self._reboot(now, f"reboot at item {item.seq} (fault injection)")
            return
        rejected = self._reject_now(up.mission_type, item.seq)
        if rejected is not None:
            self._fail_upload(up, rejected, now, f"rejected item {item.seq} (fault injection)")
            return

        result, stored = self._validate(item, up.mission_type, is_int)
        if result != _R.MAV_MISSION_ACCEPTED or stored is None:
            if not ap:
                self._statustext("IGN MISSION_ITEM: Invalid item")
            self._fail_upload(up, result, now, f"item {item.seq} {item.command_name()} frame {item.frame}")
            return
        if item.current:
            up.current_seq = item.seq
        if ap and up.mission_type != mavlink.MAV_MISSION_TYPE_FENCE:
            plan = list(self._plans[up.mission_type])
            if item.seq < len(plan):
                plan[item.seq] = stored
            else:
                plan.append(stored)
            self._set_plan(up.mission_type, plan)
        else:
            up.buffer.append(stored)
        up.next_seq += 1
        up.last_recv = now
        if up.next_seq < up.count:
            self._request(up, now)
            return
        self._finish_upload(up, now)

    def _validate(self, item: MissionItem, mission_type: int, is_int: bool) -> tuple[int, MissionItem | None]:
        if self.firmware is Firmware.ARDUPILOT:
            convert = {
                mavlink.MAV_MISSION_TYPE_MISSION: ardupilot_mission_item,
                mavlink.MAV_MISSION_TYPE_FENCE: ardupilot_fence_item,
                mavlink.MAV_MISSION_TYPE_RALLY: ardupilot_rally_item,
            }[mission_type]
            return convert(item)
        result, stored = px4_item(item, mission_type, is_int)
        if result != _R.MAV_MISSION_ACCEPTED or stored is None:
            return result, None
        if self.config.check_coordinates and stored.frame != mavlink.MAV_FRAME_MISSION:
            result = _check_lat_lon(stored)
            if result != _R.MAV_MISSION_ACCEPTED:
                return result, None
        return px4_check_for_type(stored, mission_type), stored

    def _finish_upload(self, up: _Upload, now: float) -> None:
        ap = self.firmware is Firmware.ARDUPILOT
        result = _R.MAV_MISSION_ACCEPTED
        if ap and up.mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
            result = ardupilot_fence_complete(up.buffer)
            if result == _R.MAV_MISSION_ACCEPTED:
                self._set_plan(up.mission_type, up.buffer)
        elif not ap:
            self._set_plan(up.mission_type, up.buffer)  # atomic swap
        if up.mission_type == mavlink.MAV_MISSION_TYPE_MISSION and result == _R.MAV_MISSION_ACCEPTED:
            if not ap:
                self._current_seq = max(up.current_seq, 0)
            elif self._current_seq >= up.count:
                self._current_seq = 0
            self._send_mission_current()
        self._upload = None
        self._completed = _Completed(up.partner, up.mission_type, up.count)
        self._ack(up.partner, result, up.mission_type)
        self._record("upload", up.mission_type, result, up.count, up.partner, up.started, now)

    def _fail_upload(self, up: _Upload, result: int, now: float, detail: str) -> None:
        """An error ends the transfer (both firmwares): PX4 keeps its old plan, ArduPilot what it stored so far."""
        self._upload = None
        self._ack(up.partner, result, up.mission_type)
        self._record("upload", up.mission_type, result, up.count, up.partner, up.started, now, detail)

    def _tick_upload(self, now: float) -> None:
        up = self._upload
        if up is None:
            return
        if now - up.last_recv > self.config.transfer_timeout_s:
            self._upload = None
            if self.firmware is Firmware.ARDUPILOT:
                self._statustext("Mission upload timeout")
                self._ack(up.partner, _R.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            else:
                self._statustext("Operation timeout")
            self._record("upload", up.mission_type, _R.MAV_MISSION_OPERATION_CANCELLED, up.count, up.partner,
                         up.started, now, f"timed out waiting for item {up.next_seq}")
            return
        if now - up.last_request >= self.config.retry_interval_s:
            self._request(up, now)

    # ------------------------------------------------------------------ download

    def _on_request_list(self, msg, partner, now, mavlink2) -> None:
        mt = msg.mission_type
        ap = self.firmware is Firmware.ARDUPILOT
        if self._refuse_mission_type(mt, partner, mavlink2):
            return
        if self._upload is not None:
            if ap:
                self._ack(partner, _R.MAV_MISSION_DENIED, mt)
            else:
                self._statustext("Mission download request ignored, already active")
            return
        dl = self._download
        if not ap and dl is not None and not (dl.partner == partner and dl.mission_type == mt) and dl.next_seq < dl.count:
            self._statustext("Mission download request ignored, already active")
            return
        count = self._count(mt)
        self._download = _Download(partner, mt, count, started=now, last_recv=now)
        self._send(mavlink.MAVLink_mission_count_message(partner[0], partner[1], count, mt))

    def _on_request(self, msg, partner, now, mavlink2) -> None:
        as_int = msg.get_type() == "MISSION_REQUEST_INT"
        mt = msg.mission_type
        if self.firmware is Firmware.ARDUPILOT:
            if mt not in _MISSION_TYPES:
                self._ack(partner, _R.MAV_MISSION_UNSUPPORTED, mt)
                return
            if self._upload is not None:
                self._ack(partner, _R.MAV_MISSION_DENIED, mt)
                return
            if msg.seq >= self._count(mt):
                self._ack(partner, _R.MAV_MISSION_INVALID_SEQUENCE, mt)
                return
            if self._download is not None and self._download.partner == partner:
                self._download.last_recv = now
            self._send_item(partner, mt, msg.seq, as_int)
            return
        dl = self._download
        if self._upload is not None:
            self._statustext("WPM: REJ. CMD: Busy")
            return
        if dl is None:
            return  # PX4 silently ignores requests outside a transfer
        if partner != dl.partner:
            self._statustext("WPM: REJ. CMD: partner id mismatch")
            return
        if mt != dl.mission_type:
            return
        dl.last_recv = now
        self._px4_int_mode = as_int
        if msg.seq == dl.next_seq and dl.next_seq < dl.count:
            dl.next_seq += 1
        elif msg.seq != dl.next_seq - 1 or msg.seq >= self._count(mt):
            self._download = None
            self._ack(partner, _R.MAV_MISSION_ERROR, mt)
            self._statustext("WPM: REJ. CMD: Req. WP was unexpected")
            return
        self._send_item(partner, mt, msg.seq, as_int)

    def _on_ack(self, msg, partner, now, mavlink2) -> None:
        dl = self._download
        up = self._upload
        if dl is not None and partner == dl.partner and msg.mission_type == dl.mission_type:
            self._download = None
            self._record("download", dl.mission_type, msg.type, dl.count, partner, dl.started, now)
            return
        if self.firmware is Firmware.PX4 and up is not None and partner == up.partner:
            if msg.type == _R.MAV_MISSION_UNSUPPORTED:  # the GCS does not speak this request: toggle int/float
                up.int_mode = not up.int_mode
                self._request(up, now)
            elif msg.type == _R.MAV_MISSION_OPERATION_CANCELLED:
                self._upload = None
                self._record("upload", up.mission_type, msg.type, up.count, partner, up.started, now, "cancelled by GCS")

    def _tick_download(self, now: float) -> None:
        dl = self._download
        if dl is not None and self.firmware is Firmware.PX4 and now - dl.last_recv > self.config.transfer_timeout_s:
            self._download = None  # PX4: "Operation timeout"; ArduPilot keeps no download state

    # ------------------------------------------------------------------ clear, set current, commands

    def _clear(self, mission_type: int) -> None:
        if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            home = [self._home_item()] if self.firmware is Firmware.ARDUPILOT else []
            self._set_plan(mission_type, home)
            self._current_seq = 0
            self._send_mission_current()
        else:
            self._set_plan(mission_type, [])

    def _on_clear_all(self, msg, partner, now, mavlink2) -> None:
        mt = msg.mission_type
        ap = self.firmware is Firmware.ARDUPILOT
        if ap:
            if mt not in _MISSION_TYPES:
                self._ack(partner, _R.MAV_MISSION_UNSUPPORTED, mt)
                return
            if self._upload is not None:
                self._ack(partner, _R.MAV_MISSION_ERROR, mt)
                return
        else:
            if self._upload is not None or self._download is not None:
                self._statustext("WPM: IGN CLEAR CMD: Busy")
                return
            if mt not in _MISSION_TYPES and mt != mavlink.MAV_MISSION_TYPE_ALL:
                self._ack(partner, _R.MAV_MISSION_ERROR, mt)
                return
        for t in (_MISSION_TYPES if mt == mavlink.MAV_MISSION_TYPE_ALL else (mt,)):
            self._clear(t)
        self._ack(partner, _R.MAV_MISSION_ACCEPTED, mt)
        self._record("clear", mt, _R.MAV_MISSION_ACCEPTED, 0, partner, now, now)

    def _set_current(self, seq: int) -> bool:
        count = self._count(mavlink.MAV_MISSION_TYPE_MISSION)
        if self.firmware is Firmware.ARDUPILOT and seq == 0 and count > 1:
            seq = 1  # ArduPilot never makes home the current item
        if not 0 <= seq < count:
            return False
        self._current_seq = seq
        self._send_mission_current()
        return True

    def _on_set_current(self, msg, partner, now, mavlink2) -> None:
        if self.firmware is Firmware.PX4 and (self._upload is not None or self._download is not None):
            self._statustext("WPM: IGN WP CURR CMD: Busy")
            return
        if not self._set_current(msg.seq):
            self._statustext("WPM: WP CURR CMD: Not in list" if self.firmware is Firmware.PX4
                             else f"Mission seq {msg.seq} out of range")

    def _on_command(self, msg, partner, now, mavlink2) -> None:
        C = mavlink
        cmd = msg.command
        result = C.MAV_RESULT_UNSUPPORTED
        reply = None
        if cmd == C.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(msg.param1)
            if seq == -1:
                seq = self._current_seq
            result = C.MAV_RESULT_ACCEPTED if self._set_current(seq) else C.MAV_RESULT_DENIED
        elif cmd == C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or (
            cmd == C.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == C.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        ):
            result, reply = C.MAV_RESULT_ACCEPTED, self._autopilot_version()
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == C.MAVLINK_MSG_ID_HEARTBEAT:
            result = C.MAV_RESULT_ACCEPTED  # one heartbeat at once, off the 1 Hz beat
            self._send_heartbeat()
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == C.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon, alt = self._home
            result = C.MAV_RESULT_ACCEPTED
            reply = C.MAVLink_home_position_message(
                deg_to_e7(lat), deg_to_e7(lon), int(alt * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        self._send(C.MAVLink_command_ack_message(cmd, result, 0, 0, partner[0], partner[1]))
        if reply is not None:
            self._send(reply)

    def _autopilot_version(self):
        C = mavlink
        capabilities = (
            C.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | C.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | C.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | C.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
        )
        return C.MAVLink_autopilot_version_message(
            capabilities, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid, [0] * 18)

    # ------------------------------------------------------------------ faults

    def _reboot(self, now: float, detail: str) -> None:
        """Drop all transfer state and go quiet for ``reboot_s``; stored plans survive (EEPROM / SD card)."""
        up = self._upload
        self._upload = None
        self._download = None
        self._completed = None
        self._reboots += 1
        self._rebooting_until = now + self.config.reboot_s
        if up is not None:
            self._record("upload", up.mission_type, _R.MAV_MISSION_ERROR, up.count, up.partner, up.started, now, detail)


# --------------------------------------------------------------------------- the socket side


def _free_udp_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class _Endpoint:
    """One socket (one pymavlink connection) serving one or more vehicles, in one thread."""

    def __init__(self, configs: list[MockVehicleConfig], on_event: Callable[[str], None] | None):
        first = configs[0]
        for c in configs[1:]:
            if (c.host, c.mode, c.transport, c.signing_key, c.faults_in, c.faults_out, c.seed) != (
                first.host, first.mode, first.transport, first.signing_key, first.faults_in, first.faults_out, first.seed
            ):
                raise ValueError("vehicles sharing a port must share host, mode, transport, signing and faults")
        self.config = first
        if first.mode is LinkMode.LISTEN:
            scheme = "udpin" if first.transport is Transport.UDP else "tcpin"
            local_url = f"{scheme}:{first.host}:{first.port}"
        else:
            self.gcs_port = first.port or _free_udp_port(first.host)
            local_url = f"udpout:{first.host}:{self.gcs_port}"
        self.conn = open_connection(local_url, source_system=first.sysid, source_component=AUTOPILOT_COMPONENT,
                                    signing_key=first.signing_key)
        if first.mode is LinkMode.LISTEN:
            sock = self.conn.port if first.transport is Transport.UDP else self.conn.listen
            port = sock.getsockname()[1]
            self.gcs_url = f"{'udpout' if first.transport is Transport.UDP else 'tcp'}:{first.host}:{port}"
        else:
            self.gcs_url = f"udpin:{first.host}:{self.gcs_port}"
        self._inbound = FaultInjector(first.faults_in, first.seed)
        self._outbound = FaultInjector(first.faults_out, first.seed + 1_000_003)
        self._queue: list[tuple[float, int, str, object]] = []  # (release time, n, "in"/"out", payload)
        self._queue_n = 0
        self._seqs: dict[int, int] = {}
        self._send_lock = threading.Lock()
        self.vehicles: dict[int, MockVehicle] = {}
        for c in configs:
            if c.sysid in self.vehicles:
                raise ValueError(f"two vehicles with sysid {c.sysid} on one port")
            v = MockVehicle(c, self._send, on_event)
            v.url = self.gcs_url
            v._fault_logs = [self._inbound.log, self._outbound.log]
            self.vehicles[c.sysid] = v
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"mock-vehicle-{first.sysid}", daemon=True)

    # -- lifecycle

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self.conn.close()

    # -- outgoing

    def _send(self, sysid: int, msg) -> None:
        """Pack ``msg`` as vehicle ``sysid`` (signed if configured) and release it through the faults."""
        with self._send_lock:
            mav = self.conn.mav
            mav.srcSystem, mav.srcComponent = sysid, AUTOPILOT_COMPONENT
            mav.seq = self._seqs.get(sysid, 0)
            buf = msg.pack(mav)
            self._seqs[sysid] = (mav.seq + 1) % 256
            delays = self._outbound.decide(msg.get_type())
            now = time.monotonic()
            for d in delays:
                if d <= 0:
                    self.conn.write(buf)
                else:
                    self._push(now + d, "out", buf)

    def _push(self, when: float, direction: str, payload) -> None:
        self._queue_n += 1
        heapq.heappush(self._queue, (when, self._queue_n, direction, payload))

    # -- incoming

    def _dispatch(self, msg, now: float) -> None:
        mavlink2 = msg.get_msgbuf()[0] == mavlink.PROTOCOL_MARKER_V2
        target = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        if target_comp not in (0, AUTOPILOT_COMPONENT, mavlink.MAV_COMP_ID_MISSIONPLANNER):
            return
        for v in self.vehicles.values():
            if target in (0, v.sysid):
                v.handle(msg, now, mavlink2)

    def _receive(self, now: float) -> None:
        while True:
            msg = self.conn.recv_msg()
            if msg is None:
                return
            name = msg.get_type()
            if name == "BAD_DATA":
                if "signature" in str(getattr(msg, "reason", "")).lower():
                    for v in self.vehicles.values():
                        v.rejected_signatures += 1
                continue
            delays = self._inbound.decide(name)
            with self._send_lock:
                for d in delays:
                    self._push(now + d, "in", msg)

    def _tcp_peer_closed(self) -> bool:
        """mavtcpin never notices a closed client; peek, and fall back to accepting a new one."""
        port = getattr(self.conn, "port", None)
        if self.config.transport is not Transport.TCP or port is None:
            return False
        try:
            data = port.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
        except BlockingIOError:
            return False
        except OSError:
            data = b""
        if data:
            return False
        port.close()
        self.conn.port = None
        self.conn.fd = self.conn.listen.fileno()
        return True

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            wait = min([0.05] + [v.next_deadline(now) for v in self.vehicles.values()])
            with self._send_lock:
                if self._queue:
                    wait = min(wait, max(0.0, self._queue[0][0] - now))
            try:
                readable, _, _ = select.select([self.conn.fd], [], [], wait)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                raise
            now = time.monotonic()
            if readable and not self._tcp_peer_closed():
                self._receive(now)
            due: list[tuple[str, object]] = []
            with self._send_lock:
                while self._queue and self._queue[0][0] <= now:
                    _, _, direction, payload = heapq.heappop(self._queue)
                    due.append((direction, payload))
            for direction, payload in due:
                if direction == "in":
                    self._dispatch(payload, now)
                else:
                    self.conn.write(payload)
            for v in self.vehicles.values():
                v.tick(now)


class MockFleet:
    """Runs mock vehicles in background threads; a context manager.

    Each config gets its own socket unless ``share_port`` is set (then all
    vehicles, with distinct sysids, answer on one socket) or several configs
    name the same non-zero ``port``.  ``on_event`` receives one line per
    finished transfer (from the vehicle thread).
    """

    def __init__(self, configs: Iterable[MockVehicleConfig], *, share_port: bool = False,
                 on_event: Callable[[str], None] | None = None):
        self.configs = list(configs)
        if not self.configs:
            raise ValueError("MockFleet needs at least one MockVehicleConfig")
        groups: dict[object, list[MockVehicleConfig]] = {}
        for i, c in enumerate(self.configs):
            key: object = "shared" if share_port else ((c.host, c.port, c.mode, c.transport) if c.port else i)
            groups.setdefault(key, []).append(c)
        self._endpoints: list[_Endpoint] = []
        try:
            for group in groups.values():
                self._endpoints.append(_Endpoint(group, on_event))
        except Exception:
            for ep in self._endpoints:
                ep.conn.close()
            raise
        by_sysid: dict[int, MockVehicle] = {}
        for ep in self._endpoints:
            for sysid, v in ep.vehicles.items():
                if sysid in by_sysid:
                    raise ValueError(f"sysid {sysid} used twice in the fleet")
                by_sysid[sysid] = v
        self.vehicles: list[MockVehicle] = [by_sysid[c.sysid] for c in self.configs]
        self._started = False

    @property
    def urls(self) -> list[str]:
        """For each config, in order: the URL a ground station opens to reach that vehicle."""
        return [v.url for v in self.vehicles]

    def vehicle(self, sysid: int) -> MockVehicle:
        for v in self.vehicles:
            if v.sysid == sysid:
                return v
        raise KeyError(sysid)

    def url(self, sysid: int) -> str:
        return self.vehicle(sysid).url

    def start(self) -> MockFleet:
        if not self._started:
            for ep in self._endpoints:
                ep.start()
            self._started = True
        return self

    def stop(self) -> None:
        for ep in self._endpoints:
            ep.stop()
        self._started = False

    def __enter__(self) -> MockFleet:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def serve(fleet: MockFleet, duration_s: float | None = None, stop: threading.Event | None = None) -> None:
    """Run ``fleet`` until ``duration_s`` has passed, ``stop`` is set, or Ctrl-C."""
    stop = stop or threading.Event()
    with fleet:
        try:
            stop.wait(duration_s)
        except KeyboardInterrupt:
            pass
