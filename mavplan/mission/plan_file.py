"""QGroundControl ``.plan`` files (JSON): write a :class:`VehiclePlan`, read one back.

API
---
* ``plan_document(plan, *, cruise_speed=None) -> dict`` - the JSON document, no I/O.
* ``write_plan(plan, path, *, cruise_speed=None) -> Path`` - the same, written atomically.
* ``plan_from_document(document, *, name, source=None) -> VehiclePlan`` and
  ``read_plan(path) -> VehiclePlan`` - back into mission items (``InputError``
  naming the key for a bad file).  The UAV's name is the file's stem.
* ``to_file_frame`` / ``from_file_frame`` - the frame numbering of mission files
  (shared with :mod:`mavplan.mission.wpl`).
* ``home_item``, ``fence_circle_item``, ``fence_vertex_item``, ``rally_item`` -
  the canonical items the readers produce where the file has no item of its own.
* ``plan_differences(expected, got) -> list[str]`` - exact, field by field.

The layout is QGC's (MAVLINK.md 3.1): ``fileType`` "Plan", ``version`` 1,
``mission`` version 2 with ``firmwareType`` (MAV_AUTOPILOT), ``vehicleType`` 1
(fixed wing), ``cruiseSpeed``, ``plannedHomePosition`` [lat, lon, alt AMSL] and
``SimpleItem``s of exactly 7 params (``null`` = NaN), a JSON boolean
``autoContinue`` and a ``doJumpId``; ``geoFence`` (version 2) and
``rallyPoints`` (version 2) are always written, because QGC's and MAVSDK's
loaders refuse a file without them.

Choices, and why
----------------
* **Frames.** mavplan's items carry the ``_INT`` frames it sends on the wire
  (5 GLOBAL_INT, 6 GLOBAL_RELATIVE_ALT_INT, 11 GLOBAL_TERRAIN_ALT_INT; 2 MISSION
  for non-positional commands).  Files carry QGC's numbering instead (0, 3, 10;
  2): QGC writes those, derives its altitude mode only from them, and converts
  the ``_INT`` frames itself on download.  MAVSDK's importer keeps a file's
  frame numbers as given (verified: 3 stays 3, 6 stays 6), and uploads them in
  MISSION_ITEM_INT with lat/lon x 1e7, which PX4 and ArduPilot both accept for
  0/3 (MAVLINK.md 2.2).  The readers map 0/3/10 back to 5/6/11 (and accept
  5/6/11 as they are), so ``read(write(plan))`` is item for item ``plan``.  A
  plan holding frames 0/3/10 itself cannot round-trip and is refused.
* **ArduPilot home.** ArduPilot's seq 0 is home; it is not an item of the file
  but ``plannedHomePosition``, as QGC writes it.  Both QGC and MAVSDK insert it
  back as seq 0 for an ArduPilot vehicle (MAVSDK: frame GLOBAL_INT, NAV_WAYPOINT,
  params 0, alt AMSL); the reader does the same, so seq 0 must have that form.
* **current.** The file has no ``current`` flag; the reader marks seq 0 (the
  ArduPilot home, the first PX4 item) ``current = 1`` and no other, as
  :mod:`mavplan.mission.builder` does.  (MAVSDK's importer marks the first
  item of the file instead; firmwares ignore the flag on upload.)
* **DO_JUMP.** ``doJumpId`` is the item's seq as the firmware stores it and a
  DO_JUMP's param1 is the target's seq, hence also its ``doJumpId``: QGC
  resolves param1 through ``doJumpId``, MAVSDK uses param1 as it is, and both
  land on the same item.  The reader maps param1 through ``doJumpId`` too, so a
  QGC-written PX4 file (``doJumpId`` from 1) reads correctly.
* **Fence and rally.** A fence is exclusion/inclusion circles and polygons
  (z 0, params beyond radius / vertex count 0; polygons before circles, the
  order QGC and MAVSDK produce) in the frame :mod:`mavplan.mission.fence` uses:
  GLOBAL_INT on ArduPilot, GLOBAL on PX4 (what QGC and MAVSDK send); rally
  points are NAV_RALLY_POINT in frame GLOBAL_RELATIVE_ALT_INT (both as the
  builder makes them; the helpers below make the same items).  Other fence or
  rally commands (return point, loiter rally) have no place in the file and are
  refused.

The writer reads its own document back and compares: a plan the file cannot
carry exactly raises ``ValueError`` listing what would change, instead of
writing a file that silently says something else.
"""

