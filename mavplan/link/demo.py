"""The quick-start demo's last step: one mock vehicle per UAV on loopback, upload, verify.

This is the same code path a real vehicle gets (``upload_plans`` over a real
UDP socket and MAVLink 2 framing); only the far end is our mock vehicle
instead of an autopilot.  After the client's own read-back, the vehicle side
is asked what it really stored, as a second, independent confirmation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from rich.console import Console

from mavplan.link.client import UploadResult, compare_plans
from mavplan.link.mock_vehicle import SITL_HOME, MockFleet, MockVehicleConfig
from mavplan.link.upload import Target, upload_plans
from mavplan.mission.items import MissionType, VehiclePlan


def upload_to_mock_fleet(
    plans: Sequence[VehiclePlan], *, console: Console | None = None, signing_key: bytes | None = None
) -> list[UploadResult]:
    """Start a mock vehicle per plan (sysid 1, 2, ... of the plan's firmware), upload every plan, verify."""
    console = console or Console()
    configs = [
        MockVehicleConfig(
            sysid=i + 1,
            firmware=plan.firmware,
            home=plan.home_lat_lon_alt or SITL_HOME,
            signing_key=signing_key,
        )
        for i, plan in enumerate(plans)
    ]
    with MockFleet(configs) as fleet:
        for cfg, url, plan in zip(configs, fleet.urls, plans):
            console.print(f"  mock vehicle {plan.name}: sysid {cfg.sysid}, {cfg.firmware.value}, at {url}")
        targets = [Target(url=url, system_id=cfg.sysid) for cfg, url in zip(configs, fleet.urls)]
        results = upload_plans(plans, targets, signing_key=signing_key, console=console, progress=True)
        for result, plan, vehicle in zip(results, plans, fleet.vehicles):
            # Compared with what the vehicle stores, not with what came back over the link.
            problems = [
                f"{t.name.lower()} {problem}"
                for t in MissionType
                for problem in compare_plans(
                    [replace(i, mission_type=int(t)) for i in plan.items_of(t)], vehicle.items(t), plan.firmware.mav_autopilot
                )
            ]
            if result.verified and problems:
                result.verified = False
                result.error = "the vehicle stores something else: " + "; ".join(problems[:3])
    return results
