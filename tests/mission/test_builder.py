"""Building missions from a Solution (mavplan.mission.builder): the item sequence per firmware as a
specification to check against MAVLINK.md, the lead-in and hold, speeds, the end behaviour, limits,
and properties over random trajectories."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from mavplan.errors import InputError, JobError
from mavplan.geodesy import enu_to_geodetic, geodetic_to_enu
from mavplan.mission import leadins
from mavplan.mission.builder import PX4_SWITCH_DISTANCE_M, BuiltMission, build_vehicle_plans
from mavplan.mission.holds import point_to_segment_xy_m
from mavplan.mission.items import Firmware, MissionType, e7_to_deg
from mavplan.model import NO_GT
from mavplan.scenario import parse_scenario
from mavplan.solution import Solution

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
CMD = mavlink
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION_FRAME = mavlink.MAV_FRAME_MISSION


def _doc(name: str) -> dict:
    return yaml.safe_load((MISSIONS / f"{name}.yaml").read_text())


def _straight_scenario(end: str = "loiter", firmware: str = "ardupilot"):
    """plane_sitl's airframe (14-26 m/s, 2-s slots), two UAVs flying 800 m east in 40 s."""
    doc = _doc("plane_sitl")
    doc["time"] = {"horizon": 40.0, "slot": 2.0}
    doc["uavs"][0].update(start=[-400, 600, 120], end=[400, 600, 120])
    doc["uavs"][1].update(start=[-400, -600, 120], end=[400, -600, 120])
    doc["vehicle"]["end"] = end
    doc["vehicle"]["firmware"] = firmware
    doc["vehicle"]["groundspeed_ratio"] = 1.0  # the specifications below are for airspeed = ground speed
    return parse_scenario(doc)


def _solution(scenario, trajectories: np.ndarray, slot_s: float) -> Solution:
    n = trajectories.shape[1] - 1
    return Solution(
        scenario_name=scenario.name, scheme="joint", slot_s=slot_s, uav_names=list(scenario.uav_names),
        trajectories=np.asarray(trajectories, dtype=float), gt_names=list(scenario.gt_names),
        schedule=np.full((n, scenario.n_uavs), NO_GT), power_w=np.zeros((scenario.n_gts, n)),
        throughput_bits_per_hz=0.0,
    )


def _straight_solution(scenario):
    f = np.linspace(0.0, 1.0, 21)[:, None]
    traj = np.array([s + f * (e - s) for s, e in zip(scenario.starts, scenario.ends)])
    return _solution(scenario, traj, 2.0)


def _commands(built: BuiltMission) -> list[tuple[str, str]]:
    return [(it.command_name().removeprefix("MAV_CMD_"), it.frame_name().removeprefix("MAV_FRAME_")) for it in built.plan.mission]


def _home_geodetic(scenario, home_enu):
    return enu_to_geodetic(*home_enu, scenario.origin)


def _enu_of(item, scenario, home_enu) -> np.ndarray:
    """Decode an item's lat/lon and height above home back to ENU metres."""
    h_home = float(_home_geodetic(scenario, home_enu)[2])
    e, n, u = geodetic_to_enu(e7_to_deg(item.x), e7_to_deg(item.y), h_home + item.z, scenario.origin)
    return np.array([float(e), float(n), float(u)])


# --------------------------------------------------------------------------- the specification


def test_ardupilot_mission_of_a_straight_leg_is_home_takeoff_speed_hold_leadin_path_loiter():
    scenario = _straight_scenario("loiter")
    b = build_vehicle_plans(_straight_solution(scenario), scenario, Firmware.ARDUPILOT)[0]
    assert _commands(b) == [
        ("NAV_WAYPOINT", "GLOBAL_INT"),  # 0 home (AMSL)
        ("NAV_TAKEOFF", "GLOBAL_RELATIVE_ALT_INT"),  # 1
        ("DO_CHANGE_SPEED", "MISSION"),  # 2 lead-in speed, takes effect when the takeoff completes
        ("NAV_LOITER_UNLIM", "GLOBAL_RELATIVE_ALT_INT"),  # 3 hold
        ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT"),  # 4 lead-in start A = release seq
        ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT"),  # 5 q0
        ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT"),  # 6 qN (a straight leg needs no more)
        ("NAV_LOITER_UNLIM", "GLOBAL_RELATIVE_ALT_INT"),  # 7 end (cruise 20 m/s = path speed: no speed item)
    ]
    m = b.plan.mission
    home_lat, home_lon, home_alt = b.plan.home_lat_lon_alt
    assert (m[0].x, m[0].y, m[0].z) == (round(home_lat * 1e7), round(home_lon * 1e7), pytest.approx(584.0))
    assert m[1].param1 == 15.0 and m[1].z == 50.0  # min pitch, takeoff_alt above home
    assert (m[2].param1, m[2].param2, m[2].param3) == (mavlink.SPEED_TYPE_AIRSPEED, pytest.approx(20.0), -1.0)
    assert (m[2].x, m[2].y) == (0, 0)
    assert m[3].param3 >= 80.0  # loiter radius, + = clockwise
    assert m[3].z == m[4].z == m[5].z  # hold and lead-in at the first point's height above home
    assert m[5].z == pytest.approx(120.0 + (400.0**2 + 600.0**2) / 2 / 6.37e6, abs=0.005)  # q0 = (-400, 600, 120): + d^2/2R
    assert m[4].param2 == m[5].param2 == 0.0 and m[6].param2 == 3.0  # ArduPlane anticipates turns; the finish q_N is flown through
    assert [it.current for it in m] == [1] + [0] * 7
    assert b.release_seq == 4 and b.release.hold_seq == 3
    assert b.timed_seqs == (5, 6)
    assert b.waypoint_indices == (0, 20)