from __future__ import annotations

import json
import math
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from mavplan.errors import InputError, Problem
from mavplan.fileio import write_json
from mavplan.mission import mavlink_ids as mavlink
from mavplan.mission.items import (
    Firmware,
    MissionItem,
    MissionType,
    VehiclePlan,
    deg_to_e7,
    e7_to_deg,
)

GROUND_STATION = "mavplan"
PLAN_FILE_VERSION = 1
MISSION_VERSION = 2
GEOFENCE_VERSION = 2
RALLY_VERSION = 2
SHAPE_VERSION = 1  # version of each geoFence circle / polygon entry

#: Item frame -> the frame number a mission file carries (QGC's numbering).
_FILE_FRAME = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_MISSION: mavlink.MAV_FRAME_MISSION,
}
#: File frame -> item frame; the ``_INT`` frames are accepted as they are.
_ITEM_FRAME = {file: item for item, file in _FILE_FRAME.items()} | {item: item for item in _FILE_FRAME}

FENCE_FRAMES = {Firmware.ARDUPILOT: mavlink.MAV_FRAME_GLOBAL_INT, Firmware.PX4: mavlink.MAV_FRAME_GLOBAL}
RALLY_FRAME = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
HOME_FRAME = mavlink.MAV_FRAME_GLOBAL_INT

_CIRCLES = {
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True,
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False,
}
_VERTICES = {
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True,
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False,
}
_FIRMWARE_OF_AUTOPILOT = {fw.mav_autopilot: fw for fw in Firmware}


# --------------------------------------------------------------------------- shared conventions


def to_file_frame(frame: int) -> int:
    """The frame number a mission file carries for an item frame (5 -> 0, 6 -> 3, 11 -> 10, 2 -> 2)."""
    try:
        return _FILE_FRAME[frame]
    except KeyError:
        raise ValueError(
            f"frame {frame} cannot be written to a mission file: mavplan items use "
            f"GLOBAL_INT (5), GLOBAL_RELATIVE_ALT_INT (6), GLOBAL_TERRAIN_ALT_INT (11) or MISSION (2)"
        ) from None


def from_file_frame(frame: int) -> int | None:
    """The item frame for a file's frame number (0 -> 5, 3 -> 6, 10 -> 11; 2, 5, 6, 11 unchanged), None if unknown."""
    return _ITEM_FRAME.get(frame)


def home_item(lat_deg: float, lon_deg: float, alt_amsl_m: float) -> MissionItem:
    """ArduPilot's seq 0 as the readers rebuild it from a file's home (MAVSDK's form)."""
    return MissionItem(
        seq=0, frame=HOME_FRAME, command=mavlink.MAV_CMD_NAV_WAYPOINT,
        x=deg_to_e7(lat_deg), y=deg_to_e7(lon_deg), z=float(alt_amsl_m),
    )


def fence_circle_item(
    seq: int, lat_deg: float, lon_deg: float, radius_m: float, *, inclusion: bool, firmware: Firmware
) -> MissionItem:
    """A fence circle (NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION, param1 = radius in m)."""
    command = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion else mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    return MissionItem(
        seq=seq, frame=FENCE_FRAMES[firmware], command=command, param1=float(radius_m),
        x=deg_to_e7(lat_deg), y=deg_to_e7(lon_deg), mission_type=MissionType.FENCE,
    )


def fence_vertex_item(
    seq: int, lat_deg: float, lon_deg: float, n_vertices: int, *, inclusion: bool, firmware: Firmware
) -> MissionItem:
    """One vertex of a fence polygon (param1 = the polygon's vertex count)."""
    command = (
        mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion
        else mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    )
    return MissionItem(
        seq=seq, frame=FENCE_FRAMES[firmware], command=command, param1=float(n_vertices),
        x=deg_to_e7(lat_deg), y=deg_to_e7(lon_deg), mission_type=MissionType.FENCE,
    )


def rally_item(seq: int, lat_deg: float, lon_deg: float, alt_rel_m: float) -> MissionItem:
    """A rally point, altitude relative to home (m)."""
    return MissionItem(
        seq=seq, frame=RALLY_FRAME, command=mavlink.MAV_CMD_NAV_RALLY_POINT,
        x=deg_to_e7(lat_deg), y=deg_to_e7(lon_deg), z=float(alt_rel_m), mission_type=MissionType.RALLY,
    )


