"""The PX4 adapter of ``mavplan fly``: mode encoding, commands, parameters (no vehicle needed)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import yaml

from mavplan.fly.ardupilot import ArduPilot
from mavplan.fly.firmware import autopilot_for
from mavplan.fly.px4 import (
    ALT_ACCEPTANCE_M,
    VERTICAL_RATE_MARGIN,
    Px4,
    decode_int_parameter,
    px4_flight_parameters,
    split_custom_mode,
    steepest_rates,
)
from mavplan.link.connection import mavlink
from mavplan.mission.builder import build_vehicle_plans
from mavplan.mission.items import Firmware
from mavplan.model import NO_GT
from mavplan.scenario import parse_scenario
from mavplan.solution import Solution

ROOT = Path(__file__).resolve().parents[2]
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _encoded_int(value: int) -> float:
    """An INT32 parameter as PX4 puts it in PARAM_VALUE's float (byte-wise)."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


#: The tuned SIH airframe as read from PX4 v1.17 SITL (MIS_TKO_LAND_REQ arrives byte-wise).
SIH_READ = {"FW_AIRSPD_MIN": 10.0, "FW_AIRSPD_TRIM": 15.0, "FW_AIRSPD_MAX": 20.0, "NAV_ACC_RAD": 40.0,
            "NAV_LOITER_RAD": 80.0, "FW_R_LIM": 50.0, "FW_T_CLMB_MAX": 8.0, "FW_T_SINK_MAX": 5.0,
            "FW_LND_ANG": 5.0, "MIS_TKO_LAND_REQ": _encoded_int(2)}


def test_heartbeat_modes_seen_in_px4_sitl_are_named():
    px4 = autopilot_for(Firmware.PX4)
    assert isinstance(px4, Px4)
    assert split_custom_mode(50593792) == (4, 3)  # a fresh SIH vehicle's HEARTBEAT: AUTO.LOITER
    assert px4.mode_name(50593792, CUSTOM) == "LOITER"
    assert px4.mode_name((4 << 16) | (4 << 24), CUSTOM) == "AUTO"  # AUTO.MISSION
    assert px4.mode_name((4 << 16) | (5 << 24), CUSTOM) == "RTL"
    assert px4.mode_name(3 << 16, CUSTOM) == "POSCTL"
    assert px4.mode_name(0, 0) == "UNKNOWN"


@pytest.mark.parametrize("mode, main, sub", [("AUTO", 4, 4), ("LOITER", 4, 3), ("RTL", 4, 5)])
def test_set_mode_is_do_set_mode_with_main_and_sub_mode(mode, main, sub):
    cmd = Px4().set_mode(mode)
    assert cmd.command == mavlink.MAV_CMD_DO_SET_MODE and cmd.params[:3] == (CUSTOM, main, sub)
    assert Px4().mode_name((main << 16) | (sub << 24), CUSTOM) == mode  # what it sets is what it reads


def test_airspeed_release_and_upload_rules():
    px4 = Px4()
    cmd = px4.change_airspeed(13.5)
    assert cmd.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and cmd.params[:3] == (0.0, 13.5, -1.0)
    assert px4.clear_before_upload is True
    assert decode_int_parameter(_encoded_int(2)) == 2 and decode_int_parameter(_encoded_int(-7)) == -7
    assert px4.booting("Preflight Fail: heading estimate not stable")


def _px4_mission():
    doc = yaml.safe_load((ROOT / "missions/px4_sitl.yaml").read_text())
    doc["time"] = {"horizon": 40.0, "slot": 2.0}
    doc["uavs"][0].update(start=[-300, 600, 100], end=[300, 600, 100])  # 15 m/s east
    doc["uavs"][1].update(start=[-300, -600, 100], end=[300, -600, 100])
    scenario = parse_scenario(doc)
    f = np.linspace(0.0, 1.0, 21)[:, None]
    traj = np.array([s + f * (e - s) for s, e in zip(scenario.starts, scenario.ends)])
    solution = Solution(scenario_name=scenario.name, scheme="joint", slot_s=2.0, uav_names=list(scenario.uav_names),
                        trajectories=traj, gt_names=list(scenario.gt_names), schedule=np.full((20, 2), NO_GT),
                        power_w=np.zeros((scenario.n_gts, 20)), throughput_bits_per_hz=0.0)
    return scenario, build_vehicle_plans(solution, scenario, Firmware.PX4)[0]