def test_px4_mission_has_no_home_and_appends_a_landing_after_the_loiter():
    scenario = _straight_scenario("loiter", "px4")
    b = build_vehicle_plans(_straight_solution(scenario), scenario)[0]
    assert b.firmware is Firmware.PX4
    assert _commands(b) == [
        ("NAV_TAKEOFF", "GLOBAL_RELATIVE_ALT_INT"),  # 0, lat/lon = takeoff course
        ("DO_CHANGE_SPEED", "MISSION"),  # 1
        ("NAV_LOITER_UNLIM", "GLOBAL_RELATIVE_ALT_INT"),  # 2 hold
        ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT"),  # 3 A = release seq
        ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT"),  # 4 q0
        ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT"),  # 5 qN
        ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT"),  # 6 run-out: PX4 leaves qN on course
        ("NAV_LOITER_UNLIM", "GLOBAL_RELATIVE_ALT_INT"),  # 7 end
        ("DO_LAND_START", "MISSION"),  # 8 (MIS_TKO_LAND_REQ=2 wants a landing)
        ("NAV_LOITER_TO_ALT", "GLOBAL_RELATIVE_ALT_INT"),  # 9 approach loiter
        ("NAV_LAND", "GLOBAL_RELATIVE_ALT_INT"),  # 10 at home
    ]
    m = b.plan.mission
    assert m[0].current == 1 and sum(it.current for it in m) == 1
    assert math.isnan(m[0].param4) and m[0].z == 50.0
    home = _home_geodetic(scenario, scenario.uav_homes[0])
    assert (m[0].x, m[0].y) != (round(float(home[0]) * 1e7), round(float(home[1]) * 1e7))  # a real course point
    assert (m[8].x, m[8].y, m[8].z) == (0, 0, 0.0)
    assert m[9].param1 == 1.0 and m[9].param2 >= 80.0 and m[9].z == 40.0
    assert m[10].z == 0.0 and math.isnan(m[10].param4)
    assert any("MIS_TKO_LAND_REQ" in n and "seq 8" in n for n in b.notes)
    assert b.release_seq == 3
    # the run-out lies one switch distance beyond qN on the last leg (east), at qN's height
    q_n, run_out = (_enu_of(m[k], scenario, scenario.uav_homes[0]) for k in (5, 6))
    np.testing.assert_allclose(run_out - q_n, [PX4_SWITCH_DISTANCE_M, 0.0, 0.0], atol=0.05)


def test_px4_landing_glide_slope_from_the_loiter_tangent_is_within_fw_lnd_ang():
    scenario = _straight_scenario("land", "px4")
    b = build_vehicle_plans(_straight_solution(scenario), scenario)[0]
    loiter, land = b.plan.mission[-2], b.plan.mission[-1]
    assert (loiter.command, land.command) == (CMD.MAV_CMD_NAV_LOITER_TO_ALT, CMD.MAV_CMD_NAV_LAND)
    centre = _enu_of(loiter, scenario, scenario.uav_homes[0])
    touchdown = _enu_of(land, scenario, scenario.uav_homes[0])
    tangent = math.sqrt(np.hypot(*(centre - touchdown)[:2]) ** 2 - loiter.param2**2)
    slope = math.degrees(math.atan2(loiter.z - land.z, tangent))
    assert 3.5 < slope <= 5.0  # PX4's FW_LND_ANG default is 5 deg
    assert np.hypot(*(touchdown - scenario.uav_homes[0])[:2]) < 0.05


def test_ardupilot_landing_is_land_start_descent_approach_and_land_at_home():
    scenario = _straight_scenario("land")
    b = build_vehicle_plans(_straight_solution(scenario), scenario)[0]
    tail = b.plan.mission[-4:]
    assert [it.command for it in tail] == [
        CMD.MAV_CMD_DO_LAND_START, CMD.MAV_CMD_NAV_LOITER_TO_ALT, CMD.MAV_CMD_NAV_WAYPOINT, CMD.MAV_CMD_NAV_LAND]
    assert tail[0].frame == REL and (tail[0].x, tail[0].y) == (tail[2].x, tail[2].y)  # AP picks the nearest DO_LAND_START by location
    approach = _enu_of(tail[2], scenario, scenario.uav_homes[0])
    glide = math.degrees(math.atan2(tail[2].z, np.hypot(*approach[:2])))
    assert glide == pytest.approx(4.0, abs=0.05)
    assert not any("MIS_TKO_LAND_REQ" in n for n in b.notes)


@pytest.mark.parametrize("firmware", list(Firmware))
def test_rtl_end_is_a_return_to_launch_in_the_mission_frame(firmware):
    scenario = _straight_scenario("rtl")
    b = build_vehicle_plans(_straight_solution(scenario), scenario, firmware)[0]
    rtl = [it for it in b.plan.mission if it.command == CMD.MAV_CMD_NAV_RETURN_TO_LAUNCH]
    assert len(rtl) == 1 and rtl[0].frame == MISSION_FRAME and (rtl[0].x, rtl[0].y) == (0, 0)
    if firmware is Firmware.PX4:
        land_start = [it.seq for it in b.plan.mission if it.command == CMD.MAV_CMD_DO_LAND_START]
        assert land_start and land_start[0] > rtl[0].seq  # PX4: DO_LAND_START may not precede an RTL item
    else:
        assert rtl[0].seq == len(b.plan.mission) - 1


# --------------------------------------------------------------------------- rules every mission keeps


