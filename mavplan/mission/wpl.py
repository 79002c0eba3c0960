"""``QGC WPL 110`` text files (``.waypoints``): Mission Planner's and MAVProxy's mission format.

API
---
* ``waypoints_text(plan) -> str`` - the file's text, no I/O.
* ``write_waypoints(plan, path) -> Path`` - the same, written atomically.
* ``plan_from_waypoints(text, *, name, firmware=Firmware.ARDUPILOT, source=None) -> VehiclePlan``
  and ``read_waypoints(path, *, firmware=Firmware.ARDUPILOT) -> VehiclePlan`` - back into
  mission items (``InputError`` naming the line and column for a bad file).

Layout (MAVLINK.md 3.2): the header ``QGC WPL 110``, then one line per item,
12 tab-separated columns ``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT
AUTOCONTINUE``; lat/lon in plain degrees with 10 decimals (8 are needed to keep
degE7 exact; pymavlink's 6 lose ~0.1 m), params and altitude in Python's
shortest exact form.  No comment lines (QGC rejects any line without 12
fields); no fence or rally (the format has none: use the ``.plan``).

Choices, and why
----------------
* **Line 0 is home**, as Mission Planner and QGC read "110" files.  On ArduPilot
  it is the mission's seq 0 (home) and every line's index is the item's seq.
  On PX4 home is not part of the mission: line 0 is written from
  ``plan.home_lat_lon_alt`` (frame GLOBAL, NAV_WAYPOINT, AMSL) and line ``i``
  holds seq ``i - 1``.  The file cannot say which firmware it is for, so the
  reader takes ``firmware`` (default ArduPilot, the format's home); for PX4 it
  reads line 0 as ``home_lat_lon_alt`` and numbers the other lines from seq 0.
  Either way ``home_lat_lon_alt`` comes from line 0, so it carries the file's
  precision (10 decimals of a degree; on ArduPilot seq 0's degE7).
  (MAVSDK's importer differs: for ArduPilot it copies line 0 into an extra
  seq 0, for PX4 it keeps line 0 as item 0 - MAVLINK.md 7.2.)
* **Frames** are written in QGC's numbering (5 -> 0, 6 -> 3, 11 -> 10; 2 stays
  2), exactly as in ``.plan`` files (see :mod:`mavplan.mission.plan_file`); MAVSDK
  scales lat/lon only for frames 0/3/5/6/10, so 11 must not appear in a file.
* **No NaN.** Mission Planner parses the columns as plain numbers, so a NaN
  param is written as 0, what the firmwares read as "unset / default" for the
  commands mavplan emits (NAV_WAYPOINT/TAKEOFF/LAND yaw: ArduPlane ignores it,
  PX4's fixed-wing controller flies the leg's course).  Reading such a file
  gives 0 there; every other field round-trips exactly.
"""

from __future__ import annotations

import math
from pathlib import Path

from mavplan.errors import InputError, Problem
from mavplan.fileio import write_text
from mavplan.mission import mavlink_ids as mavlink
from mavplan.mission.items import Firmware, MissionItem, VehiclePlan, deg_to_e7, e7_to_deg
from mavplan.mission.plan_file import from_file_frame, to_file_frame

HEADER = "QGC WPL 110"
COLUMNS = ("INDEX", "CURRENT", "FRAME", "COMMAND", "P1", "P2", "P3", "P4", "LAT", "LON", "ALT", "AUTOCONTINUE")


def _number(value: float) -> str:
    """Shortest exact decimal of a param or altitude; NaN -> 0 (see the module notes)."""
    if math.isnan(value):
        return "0.0"
    if math.isinf(value):
        raise ValueError(f"an infinite value ({value}) cannot be written to a .waypoints file")
    return repr(float(value))


def _degrees(value: float) -> str:
    return f"{value:.10f}"


def _line(index: int, item: MissionItem) -> str:
    if item.is_global:
        lat, lon = _degrees(e7_to_deg(item.x)), _degrees(e7_to_deg(item.y))
    else:  # MAV_FRAME_MISSION: x/y are plain integers (normally 0)
        lat, lon = str(int(item.x)), str(int(item.y))
    columns = [
        str(index), str(int(item.current)), str(to_file_frame(item.frame)), str(int(item.command)),
        *(_number(p) for p in item.params), lat, lon, _number(item.z), str(int(item.autocontinue)),
    ]
    return "\t".join(columns)


def _px4_home_line(plan: VehiclePlan) -> str:
    if plan.home_lat_lon_alt is None:
        raise ValueError(f"{plan.name}: a .waypoints file starts with home; this PX4 plan has no home_lat_lon_alt")
    lat, lon, alt = plan.home_lat_lon_alt
    columns = ["0", "0", str(mavlink.MAV_FRAME_GLOBAL), str(mavlink.MAV_CMD_NAV_WAYPOINT),
               "0", "0", "0", "0", _degrees(lat), _degrees(lon), _number(alt), "1"]
    return "\t".join(columns)


