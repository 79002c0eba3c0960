"""ArduPilot's and PX4's rules for storing a mission, fence or rally item: what is refused, what reads back.

Each ``*_item`` function maps an uploaded item to ``(MAV_MISSION_RESULT, item
as a download returns it)`` and is usable without a socket.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Iterable

from mavplan.link.connection import mavlink  # first: forces MAVLink 2
from mavplan.mission.items import GLOBAL_FRAMES, MissionItem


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
    # autocontinue reads back 0: seen on ArduPlane SITL (V4.7.0-dev), AC_PolyFence_loader keeps no flag.
    return _R.MAV_MISSION_ACCEPTED, MissionItem(
        seq=item.seq, frame=mavlink.MAV_FRAME_GLOBAL, command=item.command, autocontinue=0,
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
    # autocontinue reads back 0 (seen on ArduPlane SITL): AP_Rally keeps no flag.
    return _R.MAV_MISSION_ACCEPTED, MissionItem(
        seq=item.seq, frame=frame, command=item.command, autocontinue=0,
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

    # Fence items read back with autocontinue 0 whatever was sent (seen on PX4 SITL v1.17-dev: PX4 keeps
    # fence vertices as mission_fence_point_s, which has no autocontinue); missions and rally keep theirs.
    autocontinue = 0 if mission_type == C.MAV_MISSION_TYPE_FENCE else item.autocontinue
    stored = MissionItem(
        seq=item.seq, frame=stored_frame, command=cmd, current=0, autocontinue=autocontinue,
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
