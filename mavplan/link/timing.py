"""The mission protocol's timeouts and retry counts (QGC's defaults, MAVLINK.md 1.5)."""

from __future__ import annotations

from dataclasses import dataclass

from mavplan.link.connection import mavlink


@dataclass(frozen=True)
class Timing:
    """Timeouts (s) and retry counts of the protocol; defaults are QGC's (MAVLINK.md 1.5).

    ``ack_timeout`` bounds each wait for a reply to MISSION_COUNT, REQUEST_LIST,
    CLEAR_ALL, SET_CURRENT and the final ack; ``item_timeout`` is the download
    re-request period; ``retries`` is how often a lost message is re-sent;
    ``vehicle_timeout`` (None: the firmware's own, 8 s ArduPilot / 5 s PX4)
    is how long an upload waits for the vehicle's next request before giving up;
    ``boot_timeout`` is how long an upload refused by a vehicle that is still
    booting waits for it to finish (ArduPlane SITL takes 2-3 s at 1x).
    """

    ack_timeout: float = 1.5
    item_timeout: float = 0.25
    retries: int = 5
    vehicle_timeout: float | None = None
    heartbeat_timeout: float = 5.0
    boot_timeout: float = 60.0

    def upload_silence(self, autopilot: int | None) -> float:
        if self.vehicle_timeout is not None:
            return self.vehicle_timeout
        if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return 8.0
        return 5.0


#: The defaults, shared (Timing is frozen) by every client built without its own.
DEFAULT_TIMING = Timing()
