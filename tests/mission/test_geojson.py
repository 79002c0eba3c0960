"""``mission.geojson``: RFC 7946 features for trajectories, missions, GTs and jammer regions."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from pyproj import Geod

from mavplan.geodesy import enu_points_to_geodetic
from mavplan.mission.geojson import (
    geodesic_circle,
    geojson_document,
    read_trajectories,
    write_geojson,
)
from mavplan.mission.items import Firmware, MissionItem, VehiclePlan, deg_to_e7


def _kind(doc, kind):
    return [f for f in doc["features"] if f["properties"]["kind"] == kind]


def test_trajectories_round_trip_to_enu_within_a_millimetre(paper_solution, paper_scenario, tmp_path):
    path = write_geojson(paper_solution, paper_scenario, tmp_path / "mission.geojson")
    back = read_trajectories(path, paper_scenario.origin)
    assert sorted(back) == ["uav1", "uav2"]
    for u, name in enumerate(paper_solution.uav_names):
        assert np.max(np.linalg.norm(back[name] - paper_solution.trajectories[u], axis=1)) < 1e-3


def test_positions_are_lon_lat_alt(paper_solution, paper_scenario):
    doc = geojson_document(paper_solution, paper_scenario)
    lon, lat, alt = _kind(doc, "optimized")[0]["geometry"]["coordinates"][0]
    expected = enu_points_to_geodetic(paper_solution.trajectories[0, :1], paper_scenario.origin)[0]
    assert (lat, lon) == pytest.approx(tuple(expected[:2]), abs=1e-9)  # 9 decimals
    assert alt == pytest.approx(expected[2], abs=1e-4)  # 4 decimals
    assert lat < 0 < lon  # Canberra: a swapped pair would put lat > 90


def test_every_feature_is_named_and_kinds_are_complete(paper_solution, paper_scenario):
    doc = geojson_document(paper_solution, paper_scenario)
    assert doc["type"] == "FeatureCollection"
    assert {f["properties"]["uav"]: f["properties"]["firmware"] for f in _kind(doc, "optimized")} == {
        "uav1": "ardupilot", "uav2": "ardupilot"}
    assert len(_kind(doc, "start")) == len(_kind(doc, "end")) == 2
    assert [f["properties"]["name"] for f in _kind(doc, "ground_terminal")] == ["gt1", "gt2", "gt3", "gt4"]
    assert len(_kind(doc, "optimized")[0]["geometry"]["coordinates"]) == paper_solution.n_slots + 1
    json.dumps(doc, allow_nan=False)


def test_jammer_region_is_a_closed_counter_clockwise_geodesic_circle(paper_solution, paper_scenario):
    regions = _kind(geojson_document(paper_solution, paper_scenario), "jammer_region")
    assert [r["properties"]["name"] for r in regions] == ["j1", "j2"]
    j2 = regions[1]
    assert j2["properties"]["radius_m"] == 60.0 and j2["properties"]["power_w"] == 0.4
    ring = j2["geometry"]["coordinates"][0]
    assert len(ring) == 65 and ring[0] == ring[-1]
    lon0, lat0, _ = j2["properties"]["estimate"]
    _, _, dist = Geod(ellps="WGS84").inv([lon0] * 64, [lat0] * 64, [p[0] for p in ring[:-1]], [p[1] for p in ring[:-1]])
    assert np.allclose(dist, 60.0, atol=1e-3)
    signed_area = sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(ring[:-1], ring[1:])) / 2
    assert signed_area > 0  # counter-clockwise in lon/lat (RFC 7946 right-hand rule)


def test_geodesic_circle_radius_holds_far_from_the_equator():
    ring = geodesic_circle(69.0, 18.9, 5000.0, vertices=16)
    _, _, dist = Geod(ellps="WGS84").inv([18.9] * 16, [69.0] * 16, [p[0] for p in ring[:-1]], [p[1] for p in ring[:-1]])
    assert np.allclose(dist, 5000.0, atol=1e-3)


def test_mission_line_places_relative_items_at_home_altitude_plus_their_own(paper_solution, paper_scenario):
    home = (-35.363261, 149.16523, 584.0)

    def wp(seq, frame, z):
        return MissionItem(seq=seq, frame=frame, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                           x=deg_to_e7(-35.36 - seq * 1e-3), y=deg_to_e7(149.17), z=z)

    plan = VehiclePlan(
        name="uav1", firmware=Firmware.ARDUPILOT, home_lat_lon_alt=home,
        mission=[
            wp(0, mavlink.MAV_FRAME_GLOBAL_INT, 584.0),
            wp(1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 100.0),
            MissionItem(seq=2, frame=mavlink.MAV_FRAME_MISSION, command=mavlink.MAV_CMD_DO_CHANGE_SPEED, param2=20.0),
            wp(3, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, 50.0),
            wp(4, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 120.0),
        ],
    )
    doc = geojson_document(paper_solution, paper_scenario, [plan])
    (line,) = _kind(doc, "mission")
    assert line["properties"] == {"kind": "mission", "uav": "uav1", "firmware": "ardupilot", "seq": [0, 1, 4]}
    assert [c[2] for c in line["geometry"]["coordinates"]] == [584.0, 684.0, 704.0]
    assert line["geometry"]["coordinates"][1][:2] == [149.17, -35.361]
    assert any("seq 3" in n for n in doc["notes"])
