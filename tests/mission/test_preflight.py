"""Preflight judgement of a PX4 mission against the vehicle's parameters (no vehicle needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from mavplan.errors import JobError
from mavplan.mission.builder import build_vehicle_plans
from mavplan.mission.items import Firmware
from mavplan.mission.preflight import (
    PX4_PARAMETERS,
    px4_mission_problems,
    require_flyable,
    switch_distance_of,
)
from mavplan.model import NO_GT
from mavplan.scenario import parse_scenario
from mavplan.solution import Solution

MISSIONS = Path(__file__).resolve().parents[2] / "missions"

#: The tuned PX4 SIH airframe's values (docs/px4.md), read from a running instance.
SIH = {"FW_AIRSPD_MIN": 10.0, "FW_AIRSPD_TRIM": 15.0, "FW_AIRSPD_MAX": 20.0, "NAV_ACC_RAD": 40.0,
       "NAV_LOITER_RAD": 80.0, "FW_R_LIM": 50.0, "FW_T_CLMB_MAX": 8.0, "FW_T_SINK_MAX": 5.0,
       "FW_LND_ANG": 5.0, "MIS_TKO_LAND_REQ": 2}


def _built(speed_m_s: float = 15.0, **options):
    """px4_sitl's airframe, two UAVs flying straight east at ``speed_m_s`` for 40 s."""
    doc = yaml.safe_load((MISSIONS / "px4_sitl.yaml").read_text())
    doc["time"] = {"horizon": 40.0, "slot": 2.0}
    doc["limits"]["v_max"] = max(doc["limits"]["v_max"], speed_m_s)
    doc["limits"]["v_min"] = min(doc["limits"]["v_min"], speed_m_s)
    span = speed_m_s * 40.0
    doc["uavs"][0].update(start=[-span / 2, 600, 100], end=[span / 2, 600, 100])
    doc["uavs"][1].update(start=[-span / 2, -600, 100], end=[span / 2, -600, 100])
    scenario = parse_scenario(doc)
    f = np.linspace(0.0, 1.0, 21)[:, None]
    traj = np.array([s + f * (e - s) for s, e in zip(scenario.starts, scenario.ends)])
    solution = Solution(
        scenario_name=scenario.name, scheme="joint", slot_s=2.0, uav_names=list(scenario.uav_names),
        trajectories=traj, gt_names=list(scenario.gt_names), schedule=np.full((20, 2), NO_GT),
        power_w=np.zeros((scenario.n_gts, 20)), throughput_bits_per_hz=0.0,
    )
    return build_vehicle_plans(solution, scenario, Firmware.PX4, **options)[0]


def test_the_px4_sitl_mission_is_flyable_by_the_tuned_sih_airframe():
    built = _built()
    assert set(SIH) == set(PX4_PARAMETERS)
    assert px4_mission_problems(built, SIH) == []
    require_flyable([])  # nothing to refuse


def test_a_plan_faster_than_the_vehicle_is_refused_naming_the_parameter_and_the_need():
    built = _built(speed_m_s=22.0)  # ground 22 m/s, airspeed 22 > FW_AIRSPD_MAX 20 (clamped in the mission)
    problems = px4_mission_problems(built, SIH)
    assert any(p.parameter == "FW_AIRSPD_MAX" and "22.0 m/s" in p.needed for p in problems), problems
    with pytest.raises(JobError, match="uav1: FW_AIRSPD_MAX = 20, the mission needs airspeed 22.0 m/s"):
        require_flyable(problems)


def test_a_scenario_band_wider_than_the_vehicles_is_refused():
    narrow = dict(SIH, FW_AIRSPD_MIN=12.0)  # scenario vehicle.airspeed_min 10 < 12
    problems = px4_mission_problems(_built(), narrow)
    assert [p.parameter for p in problems] == ["FW_AIRSPD_MIN"] and "vehicle.airspeed_min 10" in problems[0].needed


def test_a_switch_distance_other_than_the_missions_is_refused_with_the_rebuild_option():
    built = _built()
    assert switch_distance_of(built) == 40.0
    problems = px4_mission_problems(built, dict(SIH, NAV_ACC_RAD=10.0))
    assert [p.parameter for p in problems] == ["NAV_ACC_RAD"]
    assert "--acceptance-radius 10" in problems[0].needed
    rebuilt = _built(switch_distance_m=10.0)
    assert px4_mission_problems(rebuilt, dict(SIH, NAV_ACC_RAD=10.0)) == []


def test_limits_of_roll_climb_landing_and_unread_parameters_are_each_named():
    built = _built()
    bank = max(leg.bank_deg for leg in built.flyability.legs)  # the hold circle's
    slope_ok = dict(SIH, FW_R_LIM=bank - 1.0, FW_LND_ANG=3.0, MIS_TKO_LAND_REQ=2)
    names = [p.parameter for p in px4_mission_problems(built, slope_ok)]
    assert names == ["FW_R_LIM", "FW_LND_ANG"]  # the builder's glide slope is 4 deg
    missing = {k: v for k, v in SIH.items() if k != "FW_T_CLMB_MAX"}
    problems = px4_mission_problems(built, missing)
    assert [str(p) for p in problems] == ["uav1: FW_T_CLMB_MAX = not read, the mission needs a value (parameter read failed)"]


def test_a_mixed_fleet_gets_each_uav_its_own_firmware():
    doc = yaml.safe_load((MISSIONS / "px4_sitl.yaml").read_text())
    doc["time"] = {"horizon": 40.0, "slot": 2.0}
    doc["uavs"][0].update(start=[-300, 600, 100], end=[300, 600, 100])
    doc["uavs"][1].update(start=[-300, -600, 100], end=[300, -600, 100], firmware="ardupilot")
    scenario = parse_scenario(doc)
    assert [scenario.firmware_of(u) for u in range(2)] == ["px4", "ardupilot"]
    f = np.linspace(0.0, 1.0, 21)[:, None]
    traj = np.array([s + f * (e - s) for s, e in zip(scenario.starts, scenario.ends)])
    solution = Solution(
        scenario_name=scenario.name, scheme="joint", slot_s=2.0, uav_names=list(scenario.uav_names),
        trajectories=traj, gt_names=list(scenario.gt_names), schedule=np.full((20, 2), NO_GT),
        power_w=np.zeros((scenario.n_gts, 20)), throughput_bits_per_hz=0.0,
    )
    px4, ardupilot = build_vehicle_plans(solution, scenario)
    assert (px4.firmware, ardupilot.firmware) == (Firmware.PX4, Firmware.ARDUPILOT)
    assert [it.command for it in ardupilot.plan.mission[:2]] == [16, 22]  # ArduPilot: home at seq 0, then NAV_TAKEOFF
    assert px4.plan.mission[0].command == 22  # PX4: NAV_TAKEOFF first, no home item
    # released together: the same lead-in time whatever the firmware
    assert px4.release.release_to_start_s == pytest.approx(ardupilot.release.release_to_start_s, rel=1e-9)
    forced = build_vehicle_plans(solution, scenario, "px4")  # --firmware still overrides every UAV
    assert {b.firmware for b in forced} == {Firmware.PX4}