def _check_firmware_rules(b: BuiltMission) -> None:
    m = b.plan.mission
    assert [it.seq for it in m] == list(range(len(m)))
    assert sum(it.current for it in m) == 1 and m[0].current == 1
    for it in m:
        assert it.command in mavlink.enums["MAV_CMD"] and it.frame in mavlink.enums["MAV_FRAME"]
        assert isinstance(it.x, int) and isinstance(it.y, int)
        assert it.mission_type == MissionType.MISSION
        if it.frame == MISSION_FRAME:
            assert (it.x, it.y) == (0, 0)
        else:
            assert -90e7 <= it.x <= 90e7 and -180e7 <= it.y <= 180e7
    non_positional = {CMD.MAV_CMD_DO_CHANGE_SPEED, CMD.MAV_CMD_NAV_RETURN_TO_LAUNCH}
    if b.firmware is Firmware.PX4:
        non_positional.add(CMD.MAV_CMD_DO_LAND_START)
        assert all(it.command != CMD.MAV_CMD_NAV_LOITER_TURNS for it in m)
        assert all(it.frame in (REL, MISSION_FRAME) for it in m)
    else:
        assert m[0].command == CMD.MAV_CMD_NAV_WAYPOINT and m[0].frame == mavlink.MAV_FRAME_GLOBAL_INT
        nan_ok = {CMD.MAV_CMD_NAV_WAYPOINT, CMD.MAV_CMD_NAV_LAND, CMD.MAV_CMD_NAV_TAKEOFF}
        for it in m:
            assert not any(math.isnan(p) for p in it.params[:3]) and not math.isnan(it.z)
            assert not math.isnan(it.param4) or it.command in nan_ok
            if it.command == CMD.MAV_CMD_NAV_WAYPOINT:
                assert 0 <= it.param2 <= 255 and 0 <= it.param3 <= 255
    for it in m:
        if it.command in non_positional:
            assert it.frame == MISSION_FRAME
    for it in b.plan.fence:
        assert it.mission_type == MissionType.FENCE and it.command == CMD.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    assert [it.command for it in b.plan.rally] == [CMD.MAV_CMD_NAV_RALLY_POINT]
    assert b.plan.rally[0].mission_type == MissionType.RALLY


@pytest.mark.parametrize("end", ["loiter", "rtl", "land"])
@pytest.mark.parametrize("firmware", list(Firmware))
def test_every_mission_keeps_its_firmwares_rules(firmware, end):
    scenario = _straight_scenario(end)
    for b in build_vehicle_plans(_straight_solution(scenario), scenario, firmware):
        _check_firmware_rules(b)


def test_positional_items_decode_back_to_the_trajectory_within_two_centimetres():
    scenario = _straight_scenario()
    solution = _straight_solution(scenario)
    for b in build_vehicle_plans(solution, scenario, Firmware.ARDUPILOT):
        home = scenario.uav_homes[b.uav_index]
        for seq, k in zip(b.timed_seqs, b.waypoint_indices):
            got = _enu_of(b.plan.mission[seq], scenario, home)
            # degE7 is ~1.1 cm of latitude; z is exact (float64 here)
            assert np.linalg.norm(got - solution.trajectories[b.uav_index, k]) < 0.02


def test_lead_in_arrives_at_the_first_point_at_altitude_and_on_the_first_segments_heading():
    scenario = _straight_scenario()
    f = np.linspace(0.0, 1.0, 21)[:, None]
    traj = np.array([s + f * (e - s) for s, e in zip(scenario.starts, scenario.ends)])
    traj[0] = traj[0] @ np.array([[0.8, 0.6, 0], [-0.6, 0.8, 0], [0, 0, 1]]).T  # turn uav1's line
    traj[0, :, 2] = np.linspace(120, 140, 21)
    b = build_vehicle_plans(_solution(scenario, traj, 2.0), scenario, Firmware.ARDUPILOT)[0]
    m, home = b.plan.mission, scenario.uav_homes[0]
    a = _enu_of(m[b.release_seq], scenario, home)
    q0 = _enu_of(m[b.timed_seqs[0]], scenario, home)
    hold = _enu_of(m[b.release.hold_seq], scenario, home)
    first = traj[0, 1] - traj[0, 0]
    lead = q0 - a
    cos = (lead[:2] @ first[:2]) / (np.linalg.norm(lead[:2]) * np.linalg.norm(first[:2]))
    assert cos > math.cos(math.radians(0.01))  # aligned with the first optimized segment
    assert m[b.release_seq].z == m[b.release.hold_seq].z == m[b.timed_seqs[0]].z  # at altitude, before the release
    assert abs(a[2] - traj[0, 0, 2]) < 0.2  # same height above home ~ same ENU up (curvature d^2/2R)
    assert np.linalg.norm(lead[:2]) >= 300.0 - 0.05
    assert m[b.release.hold_seq].command == CMD.MAV_CMD_NAV_LOITER_UNLIM
    assert m[b.release_seq - 1].seq == b.release.hold_seq  # release = the item after the hold
    # the release point is on the lead-in line extended backwards, 3 radii before A, and the
    # clockwise loiter (centre one radius to the right of the line) heads along the line there
    radius = m[b.release.hold_seq].param3
    course = lead[:2] / np.linalg.norm(lead[:2])
    release = b.release.release_point_enu[:2]
    np.testing.assert_allclose(release, a[:2] - 3.0 * radius * course, atol=0.05)
    right = np.array([course[1], -course[0]])
    np.testing.assert_allclose(hold[:2], release + radius * right, atol=0.05)
    # so release -> A -> q0 is one straight line: no turn on the lead-in
    lead_in_legs = [leg for leg in b.flyability.legs if leg.kind == "lead-in"]
    assert len(lead_in_legs) == 2 and all(leg.turn_deg < 0.01 for leg in lead_in_legs)
    # radius >= the turn radius at the lead-in speed and max bank
    v = b.release.ground_speed_m_s
    assert radius >= v**2 / (9.80665 * math.tan(math.radians(45.0)))


