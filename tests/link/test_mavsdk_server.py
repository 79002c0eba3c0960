"""Our client against MAVSDK as an independent peer (MAVLINK.md 7.3).

MAVSDK's ``MissionRawServer`` plays the vehicle (heartbeat autopilot
MAV_AUTOPILOT_GENERIC): our client uploads to it, and MAVSDK itself says what
arrived, twice over: the server's incoming-mission callback, and a separate
MAVSDK ground station (``MissionRaw``) downloading from the same server.
"""

from __future__ import annotations

import math
import queue
import socket

import pytest

# A dependency (pyproject.toml), imported plainly: a broken install must fail here, not skip the peer tests.
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw  # noqa: E402
from mavsdk.plugins.mission_raw_server.mission_raw_server import MissionRawServer  # noqa: E402

from mavplan.link.client import Link, MissionClient, Timing
from mavplan.link.connection import mavlink
from mavplan.mission.items import Firmware, MissionItem, MissionType, VehiclePlan

TIMING = Timing(ack_timeout=0.5, item_timeout=0.1, retries=5, heartbeat_timeout=5.0)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MavsdkVehicle:
    """A MAVSDK autopilot with a MissionRawServer listening on a loopback UDP port."""

    def __init__(self):
        self.port = free_udp_port()
        self.sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
        self.sdk.add_any_connection(f"udpin://127.0.0.1:{self.port}")
        self.server = MissionRawServer(self.sdk.server_component())
        self.incoming: queue.Queue = queue.Queue()
        self.server.subscribe_incoming_mission(lambda result, plan, _ud: self.incoming.put((result, plan)))


@pytest.fixture(scope="module")
def vehicle():
    peer = MavsdkVehicle()
    yield peer
    peer.sdk.destroy()


@pytest.fixture(scope="module")
def client(vehicle):
    link = Link(f"udpout:127.0.0.1:{vehicle.port}")
    yield MissionClient(link, timing=TIMING)
    link.close()


@pytest.fixture(scope="module")
def mavsdk_gcs(vehicle, client):
    client.wait_heartbeat()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(f"udpout://127.0.0.1:{vehicle.port}")
    system = sdk.first_autopilot(10.0)
    assert system is not None, "MAVSDK ground station did not discover the MAVSDK vehicle"
    raw = MissionRaw(system)
    yield raw  # sdk and system stay referenced until here: MAVSDK destroys plugins with their owner
    del raw, system
    sdk.destroy()


def mission(n: int, alt: float) -> list[MissionItem]:
    items = [
        MissionItem(seq=i, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                    current=int(i == 0), param2=25.0, param4=math.nan,
                    x=-353600000 + 1234 * i, y=1491600000 - 987 * i, z=alt + 0.25 * i)
        for i in range(n)
    ]
    items.append(MissionItem(seq=n, frame=mavlink.MAV_FRAME_MISSION, command=mavlink.MAV_CMD_DO_CHANGE_SPEED,
                             param1=0, param2=17.5, param3=-1))
    return items


def fence() -> list[MissionItem]:
    return [MissionItem(seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                        param1=45.0, x=-353610000, y=1491610000, mission_type=MissionType.FENCE)]


def rally() -> list[MissionItem]:
    return [MissionItem(seq=0, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, command=mavlink.MAV_CMD_NAV_RALLY_POINT,
                        x=-353620000, y=1491620000, z=70.0, mission_type=MissionType.RALLY)]


def as_tuple(item) -> tuple:
    """The wire fields of a mavplan or MAVSDK mission item, NaN made comparable."""
    fields = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z")
    out = []
    for name in fields:
        value = getattr(item, name)
        if isinstance(value, float):
            value = "nan" if math.isnan(value) else round(value, 3)
        out.append(value)
    return tuple(out)


def test_mavsdk_server_heartbeat_is_a_generic_autopilot(client):
    info = client.wait_heartbeat()
    assert info.autopilot == mavlink.MAV_AUTOPILOT_GENERIC and info.system_id == 1


def test_mavsdk_server_receives_exactly_the_mission_we_uploaded(vehicle, client):
    while not vehicle.incoming.empty():
        vehicle.incoming.get_nowait()
    plan = VehiclePlan("uav1", Firmware.PX4, mission(120, alt=110.0), fence(), rally())
    result = client.upload_plan(plan)
    assert result.verified, result.error
    assert result.autopilot == "MAV_AUTOPILOT_GENERIC"
    mavsdk_result, incoming = vehicle.incoming.get(timeout=5)
    assert mavsdk_result.name == "SUCCESS"
    assert [as_tuple(i) for i in incoming.mission_items] == [as_tuple(i) for i in plan.mission]


def test_a_mavsdk_ground_station_downloads_what_our_client_uploaded(client, mavsdk_gcs):
    plan = VehiclePlan("uav1", Firmware.ARDUPILOT, mission(40, alt=150.0), fence(), rally())
    # A generic autopilot takes the mission as the plan has it, whichever firmware it was built for.
    result = client.upload_plan(plan)
    assert result.verified, result.error
    assert [as_tuple(i) for i in mavsdk_gcs.download_mission()] == [as_tuple(i) for i in plan.mission]
    assert [as_tuple(i) for i in mavsdk_gcs.download_geofence()] == [as_tuple(i) for i in plan.fence]
    assert [as_tuple(i) for i in mavsdk_gcs.download_rallypoints()] == [as_tuple(i) for i in plan.rally]


def test_our_client_downloads_what_a_mavsdk_ground_station_uploaded(client, mavsdk_gcs):
    from mavsdk.plugins.mission_raw.mission_raw import MissionItem as MavsdkItem

    theirs = [
        MavsdkItem(seq=i, frame=6, command=16, current=int(i == 0), autocontinue=1, param1=0, param2=10.0,
                   param3=0, param4=0, x=-353000000 + 10 * i, y=1490000000 + 20 * i, z=90.0 + i, mission_type=0)
        for i in range(25)
    ]
    mavsdk_gcs.upload_mission(theirs)
    ours = client.download(MissionType.MISSION)
    assert [as_tuple(i) for i in ours] == [as_tuple(i) for i in theirs]


def test_clear_and_set_current_on_the_mavsdk_server(client):
    client.upload(mission(5, alt=100.0))
    client.set_current(2)  # confirmed by MISSION_CURRENT(2), else it raises
    assert client.set_current_via == "MISSION_SET_CURRENT"  # MAVSDK 4.1's server ignores DO_SET_MISSION_CURRENT
    client.clear(MissionType.MISSION)
    assert client.download(MissionType.MISSION) == []
