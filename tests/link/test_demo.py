"""The quick-start's last step: a mock vehicle per plan on loopback, upload, verify (mavplan.link.demo)."""

from __future__ import annotations

import io

from rich.console import Console
from test_upload import plan  # noqa: E402  (tests/link is on sys.path under pytest's rootdir-less import mode)

from mavplan.link.demo import upload_to_mock_fleet
from mavplan.link.upload import require_verified
from mavplan.mission.items import Firmware


def test_each_plan_gets_its_own_mock_vehicle_of_its_firmware_and_is_verified():
    plans = [plan("uav1", Firmware.ARDUPILOT, 6, alt=100), plan("uav2", Firmware.PX4, 9, alt=150)]
    out = io.StringIO()
    results = upload_to_mock_fleet(plans, console=Console(file=out, width=120, color_system=None))
    assert [r.vehicle for r in results] == ["uav1", "uav2"]
    assert all(r.verified for r in results), [r.error for r in results]
    assert [r.system_id for r in results] == [1, 2]
    assert [r.autopilot for r in results] == ["MAV_AUTOPILOT_ARDUPILOTMEGA", "MAV_AUTOPILOT_PX4"]
    assert "mock vehicle uav1: sysid 1, ardupilot" in out.getvalue() and "mock vehicle uav2: sysid 2, px4" in out.getvalue()
    require_verified(results)