def test_uavs_released_together_from_their_release_points_reach_their_first_points_together():
    scenario = _straight_scenario()
    traj = _straight_solution(scenario).trajectories.copy()
    traj[1] = traj[1][:1] + (traj[1] - traj[1][:1]) * 0.7  # uav2 flies 14 m/s, uav1 20 m/s
    built = build_vehicle_plans(_solution(scenario, traj, 2.0), scenario, Firmware.ARDUPILOT)
    lead_times = [b.release.lead_in_m / b.release.ground_speed_m_s for b in built]
    assert lead_times[0] == pytest.approx(lead_times[1], rel=1e-9)
    assert built[0].release.ground_speed_m_s == pytest.approx(20.0, abs=0.01)
    assert built[1].release.ground_speed_m_s == pytest.approx(14.0, abs=0.01)
    for b in built:
        assert b.release.time_to_start_s(b.release.release_point_enu) == pytest.approx(b.release.release_to_start_s)


def test_slot_to_seq_names_the_waypoint_being_flown_toward_in_each_slot():
    scenario = _straight_scenario()
    traj = _straight_solution(scenario).trajectories.copy()
    step = traj[0, 1] - traj[0, 0]
    turned = np.array([step[0] * 0.6, step[0] * 0.8, 0.0])  # same speed, 53 deg left at row 10
    traj[0, 10:] = traj[0, 10] + np.arange(11)[:, None] * turned
    b = build_vehicle_plans(_solution(scenario, traj, 2.0), scenario, Firmware.ARDUPILOT)[0]
    assert b.waypoint_indices == (0, 10, 20)
    corner_seq = b.seq_of_row[10]
    assert b.timed_seqs == (b.seq_of_row[0], corner_seq, b.seq_of_row[20])
    assert len(b.slot_to_seq) == 20
    assert all(b.seq_for_slot(n) == corner_seq for n in range(1, 11))
    assert all(b.seq_for_slot(n) == b.timed_seqs[-1] for n in range(11, 21))
    with pytest.raises(IndexError):
        b.seq_for_slot(21)


def test_speed_change_is_commanded_ahead_of_where_the_plan_needs_it():
    scenario = _straight_scenario()
    s = scenario.starts[0]
    steps = np.array([16.0] * 10 + [24.0] * 10) * 2.0  # metres per 2-s slot
    line = s + np.concatenate([[0.0], np.cumsum(steps)])[:, None] * np.array([1.0, 0.0, 0.0])
    traj = np.array([line, _straight_solution(scenario).trajectories[1]])
    for firmware, reach, options in ((Firmware.ARDUPILOT, 0.0, {}), (Firmware.ARDUPILOT, 3.0, {"acceptance_radius_m": 3.0}),
                                     (Firmware.PX4, PX4_SWITCH_DISTANCE_M, {}),
                                     (Firmware.PX4, 25.0, {"switch_distance_m": 25.0})):
        b = build_vehicle_plans(_solution(scenario, traj, 2.0), scenario, firmware, **options)[0]
        speeds = [it for it in b.plan.mission if it.command == CMD.MAV_CMD_DO_CHANGE_SPEED]
        assert [it.param2 for it in speeds] == [pytest.approx(16.0), pytest.approx(24.0), pytest.approx(20.0)]
        trigger_seq = b.plan.mission.index(speeds[1]) - 1
        trigger = _enu_of(b.plan.mission[trigger_seq], scenario, scenario.uav_homes[0])
        change_x = line[10, 0]
        # takes effect 4 s (lead) at 16 m/s = 64 m before the change; the firmware reaches the
        # trigger waypoint `reach` before it (ArduPlane: its param2, or its turn distance, 0 on a straight
        # line, with param2 0; PX4 its NAV_ACC_RAD)
        assert trigger[0] == pytest.approx(change_x - 64.0 + reach, abs=0.1)
        # first-order lag commanded tau early: the worst clock error is ~ e^-1 dv tau / v = 0.74 s
        assert b.timing.within_one_slot and b.timing.max_abs_error_s < math.exp(-1) * 8.0 * 4.0 / 16.0


def test_a_speed_outside_the_airframe_range_is_clamped_noted_and_flagged():
    scenario = _straight_scenario()
    traj = _straight_solution(scenario).trajectories.copy()
    traj[0] = traj[0][:1] + (traj[0] - traj[0][:1]) * 0.4  # 8 m/s, below airspeed_min 10
    b = build_vehicle_plans(_solution(scenario, traj, 2.0), scenario, Firmware.ARDUPILOT)[0]
    assert b.plan.mission[2].param2 == pytest.approx(10.0)
    assert any("clamped" in n for n in b.notes)
    assert not b.timing.within_one_slot and any(n.startswith("timing:") for n in b.notes)
    assert any("airspeed 8.0 < airspeed_min 10" in f for leg in b.flyability.flagged_legs for f in leg.flags)
    with pytest.raises(JobError, match="uav1"):
        build_vehicle_plans(_solution(scenario, traj, 2.0), scenario, Firmware.ARDUPILOT, strict=True)


def test_too_many_items_for_the_firmware_is_a_job_error_naming_the_uav():
    scenario = _straight_scenario()
    with pytest.raises(JobError, match=r"at most 7 items.*uav1: 8 items"):
        build_vehicle_plans(_straight_solution(scenario), scenario, Firmware.ARDUPILOT, max_items=7)


