"""``QGC WPL 110`` files: Mission Planner's layout, home on line 0, and a round trip through our reader."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from mavplan.errors import InputError
from mavplan.mission.items import Firmware
from mavplan.mission.plan_file import plan_differences
from mavplan.mission.wpl import plan_from_waypoints, read_waypoints, waypoints_text, write_waypoints


def _nan_to_zero(plan):
    """What a ``.waypoints`` file keeps of a plan: NaN params become 0, fence and rally are not in it."""
    def fix(item):
        params = {f"param{i}": (0.0 if math.isnan(p) else p) for i, p in enumerate(item.params, start=1)}
        return replace(item, z=0.0 if math.isnan(item.z) else item.z, **params)
    return replace(plan, mission=[fix(i) for i in plan.mission], fence=[], rally=[])


def _rows(text):
    return [line.split("\t") for line in text.splitlines()[1:]]


def test_file_is_a_header_and_twelve_tab_separated_columns(plan):
    text = waypoints_text(plan)
    assert text.splitlines()[0] == "QGC WPL 110"
    assert all(len(row) == 12 for row in _rows(text))
    assert "nan" not in text.lower()
    assert text.endswith("\n")


def test_ardupilot_line_0_is_seq_0_home_and_index_is_seq(make_plan, home):
    plan = make_plan(Firmware.ARDUPILOT)
    rows = _rows(waypoints_text(plan))
    assert len(rows) == len(plan.mission)
    assert [int(r[0]) for r in rows] == [item.seq for item in plan.mission]
    assert rows[0][2:4] == [str(mavlink.MAV_FRAME_GLOBAL), str(mavlink.MAV_CMD_NAV_WAYPOINT)]
    assert (float(rows[0][8]), float(rows[0][9]), float(rows[0][10])) == home


def test_px4_line_0_is_the_home_position_and_items_follow(make_plan, home):
    plan = make_plan(Firmware.PX4)
    rows = _rows(waypoints_text(plan))
    assert len(rows) == len(plan.mission) + 1
    assert (float(rows[0][8]), float(rows[0][9]), float(rows[0][10])) == home
    assert int(rows[1][3]) == plan.mission[0].command == mavlink.MAV_CMD_NAV_TAKEOFF


def test_lat_lon_carry_at_least_8_decimals(plan):
    for row in _rows(waypoints_text(plan)):
        if row[2] != str(mavlink.MAV_FRAME_MISSION):
            assert len(row[8].split(".")[1]) >= 8 and len(row[9].split(".")[1]) >= 8


def test_nan_params_are_written_as_zero(plan):
    first = plan.mission[1] if plan.firmware.home_at_seq0 else plan.mission[0]
    assert math.isnan(first.param4)
    row = _rows(waypoints_text(plan))[1]
    assert row[4:8] == ["15.0", "0.0", "0.0", "0.0"]


def test_written_file_reads_back_item_for_item(plan, tmp_path):
    path = write_waypoints(plan, tmp_path / "uav1.waypoints")
    back = read_waypoints(path, firmware=plan.firmware)
    assert plan_differences(_nan_to_zero(plan), back) == []
    assert back.fence == [] and back.rally == []


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_plans_round_trip_with_nan_as_zero(random_plans, data):
    plan = data.draw(random_plans)
    back = plan_from_waypoints(waypoints_text(plan), name=plan.name, firmware=plan.firmware)
    # home comes back in the file's precision: 10 decimals of a degree (PX4), degE7 (ArduPilot seq 0)
    assert plan_differences(_nan_to_zero(plan), back, home_exact=False) == []


def test_reader_defaults_to_ardupilot_where_line_0_is_seq_0(make_plan):
    plan = make_plan(Firmware.ARDUPILOT)
    back = plan_from_waypoints(waypoints_text(plan), name="uav1")
    assert back.firmware is Firmware.ARDUPILOT and back.mission[0].seq == 0 and len(back.mission) == len(plan.mission)


def test_reader_skips_comments_and_blank_lines_and_accepts_crlf(make_plan):
    plan = make_plan(Firmware.PX4)
    lines = waypoints_text(plan).splitlines()
    text = "\r\n".join([lines[0], "# made by hand", ""] + lines[1:]) + "\r\n"
    back = plan_from_waypoints(text, name="uav1", firmware=Firmware.PX4)
    assert plan_differences(_nan_to_zero(plan), back) == []


def test_reader_reads_a_mission_planner_file():
    text = (
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584.000000\t1\n"
        "1\t0\t3\t22\t15.000000\t0.000000\t0.000000\t0.000000\t-35.362200\t149.165200\t60.000000\t1\n"
        "2\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.360123\t149.167654\t100.000000\t1\n"
    )
    plan = plan_from_waypoints(text, name="mp")
    assert [i.frame for i in plan.mission] == [mavlink.MAV_FRAME_GLOBAL_INT] + [mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT] * 2
    assert plan.mission[2].x == -353601230 and plan.mission[2].y == 1491676540 and plan.mission[2].z == 100.0
    assert plan.home_lat_lon_alt == (-35.363261, 149.16523, 584.0)


@pytest.mark.parametrize(
    "text, where",
    [
        ("QGC WPL 120\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "line 1"),
        ("QGC WPL 110\n0 0 0 16 0 0 0 0 1 2 3 1\n", "line 2"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n2\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "line 3 INDEX"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\tnan\t1\t2\t3\t1\n", "line 2 P4"),
        ("QGC WPL 110\n0\t0\t1\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "line 2 FRAME"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t91\t2\t3\t1\n", "line 2 LAT/LON"),
        ("QGC WPL 110\n0\t0\t0\tx\t0\t0\t0\t0\t1\t2\t3\t1\n", "line 2 COMMAND"),
        ("QGC WPL 110\n", "line 2"),
    ],
    ids=["wrong header", "spaces", "index gap", "nan", "local frame", "latitude", "command", "no home"],
)
def test_reader_names_the_line_and_column_of_a_bad_file(text, where):
    with pytest.raises(InputError) as err:
        plan_from_waypoints(text, name="uav1", source="uav1.waypoints")
    assert any(p.path == where for p in err.value.problems), err.value.render()


def test_writer_refuses_a_px4_plan_without_home(make_plan):
    with pytest.raises(ValueError, match="home"):
        waypoints_text(replace(make_plan(Firmware.PX4), home_lat_lon_alt=None))


def test_writer_refuses_gaps_in_seq(make_plan):
    plan = make_plan(Firmware.PX4)
    plan.mission[2] = plan.mission[2].with_seq(7)
    with pytest.raises(ValueError, match="seq"):
        waypoints_text(plan)


def test_read_waypoints_names_the_vehicle_after_the_file(tmp_path, make_plan):
    path = write_waypoints(make_plan(Firmware.ARDUPILOT), tmp_path / "uav9.waypoints")
    assert read_waypoints(path).name == "uav9"
    assert [p.name for p in tmp_path.iterdir()] == ["uav9.waypoints"]
