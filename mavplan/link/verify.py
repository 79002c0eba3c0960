"""Read-back verification: is what the vehicle stores the plan that was uploaded?

After an upload every plan type is read back and compared item by item, with
the tolerances the firmware's storage implies (:func:`readback_differences`).
Only a verified upload counts: uploads to ArduPilot are not atomic, and a lost
final ack proves nothing either way.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import replace

from mavplan.link.connection import mavlink
from mavplan.link.errors import mission_type_name
from mavplan.mission.items import MissionItem, MissionType, VehiclePlan

#
# A read-back differs from the upload in ways that change nothing the vehicle
# does: params and z travel as float32, frames come back as the non-_INT twin,
# ArduPilot stores altitudes in whole centimetres and some params as integers,
# and each firmware drops params it ignores (MAVLINK.md 2.1, 2.3, 9).  The
# table below says, per firmware and command, how each of param1..4 is stored;
# both sides are mapped through it before comparing.  A clamped value (an
# ArduPilot acceptance radius over 255 m) is *not* forgiven: the vehicle would
# fly something else than the plan.

_FRAME_NON_INT = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}


def _float32(value: float) -> float:
    """``value`` as the float32 a MAVLink param/z field carries."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _keep(v: float) -> float:
    return _float32(v)


def _drop(_v: float) -> float:
    return 0.0  # the firmware ignores this param and does not store it


def _int(v: float) -> float:
    v = _float32(v)
    return float(math.trunc(v)) if math.isfinite(v) else v


def _sign(v: float) -> float:
    return -1.0 if v < 0 else 1.0


def _flag(v: float) -> float:
    return 1.0 if v > 0 else 0.0


def _yaw(v: float) -> float:
    """Yaw in degrees, wrapped to 0..360 as PX4 stores it (to 0.01 deg)."""
    return v if not math.isfinite(v) else round(_float32(v) % 360.0, 2) % 360.0


