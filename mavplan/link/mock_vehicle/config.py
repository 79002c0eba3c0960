"""What one mock vehicle is (``MockVehicleConfig``), its link modes, and its transfer records."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

from mavplan.link.connection import mavlink  # first: forces MAVLink 2
from mavplan.link.mock_vehicle.faults import LinkFaults, Rejection
from mavplan.link.mock_vehicle.flight import Wind
from mavplan.mission.items import Firmware, VehiclePlan

#: ArduPlane SITL's default home (CMAC, Canberra): lat, lon in degrees, altitude in m AMSL.
SITL_HOME: tuple[float, float, float] = (-35.363261, 149.165230, 584.0)

#: PX4 SITL's SIH airframe's home altitude, m AMSL (SIH_LOC_H0 0 unless PX4_HOME_ALT is set; shared/sitl notes).
PX4_SIH_HOME_ALT = 0.0

#: Component id the mock speaks from (MAV_COMP_ID_AUTOPILOT1).
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1


class LinkMode(StrEnum):
    """Who sends first: the vehicle listens (``listen``) or sends to a listening GCS (``connect``)."""

    LISTEN = "listen"
    CONNECT = "connect"


class Transport(StrEnum):
    UDP = "udp"
    TCP = "tcp"



@dataclass(frozen=True)
class MockVehicleConfig:
    """One mock vehicle.  Defaults: ArduPilot, sysid 1, listening on a free UDP port of 127.0.0.1."""

    sysid: int = 1
    firmware: Firmware = Firmware.ARDUPILOT
    port: int = 0
    host: str = "127.0.0.1"
    mode: LinkMode = LinkMode.LISTEN
    transport: Transport = Transport.UDP
    home: tuple[float, float, float] = SITL_HOME  # degrees, degrees, m AMSL: where the plan puts home
    gps_alt_offset_m: float = 0.0  # GPS altitude error: the vehicle's home (and every AMSL altitude) is N m above `home`
    max_items: int | None = None  # None: 700 (ArduPilot), 65534 (PX4 SITL)
    signing_key: bytes | None = None
    faults_in: LinkFaults = LinkFaults()  # GCS -> vehicle
    faults_out: LinkFaults = LinkFaults()  # vehicle -> GCS
    seed: int = 0
    reject: Rejection | None = None
    reboot_at: int | None = None  # reboot when this upload item seq arrives (once)
    reboot_s: float = 2.0  # silence after a reboot, seconds
    silent: bool = False  # heartbeats only, never answers
    heartbeat_interval_s: float = 1.0
    mission_current_interval_s: float = 1.0
    retry_s: float | None = None  # item re-request interval; None: 1.0 (AP), 0.25 (PX4)
    timeout_s: float | None = None  # upload abandoned after this silence; None: 8.0 (AP), 5.0 (PX4)
    check_coordinates: bool = True  # PX4: report lat/lon out of range at upload (see module doc)
    # Flight (autopilot.py, flight.py): off by default, so a mock without it is only a mission store.
    fly: bool = False  # fly the mission with the kinematic model; telemetry, modes, arming, params
    speedup: float = 1.0  # sim seconds per wall second, from this vehicle's boot
    wind: Wind | None = None  # steady wind + turbulence (ArduPilot: also SIM_WIND_* parameters)
    heading_deg: float = 353.0  # heading on the ground at boot (ArduPlane SITL's default runway)
    arm_delay_s: float | None = None  # sim s before arming is accepted; None: 23 (ArduPilot SITL), 4.6 (PX4)
    boot_offset_s: float = 0.0  # sim s already on the boot clock at start (vehicles booted at other times)
    params: Mapping[str, float] = field(default_factory=dict)  # parameter overrides (names in params.py)
    max_stream_hz_wall: float = 50.0  # cap of each stream's rate in wall Hz (high speedups), 0: none
    #: an ArduPilot Lua script the vehicle runs (fly=True, ArduPilot; lupa): its directory is the vehicle's scripts/
    lua_script: str | None = None
    # MAVFTP and Lua scripting (ftp.py; ArduPilot): the SD card's APM/ directory (a board) or SITL's root
    sd_card: bool = False
    scripting: bool = True  # False: a firmware built without scripting (no SCR_* parameters)
    scripting_heap_max: int = 1_000_000  # bytes: a larger SCR_HEAP_SIZE fails at boot ("Unable to allocate ...")

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"sysid = {self.sysid!r}, expected 1..255")
        object.__setattr__(self, "firmware", Firmware(self.firmware))
        object.__setattr__(self, "mode", LinkMode(self.mode))
        object.__setattr__(self, "transport", Transport(self.transport))
        if self.mode is LinkMode.CONNECT and self.transport is Transport.TCP:
            raise ValueError("connect mode is UDP only (the vehicle sends to a GCS listening with udpin)")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError("signing_key must be 32 bytes")
        if not self.speedup > 0:
            raise ValueError(f"speedup = {self.speedup!r}, expected > 0")
        if self.lua_script is not None and (not self.fly or self.firmware is not Firmware.ARDUPILOT):
            raise ValueError("lua_script needs fly=True and firmware ArduPilot (PX4 has no Lua scripting)")
        if not math.isfinite(self.gps_alt_offset_m):
            raise ValueError(f"gps_alt_offset_m = {self.gps_alt_offset_m!r}, expected a finite number of metres")

    @property
    def vehicle_home(self) -> tuple[float, float, float]:
        """The home the vehicle itself has: lat, lon of ``home``; its altitude is PX4's SIH_LOC_H0 when
        ``params`` set it (PX4 SITL's SIH airframe: 0 m unless PX4_HOME_ALT says otherwise), else
        ``home``'s, plus ``gps_alt_offset_m``."""
        lat, lon, alt = self.home
        if self.firmware is Firmware.PX4 and "SIH_LOC_H0" in self.params:
            alt = float(self.params["SIH_LOC_H0"])
        return lat, lon, alt + self.gps_alt_offset_m

    @property
    def item_limit(self) -> int:
        if self.max_items is not None:
            return self.max_items
        return 700 if self.firmware is Firmware.ARDUPILOT else 65534

    @property
    def retry_interval_s(self) -> float:
        if self.retry_s is not None:
            return self.retry_s
        return 1.0 if self.firmware is Firmware.ARDUPILOT else 0.25

    @property
    def transfer_timeout_s(self) -> float:
        if self.timeout_s is not None:
            return self.timeout_s
        return 8.0 if self.firmware is Firmware.ARDUPILOT else 5.0


@dataclass(frozen=True)
class TransferRecord:
    """One finished mission-protocol operation, as the vehicle saw it.

    ``direction`` is ``upload``, ``download`` or ``clear``; ``result`` a
    MAV_MISSION_RESULT (for a download: the GCS's final ACK); ``partner`` the
    GCS (sysid, compid); times are ``time.monotonic()`` seconds.
    """

    sysid: int
    direction: str
    mission_type: int
    result: int
    count: int
    partner: tuple[int, int]
    started: float
    finished: float
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.result == mavlink.MAV_MISSION_ACCEPTED

    def __str__(self) -> str:
        kind = {0: "mission", 1: "fence", 2: "rally", 255: "all"}.get(self.mission_type, str(self.mission_type))
        text = (
            f"sysid {self.sysid}: {self.direction} {kind} {self.count} items "
            f"from {self.partner[0]}/{self.partner[1]}: {mission_result_name(self.result)} "
            f"in {self.finished - self.started:.3f} s"
        )
        return text + (f" ({self.detail})" if self.detail else "")


def mission_result_name(result: int) -> str:
    """``ACCEPTED``, ``NO_SPACE`` ... for a MAV_MISSION_RESULT value."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name.replace("MAV_MISSION_", "") if entry else str(result)


def parse_mission_result(text: str) -> int:
    """``NO_SPACE``, ``MAV_MISSION_NO_SPACE`` or ``4`` -> 4.  Raises ValueError otherwise."""
    text = text.strip().upper()
    results = {v: e.name for v, e in mavlink.enums["MAV_MISSION_RESULT"].items() if not e.name.endswith("ENUM_END")}
    if text.isdigit() and int(text) in results:
        return int(text)
    name = text if text.startswith("MAV_MISSION_") else "MAV_MISSION_" + text
    for value, known in results.items():
        if known == name:
            return value
    raise ValueError(text)


def configs_for_plans(
    plans: Sequence[VehiclePlan],
    *,
    fly: bool = True,
    speedup: float = 1.0,
    wind: Wind | None = None,
    host: str = "127.0.0.1",
    first_port: int = 0,
    first_sysid: int = 1,
    px4_home_alt: float | None = None,
    **options,
) -> list[MockVehicleConfig]:
    """One vehicle per plan: its firmware, its home (else SITL_HOME), sysid ``first_sysid + i``.

    ``first_port`` 0 lets the OS pick a free port per vehicle, else PORT, PORT+1, ...
    ``px4_home_alt`` (m AMSL): the PX4 vehicles' SIH_LOC_H0, e.g. :data:`PX4_SIH_HOME_ALT` for PX4 SITL's
    SIH airframe as it comes (None: at the plan's home altitude).  Further ``options`` go to every
    MockVehicleConfig (e.g. ``arm_delay_s``, ``params``, ``gps_alt_offset_m``).
    """
    out = []
    for i, plan in enumerate(plans):
        opts = dict(options)
        if px4_home_alt is not None and Firmware(plan.firmware) is Firmware.PX4:
            opts["params"] = {"SIH_LOC_H0": px4_home_alt, **dict(opts.get("params") or {})}
        out.append(MockVehicleConfig(
            sysid=first_sysid + i, firmware=plan.firmware, home=plan.home_lat_lon_alt or SITL_HOME,
            host=host, port=first_port + i if first_port else 0, fly=fly, speedup=speedup, wind=wind, **opts,
        ))
    return out
