"""Names of MAVLink enum values in messages, and the errors a mission transfer raises."""

from __future__ import annotations

from mavplan.link.connection import mavlink
from mavplan.mission.items import MissionType


def result_name(code: int) -> str:
    """``MAV_MISSION_DENIED`` for 14, etc."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry else f"MAV_MISSION_RESULT({code})"


def autopilot_name(code: int) -> str:
    entry = mavlink.enums["MAV_AUTOPILOT"].get(code)
    return entry.name if entry else f"MAV_AUTOPILOT({code})"


def mission_type_name(mission_type: int) -> str:
    return MissionType(mission_type).name.lower()


class MissionError(Exception):
    """A mission transfer failed; ``result`` is the vehicle's MAV_MISSION_RESULT when it sent one."""

    def __init__(self, message: str, result: int | None = None):
        super().__init__(message)
        self.result = result


class MissionCancelled(MissionError):
    """The transfer was cancelled from our side (``MissionClient.cancel``)."""




class DownloadAborted(MissionError):
    """The vehicle ended a download with an error ack; the download may be started again."""
