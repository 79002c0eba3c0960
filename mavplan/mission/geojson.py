"""``mission.geojson``: a solution and its missions as one GeoJSON FeatureCollection for GIS tools.

API
---
* ``geojson_document(solution, scenario, plans=(), *, firmware=None) -> dict`` - no I/O.
* ``write_geojson(solution, scenario, path, plans=(), *, firmware=None) -> Path`` - atomically.
* ``read_trajectories(path, origin) -> dict[str, np.ndarray]`` - the optimized
  trajectories back in local ENU metres (``(N+1, 3)`` per UAV).
* ``geodesic_circle(lat, lon, radius_m, vertices=64) -> list[[lon, lat]]``.

Features (every one has a ``kind`` property):

==================  ==========  ===========================================================
kind                geometry    properties
==================  ==========  ===========================================================
``optimized``       LineString  uav, firmware: the optimized trajectory, N+1 points
``mission``         LineString  uav, firmware, seq: the mission's NAV items in order
``start``/``end``   Point       uav
``ground_terminal`` Point       name
``jammer_region``   Polygon     name, radius_m, margin_m, power_w, estimate [lon, lat, alt]
==================  ==========  ===========================================================

Positions are ``[lon, lat, alt]`` (RFC 7946 order), degrees with 9 decimals
(0.1 mm) and metres with 4.  ``alt`` is the height above the datum the
scenario's ``origin.alt_amsl`` refers to (mavplan does not model the geoid, so
read it as AMSL); a mission item in a relative frame is placed at home's
altitude plus its own.  Terrain-frame items have no known altitude and are
left out of the mission line (a note in the collection's ``notes`` says so).
A jammer's uncertainty region is drawn as a geodesic circle of radius ``Q_j``
(``vertices`` points by ``pyproj.Geod.fwd`` on WGS84), its ring
counter-clockwise as RFC 7946 asks; circles crossing the antimeridian are not
split.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import Geod

from mavplan.errors import InputError, Problem
from mavplan.fileio import write_json
from mavplan.geodesy import GeodeticOrigin, enu_points_to_geodetic, geodetic_to_enu
from mavplan.mission import mavlink_ids as mavlink
from mavplan.mission.items import MissionItem, VehiclePlan

_GEOD = Geod(ellps="WGS84")
_DEG_DECIMALS = 9
_ALT_DECIMALS = 4


def _position(lat: float, lon: float, alt: float | None = None) -> list[float]:
    p = [round(float(lon), _DEG_DECIMALS), round(float(lat), _DEG_DECIMALS)]
    return p if alt is None else p + [round(float(alt), _ALT_DECIMALS)]


def _feature(geometry_type: str, coordinates: Any, **properties: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": {"type": geometry_type, "coordinates": coordinates}, "properties": properties}


def geodesic_circle(lat_deg: float, lon_deg: float, radius_m: float, vertices: int = 64) -> list[list[float]]:
    """A closed, counter-clockwise ring of ``vertices`` points at ``radius_m`` (geodesic) around a centre."""
    azimuths = np.linspace(360.0, 0.0, vertices, endpoint=False)  # decreasing azimuth = counter-clockwise
    lons, lats, _back = _GEOD.fwd(
        np.full(vertices, lon_deg), np.full(vertices, lat_deg), azimuths, np.full(vertices, float(radius_m))
    )
    ring = [_position(la, lo) for la, lo in zip(lats, lons)]
    return ring + [ring[0]]


def _is_flown(item: MissionItem) -> bool:
    name = item.command_name()
    return item.is_global and name.startswith("MAV_CMD_NAV_") and "FENCE" not in name and "RALLY" not in name


def _mission_line(plan: VehiclePlan, notes: list[str]) -> dict[str, Any] | None:
    home_alt = plan.home_lat_lon_alt[2] if plan.home_lat_lon_alt is not None else None
    coordinates, seqs = [], []
    for item in plan.mission:
        if not _is_flown(item):
            continue
        if item.frame in (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL):
            alt = item.z
        elif item.frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT) and home_alt is not None:
            alt = home_alt + item.z
        else:
            notes.append(f"{plan.name}: mission seq {item.seq} ({item.frame_name()}) has no known altitude; left out")
            continue
        coordinates.append(_position(item.lat_deg, item.lon_deg, alt))
        seqs.append(item.seq)
    if len(coordinates) < 2:
        return None
    return _feature("LineString", coordinates, kind="mission", uav=plan.name, firmware=plan.firmware.value, seq=seqs)


def geojson_document(solution, scenario, plans: Sequence[VehiclePlan] = (), *, firmware: str | None = None) -> dict[str, Any]:
    """The FeatureCollection of ``solution`` (planned for ``scenario``) and its mission ``plans``."""
    origin: GeodeticOrigin = scenario.origin
    firmware_of = {p.name: p.firmware.value for p in plans}
    default_firmware = firmware or scenario.vehicle.firmware
    features: list[dict[str, Any]] = []
    notes: list[str] = []
    for u, uav in enumerate(solution.uav_names):
        geo = enu_points_to_geodetic(solution.trajectories[u], origin)
        fw = firmware_of.get(uav, default_firmware)
        features.append(_feature("LineString", [_position(*row) for row in geo], kind="optimized", uav=uav, firmware=fw))
        features.append(_feature("Point", _position(*geo[0]), kind="start", uav=uav))
        features.append(_feature("Point", _position(*geo[-1]), kind="end", uav=uav))
    for plan in plans:
        line = _mission_line(plan, notes)
        if line is not None:
            features.append(line)
    gts = enu_points_to_geodetic(scenario.gt_positions, origin)
    for name, row in zip(scenario.gt_names, gts):
        features.append(_feature("Point", _position(*row), kind="ground_terminal", name=name))
    if scenario.n_jammers:
        estimates = enu_points_to_geodetic(scenario.jammer_positions, origin)
        for j, name in enumerate(scenario.jammer_names):
            lat, lon, alt = estimates[j]
            radius = float(scenario.jammer_radii[j])
            features.append(_feature(
                "Polygon", [geodesic_circle(lat, lon, radius)], kind="jammer_region", name=name, radius_m=radius,
                margin_m=float(scenario.limits.jammer_margin), power_w=float(scenario.jammer_powers[j]),
                estimate=_position(lat, lon, alt),
            ))
    return {"type": "FeatureCollection", "name": solution.scenario_name, "notes": notes, "features": features}


def write_geojson(solution, scenario, path: str | Path, plans: Sequence[VehiclePlan] = (), *, firmware: str | None = None) -> Path:
    """Write ``mission.geojson`` atomically."""
    return write_json(path, geojson_document(solution, scenario, plans, firmware=firmware))


def read_trajectories(path: str | Path, origin: GeodeticOrigin) -> dict[str, np.ndarray]:
    """The ``optimized`` LineStrings of a ``mission.geojson``, in ENU metres around ``origin``, by UAV."""
    p = Path(path)
    try:
        document = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(Problem("GEOJSON", str(path), f"a readable GeoJSON file ({exc})")) from None
    out: dict[str, np.ndarray] = {}
    for i, feature in enumerate(document.get("features", [])):
        props = feature.get("properties") or {}
        if props.get("kind") != "optimized":
            continue
        coords = np.asarray(feature["geometry"]["coordinates"], dtype=float)
        if coords.ndim != 2 or coords.shape[1] != 3:
            raise InputError(Problem(f"features[{i}].geometry.coordinates", f"shape {coords.shape}", "[[lon, lat, alt], ...]"), str(p))
        e, n, u = geodetic_to_enu(coords[:, 1], coords[:, 0], coords[:, 2], origin)
        out[props["uav"]] = np.column_stack([e, n, u])
    return out
