"""Heights in the mission's own frame: a relative-altitude mission is judged above the vehicle's home.

Real MAVLink messages (framed and parsed by pymavlink) go through the vehicle's
reader thread, as the link delivers them: a vehicle whose home is 20 m above
the plan's reports an AMSL altitude 20 m higher for the same height above its
home; its position in the plan's frame is the same as a vehicle at the plan's home.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from mavplan.fly.ardupilot import ArduPilot
from mavplan.fly.vehicle import RELATIVE_FRAMES, Vehicle, relative_heights
from mavplan.geodesy import enu_to_geodetic
from mavplan.link.connection import mavlink

from .wire import QueueLink, parsed, wait_for


def _position_of(uav, origin, *, home_alt_m: float, height_above_home_m: float) -> np.ndarray:
    """The ENU position the vehicle reads from one GLOBAL_POSITION_INT over the plan's hold centre."""
    link = QueueLink()
    v = Vehicle(uav, link, ArduPilot(), origin, sysid=1, compid=1)
    lat, lon, _ = enu_to_geodetic(*uav.mission.release.hold_centre_enu, origin)
    try:
        link.q.put(parsed(mavlink.MAVLink_gps_raw_int_message(0, 6, 0, 0, 0, 121, 200, 0, 0, 10)))
        link.q.put(parsed(mavlink.MAVLink_global_position_int_message(
            5000, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
            int(round((home_alt_m + height_above_home_m) * 1000)), int(round(height_above_home_m * 1000)), 0, 0, 0, 0)))
        wait_for(lambda: v.telemetry.enu is not None, "read the position")
    finally:
        v.close()
    assert v.telemetry.enu is not None
    return v.telemetry.enu


def test_a_home_20_m_above_the_plans_puts_the_vehicle_where_its_mission_says(fleet):
    uav = fleet.uavs[0]
    plan_alt = uav.mission.plan.home_lat_lon_alt[2]
    hold = uav.mission.release.hold_centre_enu
    height = 120.0
    at_plan = _position_of(uav, fleet.origin, home_alt_m=plan_alt, height_above_home_m=height)
    higher = _position_of(uav, fleet.origin, home_alt_m=plan_alt + 20.0, height_above_home_m=height)
    assert higher == pytest.approx(at_plan, abs=0.01)  # the same place in the mission's frame
    assert at_plan[:2] == pytest.approx(hold[:2], abs=0.05)
    # the plan's home height + 120 m, up to the earth's curvature between home and hold (d^2 / 2R, < 0.3 m)
    assert at_plan[2] == pytest.approx(uav.home_enu[2] + height, abs=0.3)


def test_a_mission_in_an_absolute_frame_keeps_the_reported_altitude(fleet):
    uav = copy.deepcopy(fleet.uavs[0])
    uav.mission.plan.mission = [replace(it, frame=mavlink.MAV_FRAME_GLOBAL_INT) if it.frame in RELATIVE_FRAMES else it
                                for it in uav.mission.plan.mission]
    assert relative_heights(fleet.uavs[0].mission) and not relative_heights(uav.mission)
    plan_alt = uav.mission.plan.home_lat_lon_alt[2]
    at_plan = _position_of(uav, fleet.origin, home_alt_m=plan_alt, height_above_home_m=120.0)
    higher = _position_of(uav, fleet.origin, home_alt_m=plan_alt + 20.0, height_above_home_m=120.0)
    assert higher[2] - at_plan[2] == pytest.approx(20.0, abs=0.01)