def test_bad_options_and_mismatched_solutions_are_input_errors():
    scenario = _straight_scenario()
    solution = _straight_solution(scenario)
    with pytest.raises(InputError, match="tolerance_m"):
        build_vehicle_plans(solution, scenario, tolerance_m=0.0)
    with pytest.raises(InputError, match="firmware"):
        build_vehicle_plans(solution, scenario, "inav")
    with pytest.raises(InputError, match="options"):
        build_vehicle_plans(solution, scenario, no_such_option=1)
    other = copy.copy(solution)
    other.uav_names = ["a", "b"]
    with pytest.raises(InputError, match="uavs"):
        build_vehicle_plans(other, scenario)
    other = copy.copy(solution)
    other.slot_s = 0.5
    with pytest.raises(InputError, match="slot_s: got 0.5, expected the scenario's slot 2 s"):
        build_vehicle_plans(other, scenario)


def test_overlapping_hold_circles_are_stacked_in_altitude():
    """Lines 100 m apart at the same altitude from one home: 80+ m circles touch, so one hold is stacked.

    The rule (mavplan.mission.holds): d_min 60 m + 10 m above, on the UAV that launches first; its
    mission item and its rally point are raised, and it descends on release -> A.
    """
    scenario = _straight_scenario()
    traj = _straight_solution(scenario).trajectories.copy()
    traj[1, :, 1] = traj[0, :, 1] - 100.0
    built = build_vehicle_plans(_solution(scenario, traj, 2.0), scenario, Firmware.ARDUPILOT)
    raised = [b for b in built if b.release.hold_raise_m > 0]
    assert len(raised) == 1 and raised[0].release.hold_raise_m == pytest.approx(70.0)
    r = raised[0]
    dz = abs(float(built[0].release.hold_centre_enu[2] - built[1].release.hold_centre_enu[2]))
    assert dz == pytest.approx(70.0)
    hold_item = r.plan.mission[r.release.hold_seq]
    assert hold_item.z == pytest.approx(120.0 + 70.0, abs=0.5)  # relative altitude, home at 0
    # one glide from the release point down to q0: release -> A -> q0, A on the slope
    s_rel, lead_in = 3.0 * r.release.hold_radius_m, r.release.lead_in_m
    a_z = 120.0 + 70.0 * lead_in / (s_rel + lead_in)
    assert r.plan.mission[r.release.release_seq].z == pytest.approx(a_z, abs=0.5)
    assert r.plan.mission[r.release.release_seq + 1].z == pytest.approx(120.0, abs=0.5)  # q0
    assert any(n.startswith("hold: stacked 70 m") for n in r.notes)
    descent = [leg for leg in r.flyability.legs if leg.kind == "lead-in"]
    slope = -math.degrees(math.atan(70.0 / (s_rel + lead_in)))
    assert [leg.climb_deg for leg in descent] == pytest.approx([slope, slope], abs=0.3)
    assert not any(leg.flagged for leg in descent), descent
    assert not any("come within" in n for b in built for n in b.notes)  # no conflict left to note


def test_lead_ins_that_would_cross_are_turned_at_q0_until_they_clear_by_d_min_and_the_margin():
    """Flight ap-2480-2 of issue 16: paths fanning out from q0s 100 m apart had lead-ins crossing 10-15 s before t = 0.

    Extended backwards, uav1's first segment (heading north-west) and uav2's
    (north-east) cross.  The builder turns one or both lead-ins about q0 by
    at most 30 deg, so that at any speed of the start's window the lead-ins
    stay d_min + 30 m apart, and says so; the timed part is untouched.
    """
    scenario = _straight_scenario()
    f = np.linspace(0.0, 1.0, 21)[:, None]
    q0s = [np.array([-50.0, 0.0, 120.0]), np.array([50.0, 0.0, 120.0])]
    heads = [np.array([-0.5, math.sqrt(3) / 2, 0.0]), np.array([0.5, math.sqrt(3) / 2, 0.0])]
    traj = np.array([q + f * 800.0 * h for q, h in zip(q0s, heads)])
    built = build_vehicle_plans(_solution(scenario, traj, 2.0), scenario, Firmware.ARDUPILOT)
    clear = scenario.limits.d_min + leadins.LEAD_IN_MARGIN_M
    lims = scenario.limits
    lo, hi = leadins.speed_window(lims.v_min, lims.v_max, scenario.vehicle.airspeed_min,
                                  scenario.vehicle.airspeed_max, 1.0, scenario.vehicle.wind_max)

    straight = [leadins.LeadIn(b.name, traj[k, 0], heads[k], b.release.lead_in_m, 3.0 * b.release.hold_radius_m, lo, hi)
                for k, b in enumerate(built)]
    assert leadins.clearance_m(straight[0], 0.0, straight[1], 0.0) < scenario.limits.d_min  # as they were
    flown = [leadins.LeadIn.from_line(b.name, b.release.release_point_enu, b.release.lead_in_start_enu,
                                      b.release.start_enu, lo, hi) for b in built]  # as the missions fly them
    assert leadins.clearance_m(flown[0], 0.0, flown[1], 0.0) >= clear
    turns = [math.degrees(math.acos(float(np.clip(fl.course @ h, -1, 1)))) for fl, h in zip(flown, heads)]
    assert max(turns) > 5.0 and all(t <= leadins.MAX_TURN_DEG + 1e-6 for t in turns)
    for b, k in zip(built, range(2)):
        np.testing.assert_allclose(b.release.start_enu, traj[k, 0])  # q0 and the timed part stay the plan's
        assert b.release.release_point_enu[:2] == pytest.approx(
            (b.release.lead_in_start_enu - 3.0 * b.release.hold_radius_m * flown[k].course)[:2], abs=0.05)
        assert not any(leg.flagged for leg in b.flyability.legs if leg.kind in ("lead-in", "timed")), b.flyability.render()
    assert any(n.startswith("lead-in: turned at q0") for n in built[0].notes + built[1].notes)


