"""QGC ``.plan`` files: the layout QGC and MAVSDK require, and an exact round trip through our reader."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from mavplan.errors import InputError
from mavplan.mission.items import Firmware, MissionItem, MissionType, VehiclePlan
from mavplan.mission.plan_file import (
    home_item,
    plan_differences,
    plan_document,
    plan_from_document,
    read_plan,
    write_plan,
)


def test_document_has_the_keys_qgc_and_mavsdk_require(plan, home):
    doc = plan_document(plan, cruise_speed=22.0)
    assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "mavplan")
    mission = doc["mission"]
    assert mission["version"] == 2
    assert mission["firmwareType"] == plan.firmware.mav_autopilot
    assert mission["vehicleType"] == mavlink.MAV_TYPE_FIXED_WING
    assert mission["cruiseSpeed"] == 22.0
    assert mission["plannedHomePosition"] == list(home)
    for item in mission["items"]:
        assert item["type"] == "SimpleItem"
        assert len(item["params"]) == 7
        assert isinstance(item["autoContinue"], bool)
        assert isinstance(item["doJumpId"], int)
    assert doc["geoFence"]["version"] == 2 and doc["rallyPoints"]["version"] == 2


def test_fence_and_rally_sections_are_present_even_when_empty(make_plan):
    plan = replace(make_plan(Firmware.PX4), fence=[], rally=[])
    doc = plan_document(plan)
    assert doc["geoFence"] == {"version": 2, "circles": [], "polygons": []}
    assert doc["rallyPoints"] == {"version": 2, "points": []}
    assert "cruiseSpeed" not in doc["mission"]


def test_exclusion_circles_are_written_as_qgc_circles(plan):
    circles = plan_document(plan)["geoFence"]["circles"]
    assert circles[0] == {"version": 1, "inclusion": False, "circle": {"center": [-35.3627, 149.1663], "radius": 30.0}}
    assert len(circles) == 2
    assert plan_document(plan)["geoFence"]["polygons"][0]["polygon"][1] == [-35.37, 149.18]
    assert plan_document(plan)["rallyPoints"]["points"] == [[-35.361, 149.164, 100.0]]


def test_nan_params_are_written_as_null(plan):
    takeoff = plan_document(plan)["mission"]["items"][0]
    assert takeoff["command"] == mavlink.MAV_CMD_NAV_TAKEOFF
    assert takeoff["params"][:4] == [15.0, 0.0, 0.0, None]


def test_int_frames_are_written_in_qgc_numbering(plan):
    frames = {item["frame"] for item in plan_document(plan)["mission"]["items"]}
    assert frames == {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_MISSION}


def test_ardupilot_home_is_the_planned_home_position_not_an_item(make_plan):
    plan = make_plan(Firmware.ARDUPILOT)
    doc = plan_document(plan)
    assert len(doc["mission"]["items"]) == len(plan.mission) - 1
    assert doc["mission"]["items"][0]["command"] == mavlink.MAV_CMD_NAV_TAKEOFF
    assert [i["doJumpId"] for i in doc["mission"]["items"]] == [item.seq for item in plan.mission[1:]]


def test_px4_mission_lists_every_item_from_seq_0(make_plan):
    plan = make_plan(Firmware.PX4)
    items = plan_document(plan)["mission"]["items"]
    assert len(items) == len(plan.mission)
    assert [i["doJumpId"] for i in items] == list(range(len(plan.mission)))


def test_do_jump_param1_is_the_doJumpId_of_its_target(plan):
    items = plan_document(plan)["mission"]["items"]
    jump = next(i for i in items if i["command"] == mavlink.MAV_CMD_DO_JUMP)
    target = next(i for i in items if i["doJumpId"] == jump["params"][0])
    assert target["command"] == mavlink.MAV_CMD_NAV_WAYPOINT and target["params"][6] == 100.25


def test_written_file_reads_back_item_for_item(plan, tmp_path, home):
    path = write_plan(plan, tmp_path / "uav1.plan", cruise_speed=20.0)
    back = read_plan(path)
    assert plan_differences(plan, back) == []
    assert back.home_lat_lon_alt == home
    assert [p.name for p in tmp_path.iterdir()] == ["uav1.plan"]  # no temporary left behind


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_plans_round_trip_exactly(random_plans, data):
    plan = data.draw(random_plans)
    text = json.dumps(plan_document(plan), allow_nan=False)
    back = plan_from_document(json.loads(text), name=plan.name)
    assert plan_differences(plan, back) == []


def test_reader_inserts_ardupilot_home_at_seq_0_and_makes_seq_0_current(make_plan, home):
    back = plan_from_document(plan_document(make_plan(Firmware.ARDUPILOT)), name="uav1")
    assert back.mission[0] == replace(home_item(*home), current=1)
    assert [item.current for item in back.mission] == [1] + [0] * (len(back.mission) - 1)


def test_reader_makes_the_first_px4_item_current(make_plan):
    back = plan_from_document(plan_document(make_plan(Firmware.PX4)), name="uav1")
    assert back.mission[0].command == mavlink.MAV_CMD_NAV_TAKEOFF
    assert [item.current for item in back.mission] == [1] + [0] * (len(back.mission) - 1)


def test_reader_resolves_do_jump_through_doJumpId_of_a_qgc_written_px4_file():
    # QGC numbers doJumpId from 1 (its seq 0 is the planned home), also for PX4.
    doc = {
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {
            "version": 2, "firmwareType": 12, "vehicleType": 1, "plannedHomePosition": [47.39, 8.54, 488.0],
            "items": [
                {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 47.391, 8.541, 50],
                 "autoContinue": True, "doJumpId": 1, "Altitude": 50, "AltitudeMode": 1, "AMSLAltAboveTerrain": None},
                {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 47.392, 8.542, 50],
                 "autoContinue": True, "doJumpId": 2},
                {"type": "SimpleItem", "command": 177, "frame": 2, "params": [2, 3, 0, 0, 0, 0, 0],
                 "autoContinue": True, "doJumpId": 3},
            ],
        },
        "geoFence": {"version": 2, "circles": [], "polygons": []},
        "rallyPoints": {"version": 2, "points": [[47.393, 8.543, 30.0]]},
    }
    plan = plan_from_document(doc, name="qgc")
    assert plan.firmware is Firmware.PX4
    assert [i.frame for i in plan.mission] == [mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT] * 2 + [mavlink.MAV_FRAME_MISSION]
    assert plan.mission[0].x == 473910000 and plan.mission[0].y == 85410000 and math.isnan(plan.mission[0].param4)
    assert plan.mission[2].param1 == 1.0  # doJumpId 2 is seq 1
    assert plan.rally[0].frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and plan.rally[0].z == 30.0
    assert plan.home_lat_lon_alt == (47.39, 8.54, 488.0)


def test_writer_refuses_a_frame_the_file_would_change(make_plan):
    plan = make_plan(Firmware.PX4)
    plan.mission[2] = replace(plan.mission[2], frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT)
    with pytest.raises(ValueError, match="frame 3"):
        plan_document(plan)


def test_writer_refuses_a_current_flag_the_file_cannot_carry(make_plan):
    plan = make_plan(Firmware.PX4)
    plan.mission[3] = replace(plan.mission[3], current=1)
    with pytest.raises(ValueError, match=r"mission\[3\] current 1 -> 0"):
        plan_document(plan)


def test_writer_refuses_fence_items_without_a_place_in_geofence(make_plan):
    plan = make_plan(Firmware.ARDUPILOT)
    plan.fence.append(MissionItem(seq=5, frame=5, command=mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT,
                                  x=1, y=1, mission_type=MissionType.FENCE))
    with pytest.raises(ValueError, match="FENCE_RETURN_POINT"):
        plan_document(plan)


def test_writer_refuses_a_px4_plan_without_home(make_plan):
    plan = replace(make_plan(Firmware.PX4), home_lat_lon_alt=None)
    with pytest.raises(ValueError, match="home"):
        plan_document(plan)


def test_ardupilot_plan_without_home_tuple_takes_home_from_seq_0(make_plan, home):
    plan = replace(make_plan(Firmware.ARDUPILOT), home_lat_lon_alt=None)
    assert plan_document(plan)["mission"]["plannedHomePosition"] == list(home)


@pytest.mark.parametrize(
    "edit, path",
    [
        (lambda d: d.pop("geoFence"), "geoFence"),
        (lambda d: d["mission"].update(version=1), "mission.version"),
        (lambda d: d["mission"].update(firmwareType=0), "mission.firmwareType"),
        (lambda d: d["mission"]["items"][1].update(autoContinue=1), "mission.items[1].autoContinue"),
        (lambda d: d["mission"]["items"][2]["params"].pop(), "mission.items[2].params"),
        (lambda d: d["mission"]["items"][0].update(frame=4), "mission.items[0].frame"),
        (lambda d: d["mission"]["items"][5].update(params=[99, 1, 0, 0, 0, 0, 0]), "mission.items[5].params[0]"),
        (lambda d: d["mission"].pop("plannedHomePosition"), "mission.plannedHomePosition"),
    ],
    ids=["no geoFence", "mission v1", "unknown firmware", "integer autoContinue", "six params",
         "local frame", "jump to nowhere", "no home"],
)
def test_reader_names_the_key_of_a_bad_file(edit, path, make_plan):
    doc = plan_document(make_plan(Firmware.PX4))
    edit(doc)
    with pytest.raises(InputError) as err:
        plan_from_document(doc, name="uav1", source="uav1.plan")
    assert any(p.path == path for p in err.value.problems), err.value.render()


def test_read_plan_reports_invalid_json_with_its_line(tmp_path):
    bad = tmp_path / "uav1.plan"
    bad.write_text('{"fileType": "Plan",\n  "version": }\n')
    with pytest.raises(InputError, match="line 2"):
        read_plan(bad)


def test_read_plan_names_the_vehicle_after_the_file(tmp_path, make_plan):
    plan = make_plan(Firmware.PX4, name="uav7")
    assert read_plan(write_plan(plan, tmp_path / "uav7.plan")).name == "uav7"
    assert isinstance(read_plan(tmp_path / "uav7.plan"), VehiclePlan)