def waypoints_text(plan: VehiclePlan) -> str:
    """The ``QGC WPL 110`` text of ``plan``'s mission (fence and rally are not part of the format)."""
    for index, item in enumerate(plan.mission):
        if item.seq != index:
            raise ValueError(f"{plan.name}: mission[{index}] has seq {item.seq}; seqs must run 0, 1, 2, ...")
    lines = [HEADER]
    if plan.firmware.home_at_seq0:
        if not plan.mission:
            raise ValueError(f"{plan.name}: an ArduPilot mission starts with home at seq 0; the mission is empty")
        lines += [_line(item.seq, item) for item in plan.mission]
    else:
        lines.append(_px4_home_line(plan))
        lines += [_line(item.seq + 1, item) for item in plan.mission]
    return "\n".join(lines) + "\n"


def write_waypoints(plan: VehiclePlan, path: str | Path) -> Path:
    """Write ``plan``'s mission as a ``QGC WPL 110`` file, atomically."""
    return write_text(path, waypoints_text(plan))


# --------------------------------------------------------------------------- reading


def _parse_line(fields: list[str], where: str, problems: list[Problem]) -> MissionItem | None:
    def integer(col: int) -> int | None:
        try:
            return int(fields[col])
        except ValueError:
            problems.append(Problem(f"{where} {COLUMNS[col]}", fields[col], "an integer"))
            return None

    def number(col: int) -> float | None:
        try:
            value = float(fields[col])
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            problems.append(Problem(f"{where} {COLUMNS[col]}", fields[col], "a finite number"))
            return None
        return value

    read_ints = [integer(c) for c in (0, 1, 2, 3, 11)]
    read_floats = [number(c) for c in range(4, 11)]
    ints = [v for v in read_ints if v is not None]
    floats = [v for v in read_floats if v is not None]
    if len(ints) != len(read_ints) or len(floats) != len(read_floats):
        return None
    index, current, file_frame, command, auto = ints
    p1, p2, p3, p4, lat, lon, alt = floats
    frame = from_file_frame(file_frame)
    if frame is None:
        problems.append(Problem(f"{where} FRAME", file_frame, "0, 3, 10 (or 5, 6, 11) for positions, 2 for commands"))
        return None
    if frame == mavlink.MAV_FRAME_MISSION:
        x, y = int(round(lat)), int(round(lon))
    elif not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        problems.append(Problem(f"{where} LAT/LON", f"{lat} {lon}", "latitude in [-90, 90], longitude in [-180, 180]"))
        return None
    else:
        x, y = deg_to_e7(lat), deg_to_e7(lon)
    return MissionItem(
        seq=index, frame=frame, command=command, current=current, autocontinue=auto,
        param1=p1, param2=p2, param3=p3, param4=p4, x=x, y=y, z=alt,
    )


def plan_from_waypoints(
    text: str, *, name: str, firmware: Firmware | str = Firmware.ARDUPILOT, source: str | None = None
) -> VehiclePlan:
    """Rebuild the :class:`VehiclePlan` of a ``QGC WPL 110`` text for ``firmware`` (raises InputError)."""
    firmware = Firmware(firmware)
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        raise InputError(Problem("line 1", lines[0] if lines else "", f"the header {HEADER!r}"), source)
    problems: list[Problem] = []
    items: list[MissionItem] = []
    home_lat_lon_alt: tuple[float, float, float] | None = None
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.rstrip("\r\n").split("\t")
        where = f"line {number}"
        if len(fields) != len(COLUMNS):
            problems.append(Problem(where, f"{len(fields)} fields", f"{len(COLUMNS)} tab-separated fields ({' '.join(COLUMNS)})"))
            continue
        item = _parse_line(fields, where, problems)
        if item is None:
            continue
        if item.seq != len(items):
            problems.append(Problem(f"{where} INDEX", item.seq, f"{len(items)} (lines numbered 0, 1, 2, ...)"))
            continue
        if not items:  # line 0: home, in the file's own precision
            home_lat_lon_alt = (float(fields[8]), float(fields[9]), item.z)
        items.append(item)
    if not problems and not items:
        problems.append(Problem("line 2", "", "the home line (index 0)"))
    if problems:
        raise InputError(problems, source)
    mission = items if firmware.home_at_seq0 else [item.with_seq(item.seq - 1) for item in items[1:]]
    return VehiclePlan(name=name, firmware=firmware, mission=mission, home_lat_lon_alt=home_lat_lon_alt)


def read_waypoints(path: str | Path, *, firmware: Firmware | str = Firmware.ARDUPILOT) -> VehiclePlan:
    """Read a ``.waypoints`` file into a :class:`VehiclePlan` named after the file's stem."""
    p = Path(path)
    if not p.is_file():
        raise InputError(Problem("WAYPOINTS", str(path), "an existing .waypoints file"))
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(Problem("file", str(exc), "UTF-8 text"), str(p)) from None
    return plan_from_waypoints(text, name=p.stem, firmware=firmware, source=str(p))