def test_a_lead_in_is_not_turned_into_a_jammers_cylinder_it_was_clear_of():
    """The paper's scenario: the first turn that cleared its lead-ins took uav1's 13 m from jammer j1's centre,
    and j1's fence circle was left out.  A turn that brings a clear lead-in or hold into a cylinder is not used."""
    scenario = _straight_scenario()
    f = np.linspace(0.0, 1.0, 21)[:, None]
    q0s = [np.array([-50.0, 0.0, 120.0]), np.array([50.0, 0.0, 120.0])]
    heads = [np.array([-0.5, math.sqrt(3) / 2, 0.0]), np.array([0.5, math.sqrt(3) / 2, 0.0])]
    traj = np.array([q + f * 800.0 * h for q, h in zip(q0s, heads)])
    sol = _solution(scenario, traj, 2.0)
    first = build_vehicle_plans(sol, scenario, Firmware.ARDUPILOT)
    def course(b):
        d = (b.release.start_enu - b.release.lead_in_start_enu)[:2]
        return d / np.linalg.norm(d)

    turned = [b for b in first if float(course(b) @ heads[b.uav_index][:2]) < math.cos(math.radians(5.0))]
    assert turned  # the fanning pair of the test above
    b = turned[0]
    mid = 0.5 * (b.release.lead_in_start_enu + b.release.start_enu)  # a jammer on that turned lead-in
    doc = _doc("plane_sitl")
    doc["time"] = {"horizon": 40.0, "slot": 2.0}
    doc["uavs"][0].update(start=q0s[0].tolist(), end=(q0s[0] + 800.0 * heads[0]).tolist())
    doc["uavs"][1].update(start=q0s[1].tolist(), end=(q0s[1] + 800.0 * heads[1]).tolist())
    doc["vehicle"]["groundspeed_ratio"] = 1.0
    doc["jammers"] = [{"name": "j1", "position": [float(mid[0]), float(mid[1]), 0.0], "radius": 30, "power": 0.4},
                      {"name": "j2", "position": [3000, 3000, 0], "radius": 30, "power": 0.4}]
    jammed = parse_scenario(doc)
    keep = 30.0 + jammed.limits.jammer_margin
    rebuilt = build_vehicle_plans(_solution(jammed, traj, 2.0), jammed, Firmware.ARDUPILOT)
    r = rebuilt[b.uav_index].release
    seg = np.array([r.release_point_enu, r.start_enu])
    along = float(np.dot(mid[:2] - traj[b.uav_index, 0, :2], -heads[b.uav_index][:2]))
    off = float(np.linalg.norm(mid[:2] - traj[b.uav_index, 0, :2] + along * heads[b.uav_index][:2]))
    assert off > keep  # the unturned line was clear of the jammer
    assert point_to_segment_xy_m(mid, seg[0], seg[1]) > keep  # and the lead-in flown is too
    fence = {d.jammer: d.included for d in rebuilt[b.uav_index].fence_decisions}
    assert fence["j1"], rebuilt[b.uav_index].fence_decisions  # so its exclusion circle is kept


# --------------------------------------------------------------------------- properties


@st.composite
def gentle_trajectory(draw, start):
    """2-s slots, ground speed 14-26 m/s changing by <= 3 m/s per slot, turns <= 20 deg, climbs <= 5 deg."""
    n = draw(st.integers(8, 60))
    speed = draw(st.floats(14.0, 26.0))
    heading = draw(st.floats(0.0, 2 * math.pi))
    points = [np.asarray(start, dtype=float)]
    for _ in range(n):
        speed = min(26.0, max(14.0, speed + draw(st.floats(-3.0, 3.0))))
        heading += math.radians(draw(st.floats(-20.0, 20.0)))
        climb = math.radians(draw(st.floats(-5.0, 5.0)))
        step = speed * 2.0
        z = min(150.0, max(80.0, points[-1][2] + step * math.sin(climb)))
        dz = z - points[-1][2]
        horiz = math.sqrt(max(step**2 - dz**2, 0.0))
        points.append(points[-1] + np.array([horiz * math.sin(heading), horiz * math.cos(heading), dz]))
    return np.array(points)


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), tolerance=st.sampled_from([2.0, 5.0, 10.0]))
def test_simplified_path_stays_within_tolerance_and_on_the_schedules_clock(data, tolerance, dense_hausdorff):
    scenario = _straight_scenario()
    traj_a = data.draw(gentle_trajectory(scenario.starts[0]))
    n = len(traj_a) - 1
    traj_b = scenario.starts[1] + np.linspace(0, 1, n + 1)[:, None] * np.array([20.0 * 2 * n, 0.0, 0.0])
    solution = _solution(scenario, np.array([traj_a, traj_b]), 2.0)
    b = build_vehicle_plans(solution, scenario, Firmware.ARDUPILOT, tolerance_m=tolerance)[0]
    flown = b.speed.points
    assert b.max_deviation_m <= tolerance + 1e-9  # legs >= 28 m, above ArduPilot's 20 m spacing: no merging
    assert dense_hausdorff(traj_a, flown, per_segment=12) <= b.max_deviation_m + 1e-6
    assert b.timing.within_one_slot, b.timing.errors_s
    assert np.all(np.abs(b.timing.errors_s) <= solution.slot_s)
    assert b.flyability.ok, b.flyability.render(only_flagged=True)
    _check_firmware_rules(b)


