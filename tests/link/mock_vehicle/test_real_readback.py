"""Fence and rally read-back as the real vehicles answered it (PX4 SITL v1.17-dev, ArduPlane SITL V4.7.0-dev).

Seen on the real simulators with mavplan's PX4 and ArduPilot plans of
missions/plane_sitl.yaml: PX4 returns fence items with autocontinue 0 (whatever was
sent) and marks seq 0 of the fence and of the rally current; ArduPilot returns fence
and rally items with autocontinue 0.  The mock answers the same, and the client
verifies such a read-back.
"""

from __future__ import annotations

import pytest

from mavplan.link.client import connect
from mavplan.link.connection import mavlink
from mavplan.link.mock_vehicle import MockFleet, configs_for_plans
from mavplan.mission.items import Firmware, MissionItem, MissionType, VehiclePlan, deg_to_e7

C = mavlink
LAT, LON = -35.363261, 149.165230


def plan_with_fence(firmware: Firmware) -> VehiclePlan:
    def item(seq, command, frame, mission_type, p1=0.0, dlat=0.0, z=0.0):
        return MissionItem(seq=seq, frame=frame, command=command, autocontinue=1, param1=p1,
                           x=deg_to_e7(LAT + dlat), y=deg_to_e7(LON), z=z, mission_type=int(mission_type))

    mission = [item(0, C.MAV_CMD_NAV_TAKEOFF, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MissionType.MISSION, 15, 0.0, 50),
               item(1, C.MAV_CMD_NAV_WAYPOINT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MissionType.MISSION, 0, 0.01, 100)]
    if firmware is Firmware.ARDUPILOT:
        mission = [item(0, C.MAV_CMD_NAV_WAYPOINT, C.MAV_FRAME_GLOBAL_INT, MissionType.MISSION, z=584)] + [
            MissionItem(**{**m.__dict__, "seq": m.seq + 1}) for m in mission]
    mission[0 if firmware is Firmware.PX4 else 1] = MissionItem(**{**mission[0 if firmware is Firmware.PX4 else 1].__dict__, "current": 1})
    fence = [item(0, C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, C.MAV_FRAME_GLOBAL_INT, MissionType.FENCE, 100, 0.005)]
    rally = [item(0, C.MAV_CMD_NAV_RALLY_POINT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MissionType.RALLY, 0, -0.003, 120)]
    return VehiclePlan(name="uav1", firmware=firmware, mission=mission, fence=fence, rally=rally,
                       home_lat_lon_alt=(LAT, LON, 584.0))


@pytest.mark.parametrize("firmware", [Firmware.PX4, Firmware.ARDUPILOT])
def test_fence_and_rally_read_back_as_the_real_vehicle_does_and_verify(firmware):
    plan = plan_with_fence(firmware)
    with MockFleet(configs_for_plans([plan], fly=False)) as fleet:
        link, client = connect(fleet.urls[0], target_system=1)
        try:
            client.wait_heartbeat(5)
            result = client.upload_plan(plan)
            fence = client.download(MissionType.FENCE)
            rally = client.download(MissionType.RALLY)
        finally:
            link.close()
    assert result.verified, result.error
    assert [f.autocontinue for f in fence] == [0]
    if firmware is Firmware.PX4:
        assert [(f.frame, f.current) for f in fence] == [(C.MAV_FRAME_GLOBAL_INT, 1)]
        assert [(r.frame, r.current, r.autocontinue) for r in rally] == [(C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 1, 1)]
    else:
        assert [(f.frame, f.z) for f in fence] == [(C.MAV_FRAME_GLOBAL, 0.0)]
        assert [(r.frame, r.z, r.autocontinue) for r in rally] == [(C.MAV_FRAME_GLOBAL_RELATIVE_ALT, 120.0, 0)]


def test_configs_for_plans_give_each_plan_its_firmware_home_and_sysid():
    plans = [plan_with_fence(Firmware.PX4), plan_with_fence(Firmware.ARDUPILOT)]
    configs = configs_for_plans(plans, speedup=12.0, first_port=0, first_sysid=5)
    assert [(c.sysid, c.firmware, c.home, c.fly, c.speedup) for c in configs] == [
        (5, Firmware.PX4, (LAT, LON, 584.0), True, 12.0), (6, Firmware.ARDUPILOT, (LAT, LON, 584.0), True, 12.0)]
