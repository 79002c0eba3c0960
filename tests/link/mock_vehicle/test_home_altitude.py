"""The home altitude a mock vehicle has: PX4 SIH's SIH_LOC_H0, and a GPS altitude error (--gps-alt-offset).

Over a real UDP link: what a ground station reads in HOME_POSITION,
GLOBAL_POSITION_INT (alt AMSL against relative_alt) and, on ArduPilot,
mission item 0 (home).
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from mavplan.link.connection import mavlink, open_connection
from mavplan.link.mock_vehicle import (
    PX4_SIH_HOME_ALT,
    MockFleet,
    MockVehicleConfig,
    configs_for_plans,
)
from mavplan.mission.items import Firmware, VehiclePlan

C = mavlink
PLAN_HOME = (-35.363261, 149.165230, 584.0)


def _read_home(url: str, sysid: int) -> tuple[float, float]:
    """(HOME_POSITION altitude, GLOBAL_POSITION_INT alt - relative_alt), m, from a fresh connection."""
    conn = open_connection(url)
    try:
        home_alt = position_ref = None
        deadline = time.monotonic() + 30.0
        while (home_alt is None or position_ref is None) and time.monotonic() < deadline:
            conn.mav.heartbeat_send(C.MAV_TYPE_GCS, C.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            conn.mav.command_long_send(sysid, 1, C.MAV_CMD_REQUEST_MESSAGE, 0, C.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
            msg = conn.recv_match(type=["HOME_POSITION", "GLOBAL_POSITION_INT"], blocking=True, timeout=0.5)
            if msg is None:
                continue
            if msg.get_type() == "HOME_POSITION":
                home_alt = msg.altitude / 1000.0
            elif msg.lat != 0:
                position_ref = (msg.alt - msg.relative_alt) / 1000.0
        assert home_alt is not None and position_ref is not None, "no HOME_POSITION / GLOBAL_POSITION_INT within 30 s"
        return home_alt, position_ref
    finally:
        conn.close()


@pytest.mark.parametrize("firmware", [Firmware.ARDUPILOT, Firmware.PX4])
def test_a_gps_altitude_error_moves_the_vehicles_home_and_every_altitude_it_reports(firmware):
    cfg = MockVehicleConfig(sysid=1, firmware=firmware, fly=True, speedup=20.0, home=PLAN_HOME, gps_alt_offset_m=11.6)
    with MockFleet([cfg]) as fleet:
        home_alt, reference = _read_home(fleet.urls[0], 1)
        items = fleet.vehicles[0].items()
    assert home_alt == pytest.approx(595.6, abs=0.01) and reference == pytest.approx(595.6, abs=0.01)
    if firmware is Firmware.ARDUPILOT:
        assert items[0].z == pytest.approx(595.6, abs=0.01)  # mission item 0 reads back as the vehicle's home


def test_px4_sih_home_is_at_its_sih_loc_h0_whatever_the_plan_says():
    plan = VehiclePlan(name="uav1", firmware=Firmware.PX4, home_lat_lon_alt=PLAN_HOME)
    configs = configs_for_plans([plan], speedup=20.0, px4_home_alt=PX4_SIH_HOME_ALT)
    assert configs[0].vehicle_home == (PLAN_HOME[0], PLAN_HOME[1], 0.0)
    with MockFleet(configs) as fleet:
        home_alt, reference = _read_home(fleet.urls[0], 1)
        reported = fleet.vehicles[0]
    assert home_alt == pytest.approx(0.0, abs=0.01) and reference == pytest.approx(0.0, abs=0.01)
    assert reported.home[2] == pytest.approx(0.0)
    # without SIH_LOC_H0 the vehicle is set up at the plan's home (as a simulator started with PX4_HOME_ALT)
    assert configs_for_plans([plan])[0].vehicle_home == PLAN_HOME
    # ArduPilot has no SIH: the option leaves it alone
    ap = VehiclePlan(name="uav2", firmware=Firmware.ARDUPILOT, home_lat_lon_alt=PLAN_HOME)
    assert configs_for_plans([ap], px4_home_alt=0.0)[0].vehicle_home == PLAN_HOME


def test_mock_vehicle_command_line_takes_a_gps_altitude_offset_and_refuses_a_bad_one():
    ok = subprocess.run([sys.executable, "-m", "mavplan", "mock-vehicle", "--fly", "--gps-alt-offset", "-20.4",
                         "--duration", "0.5"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    bad = subprocess.run([sys.executable, "-m", "mavplan", "mock-vehicle", "--gps-alt-offset", "nan", "--duration", "0.5"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--gps-alt-offset" in bad.stderr + bad.stdout and "Traceback" not in bad.stderr