@settings(max_examples=20, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_px4_keeps_every_simplified_waypoint_and_writes_its_switch_distance(data, dense_hausdorff):
    scenario = _straight_scenario()
    traj_a = data.draw(gentle_trajectory(scenario.starts[0]))
    n = len(traj_a) - 1
    traj_b = scenario.starts[1] + np.linspace(0, 1, n + 1)[:, None] * np.array([40.0 * n, 0.0, 0.0])
    switch = data.draw(st.sampled_from([10.0, 40.0, 70.0]))
    b = build_vehicle_plans(_solution(scenario, np.array([traj_a, traj_b]), 2.0), scenario, Firmware.PX4,
                            switch_distance_m=switch)[0]
    # PX4 passes a waypoint closer than its switch distance at once and still flies its line: nothing merged
    assert not b.simplification.merged_indices and not any(n.startswith("spacing:") for n in b.notes)
    assert b.max_deviation_m <= 5.0 + 1e-9  # the tolerance pass is what is flown
    assert dense_hausdorff(traj_a, b.speed.points, per_segment=12) <= b.max_deviation_m + 1e-6
    wps = [it for it in b.plan.mission if it.command == CMD.MAV_CMD_NAV_WAYPOINT]
    assert wps and all(it.param2 == switch for it in wps)  # the switch distance the mission was built for
    assert b.speed.settings.reach_m == switch
    assert b.timing.within_one_slot, b.timing.errors_s  # PX4 reaches waypoints `switch` early: triggers account for it
    _check_firmware_rules(b)


# --------------------------------------------------------------------------- optimized plans


@pytest.fixture(scope="module")
def optimized():
    """The optimizer's plans for paper.yaml and plane_sitl.yaml (about 4 s on 2 cores, once per module)."""
    from mavplan.optimize import optimize
    from mavplan.scenario import load_scenario

    out = {}
    for name in ("paper", "plane_sitl"):
        scenario = load_scenario(MISSIONS / f"{name}.yaml")
        out[name] = (scenario, optimize(scenario, "joint"))
    return out


@pytest.mark.parametrize("firmware", list(Firmware))
def test_plane_sitl_missions_pass_the_flyability_report_and_keep_the_clock(optimized, firmware):
    scenario, solution = optimized["plane_sitl"]
    ratio = 1.066 if firmware is Firmware.ARDUPILOT else 1.0  # ArduPlane SITL's ground/air speed (MAVLINK.md 9.1)
    for b in build_vehicle_plans(solution, scenario, firmware, groundspeed_ratio=ratio):
        assert b.flyability.ok, b.flyability.render(only_flagged=True)
        assert b.timing.within_one_slot, b.timing.errors_s
        _check_firmware_rules(b)
        if firmware is Firmware.ARDUPILOT:
            assert b.max_deviation_m <= 5.0
            speeds = [it.param2 for it in b.plan.mission if it.command == CMD.MAV_CMD_DO_CHANGE_SPEED]
            assert all(10.0 <= s <= 30.0 for s in speeds)
            assert len(b.plan.mission) < 100


def test_paper_scenario_is_flagged_by_the_flyability_report(optimized):
    """The paper lets UAVs hover (v_min = 0) and fly 60 m/s: no ArduPlane can fly that."""
    scenario, solution = optimized["paper"]
    for firmware in Firmware:
        built = build_vehicle_plans(solution, scenario, firmware)
        for b in built:
            _check_firmware_rules(b)
            assert not b.flyability.ok
            flags = [f for leg in b.flyability.flagged_legs for f in leg.flags]
            assert any("> airspeed_max 30" in f for f in flags)
            assert not b.timing.within_one_slot
        with pytest.raises(JobError, match=r"uav1: \d+ legs over the airframe's limits.*\| uav2: \d+ legs over"):
            build_vehicle_plans(solution, scenario, firmware, strict=True)  # every flagged UAV is named


# --------------------------------------------------------------------------- the paper's mission, written out


def _paper_straight():
    """paper.yaml with each UAV flying straight from its start to its end (22.4 m/s, 0.5-s slots)."""
    from mavplan.scenario import load_scenario

    scenario = load_scenario(MISSIONS / "paper.yaml")
    f = np.linspace(0.0, 1.0, scenario.n_slots + 1)[:, None]
    traj = np.array([s + f * (e - s) for s, e in zip(scenario.starts, scenario.ends)])
    return scenario, _solution(scenario, traj, scenario.slot_s)


NAN = math.nan
# uav1 of paper.yaml: start (50, 100, 200), end (450, -100, 200), home (0, 0, 0) at the SITL origin;
# first segment course 116.6 deg, lead-in 300 m at 22.36 m/s, hold radius 80 m (> 22.36^2 / g tan 45 = 51 m).
# (command, frame, current, param1..4, z); x/y are checked against pymap3d below.
PAPER_ARDUPILOT = [
    ("NAV_WAYPOINT", "GLOBAL_INT", 1, (0, 0, 0, 0), 584.0),  # home, AMSL
    ("NAV_TAKEOFF", "GLOBAL_RELATIVE_ALT_INT", 0, (15, 0, 0, 0), 60.0),  # min pitch 15, takeoff_alt
    ("DO_CHANGE_SPEED", "MISSION", 0, (0, 22.361, -1, 0), 0.0),  # airspeed 22.36, throttle unchanged
    ("NAV_LOITER_UNLIM", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 0, 80, 0), 200.001),  # hold, r 80 clockwise
    ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 0, 0, 0), 200.001),  # A: release seq 4; param2 0: own turn anticipation
    ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 0, 0, 0), 200.001),  # q0 (t = 0)
    ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 3, 0, 0), 200.017),  # qN, the finish: 3 m (t = 20 s); +d^2/2R at 461 m
    ("DO_CHANGE_SPEED", "MISSION", 0, (0, 22.0, -1, 0), 0.0),  # back to cruise_speed
    ("NAV_LOITER_UNLIM", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 0, 80, 0), 200.017),  # end: loiter
]
PAPER_PX4 = [
    ("NAV_TAKEOFF", "GLOBAL_RELATIVE_ALT_INT", 1, (15, 0, 0, NAN), 60.0),  # lat/lon: course toward the hold
    ("DO_CHANGE_SPEED", "MISSION", 0, (0, 22.361, -1, 0), 0.0),
    ("NAV_LOITER_UNLIM", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 0, 80, 0), 200.001),  # hold
    ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 40, 0, NAN), 200.001),  # A: release seq 3; p2 NAV_ACC_RAD
    ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 40, 0, NAN), 200.001),  # q0
    ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 40, 0, NAN), 200.017),  # qN
    ("NAV_WAYPOINT", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 40, 0, NAN), 200.020),  # run-out, 40 m beyond qN
    ("DO_CHANGE_SPEED", "MISSION", 0, (0, 22.0, -1, 0), 0.0),
    ("NAV_LOITER_UNLIM", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 0, 80, 0), 200.017),  # end: loiter
    ("DO_LAND_START", "MISSION", 0, (0, 0, 0, 0), 0.0),  # PX4 wants a landing (MIS_TKO_LAND_REQ=2)
    ("NAV_LOITER_TO_ALT", "GLOBAL_RELATIVE_ALT_INT", 0, (1, 80, 0, 0), 40.0),  # approach, heading required
    ("NAV_LAND", "GLOBAL_RELATIVE_ALT_INT", 0, (0, 0, 0, NAN), 0.0),  # at home
]


