"""mavplan.mission.mavlink_ids against pymavlink's generated common dialect.

Mission building reads MAVLink's enum values from a small table so that it
never imports the generated dialect; every entry must be the dialect's value
under the same name, and the names shown in messages must be the dialect's.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common

from mavplan.mission import mavlink_ids


def _table() -> dict[str, int]:
    return {name: value for name, value in vars(mavlink_ids).items() if name.isupper() and isinstance(value, int)}


def test_every_value_is_pymavlinks():
    table = _table()
    assert len(table) >= 25  # the table is not empty by accident
    wrong = {name: (value, getattr(common, name, None)) for name, value in table.items() if getattr(common, name, None) != value}
    assert not wrong, f"name: (table, pymavlink) {wrong}"


def test_every_value_sits_in_its_enum():
    """Each constant is an entry of the enum its prefix names (MAV_CMD_NAV_WAYPOINT in MAV_CMD)."""
    for name, value in _table().items():
        enum = next(e for e in ("MAV_AUTOPILOT", "MAV_TYPE", "MAV_MISSION_TYPE", "MAV_FRAME", "MAV_CMD", "SPEED_TYPE") if name.startswith(e + "_"))
        assert common.enums[enum][value].name == name


def test_every_name_mission_modules_use_is_in_the_table():
    """The mission modules read ``mavlink.X`` from the table: each X they name exists there."""
    import re
    from pathlib import Path

    used: set[str] = set()
    for path in (Path(mavlink_ids.__file__).parent).glob("*.py"):
        used |= set(re.findall(r"\bmavlink\.([A-Z][A-Z0-9_]+)\b", path.read_text(encoding="utf-8")))
    assert used, "no mission module reads the table"
    assert used <= set(_table()), f"missing from mavlink_ids: {sorted(used - set(_table()))}"


def test_names_for_messages():
    assert mavlink_ids.enum_entry_name("MAV_CMD", mavlink_ids.MAV_CMD_NAV_WAYPOINT) == "MAV_CMD_NAV_WAYPOINT"
    assert mavlink_ids.enum_entry_name("MAV_FRAME", 6) == "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT"
    assert mavlink_ids.enum_entry_name("MAV_CMD", 65000) is None


def test_every_table_value_is_named_as_pymavlink_names_it():
    for enum in ("MAV_CMD", "MAV_FRAME"):
        for value, entry in common.enums[enum].items():
            if entry.name.endswith("_ENUM_END"):
                continue
            assert mavlink_ids.enum_entry_name(enum, value) == entry.name
