"""An upload to a vehicle that is still booting waits for the boot, then verifies; a full vehicle still fails.

The peer is a small vehicle side of the mission protocol on a real UDP socket
(pymavlink framing), which behaves as ArduPlane SITL was measured to behave
while it boots: HEARTBEAT ``system_status`` MAV_STATE_CALIBRATING, and every
MISSION_COUNT answered MAV_MISSION_NO_SPACE, until it switches to STANDBY.
"""

from __future__ import annotations

import math
import threading
import time

import pytest

from mavplan.link.client import Link, MissionClient, Timing
from mavplan.link.connection import mavlink, open_connection
from mavplan.mission.items import Firmware, MissionItem, VehiclePlan

TIMING = Timing(ack_timeout=0.15, item_timeout=0.05, retries=3, vehicle_timeout=0.6, heartbeat_timeout=2.0, boot_timeout=5.0)


class BootingVehicle:
    """A PX4-like vehicle that boots for ``boot_s`` seconds (math.inf: forever) and stores ``capacity`` items."""

    def __init__(self, *, boot_s: float, capacity: int = 1000):
        self.conn = open_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
        self.capacity = capacity
        self.booted_at = time.monotonic() + boot_s
        self.plans: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.refused_while_booting = 0  # MISSION_COUNTs answered NO_SPACE before the boot ended
        self.refused_while_booted = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.conn.port.getsockname()[1]

    def booting(self) -> bool:
        return time.monotonic() < self.booted_at

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.conn.close()

    def _heartbeat(self) -> None:
        state = mavlink.MAV_STATE_CALIBRATING if self.booting() else mavlink.MAV_STATE_STANDBY
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_PX4, 0, 0, state)

    def _run(self) -> None:
        mav = self.conn.mav
        last_hb = 0.0
        upload: list | None = None  # [mission_type, count, items]
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_hb > 0.1:
                self._heartbeat()
                last_hb = now
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            kind, mt = msg.get_type(), getattr(msg, "mission_type", 0)
            if kind == "MISSION_COUNT":
                if self.booting() or msg.count > self.capacity:
                    if self.booting():
                        self.refused_while_booting += 1
                    else:
                        self.refused_while_booted += 1
                    mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_NO_SPACE, mt)
                elif msg.count == 0:
                    self.plans[mt] = []
                    mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_ACCEPTED, mt)
                else:
                    upload = [mt, msg.count, []]
                    mav.mission_request_int_send(255, 190, 0, mt)
            elif kind == "MISSION_ITEM_INT" and upload and mt == upload[0] and msg.seq == len(upload[2]):
                upload[2].append(MissionItem(
                    seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
                    autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2, param3=msg.param3,
                    param4=msg.param4, x=msg.x, y=msg.y, z=msg.z, mission_type=mt,
                ))
                if len(upload[2]) == upload[1]:
                    self.plans[mt], upload = upload[2], None
                    mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_ACCEPTED, mt)
                else:
                    mav.mission_request_int_send(255, 190, len(upload[2]), mt)
            elif kind == "MISSION_REQUEST_LIST":
                mav.mission_count_send(255, 190, len(self.plans[mt]), mt)
            elif kind == "MISSION_REQUEST_INT" and msg.seq < len(self.plans[mt]):
                it = self.plans[mt][msg.seq]
                mav.mission_item_int_send(255, 190, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                          it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mt)


@pytest.fixture
def vehicle_and_client():
    made: list[tuple[BootingVehicle, Link]] = []

    def make(**kwargs) -> tuple[BootingVehicle, MissionClient]:
        vehicle = BootingVehicle(**kwargs)
        link = Link(f"udpout:127.0.0.1:{vehicle.port}")
        made.append((vehicle, link))
        return vehicle, MissionClient(link, timing=TIMING)

    yield make
    for vehicle, link in made:
        link.close()
        vehicle.close()


def _plan(n: int) -> VehiclePlan:
    items = [
        MissionItem(seq=i, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                    current=int(i == 0), x=-353600000 + 1000 * i, y=1491600000 + 700 * i, z=100.0 + i)
        for i in range(n)
    ]
    return VehiclePlan("uav1", Firmware.PX4, items)


def test_upload_to_a_booting_vehicle_waits_says_so_and_verifies(vehicle_and_client):
    vehicle, client = vehicle_and_client(boot_s=0.8)
    said: list[str] = []
    client.on_note = said.append
    result = client.upload_plan(_plan(12))
    assert result.verified, result.error
    assert vehicle.refused_while_booting >= 1  # it really was refused first
    assert len(vehicle.plans[0]) == 12
    assert len(said) == 1 and said[0].startswith("vehicle still booting (MAV_STATE_CALIBRATING")
    assert "MAV_MISSION_NO_SPACE" in said[0] and "waiting up to 5 s" in said[0]
    assert any("still booting" in note and "until MAV_STATE_STANDBY" in note for note in result.notes)


def test_a_vehicle_that_is_full_fails_at_once_without_waiting(vehicle_and_client):
    vehicle, client = vehicle_and_client(boot_s=0.0, capacity=5)
    said: list[str] = []
    client.on_note = said.append
    result = client.upload_plan(_plan(12))
    assert not result.verified
    assert "MAV_MISSION_NO_SPACE" in (result.error or "")
    assert said == [] and not any("booting" in n for n in result.notes)
    assert vehicle.refused_while_booted == 2  # the count is sent twice (a refusal may be a late ack), no more


def test_a_vehicle_that_never_finishes_booting_fails_after_the_boot_timeout(vehicle_and_client):
    vehicle, client = vehicle_and_client(boot_s=math.inf)
    client.timing = Timing(**{**TIMING.__dict__, "boot_timeout": 0.5})
    result = client.upload_plan(_plan(3))
    assert not result.verified
    assert result.error == "vehicle still booting after 0.5 s (HEARTBEAT system_status MAV_STATE_CALIBRATING)"
    assert vehicle.plans[0] == []
