"""One typed model of MAVLink's MISSION_ITEM_INT, and a UAV's plan of three lists.

Commands, frames and mission types are MAVLink's enum names
(``mavlink.MAV_CMD_NAV_WAYPOINT``..., from :mod:`mavplan.mission.mavlink_ids`,
checked against pymavlink's generated enums), never bare numbers, so a reader
can look each one up in common.xml.

Conventions (MAVLink common.xml, MISSION_ITEM_INT):

* ``x``/``y`` are latitude/longitude in degrees x 1e7 (int32) for global frames,
  and 0 for ``MAV_FRAME_MISSION`` items (non-positional commands);
* ``z`` is altitude in metres (relative to home for the ``RELATIVE_ALT`` frames);
* ``param1..param4`` are floats, NaN where a firmware reads "unset".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum, StrEnum

from mavplan.mission import mavlink_ids as mavlink


class Firmware(StrEnum):
    """The autopilot families mavplan builds missions for."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"

    @property
    def mav_autopilot(self) -> int:
        """The HEARTBEAT ``autopilot`` value of this firmware (MAV_AUTOPILOT)."""
        return {
            Firmware.ARDUPILOT: mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            Firmware.PX4: mavlink.MAV_AUTOPILOT_PX4,
        }[self]

    @property
    def home_at_seq0(self) -> bool:
        """ArduPilot keeps home as mission item 0; PX4 does not store home in the mission."""
        return self is Firmware.ARDUPILOT


class MissionType(int, Enum):
    """MAV_MISSION_TYPE: which of the vehicle's three plans an item belongs to."""

    MISSION = mavlink.MAV_MISSION_TYPE_MISSION
    FENCE = mavlink.MAV_MISSION_TYPE_FENCE
    RALLY = mavlink.MAV_MISSION_TYPE_RALLY


#: Frames whose x/y are latitude/longitude (degE7 in MISSION_ITEM_INT).
GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)


def deg_to_e7(degrees: float) -> int:
    """Degrees -> int32 degE7, rounded to nearest (float64 until here: float32 loses ~1 m)."""
    return int(round(degrees * 1e7))


def e7_to_deg(value: int) -> float:
    """int32 degE7 -> degrees."""
    return value / 1e7


@dataclass(frozen=True)
class MissionItem:
    """A MISSION_ITEM_INT as it travels on the wire (target ids aside)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MissionType.MISSION

    @property
    def lat_deg(self) -> float:
        return e7_to_deg(self.x)

    @property
    def lon_deg(self) -> float:
        return e7_to_deg(self.y)

    @property
    def is_global(self) -> bool:
        """True when x/y hold a latitude/longitude."""
        return self.frame in GLOBAL_FRAMES

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    def with_seq(self, seq: int) -> MissionItem:
        return replace(self, seq=seq)

    def command_name(self) -> str:
        """``MAV_CMD_NAV_WAYPOINT`` etc., for messages and reports."""
        return mavlink.enum_entry_name("MAV_CMD", self.command) or f"MAV_CMD({self.command})"

    def frame_name(self) -> str:
        return mavlink.enum_entry_name("MAV_FRAME", self.frame) or f"MAV_FRAME({self.frame})"

    def same_as(self, other: MissionItem, *, param_rel: float = 1e-6, z_abs: float = 0.01) -> bool:
        """Whether ``other`` is this item up to storage rounding (NaN equals NaN)."""
        return not self.differences(other, param_rel=param_rel, z_abs=z_abs)

    def differences(
        self, other: MissionItem, *, param_rel: float = 1e-6, z_abs: float = 0.01
    ) -> list[str]:
        """Field-by-field differences beyond tolerance, as readable strings."""
        out: list[str] = []
        for name in ("seq", "frame", "command", "x", "y", "mission_type"):
            a, b = getattr(self, name), getattr(other, name)
            if a != b:
                out.append(f"{name} {a} != {b}")
        for name in ("param1", "param2", "param3", "param4"):
            a, b = getattr(self, name), getattr(other, name)
            if math.isnan(a) and math.isnan(b):
                continue
            if math.isnan(a) != math.isnan(b) or abs(a - b) > param_rel * max(1.0, abs(a)):
                out.append(f"{name} {a} != {b}")
        if abs(self.z - other.z) > z_abs:
            out.append(f"z {self.z} != {other.z}")
        return out


@dataclass
class VehiclePlan:
    """What one UAV carries: its mission, fence and rally items, for one firmware.

    ``mission`` is numbered from seq 0 as the firmware stores it: on ArduPilot
    item 0 is home.  ``fence`` and ``rally`` are numbered from 0 each.
    """

    name: str
    firmware: Firmware
    mission: list[MissionItem] = field(default_factory=list)
    fence: list[MissionItem] = field(default_factory=list)
    rally: list[MissionItem] = field(default_factory=list)
    home_lat_lon_alt: tuple[float, float, float] | None = None  # degrees, degrees, m AMSL
    notes: list[str] = field(default_factory=list)

    def items_of(self, mission_type: MissionType) -> list[MissionItem]:
        return {
            MissionType.MISSION: self.mission,
            MissionType.FENCE: self.fence,
            MissionType.RALLY: self.rally,
        }[MissionType(mission_type)]
