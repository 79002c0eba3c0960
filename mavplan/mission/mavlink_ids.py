"""The MAVLink enum values mission building uses, by their common.xml names.

Building and exporting a mission needs some thirty numbers (commands, frames,
mission types, autopilot ids) and nothing else of MAVLink; importing
pymavlink's generated ``common`` dialect for them costs more than the rest
of mission building (tens of ms: it defines every message class).  The values
are the MAVLink standard's (common.xml), fixed since they were assigned;
``tests/mission/test_mavlink_ids.py`` checks each one against pymavlink's
generated dialect, so a name here always means what it means there.
Modules import this one as ``mavlink`` and read ``mavlink.MAV_CMD_NAV_WAYPOINT``
exactly as they would the dialect.

:func:`enum_entry_name` (names for messages and reports) names this table's
values itself and reads pymavlink's enum tables for any other value.
"""

from __future__ import annotations

# MAV_AUTOPILOT
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

# MAV_TYPE
MAV_TYPE_FIXED_WING = 1

# MAV_MISSION_TYPE
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_TYPE_RALLY = 2

# MAV_FRAME
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11

# MAV_CMD
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_LOITER_TO_ALT = 31
MAV_CMD_DO_JUMP = 177
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_LAND_START = 189
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004
MAV_CMD_NAV_RALLY_POINT = 5100

# SPEED_TYPE
SPEED_TYPE_AIRSPEED = 0


def enum_entry_name(enum: str, value: int) -> str | None:
    """The common.xml name of ``value`` in enum ``enum`` (``"MAV_CMD"``, 16 -> ``"MAV_CMD_NAV_WAYPOINT"``), None if unknown.

    Values of this table are named from it; any other value from pymavlink's
    enum tables (imported then).
    """
    for name, known in globals().items():
        if known == value and name.startswith(enum + "_") and name.isupper() and type(known) is int:
            return name
    from pymavlink.dialects.v20 import common

    entry = common.enums[enum].get(value)
    return entry.name if entry else None