def test_judge_parameters_accepts_the_sih_airframe_and_gives_the_clock_keeping_band():
    scenario, mission = _px4_mission()
    verdict = Px4().judge_parameters(SIH_READ, mission, scenario.vehicle)
    assert verdict.problems == [] and verdict.values["MIS_TKO_LAND_REQ"] == 2.0
    assert verdict.limits is not None
    assert (verdict.limits.airspeed_min, verdict.limits.airspeed_max) == (10.0, 20.0)
    assert verdict.limits.switch_distance_m == 40.0


def test_judge_parameters_refuses_a_vehicle_slower_than_the_plan():
    scenario, mission = _px4_mission()
    verdict = Px4().judge_parameters(dict(SIH_READ, FW_AIRSPD_MAX=14.0), mission, scenario.vehicle)
    assert verdict.limits is None
    assert any(p.startswith("FW_AIRSPD_MAX = 14, the mission needs airspeed 15.0 m/s") for p in verdict.problems), verdict.problems


def test_a_mission_built_for_another_switch_distance_is_rebuilt_for_the_vehicles_nav_acc_rad():
    scenario, mission = _px4_mission()  # built for 40 m
    assert Px4().rebuild_options(SIH_READ, mission) == {}
    assert Px4().rebuild_options(SIH_READ | {"NAV_ACC_RAD": 40.6}, mission) == {}  # within the 1 m tolerance
    assert Px4().rebuild_options(SIH_READ | {"NAV_ACC_RAD": 60.0}, mission) == {"switch_distance_m": 60.0}
    assert Px4().judge_parameters(SIH_READ | {"NAV_ACC_RAD": 60.0}, mission, scenario.vehicle).problems  # as built: refused
    assert autopilot_for(Firmware.ARDUPILOT).rebuild_options({"WP_RADIUS": 90.0}, mission) == {}


# -- heights and the clock keeper for the flight (issue 16: PX4 SIH campaign flights missed the targets)

def _descending_px4_mission(drop_m: float):
    """The px4_sitl two-UAV scenario with uav1 descending ``drop_m`` over its first 6 slots (12 s at 15 m/s), then level."""
    doc = yaml.safe_load((ROOT / "missions/px4_sitl.yaml").read_text())
    doc["time"] = {"horizon": 40.0, "slot": 2.0}
    doc["uavs"][0].update(start=[-300, 600, 140], end=[300, 600, 140 - drop_m])
    doc["uavs"][1].update(start=[-300, -600, 100], end=[300, -600, 100])
    scenario = parse_scenario(doc)
    f = np.linspace(0.0, 1.0, 21)[:, None]
    traj = np.array([s + f * (e - s) for s, e in zip(scenario.starts, scenario.ends)])
    k = np.minimum(np.arange(21), 6) / 6.0  # uav1: the whole drop in the first 6 slots
    traj[0, :, 2] = 140.0 - drop_m * k
    solution = Solution(scenario_name=scenario.name, scheme="joint", slot_s=2.0, uav_names=list(scenario.uav_names),
                        trajectories=traj, gt_names=list(scenario.gt_names), schedule=np.full((20, 2), NO_GT),
                        power_w=np.zeros((scenario.n_gts, 20)), throughput_bits_per_hz=0.0)
    return build_vehicle_plans(solution, scenario, Firmware.PX4)


#: What PX4 v1.17 SIH (airframe 10046) reads for the parameters fly sets for the flight (stock defaults).
SIH_FLIGHT_READ = SIH_READ | {"NAV_FW_ALT_RAD": 10.0, "FW_T_SINK_R_SP": 2.0, "FW_T_CLMB_R_SP": 3.0}