@pytest.mark.parametrize("firmware, expected", [(Firmware.ARDUPILOT, PAPER_ARDUPILOT), (Firmware.PX4, PAPER_PX4)], ids=["ardupilot", "px4"])
def test_paper_mission_item_by_item(firmware, expected):
    import pymap3d

    scenario, solution = _paper_straight()
    b = build_vehicle_plans(solution, scenario, firmware)[0]
    got = [
        (it.command_name().removeprefix("MAV_CMD_"), it.frame_name().removeprefix("MAV_FRAME_"), it.current, it.params, it.z)
        for it in b.plan.mission
    ]
    assert len(got) == len(expected)
    for seq, (g, e) in enumerate(zip(got, expected)):
        assert g[:3] == e[:3], f"seq {seq}"
        np.testing.assert_allclose(g[3], e[3], atol=1e-3, err_msg=f"seq {seq} params")  # NaN == NaN here
        assert g[4] == pytest.approx(e[4], abs=1e-3), f"seq {seq} z"
    # positions, against an independent ENU -> geodetic conversion
    o = scenario.origin
    first = 1 if firmware is Firmware.ARDUPILOT else 0
    course = np.array([2.0, -1.0, 0.0]) / math.sqrt(5.0)  # first segment (400, -200) m
    right = np.array([course[1], -course[0], 0.0])
    a_point = np.array([50.0, 100.0, 200.0]) - 300.0 * course
    expected_points = {
        first + 4: (50.0, 100.0, 200.0),  # q0
        first + 5: (450.0, -100.0, 200.0),  # qN
        first + 3: tuple(a_point),  # A
        # hold: clockwise, tangent to the lead-in line 3 radii (240 m) before A, centre 80 m to its right
        first + 2: tuple(a_point - 3 * 80.0 * course + 80.0 * right),
        first + (7 if firmware is Firmware.ARDUPILOT else 8): (450.0, -100.0, 200.0),  # end loiter around qN
    }
    for seq, enu in expected_points.items():
        lat, lon, _ = pymap3d.enu2geodetic(*enu, o.lat_deg, o.lon_deg, o.height_m)
        item = b.plan.mission[seq]
        assert abs(item.x - lat * 1e7) <= 1.0 and abs(item.y - lon * 1e7) <= 1.0, f"seq {seq}"
    assert b.release_seq == first + 3 and b.timed_seqs == (first + 4, first + 5)
    assert b.flyability.ok and b.timing.max_abs_error_s < 1e-9


def test_the_scenarios_groundspeed_ratio_sets_the_commanded_airspeed_unless_overridden():
    doc = _doc("plane_sitl")
    doc["time"] = {"horizon": 40.0, "slot": 2.0}
    doc["uavs"][0].update(start=[-400, 600, 120], end=[400, 600, 120])
    doc["uavs"][1].update(start=[-400, -600, 120], end=[400, -600, 120])
    assert doc["vehicle"]["groundspeed_ratio"] == 1.066  # plane_sitl.yaml: ArduPlane SITL flies 1.066 x airspeed
    scenario = parse_scenario(doc)
    solution = _straight_solution(scenario)
    from_scenario = build_vehicle_plans(solution, scenario)[0].speed.commands[0].airspeed_m_s
    overridden = build_vehicle_plans(solution, scenario, groundspeed_ratio=1.0)[0].speed.commands[0].airspeed_m_s
    assert overridden == pytest.approx(20.0)  # 800 m in 40 s
    assert from_scenario == pytest.approx(20.0 / 1.066)
