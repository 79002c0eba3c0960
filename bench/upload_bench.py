"""Upload-and-verify time of a 500-item mission over loopback UDP: mavplan's client vs MAVSDK's MissionRaw.

Both ground stations talk to the same kind of vehicle in the same run: our
mock vehicle (PX4 and ArduPilot conventions; no faults) and, as an
independent vehicle, MAVSDK's MissionRawServer.  "Verify" means: upload, then
download the mission and compare it item by item with what was sent.

Run by hand:  python bench/upload_bench.py [--items 500] [--repeats 5]
It prints one line per (vehicle, client) with the median and best seconds.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mavplan.link.client import Link, MissionClient, compare_plans  # noqa: E402  (first: MAVLink 2)
from mavplan.link.connection import mavlink  # noqa: E402
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig  # noqa: E402
from mavplan.mission.items import Firmware, MissionItem, MissionType  # noqa: E402


def mission(n: int, firmware: Firmware | None) -> list[MissionItem]:
    """``n`` items: (ArduPilot home,) takeoff, waypoints; exactly one ``current``."""
    C = mavlink
    items: list[MissionItem] = []
    if firmware is Firmware.ARDUPILOT:
        items.append(MissionItem(seq=0, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_WAYPOINT,
                                 x=-353632610, y=1491652300, z=584.0))
    items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_TAKEOFF,
                             param1=15.0, x=-353632610, y=1491652300, z=60.0))
    while len(items) < n:
        i = len(items)
        items.append(MissionItem(seq=i, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_WAYPOINT,
                                 x=-353600000 + 700 * i, y=1491600000 + 300 * (i % 50), z=100.0 + 0.25 * (i % 80)))
    items[0] = MissionItem(**{**items[0].__dict__, "current": 1})
    return items


def ours(url: str, items: list[MissionItem], repeats: int) -> list[float]:
    """mavplan's MissionClient: upload, download, compare."""
    times = []
    with Link(url) as link:
        client = MissionClient(link)
        vehicle = client.wait_heartbeat()
        for _ in range(repeats):
            started = time.perf_counter()
            client.upload(items, MissionType.MISSION)
            back = client.download(MissionType.MISSION)
            problems = compare_plans(items, back, vehicle.autopilot)
            times.append(time.perf_counter() - started)
            if problems:
                raise SystemExit(f"our read-back differs: {problems[:3]}")
    return times


def theirs(url: str, items: list[MissionItem], repeats: int) -> list[float]:
    """MAVSDK's MissionRaw client: upload_mission, download_mission, compare."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw.mission_raw import MissionItem as RawItem
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(url.replace("udpout:", "udpout://"))
    system = sdk.first_autopilot(10.0)
    if system is None:
        raise SystemExit(f"MAVSDK found no autopilot at {url}")
    raw = MissionRaw(system)
    wire = [RawItem(seq=i.seq, frame=i.frame, command=i.command, current=i.current, autocontinue=i.autocontinue,
                    param1=i.param1, param2=i.param2, param3=i.param3, param4=i.param4, x=i.x, y=i.y, z=i.z,
                    mission_type=0) for i in items]
    times = []
    try:
        for _ in range(repeats):
            started = time.perf_counter()
            raw.upload_mission(wire)
            back = raw.download_mission()
            times.append(time.perf_counter() - started)
            got = [MissionItem(seq=b.seq, frame=b.frame, command=b.command, current=b.current,
                               autocontinue=b.autocontinue, param1=b.param1, param2=b.param2, param3=b.param3,
                               param4=b.param4, x=b.x, y=b.y, z=b.z) for b in back]
            autopilot = system_autopilot(url)
            problems = compare_plans(items, got, autopilot)
            if problems:
                raise SystemExit(f"MAVSDK read-back differs: {problems[:3]}")
    finally:
        del raw, system
        sdk.destroy()
    return times


_AUTOPILOT_OF_URL: dict[str, int] = {}


def system_autopilot(url: str) -> int:
    return _AUTOPILOT_OF_URL[url]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def report(vehicle: str, client: str, n: int, times: list[float]) -> None:
    print(f"{vehicle:<24} {client:<22} {n:>5} items  median {statistics.median(times):7.3f} s  "
          f"best {min(times):7.3f} s  ({len(times)} runs)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--items", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"upload + download + compare, {args.items} items, loopback UDP, no faults")

    for firmware in (Firmware.PX4, Firmware.ARDUPILOT):
        items = mission(args.items, firmware)
        # Default vehicle timing: PX4 re-requests after 250 ms, ArduPilot after 1 s (not hit without loss).
        with MockFleet([MockVehicleConfig(sysid=1, firmware=firmware)]) as fleet:
            url = fleet.urls[0]
            _AUTOPILOT_OF_URL[url] = firmware.mav_autopilot
            report(f"mock {firmware.value}", "mavplan MissionClient", len(items), ours(url, items, args.repeats))
            report(f"mock {firmware.value}", "MAVSDK MissionRaw", len(items), theirs(url, items, args.repeats))

    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw_server.mission_raw_server import MissionRawServer

    port = free_udp_port()
    server_sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    server_sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    server = MissionRawServer(server_sdk.server_component())
    url = f"udpout:127.0.0.1:{port}"
    _AUTOPILOT_OF_URL[url] = mavlink.MAV_AUTOPILOT_GENERIC
    items = mission(args.items, None)
    report("MAVSDK MissionRawServer", "mavplan MissionClient", len(items), ours(url, items, args.repeats))
    report("MAVSDK MissionRawServer", "MAVSDK MissionRaw", len(items), theirs(url, items, args.repeats))
    del server
    server_sdk.destroy()


if __name__ == "__main__":
    main()