def test_px4_flies_with_a_wide_altitude_acceptance_and_tecs_rates_for_the_plans_steepest_leg():
    """The campaign's PX4 flights loitered about timed waypoints in the plan's descent (NAV_FW_ALT_RAD 10 m, sink 2 m/s)."""
    descending, level = _descending_px4_mission(30.0)  # 2.5 m/s down over 12 s (stock FW_T_SINK_R_SP 2)
    climb, sink = steepest_rates(descending)
    assert sink == pytest.approx(2.5, abs=0.05) and climb == pytest.approx(0.0, abs=1e-6)
    assert steepest_rates(level) == (0.0, 0.0)
    values = Px4().judge_parameters(SIH_FLIGHT_READ, descending, _px4_mission()[0].vehicle).values
    got = {p.name: p.value for p in Px4().flight_parameters(values, descending)}
    assert got == {"NAV_FW_ALT_RAD": ALT_ACCEPTANCE_M, "FW_T_SINK_R_SP": pytest.approx(VERTICAL_RATE_MARGIN * sink, abs=0.01)}
    assert {p.name for p in px4_flight_parameters(SIH_FLIGHT_READ, level)} == {"NAV_FW_ALT_RAD"}  # no rate needed
    assert all(p.why for p in px4_flight_parameters(SIH_FLIGHT_READ, descending))


def test_px4_flight_parameters_never_lower_a_value_and_stay_inside_the_tecs_limits():
    descending, _level = _descending_px4_mission(60.0)  # 5 m/s down
    got = {p.name: p.value for p in px4_flight_parameters(SIH_FLIGHT_READ | {"FW_T_SINK_MAX": 4.0}, descending)}
    assert got["FW_T_SINK_R_SP"] == 4.0  # FW_T_SINK_MAX caps it
    generous = SIH_FLIGHT_READ | {"NAV_FW_ALT_RAD": 80.0, "FW_T_SINK_R_SP": 5.0}
    assert px4_flight_parameters(generous, descending) == []  # the user's wider values are kept
    unread = {k: v for k, v in SIH_FLIGHT_READ.items() if k not in ("NAV_FW_ALT_RAD", "FW_T_SINK_R_SP")}
    assert px4_flight_parameters(unread, descending) == []  # nothing to restore to: left alone
    assert "NAV_FW_ALT_RAD" in Px4().parameter_names() and "FW_T_SINK_R_SP" in Px4().parameter_names()
    assert autopilot_for(Firmware.ARDUPILOT).flight_parameters({"NAVL1_PERIOD": 15.0}, descending) == []


def test_px4_clock_keeper_follows_the_averaged_plan_for_its_airspeed_response():
    """PX4's airspeed lags a DO_CHANGE_SPEED ~5 s: the keeper averages the plan's 8 m/s steps over 10 s, commands 4 s ahead."""
    px4 = Px4()
    assert px4.speed_change_m_s2 == pytest.approx(0.8) and px4.command_lead_s == pytest.approx(4.0)
    assert (ArduPilot.speed_change_m_s2, ArduPilot.command_lead_s, ArduPilot.airspeed_from_wind) == (0.8, 3.0, True)
    assert px4.airspeed_from_wind is False  # SIH has no wind


def test_a_timed_hold_is_the_same_circle_ending_after_its_duration_and_marked_current():
    """--timed-hold: only the hold changes, to a NAV_LOITER_TIME PX4 keeps as its current item (docs/fly.md)."""
    _scenario, built = _px4_mission()
    items = list(built.plan.mission)
    hold = built.release.hold_seq
    timed = Px4().timed_hold_mission(items, hold, 37.5)
    assert len(timed) == len(items)
    t = timed[hold]
    assert t.command == mavlink.MAV_CMD_NAV_LOITER_TIME and t.param1 == 37.5 and t.param4 == 1.0 and t.current == 1
    assert (t.x, t.y, t.z, t.frame, t.param3) == (items[hold].x, items[hold].y, items[hold].z, items[hold].frame,
                                                  items[hold].param3)  # the circle flown does not change
    assert [i for i, it in enumerate(timed) if it.current] == [hold]
    assert all(a.same_as(b) for i, (a, b) in enumerate(zip(items, timed)) if i != hold)
    with pytest.raises(ValueError, match="not the NAV_LOITER_UNLIM hold"):
        Px4().timed_hold_mission(items, built.release.release_seq, 30.0)
    with pytest.raises(ValueError, match="positive duration"):
        Px4().timed_hold_mission(items, hold, 0.0)
    assert ArduPilot().timed_hold_lag_s is None and Px4().timed_hold_lag_s == pytest.approx(2.2)