def _same_number(a: float, b: float) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def item_differences(expected: MissionItem, got: MissionItem) -> list[str]:
    """Exact field-by-field differences (NaN equals NaN)."""
    return [
        f"{f.name} {getattr(expected, f.name)!r} -> {getattr(got, f.name)!r}"
        for f in fields(MissionItem)
        if not _same_number(getattr(expected, f.name), getattr(got, f.name))
    ]


def plan_differences(expected: VehiclePlan, got: VehiclePlan, *, home_exact: bool = True) -> list[str]:
    """How ``got`` differs from ``expected``: name, firmware, every item, home (notes are not compared).

    A home of None in ``expected`` accepts any home in ``got`` (readers fill it
    in from the file); ``home_exact=False`` compares home within 1e-7 deg / 1 mm.
    """
    out: list[str] = []
    if expected.name != got.name:
        out.append(f"name {expected.name!r} -> {got.name!r}")
    if expected.firmware != got.firmware:
        out.append(f"firmware {expected.firmware.value} -> {got.firmware.value}")
    for kind in MissionType:
        a, b = expected.items_of(kind), got.items_of(kind)
        label = kind.name.lower()
        if len(a) != len(b):
            out.append(f"{label}: {len(a)} items -> {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            out.extend(f"{label}[{i}] {d}" for d in item_differences(x, y))
    if expected.home_lat_lon_alt is not None:
        if got.home_lat_lon_alt is None:
            out.append(f"home {expected.home_lat_lon_alt} -> None")
        elif home_exact:
            if tuple(expected.home_lat_lon_alt) != tuple(got.home_lat_lon_alt):
                out.append(f"home {expected.home_lat_lon_alt} -> {got.home_lat_lon_alt}")
        else:
            (la, lo, al), (lb, lob, alb) = expected.home_lat_lon_alt, got.home_lat_lon_alt
            if abs(la - lb) > 1e-7 or abs(lo - lob) > 1e-7 or abs(al - alb) > 1e-3:
                out.append(f"home {expected.home_lat_lon_alt} -> {got.home_lat_lon_alt}")
    return out


def first_item_seq(firmware: Firmware) -> int:
    """Seq of the first item a file lists (ArduPilot's home is seq 0 and not listed)."""
    return 1 if firmware.home_at_seq0 else 0


# --------------------------------------------------------------------------- writing


def _json_number(value: float) -> float | None:
    """NaN -> null (QGC's and MAVSDK's NaN); infinities are not representable."""
    if math.isnan(value):
        return None
    if math.isinf(value):
        raise ValueError(f"an infinite parameter ({value}) cannot be written to a mission file")
    return float(value)


def _simple_item(item: MissionItem) -> dict[str, Any]:
    frame = to_file_frame(item.frame)
    if item.is_global:
        lat, lon = e7_to_deg(item.x), e7_to_deg(item.y)
    else:  # MAV_FRAME_MISSION: x/y are plain integers (normally 0), as MAVSDK reads them
        lat, lon = float(item.x), float(item.y)
    return {
        "type": "SimpleItem",
        "command": int(item.command),
        "frame": frame,
        "params": [_json_number(p) for p in item.params] + [lat, lon, _json_number(item.z)],
        "autoContinue": bool(item.autocontinue),
        "doJumpId": int(item.seq),
    }


def _planned_home(plan: VehiclePlan) -> list[float]:
    if plan.home_lat_lon_alt is not None:
        return [float(v) for v in plan.home_lat_lon_alt]
    if plan.firmware.home_at_seq0 and plan.mission:
        home = plan.mission[0]
        return [e7_to_deg(home.x), e7_to_deg(home.y), float(home.z)]
    raise ValueError(f"{plan.name}: a .plan needs a home position (plannedHomePosition); the plan has none")


def _fence_document(fence: list[MissionItem]) -> dict[str, Any]:
    circles: list[dict] = []
    polygons: list[dict] = []
    i = 0
    while i < len(fence):
        item = fence[i]
        if item.command in _CIRCLES:
            circles.append({
                "version": SHAPE_VERSION,
                "inclusion": _CIRCLES[item.command],
                "circle": {"center": [e7_to_deg(item.x), e7_to_deg(item.y)], "radius": float(item.param1)},
            })
            i += 1
        elif item.command in _VERTICES:
            count = int(item.param1)
            run = fence[i : i + count]
            if count < 3 or len(run) < count or any(v.command != item.command for v in run):
                raise ValueError(f"fence[{i}]: a polygon of param1={item.param1} vertices needs that many "
                                 f"consecutive vertex items of command {item.command}")
            polygons.append({
                "version": SHAPE_VERSION,
                "inclusion": _VERTICES[item.command],
                "polygon": [[e7_to_deg(v.x), e7_to_deg(v.y)] for v in run],
            })
            i += count
        else:
            raise ValueError(f"fence[{i}]: {item.command_name()} has no place in a .plan geoFence "
                             "(circles and polygons only)")
    return {"version": GEOFENCE_VERSION, "circles": circles, "polygons": polygons}


def _rally_document(rally: list[MissionItem]) -> dict[str, Any]:
    for i, item in enumerate(rally):
        if item.command != mavlink.MAV_CMD_NAV_RALLY_POINT:
            raise ValueError(f"rally[{i}]: {item.command_name()} has no place in .plan rallyPoints")
    return {"version": RALLY_VERSION, "points": [[e7_to_deg(r.x), e7_to_deg(r.y), float(r.z)] for r in rally]}


def plan_document(plan: VehiclePlan, *, cruise_speed: float | None = None) -> dict[str, Any]:
    """The ``.plan`` JSON document of ``plan``; ``cruise_speed`` (m/s) feeds QGC's time estimates (omitted if None).

    Raises ``ValueError`` when the file could not carry the plan exactly (see the module notes).
    """
    items = plan.mission[1:] if plan.firmware.home_at_seq0 else plan.mission
    if plan.firmware.home_at_seq0 and not plan.mission:
        raise ValueError(f"{plan.name}: an ArduPilot mission starts with home at seq 0; the mission is empty")
    mission: dict[str, Any] = {
        "version": MISSION_VERSION,
        "firmwareType": plan.firmware.mav_autopilot,
        "vehicleType": mavlink.MAV_TYPE_FIXED_WING,
    }
    if cruise_speed is not None:
        mission["cruiseSpeed"] = float(cruise_speed)
    mission["plannedHomePosition"] = _planned_home(plan)
    mission["items"] = [_simple_item(item) for item in items]
    document = {
        "fileType": "Plan",
        "version": PLAN_FILE_VERSION,
        "groundStation": GROUND_STATION,
        "mission": mission,
        "geoFence": _fence_document(plan.fence),
        "rallyPoints": _rally_document(plan.rally),
    }
    # The file must say exactly what the plan says: read it back and compare.
    back = plan_from_document(json.loads(json.dumps(document, allow_nan=False)), name=plan.name)
    differences = plan_differences(plan, back)
    if differences:
        raise ValueError(f"{plan.name}: a .plan cannot carry this plan exactly: " + "; ".join(differences[:8]))
    return document


def write_plan(plan: VehiclePlan, path: str | Path, *, cruise_speed: float | None = None) -> Path:
    """Write ``plan`` as a QGC ``.plan`` file, atomically."""
    return write_json(path, plan_document(plan, cruise_speed=cruise_speed))


# --------------------------------------------------------------------------- reading


class _Reader:
    """Collects Problems while walking a document, so every fault is reported at once."""

    def __init__(self) -> None:
        self.problems: list[Problem] = []

    def get(self, obj: Any, key: str, path: str, kinds: tuple, expected: str, *, required: bool = True):
        if not isinstance(obj, dict) or key not in obj:
            if required:
                self.problems.append(Problem(path, None, f"this required key ({expected})"))
            return None
        value = obj[key]
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            self.problems.append(Problem(path, value, expected))
            return None
        return value

    def number(self, value: Any, path: str, *, nullable: bool) -> float | None:
        if value is None and nullable:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.problems.append(Problem(path, value, "a number" + (" or null" if nullable else "")))
            return None
        return float(value)

    def coordinates(self, value: Any, path: str, n: int) -> list[float] | None:
        if not isinstance(value, list) or len(value) != n:
            self.problems.append(Problem(path, value, f"an array of {n} numbers"))
            return None
        read = [self.number(v, f"{path}[{i}]", nullable=False) for i, v in enumerate(value)]
        out = [v for v in read if v is not None]
        return out if len(out) == n else None


def _read_item(r: _Reader, raw: Any, path: str, seq: int) -> tuple[MissionItem, int | None] | None:
    if not isinstance(raw, dict):
        r.problems.append(Problem(path, raw, "a SimpleItem object"))
        return None
    if raw.get("type") != "SimpleItem":
        r.problems.append(Problem(f"{path}.type", raw.get("type"), '"SimpleItem" (complex items are not supported)'))
        return None
    command = r.get(raw, "command", f"{path}.command", (int,), "a MAV_CMD number")
    frame = r.get(raw, "frame", f"{path}.frame", (int,), "a MAV_FRAME number")
    auto = r.get(raw, "autoContinue", f"{path}.autoContinue", (bool,), "true or false")
    params = r.get(raw, "params", f"{path}.params", (list,), "an array of exactly 7 params")
    jump_id = r.get(raw, "doJumpId", f"{path}.doJumpId", (int,), "an integer", required=False)
    if None in (command, frame, auto, params):
        return None
    item_frame = from_file_frame(frame)
    if item_frame is None:
        r.problems.append(Problem(f"{path}.frame", frame, "0, 3, 10 (or 5, 6, 11) for positions, 2 for commands"))
        return None
    if len(params) != 7:
        r.problems.append(Problem(f"{path}.params", f"{len(params)} entries", "exactly 7 params"))
        return None
    read = [r.number(p, f"{path}.params[{i}]", nullable=True) for i, p in enumerate(params)]
    values = [v for v in read if v is not None]
    if len(values) != 7:
        return None
    p1, p2, p3, p4, lat, lon, alt = values
    lat, lon = (0.0 if math.isnan(lat) else lat), (0.0 if math.isnan(lon) else lon)
    if item_frame == mavlink.MAV_FRAME_MISSION:
        x, y = int(round(lat)), int(round(lon))
    else:
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            r.problems.append(Problem(f"{path}.params[4:6]", [lat, lon], "latitude in [-90, 90], longitude in [-180, 180]"))
            return None
        x, y = deg_to_e7(lat), deg_to_e7(lon)
    item = MissionItem(
        seq=seq, frame=item_frame, command=command, autocontinue=int(auto),
        param1=p1, param2=p2, param3=p3, param4=p4, x=x, y=y, z=alt,
    )
    return item, jump_id


def _resolve_jumps(r: _Reader, items: list[MissionItem], jump_ids: list[int | None]) -> list[MissionItem]:
    """DO_JUMP param1 names a doJumpId; turn it into the target's seq (identity for mavplan's files)."""
    ids = [j for j in jump_ids if j is not None]
    if len(ids) != len(jump_ids):
        return items  # without doJumpIds (MAVSDK does not need them) param1 is taken as a seq
    seq_of = {jump_id: item.seq for jump_id, item in zip(ids, items)}
    out = []
    for i, item in enumerate(items):
        if item.command == mavlink.MAV_CMD_DO_JUMP:
            target = seq_of.get(int(item.param1)) if not math.isnan(item.param1) else None
            if target is None:
                r.problems.append(Problem(f"mission.items[{i}].params[0]", item.param1, f"the doJumpId of an item ({sorted(seq_of)})"))
                continue
            item = replace(item, param1=float(target))
        out.append(item)
    return out


def plan_from_document(document: Any, *, name: str, source: str | None = None) -> VehiclePlan:
    """Rebuild the :class:`VehiclePlan` a ``.plan`` document describes (raises InputError)."""
    r = _Reader()
    if not isinstance(document, dict):
        raise InputError(Problem("", type(document).__name__, "a JSON object (a QGC .plan)"), source)
    if document.get("fileType", "Plan") != "Plan":
        r.problems.append(Problem("fileType", document.get("fileType"), '"Plan"'))
    if document.get("version") != PLAN_FILE_VERSION:
        r.problems.append(Problem("version", document.get("version"), str(PLAN_FILE_VERSION)))
    mission = r.get(document, "mission", "mission", (dict,), "the mission object")
    fence = r.get(document, "geoFence", "geoFence", (dict,), "the geoFence object (QGC and MAVSDK require it)")
    rally = r.get(document, "rallyPoints", "rallyPoints", (dict,), "the rallyPoints object (QGC and MAVSDK require it)")
    if r.problems:
        raise InputError(r.problems, source)

    if mission.get("version") != MISSION_VERSION:
        r.problems.append(Problem("mission.version", mission.get("version"), str(MISSION_VERSION)))
    autopilot = r.get(mission, "firmwareType", "mission.firmwareType", (int,), "12 (PX4) or 3 (ArduPilot)")
    firmware = _FIRMWARE_OF_AUTOPILOT.get(autopilot)
    if autopilot is not None and firmware is None:
        r.problems.append(Problem("mission.firmwareType", autopilot, "12 (PX4) or 3 (ArduPilot)"))
    home = r.coordinates(mission.get("plannedHomePosition"), "mission.plannedHomePosition", 3)
    raw_items = r.get(mission, "items", "mission.items", (list,), "an array of SimpleItems") or []
    if r.problems:
        raise InputError(r.problems, source)
    # Both are required keys: r.get/r.coordinates reported a Problem (raised above) when absent.
    assert firmware is not None and home is not None

    first = first_item_seq(firmware)
    listed: list[MissionItem] = []
    jump_ids: list[int | None] = []
    for i, raw in enumerate(raw_items):
        read = _read_item(r, raw, f"mission.items[{i}]", first + i)
        if read is not None:
            item, jump_id = read
            listed.append(item)
            jump_ids.append(jump_id)
    if r.problems:
        raise InputError(r.problems, source)
    listed = _resolve_jumps(r, listed, jump_ids)
    mission_items = ([home_item(*home)] if firmware.home_at_seq0 else []) + listed
    if mission_items:
        mission_items[0] = replace(mission_items[0], current=1)

    fence_items = _read_fence(r, fence, firmware)
    rally_items = _read_rally(r, rally)
    if r.problems:
        raise InputError(r.problems, source)
    return VehiclePlan(
        name=name,
        firmware=firmware,
        mission=mission_items,
        fence=fence_items,
        rally=rally_items,
        home_lat_lon_alt=(home[0], home[1], home[2]),
    )


def _read_fence(r: _Reader, fence: dict, firmware: Firmware) -> list[MissionItem]:
    if fence.get("version") != GEOFENCE_VERSION:
        r.problems.append(Problem("geoFence.version", fence.get("version"), f"{GEOFENCE_VERSION} (QGC ignores other versions)"))
    out: list[MissionItem] = []
    for i, poly in enumerate(r.get(fence, "polygons", "geoFence.polygons", (list,), "an array", required=False) or []):
        path = f"geoFence.polygons[{i}]"
        inclusion = r.get(poly, "inclusion", f"{path}.inclusion", (bool,), "true or false")
        vertices = r.get(poly, "polygon", f"{path}.polygon", (list,), "an array of [lat, lon] vertices")
        if inclusion is None or vertices is None:
            continue
        if len(vertices) < 3:
            r.problems.append(Problem(f"{path}.polygon", f"{len(vertices)} vertices", "at least 3 vertices"))
            continue
        read = [r.coordinates(v, f"{path}.polygon[{k}]", 2) for k, v in enumerate(vertices)]
        points = [p for p in read if p is not None]
        if len(points) == len(read):
            out.extend(fence_vertex_item(len(out), lat, lon, len(points), inclusion=inclusion, firmware=firmware) for lat, lon in points)
    for i, circle in enumerate(r.get(fence, "circles", "geoFence.circles", (list,), "an array", required=False) or []):
        path = f"geoFence.circles[{i}]"
        inclusion = r.get(circle, "inclusion", f"{path}.inclusion", (bool,), "true or false")
        body = r.get(circle, "circle", f"{path}.circle", (dict,), "{center: [lat, lon], radius: m}")
        if inclusion is None or body is None:
            continue
        center = r.coordinates(body.get("center"), f"{path}.circle.center", 2)
        radius = r.number(body.get("radius"), f"{path}.circle.radius", nullable=False)
        if center is not None and radius is not None:
            out.append(fence_circle_item(len(out), center[0], center[1], radius, inclusion=inclusion, firmware=firmware))
    return out


def _read_rally(r: _Reader, rally: dict) -> list[MissionItem]:
    if rally.get("version") != RALLY_VERSION:
        r.problems.append(Problem("rallyPoints.version", rally.get("version"), str(RALLY_VERSION)))
    out: list[MissionItem] = []
    for i, point in enumerate(r.get(rally, "points", "rallyPoints.points", (list,), "an array of [lat, lon, alt]") or []):
        p = r.coordinates(point, f"rallyPoints.points[{i}]", 3)
        if p is not None:
            out.append(rally_item(len(out), *p))
    return out


def read_plan(path: str | Path) -> VehiclePlan:
    """Read a QGC ``.plan`` file into a :class:`VehiclePlan` named after the file's stem."""
    p = Path(path)
    if not p.is_file():
        raise InputError(Problem("PLAN", str(path), "an existing .plan file"))
    try:
        document = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(Problem(f"line {exc.lineno}", exc.msg, "valid JSON"), str(p)) from None
    return plan_from_document(document, name=p.stem, source=str(p))