_C = mavlink
_ARDUPILOT_PARAMS = {
    _C.MAV_CMD_NAV_WAYPOINT: (_drop, _int, _int, _drop),
    _C.MAV_CMD_NAV_LOITER_UNLIM: (_drop, _drop, _int, _drop),
    _C.MAV_CMD_NAV_LOITER_TURNS: (_int, _drop, _int, _flag),
    _C.MAV_CMD_NAV_LOITER_TIME: (_int, _drop, _sign, _flag),
    _C.MAV_CMD_NAV_LOITER_TO_ALT: (_drop, _int, _drop, _flag),
    _C.MAV_CMD_NAV_TAKEOFF: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_LAND: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_RETURN_TO_LAUNCH: (_drop, _drop, _drop, _drop),
    _C.MAV_CMD_DO_LAND_START: (_drop, _drop, _drop, _drop),
    _C.MAV_CMD_DO_JUMP: (_int, _int, _drop, _drop),
    _C.MAV_CMD_DO_CHANGE_SPEED: (_int, _keep, _keep, _drop),
    _C.MAV_CMD_NAV_DELAY: (_keep, _int, _int, _int),
}
_PX4_PARAMS = {
    _C.MAV_CMD_NAV_WAYPOINT: (_keep, _keep, _drop, _yaw),
    _C.MAV_CMD_NAV_LOITER_UNLIM: (_drop, _drop, _keep, _yaw),
    _C.MAV_CMD_NAV_LOITER_TIME: (_keep, _flag, _keep, _flag),
    _C.MAV_CMD_NAV_LOITER_TO_ALT: (_flag, _keep, _drop, _flag),
    _C.MAV_CMD_NAV_TAKEOFF: (_drop, _drop, _drop, _yaw),
    _C.MAV_CMD_NAV_LAND: (_drop, _keep, _drop, _yaw),
    _C.MAV_CMD_DO_JUMP: (_int, _int, _keep, _keep),
    _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: (_keep, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: (_keep, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_RALLY_POINT: (_drop, _drop, _drop, _drop),
}
_ARDUPILOT_FENCE_RALLY = {
    _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: (_keep, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: (_keep, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_RETURN_POINT: (_drop, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_RALLY_POINT: (_drop, _drop, _drop, _drop),
}
_KEEP_ALL = (_keep, _keep, _keep, _keep)


def _stored_form(item: MissionItem, autopilot: int) -> MissionItem:
    """``item`` as the firmware keeps it, up to what the comparison tolerates."""
    ardupilot = autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    if autopilot == mavlink.MAV_AUTOPILOT_GENERIC:
        table: dict = {}
    elif ardupilot:
        table = _ARDUPILOT_PARAMS if item.mission_type == MissionType.MISSION else _ARDUPILOT_FENCE_RALLY
    else:
        table = _PX4_PARAMS
    maps = table.get(item.command, _KEEP_ALL)
    params = [f(v) for f, v in zip(maps, item.params)]
    frame = _FRAME_NON_INT.get(item.frame, item.frame)
    x, y, z = item.x, item.y, _float32(item.z)
    autocontinue = item.autocontinue
    if autopilot == mavlink.MAV_AUTOPILOT_PX4 and item.mission_type == MissionType.FENCE:
        autocontinue = 0  # PX4 keeps no autocontinue for fence items: they read back 0 (seen on PX4 SITL)
    if ardupilot:
        autocontinue = 1  # ArduPilot always reports 1
        if item.mission_type == MissionType.MISSION and frame in (mavlink.MAV_FRAME_MISSION, mavlink.MAV_FRAME_GLOBAL) and not (x or y):
            frame = mavlink.MAV_FRAME_GLOBAL  # DO items: frame 2 reads back as 0
        if not item.is_global and item.frame != mavlink.MAV_FRAME_GLOBAL:
            x = y = 0
            z = 0.0
        if item.mission_type == MissionType.FENCE:
            z = 0.0  # fence points carry no altitude
        elif item.mission_type == MissionType.RALLY:
            z = _int(z)  # AP_Rally keeps whole metres
        if item.seq == 0 and item.mission_type == MissionType.MISSION:
            # seq 0 is home and reads back as the vehicle's real home: only the command counts.
            frame, x, y, z, params = mavlink.MAV_FRAME_GLOBAL, 0, 0, 0.0, [0.0] * 4
    return replace(
        item, frame=frame, x=x, y=y, z=z, autocontinue=autocontinue, current=0,
        param1=params[0], param2=params[1], param3=params[2], param4=params[3],
    )


def readback_differences(sent: MissionItem, got: MissionItem, autopilot: int) -> list[str]:
    """Differences between an uploaded item and its read-back, beyond what storage explains.

    ``autopilot`` is the HEARTBEAT's MAV_AUTOPILOT of the vehicle that stored
    the item: ArduPilot and PX4 conventions as in the table above; a generic
    autopilot (MAVSDK's MissionRawServer) must return the item as sent, up to
    float32 transport.  ArduPilot's altitudes are compared to 1 cm (whole cm
    storage), others to 1 mm.
    """
    expected = _stored_form(sent, autopilot)
    observed = _stored_form(got, autopilot)
    z_abs = 0.0105 if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA else 1e-3
    out = expected.differences(observed, param_rel=1e-6, z_abs=z_abs)
    if expected.autocontinue != observed.autocontinue:
        out.append(f"autocontinue {sent.autocontinue} != {got.autocontinue}")
    return out


def compare_plans(sent: list[MissionItem], got: list[MissionItem], autopilot: int) -> list[str]:
    """Readable differences between two item lists (count first, then item by item)."""
    if len(sent) != len(got):
        return [f"{len(got)} items on the vehicle, {len(sent)} uploaded"]
    problems: list[str] = []
    for a, b in zip(sent, got):
        for diff in readback_differences(a, b, autopilot):
            problems.append(f"seq {a.seq} ({a.command_name()}): {diff}")
    return problems



def readback_problems(
    plan: VehiclePlan, download: Callable[[MissionType], list[MissionItem]], autopilot: int
) -> list[str]:
    """Every difference between ``plan`` and what ``download(mission_type)`` reads back, per plan type.

    ``autopilot`` is the vehicle's MAV_AUTOPILOT (its storage conventions);
    each problem is prefixed with its plan type (``"fence seq 3 (...): ..."``).
    """
    problems: list[str] = []
    for mission_type in MissionType:
        sent = [replace(i, mission_type=int(mission_type)) for i in plan.items_of(mission_type)]
        got = download(mission_type)
        problems += [f"{mission_type_name(mission_type)} {p}" for p in compare_plans(sent, got, autopilot)]
    return problems
