"""The mock vehicle's ground-station failsafe: what ArduPlane and PX4 do when the ground link goes quiet.

Modelled from the firmware source (see :mod:`mavplan.fly.link_loss` for the
reading): ArduPlane raises its long failsafe after ``FS_LONG_TIMEOUT`` sim
seconds without a ground-station heartbeat when ``FS_GCS_ENABL`` is non-zero
(3: only in AUTO) and, in AUTO, switches per ``FS_LONG_ACTN`` (0 and 4 keep the
mission, 1 RTL, 2 glide, modelled as RTL); PX4 after ``COM_DL_LOSS_T`` per
``NAV_DLL_ACT`` (1 Hold, 2 Return, 3 Land, 5/6 modelled as Land) unless
``COM_DLL_EXCEPT`` bit 0 exempts mission mode.  Only once airborne and armed,
and only after a ground station was heard once (as both firmwares do); any
message from system 255 counts as hearing it (ArduPilot's SYSID_MYGCS).
"""

from __future__ import annotations

from dataclasses import dataclass

from mavplan.link.mock_vehicle.params import Params
from mavplan.mission.items import Firmware


@dataclass(frozen=True)
class FailsafeAction:
    """The behaviour to switch to ("RTL", "LOITER", "LAND") and the STATUSTEXT the firmware sends."""

    behaviour: str
    text: str


def link_loss_action(firmware: Firmware, params: Params, in_mission: bool, silent_s: float) -> FailsafeAction | None:
    """The failsafe due after ``silent_s`` sim seconds without a ground station, or None (none, or not yet)."""
    if firmware is Firmware.ARDUPILOT:
        enable = int(params["FS_GCS_ENABL"])
        if enable == 0 or (enable == 3 and not in_mission) or silent_s <= params["FS_LONG_TIMEOUT"]:
            return None
        action = int(params["FS_LONG_ACTN"])
        if in_mission and action in (0, 4):
            return None
        return FailsafeAction("RTL", "GCS Failsafe On: switched to RTL")
    action = int(params["NAV_DLL_ACT"])
    if action == 0 or silent_s <= params["COM_DL_LOSS_T"]:
        return None
    if in_mission and int(params["COM_DLL_EXCEPT"]) & 1:
        return None
    behaviour = {1: "LOITER", 2: "RTL"}.get(action, "LAND")
    return FailsafeAction(behaviour, "Failsafe activated: no connection to ground station")
