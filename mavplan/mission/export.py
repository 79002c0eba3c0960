"""Export a solution as the files ground stations and GIS tools read (``mavplan export``).

API
---
``export_solution(solution, scenario, *, formats=FORMATS, firmware=None, out_dir,
tolerance_m=5.0, groundspeed_ratio=1.0, strict=False) -> ExportResult``

builds one mission per UAV (:func:`mavplan.mission.builder.build_vehicle_plans`)
and writes into ``out_dir``:

=====================  ==========  ==================================================
file                   format      read by
=====================  ==========  ==================================================
``<uav>.plan``         plan        QGroundControl, MAVSDK, ``mavplan upload``
``<uav>.waypoints``    waypoints   Mission Planner, MAVProxy (``wp load``), MAVSDK
``mission.geojson``    geojson     QGIS, geojson.io, ...
``schedule.csv``       csv         spreadsheets (slot, UAV, GT, power, rate, mission seq)
``power.csv``          csv         spreadsheets (slot x GT power)
``flyability.txt``     always      people: every leg against the airframe's limits
``flyability.json``    always      programs: the same, with each mission's summary and notes
=====================  ==========  ==================================================

Order of work: build every mission, then render every file in memory, then
write.  So an item count over the firmware's limit (raised by the builder), a
flagged leg with ``strict=True``, or a plan a file cannot carry exactly stops
the export before any file is touched (``JobError``, exit 1); unknown formats
or firmware are ``InputError`` (exit 2).  Each file is written atomically
(:mod:`mavplan.fileio`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from mavplan.errors import InputError, JobError, Problem
from mavplan.fileio import write_texts
from mavplan.mission.geojson import geojson_document
from mavplan.mission.items import Firmware
from mavplan.mission.plan_file import plan_document
from mavplan.mission.schedule_csv import power_csv_text, schedule_csv_text, schedule_rows
from mavplan.mission.wpl import waypoints_text

FORMATS = ("plan", "waypoints", "geojson", "csv")


@dataclass
class ExportResult:
    """What an export built and wrote."""

    out_dir: Path
    firmware: Firmware
    missions: list  # list[BuiltMission], in the solution's UAV order
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _formats(formats: Iterable[str]) -> tuple[str, ...]:
    chosen = tuple(dict.fromkeys(str(f).lower() for f in formats))
    unknown = [f for f in chosen if f not in FORMATS]
    if unknown:
        raise InputError(Problem("--format", ", ".join(unknown), f"one of {', '.join(FORMATS)}"))
    if not chosen:
        raise InputError(Problem("--format", "", f"at least one of {', '.join(FORMATS)}"))
    return chosen


def _firmware(firmware, scenario) -> Firmware:
    value = firmware if firmware is not None else scenario.vehicle.firmware
    try:
        return Firmware(value.value if isinstance(value, Firmware) else str(value).lower())
    except ValueError:
        raise InputError(Problem("--firmware", value, "px4 or ardupilot")) from None


def _json_text(document) -> str:
    """Indented JSON as :func:`mavplan.fileio.write_json` writes it; NaN is refused."""
    return json.dumps(document, indent=2, allow_nan=False) + "\n"


def _flyability_json(missions) -> dict:
    return {
        "version": 1,
        "uavs": [
            {
                "summary": m.summary(),
                "flyability": m.flyability.to_json(),
                "fence": [
                    {"jammer": d.jammer, "radius_m": d.radius_m, "included": d.included,
                     "clearance_m": d.clearance_m, "closest_part": d.closest_part}
                    for d in m.fence_decisions
                ],
            }
            for m in missions
        ],
    }


def export_solution(
    solution,
    scenario,
    *,
    formats: Iterable[str] = FORMATS,
    firmware: Firmware | str | None = None,
    out_dir: str | Path,
    tolerance_m: float = 5.0,
    groundspeed_ratio: float | None = None,
    strict: bool = False,
    acceptance_radius_m: float | None = None,
    slot_rates=None,
) -> ExportResult:
    """Build the missions of ``solution`` for ``firmware`` and write the chosen ``formats`` into ``out_dir``.

    ``groundspeed_ratio`` is the vehicle's ground speed over its commanded airspeed with no wind
    (1.066 in ArduPlane SITL, about 1.03 for a real airframe: MAVLINK.md 9.1); DO_CHANGE_SPEED
    commands ``planned ground speed / ratio``, so the schedule's clock is kept.  ``None`` takes the
    scenario's ``vehicle.groundspeed_ratio``.

    ``acceptance_radius_m`` (m) is how far before a waypoint the vehicle counts it reached:
    ArduPilot's NAV_WAYPOINT param2 (default 0, its own turn anticipation), PX4's switch distance NAV_ACC_RAD (default
    :data:`mavplan.mission.builder.PX4_SWITCH_DISTANCE_M`, 40 m; give the vehicle's value).

    ``slot_rates`` (N, U) bit/s/Hz: the checker's worst-case rates of this solution
    (``CheckReport.slot_rates``) for ``schedule.csv``, so they are not computed twice; None computes them.
    """
    from mavplan.mission.builder import build_vehicle_plans

    chosen = _formats(formats)
    fw = _firmware(firmware, scenario)
    out = Path(out_dir)
    extra: dict = {} if groundspeed_ratio is None else {"groundspeed_ratio": groundspeed_ratio}
    if acceptance_radius_m is not None:
        extra["switch_distance_m" if fw is Firmware.PX4 else "acceptance_radius_m"] = acceptance_radius_m
    # without --firmware each UAV keeps its own (uavs[i].firmware: a mixed fleet)
    missions = build_vehicle_plans(solution, scenario, fw if firmware is not None else None, tolerance_m=tolerance_m,
                                   strict=strict, **extra)
    plans = [m.plan for m in missions]

    pending: list[tuple[Path, str]] = []  # every file's text, rendered before anything is written
    try:
        if "plan" in chosen:
            cruise = scenario.vehicle.cruise_speed
            pending += [(out / f"{p.name}.plan", _json_text(plan_document(p, cruise_speed=cruise))) for p in plans]
        if "waypoints" in chosen:
            pending += [(out / f"{p.name}.waypoints", waypoints_text(p)) for p in plans]
    except ValueError as exc:  # a built plan the file format cannot carry exactly: a builder defect
        raise JobError(f"cannot export the {fw.value} missions: {exc}") from None
    geo_notes: list[str] = []
    if "geojson" in chosen:
        document = geojson_document(solution, scenario, plans, firmware=fw.value)
        geo_notes = list(document["notes"])
        pending.append((out / "mission.geojson", _json_text(document)))
    if "csv" in chosen:
        slot_seqs = {m.name: list(m.slot_to_seq) for m in missions}
        pending.append((out / "schedule.csv", schedule_csv_text(schedule_rows(solution, scenario, slot_seqs, rates=slot_rates))))
        pending.append((out / "power.csv", power_csv_text(solution)))
    from mavplan.fly.onboard.table import clock_tables

    if "plan" in chosen or "waypoints" in chosen:  # beside the missions: each ArduPlane's on-board clock table
        pending += [(out / name, text) for name, text in clock_tables(solution, scenario, missions).items()]
    pending.append((out / "flyability.txt", "\n\n".join(m.flyability.render() for m in missions) + "\n"))
    pending.append((out / "flyability.json", _json_text(_flyability_json(missions))))

    result = ExportResult(out_dir=out, firmware=fw, missions=missions)
    result.files.extend(write_texts(pending))
    result.notes = [f"{m.name}: {note}" for m in missions for note in m.notes] + geo_notes
    return result
