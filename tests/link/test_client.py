"""MissionClient against real MAVLink peers on loopback UDP.

Two kinds of peer, both on real loopback sockets:

* a small scripted vehicle (pymavlink) whose one misbehaviour each test
  chooses: lost MISSION_COUNTs, duplicated requests, ArduPilot's spurious
  INVALID_SEQUENCE acks, error acks, silence, a lost final ack, ArduPilot's
  read-back normalisation, signing;
* the mock vehicle (mavplan.link.mock_vehicle), which emulates ArduPilot and
  PX4 as a whole: per-firmware upload/verify/download/clear/set-current,
  fence and rally, every rejection code, reboots, silence, signing, and a
  lossy link (loss, duplication, reordering both ways).

MAVSDK as a peer is in test_mavsdk_server.py.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from dataclasses import dataclass, field, replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavplan.link.client import (
    Link,
    MissionCancelled,
    MissionClient,
    MissionError,
    Timing,
    compare_plans,
    readback_differences,
)
from mavplan.link.connection import mavlink, open_connection
from mavplan.link.mock_vehicle import LinkFaults, LinkMode, MockFleet, MockVehicleConfig, Rejection
from mavplan.mission.items import Firmware, MissionItem, MissionType, VehiclePlan

FAST = Timing(ack_timeout=0.15, item_timeout=0.05, retries=3, vehicle_timeout=0.6, heartbeat_timeout=2.0)
KEY = bytes(range(32))


# --------------------------------------------------------------------------- a scripted vehicle


@dataclass
class Script:
    """How the scripted vehicle misbehaves."""

    ignore_counts: int = 0  # MISSION_COUNTs dropped before one is answered
    duplicate_requests: bool = False  # every request sent twice
    spurious_invalid_sequence_at: int | None = None  # ack INVALID_SEQUENCE after this item, keep going
    reject_at: int | None = None  # answer this item with an error ack
    reject_code: int = mavlink.MAV_MISSION_ERROR
    silent_after: int | None = None  # stop requesting after this item
    drop_final_ack: bool = False
    corrupt_readback_seq: int | None = None  # read back this item 1 m higher
    ardupilot_storage: bool = False  # seq 0 -> home, frame 6->3, 2->0, z in cm, autocontinue 1
    command_result: int | None = None  # answer every COMMAND_LONG with this MAV_RESULT (None: ignore commands)


@dataclass
class ScriptedVehicle:
    """A minimal vehicle side of the mission protocol on a real UDP socket."""

    autopilot: int = mavlink.MAV_AUTOPILOT_PX4
    sysid: int = 1
    script: Script = field(default_factory=Script)
    url: str = "udpin:127.0.0.1:0"
    signing_key: bytes | None = None

    def __post_init__(self):
        self.conn = open_connection(self.url, source_system=self.sysid, source_component=1, signing_key=self.signing_key)
        self.plans: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.received_types: set[str] = set()
        self.cancelled = threading.Event()
        self.count_messages = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.conn.port.getsockname()[1]

    def close(self):
        self._stop.set()
        self._thread.join(2)
        self.conn.close()

    def _request(self, seq, mission_type):
        if self.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            send = lambda: self.conn.mav.mission_request_send(255, 190, seq, mission_type)  # noqa: E731
        else:
            send = lambda: self.conn.mav.mission_request_int_send(255, 190, seq, mission_type)  # noqa: E731
        send()
        if self.script.duplicate_requests:
            send()

    def _stored(self, item: MissionItem) -> MissionItem:
        if not self.script.ardupilot_storage:
            return item
        frame = {6: 3, 5: 0, 2: 0}.get(item.frame, item.frame)
        z = math.trunc(item.z * 100) / 100
        if item.seq == 0 and item.mission_type == 0:
            return replace(item, frame=0, x=-353632610, y=1491652300, z=584.0, autocontinue=1)
        return replace(item, frame=frame, z=z, autocontinue=1)

    def _run(self):
        s = self.script
        last_hb = 0.0
        upload = None  # [mission_type, count, expected, items, last_request_time]
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_hb > 0.2:
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_FIXED_WING, self.autopilot, 0, 0, mavlink.MAV_STATE_STANDBY)
                last_hb = now
            if upload and s.silent_after is None and now - upload[4] > 0.05:
                self._request(upload[2], upload[0])
                upload[4] = now
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
                continue
            kind = msg.get_type()
            self.received_types.add(kind)
            if kind == "HEARTBEAT":
                last_hb = 0.0  # answer a ground station's heartbeat at once
            mt = getattr(msg, "mission_type", 0)
            if kind == "MISSION_COUNT":
                self.count_messages += 1
                if s.ignore_counts > 0:
                    s.ignore_counts -= 1
                    continue
                if msg.count == 0:
                    self.plans[mt] = []
                    self.conn.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_ACCEPTED, mt)
                    continue
                upload = [mt, msg.count, 0, [], now]
                self._request(0, mt)
            elif kind == "MISSION_ITEM_INT" and upload and msg.seq == upload[2] and mt == upload[0]:
                seq = msg.seq
                if s.reject_at == seq:
                    self.conn.mav.mission_ack_send(255, 190, s.reject_code, mt)
                    upload = None
                    continue
                upload[3].append(replace(self._stored(_item(msg)), seq=seq))
                upload[2] += 1
                upload[4] = now
                if s.spurious_invalid_sequence_at == seq:
                    self.conn.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt)
                if s.silent_after == seq:
                    upload = None
                    continue
                if upload[2] == upload[1]:
                    self.plans[mt] = upload[3]
                    upload = None
                    if not s.drop_final_ack:
                        self.conn.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_ACCEPTED, mt)
                else:
                    self._request(upload[2], mt)
            elif kind == "MISSION_REQUEST_LIST":
                self.conn.mav.mission_count_send(255, 190, len(self.plans[mt]), mt)
            elif kind == "MISSION_REQUEST_INT" and msg.seq < len(self.plans[mt]):
                it = self.plans[mt][msg.seq]
                z = it.z + (1.0 if s.corrupt_readback_seq == it.seq else 0.0)
                self.conn.mav.mission_item_int_send(
                    255, 190, it.seq, it.frame, it.command, it.current, it.autocontinue,
                    it.param1, it.param2, it.param3, it.param4, it.x, it.y, z, mt,
                )
            elif kind == "MISSION_CLEAR_ALL":
                self.plans[mt] = []
                self.conn.mav.mission_ack_send(255, 190, mavlink.MAV_MISSION_ACCEPTED, mt)
            elif kind == "MISSION_SET_CURRENT":
                self.conn.mav.mission_current_send(msg.seq, len(self.plans[0]), 0, 0)
            elif kind == "COMMAND_LONG" and s.command_result is not None:
                self.conn.mav.command_ack_send(msg.command, s.command_result, 0, 0, 255, 190)
            elif kind == "MISSION_ACK" and msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED:
                upload = None
                self.cancelled.set()


def _item(msg) -> MissionItem:
    return MissionItem(
        seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current, autocontinue=msg.autocontinue,
        param1=msg.param1, param2=msg.param2, param3=msg.param3, param4=msg.param4,
        x=msg.x, y=msg.y, z=msg.z, mission_type=msg.mission_type,
    )


def waypoints(n: int, *, alt: float = 100.0, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) -> list[MissionItem]:
    return [
        MissionItem(
            seq=i, frame=frame, command=mavlink.MAV_CMD_NAV_WAYPOINT, current=int(i == 0),
            param2=30.0, x=-353600000 + 1000 * i, y=1491600000 + 700 * i, z=alt + 0.137 * i,
        )
        for i in range(n)
    ]


def fence_circle() -> list[MissionItem]:
    return [MissionItem(seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                        param1=60.0, x=-353610000, y=1491610000, mission_type=MissionType.FENCE)]


def rally_point() -> list[MissionItem]:
    return [MissionItem(seq=0, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, command=mavlink.MAV_CMD_NAV_RALLY_POINT,
                        x=-353620000, y=1491620000, z=80.0, mission_type=MissionType.RALLY)]


@pytest.fixture
def make_vehicle():
    made: list[ScriptedVehicle] = []

    def make(**kwargs) -> ScriptedVehicle:
        vehicle = ScriptedVehicle(**kwargs)
        made.append(vehicle)
        return vehicle

    yield make
    for vehicle in made:
        vehicle.close()


@pytest.fixture
def connect():
    links: list[Link] = []

    def make(vehicle: ScriptedVehicle, *, timing: Timing = FAST, target_system=None, signing_key=None) -> MissionClient:
        link = Link(f"udpout:127.0.0.1:{vehicle.port}", signing_key=signing_key)
        links.append(link)
        return MissionClient(link, target_system=target_system, timing=timing)

    yield make
    for link in links:
        link.close()


# --------------------------------------------------------------------------- the protocol


def test_heartbeat_names_system_component_and_autopilot(make_vehicle, connect):
    vehicle = make_vehicle(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, sysid=7)
    info = connect(vehicle).wait_heartbeat()
    assert (info.system_id, info.component_id, info.autopilot) == (7, 1, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)


def test_upload_plan_puts_mission_fence_and_rally_on_the_vehicle_and_verifies(make_vehicle, connect):
    vehicle = make_vehicle()
    plan = VehiclePlan("uav1", Firmware.PX4, waypoints(50), fence_circle(), rally_point())
    result = connect(vehicle).upload_plan(plan)
    assert result.verified, result.error
    assert result.items == {MissionType.MISSION: 50, MissionType.FENCE: 1, MissionType.RALLY: 1}
    assert [i.z for i in vehicle.plans[0]] == pytest.approx([i.z for i in plan.mission], abs=1e-4)
    assert vehicle.plans[1][0].command == mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    assert vehicle.plans[2][0].command == mavlink.MAV_CMD_NAV_RALLY_POINT


def test_float_mission_request_is_answered_with_mission_item_int(make_vehicle, connect):
    vehicle = make_vehicle(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    connect(vehicle).upload(waypoints(5))
    assert len(vehicle.plans[0]) == 5
    assert "MISSION_ITEM_INT" in vehicle.received_types and "MISSION_ITEM" not in vehicle.received_types


def test_lost_mission_count_is_resent_until_item_0_is_requested(make_vehicle, connect):
    vehicle = make_vehicle(script=Script(ignore_counts=2))
    report = connect(vehicle).upload(waypoints(10))
    assert report.acked and report.count_sends == 3
    assert len(vehicle.plans[0]) == 10


def test_vehicle_that_never_requests_item_0_fails_after_the_retries(make_vehicle, connect):
    vehicle = make_vehicle(script=Script(ignore_counts=10**6))
    with pytest.raises(MissionError, match=r"never requested mission item 0 \(4 MISSION_COUNT sent"):
        connect(vehicle).upload(waypoints(3))
    assert vehicle.count_messages == FAST.retries + 1


def test_duplicated_requests_are_answered_and_the_upload_verifies(make_vehicle, connect):
    vehicle = make_vehicle(script=Script(duplicate_requests=True))
    client = connect(vehicle)
    result = client.upload_plan(VehiclePlan("uav1", Firmware.PX4, waypoints(20)))
    assert result.verified, result.error
    assert client.reports[0].duplicate_requests >= 19


def test_spurious_invalid_sequence_ack_mid_transfer_is_tolerated(make_vehicle, connect):
    vehicle = make_vehicle(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                           script=Script(spurious_invalid_sequence_at=3, ardupilot_storage=True))
    client = connect(vehicle)
    result = client.upload_plan(VehiclePlan("uav1", Firmware.ARDUPILOT, waypoints(10)))
    assert result.verified, result.error
    assert client.reports[0].tolerated_acks == ["MAV_MISSION_INVALID_SEQUENCE"]
    assert any("spurious" in note for note in result.notes)


@pytest.mark.parametrize(
    "code",
    [mavlink.MAV_MISSION_ERROR, mavlink.MAV_MISSION_UNSUPPORTED_FRAME, mavlink.MAV_MISSION_NO_SPACE,
     mavlink.MAV_MISSION_INVALID_PARAM2, mavlink.MAV_MISSION_DENIED, mavlink.MAV_MISSION_OPERATION_CANCELLED],
)
def test_error_ack_stops_the_upload_and_names_the_result(make_vehicle, connect, code):
    vehicle = make_vehicle(script=Script(reject_at=4, reject_code=code))
    client = connect(vehicle)
    result = client.upload_plan(VehiclePlan("uav1", Firmware.PX4, waypoints(10)))
    name = mavlink.enums["MAV_MISSION_RESULT"][code].name
    assert not result.verified
    assert name in result.error and "item 4 (MAV_CMD_NAV_WAYPOINT)" in result.error
    report = client.reports[-1]
    # nothing after the rejected item: seqs 0-4 requested (a repeat request, when the vehicle's own timer fires on a
    # loaded machine, is counted apart: a CI rehearsal saw requests=6, duplicate_requests=1)
    assert report.requests - report.duplicate_requests == 5, report


def test_vehicle_that_falls_silent_mid_transfer_is_given_up_after_its_timeout(make_vehicle, connect):
    vehicle = make_vehicle(script=Script(silent_after=6))
    started = time.monotonic()
    with pytest.raises(MissionError, match=r"stopped requesting mission items after seq 6 of 20"):
        connect(vehicle).upload(waypoints(20))
    assert FAST.vehicle_timeout <= time.monotonic() - started < FAST.vehicle_timeout + 1.0


def test_lost_final_ack_leaves_the_verdict_to_the_read_back(make_vehicle, connect):
    vehicle = make_vehicle(script=Script(drop_final_ack=True))
    result = connect(vehicle).upload_plan(VehiclePlan("uav1", Firmware.PX4, waypoints(8)))
    assert result.verified, result.error
    assert "mission: no final MISSION_ACK; checked by read-back" in result.notes


def test_ardupilot_storage_normalisation_still_verifies(make_vehicle, connect):
    vehicle = make_vehicle(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, script=Script(ardupilot_storage=True))
    mission = waypoints(6)
    speed = MissionItem(seq=6, frame=mavlink.MAV_FRAME_MISSION, command=mavlink.MAV_CMD_DO_CHANGE_SPEED,
                        param1=0, param2=18.5, param3=-1, autocontinue=0)
    result = connect(vehicle).upload_plan(VehiclePlan("uav1", Firmware.ARDUPILOT, mission + [speed]))
    assert result.verified, result.error
    stored = vehicle.plans[0]
    assert stored[0].z == 584.0 and stored[1].frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert stored[6].frame == mavlink.MAV_FRAME_GLOBAL and stored[6].autocontinue == 1


def test_read_back_that_differs_is_not_verified_and_says_where(make_vehicle, connect):
    vehicle = make_vehicle(script=Script(corrupt_readback_seq=3))
    result = connect(vehicle).upload_plan(VehiclePlan("uav1", Firmware.PX4, waypoints(8)))
    assert not result.verified
    assert "read-back differs" in result.error and "seq 3 (MAV_CMD_NAV_WAYPOINT): z" in result.error


def test_plan_for_the_other_firmware_is_refused_before_anything_is_sent(make_vehicle, connect):
    vehicle = make_vehicle(autopilot=mavlink.MAV_AUTOPILOT_PX4)
    result = connect(vehicle).upload_plan(VehiclePlan("uav1", Firmware.ARDUPILOT, waypoints(3)))
    assert not result.verified
    assert "runs px4" in result.error and "built for ardupilot" in result.error
    assert vehicle.count_messages == 0


def test_clear_and_set_current(make_vehicle, connect):
    vehicle = make_vehicle()
    client = connect(vehicle)
    client.upload(waypoints(5))
    client.set_current(3)
    client.clear(MissionType.MISSION)
    assert vehicle.plans[0] == [] and client.download() == []


@pytest.mark.parametrize("command_result", [mavlink.MAV_RESULT_UNSUPPORTED, None], ids=["unsupported", "ignored"])
def test_set_current_falls_back_to_mission_set_current_without_the_command(make_vehicle, connect, command_result):
    vehicle = make_vehicle(script=Script(command_result=command_result))
    client = connect(vehicle)
    client.upload(waypoints(5))
    client.set_current(2)
    assert client.set_current_via == "MISSION_SET_CURRENT"
    assert {"COMMAND_LONG", "MISSION_SET_CURRENT"} <= vehicle.received_types


def test_set_current_refused_by_the_command_is_an_error_naming_the_result(make_vehicle, connect):
    vehicle = make_vehicle(script=Script(command_result=mavlink.MAV_RESULT_DENIED))
    client = connect(vehicle)
    client.upload(waypoints(5))
    with pytest.raises(MissionError, match=r"refused current item 2: MAV_RESULT_DENIED"):
        client.set_current(2)
    assert "MISSION_SET_CURRENT" not in vehicle.received_types


def test_empty_fence_upload_clears_an_old_fence(make_vehicle, connect):
    vehicle = make_vehicle()
    client = connect(vehicle)
    client.upload(fence_circle(), MissionType.FENCE)
    assert len(vehicle.plans[1]) == 1
    report = client.upload([], MissionType.FENCE)
    assert report.acked and vehicle.plans[1] == []


def test_cancel_tells_the_vehicle_operation_cancelled(make_vehicle, connect):
    vehicle = make_vehicle(script=Script(silent_after=2))
    client = connect(vehicle, timing=replace(FAST, vehicle_timeout=30.0))
    client.wait_heartbeat()
    sent: list[None] = []
    third_item_sent = threading.Event()
    client.on_item = lambda: (sent.append(None), len(sent) == 3 and third_item_sent.set())
    operator = threading.Thread(target=lambda: third_item_sent.wait(10) and client.cancel())  # Ctrl-C mid-transfer
    operator.start()
    started = time.monotonic()
    with pytest.raises(MissionCancelled):
        client.upload(waypoints(10))
    operator.join()
    assert time.monotonic() - started < 10  # not the 30 s vehicle timeout
    assert len(sent) == 3 and vehicle.cancelled.wait(2.0)


# --------------------------------------------------------------------------- several systems, one link


def test_wrong_system_id_on_the_link_is_not_taken_for_the_target(make_vehicle, connect):
    vehicle = make_vehicle(sysid=2)
    with pytest.raises(MissionError, match=r"no heartbeat from system 1 .*heard system 2 component 1 \(MAV_AUTOPILOT_PX4\)"):
        connect(vehicle, target_system=1, timing=replace(FAST, heartbeat_timeout=0.6)).wait_heartbeat()
    assert vehicle.count_messages == 0


def test_two_vehicles_on_one_ground_port_each_get_their_own_mission(make_vehicle):
    with Link("udpin:127.0.0.1:0") as link:
        port = link.conn.port.getsockname()[1]
        one = make_vehicle(sysid=1, url=f"udpout:127.0.0.1:{port}")
        two = make_vehicle(sysid=2, url=f"udpout:127.0.0.1:{port}")
        plans = {1: VehiclePlan("uav1", Firmware.PX4, waypoints(30, alt=100)),
                 2: VehiclePlan("uav2", Firmware.PX4, waypoints(40, alt=150))}
        results = {}
        clients = {sysid: MissionClient(link, target_system=sysid, timing=FAST) for sysid in plans}
        threads = [threading.Thread(target=lambda s=s: results.__setitem__(s, clients[s].upload_plan(plans[s])))
                   for s in plans]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
    assert results[1].verified and results[2].verified, (results[1].error, results[2].error)
    assert len(one.plans[0]) == 30 and one.plans[0][0].z == pytest.approx(100)
    assert len(two.plans[0]) == 40 and two.plans[0][0].z == pytest.approx(150)


# --------------------------------------------------------------------------- signing


def test_signed_link_with_the_right_key_verifies(make_vehicle, connect):
    vehicle = make_vehicle(signing_key=KEY)
    result = connect(vehicle, signing_key=KEY).upload_plan(VehiclePlan("uav1", Firmware.PX4, waypoints(10)))
    assert result.verified, result.error
    assert vehicle.conn.mav.signing.goodsig_count > 10


def test_unsigned_client_is_refused_by_a_signing_vehicle_with_a_hint(make_vehicle, connect):
    vehicle = make_vehicle(signing_key=KEY)
    result = connect(vehicle).upload_plan(VehiclePlan("uav1", Firmware.PX4, waypoints(3)))
    assert not result.verified
    assert "never requested" in result.error and "needs --signing-key" in result.error
    assert vehicle.plans[0] == [] and vehicle.conn.mav.signing.reject_count > 0


def test_wrong_key_drops_the_vehicle_and_says_so(make_vehicle, connect):
    vehicle = make_vehicle(signing_key=KEY)
    client = connect(vehicle, signing_key=bytes(32), timing=replace(FAST, heartbeat_timeout=0.6))
    result = client.upload_plan(VehiclePlan("uav1", Firmware.PX4, waypoints(3)))
    assert not result.verified
    assert "missing or wrong signature" in result.error
    assert vehicle.plans[0] == []


# --------------------------------------------------------------------------- read-back tolerance


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(p=st.tuples(finite, finite, finite, finite), z=st.floats(min_value=-500, max_value=5000))
def test_float32_transport_of_params_and_z_is_not_a_difference(p, z):
    sent = MissionItem(seq=1, frame=6, command=16, param1=p[0], param2=p[1], param3=p[2], param4=p[3], z=z)
    got = replace(sent, param1=_f32(p[0]), param2=_f32(p[1]), param3=_f32(p[2]), param4=_f32(p[3]), z=_f32(z))
    for autopilot in (mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_AUTOPILOT_GENERIC, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA):
        assert readback_differences(sent, got, autopilot) == []


@settings(max_examples=200, deadline=None)
@given(z=st.floats(min_value=0, max_value=5000), dz=st.floats(min_value=0.02, max_value=100))
def test_a_real_altitude_change_is_a_difference_on_every_firmware(z, dz):
    sent = MissionItem(seq=1, frame=6, command=16, z=z)
    got = replace(sent, z=z + dz)
    for autopilot in (mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_AUTOPILOT_GENERIC, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA):
        assert any(d.startswith("z ") for d in readback_differences(sent, got, autopilot))


def test_ardupilot_home_at_seq_0_is_compared_by_command_only():
    sent = MissionItem(seq=0, frame=6, command=16, x=1, y=2, z=0)
    home = MissionItem(seq=0, frame=0, command=16, x=-353632610, y=1491652300, z=584.0)
    assert readback_differences(sent, home, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) == []
    assert readback_differences(sent, home, mavlink.MAV_AUTOPILOT_PX4) != []
    assert readback_differences(sent, replace(home, command=22), mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) != []


def test_autocontinue_is_compared_except_on_ardupilot():
    sent = MissionItem(seq=2, frame=2, command=178, autocontinue=0, param2=15)
    got = replace(sent, autocontinue=1)
    assert readback_differences(sent, got, mavlink.MAV_AUTOPILOT_PX4) == ["autocontinue 0 != 1"]
    assert readback_differences(sent, replace(got, frame=0), mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) == []
    assert readback_differences(sent, replace(got, frame=0, autocontinue=0), mavlink.MAV_AUTOPILOT_PX4) != []


def test_missing_items_are_reported_as_a_count_mismatch():
    sent = waypoints(5)
    assert compare_plans(sent, sent[:4], mavlink.MAV_AUTOPILOT_PX4) == ["4 items on the vehicle, 5 uploaded"]


# =========================================================================== against the mock vehicle
#
# mavplan.link.mock_vehicle emulates ArduPilot's and PX4's conventions on a
# real socket; the tests look at what the vehicle really stored.

MOCK_TIMING = Timing(ack_timeout=0.1, item_timeout=0.03, retries=5, vehicle_timeout=0.5, heartbeat_timeout=2.0)
FIRMWARES = [Firmware.ARDUPILOT, Firmware.PX4]
HOME = (-353632610, 1491652300)


def mock_config(firmware: Firmware, **overrides) -> MockVehicleConfig:
    settings = dict(firmware=firmware, retry_s=0.02, timeout_s=0.4, heartbeat_interval_s=0.05)
    settings.update(overrides)
    return MockVehicleConfig(**settings)


def flight_plan(firmware: Firmware, n_waypoints: int = 10, *, alt: float = 100.0, name: str = "uav1") -> VehiclePlan:
    """A mission as the builder makes one: (home,) takeoff, waypoints, speed change, loiter; fence; rally."""
    C = mavlink
    items: list[MissionItem] = []
    if firmware is Firmware.ARDUPILOT:
        items.append(MissionItem(seq=0, frame=C.MAV_FRAME_GLOBAL, command=C.MAV_CMD_NAV_WAYPOINT,
                                 x=HOME[0], y=HOME[1], z=584.0))
    items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_TAKEOFF,
                             current=1, param1=15.0, param4=math.nan, x=HOME[0], y=HOME[1], z=60.0))
    for i in range(n_waypoints):
        items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_WAYPOINT,
                                 x=-353600000 + 1500 * i, y=1491600000 + 900 * i, z=alt + 0.37 * i))
    items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_MISSION, command=C.MAV_CMD_DO_CHANGE_SPEED,
                             param1=0, param2=18.0, param3=-1))
    items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_LOITER_UNLIM,
                             param3=80.0, x=-353550000, y=1491550000, z=alt))
    fence = [MissionItem(seq=0, frame=C.MAV_FRAME_GLOBAL, command=C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                         param1=60.0, x=-353610000, y=1491610000, mission_type=MissionType.FENCE)]
    fence += [MissionItem(seq=1 + k, frame=C.MAV_FRAME_GLOBAL, command=C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                          param1=4.0, x=x, y=y, mission_type=MissionType.FENCE)
              for k, (x, y) in enumerate([(-353700000, 1491500000), (-353700000, 1491700000),
                                          (-353500000, 1491700000), (-353500000, 1491500000)])]
    rally = [MissionItem(seq=0, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT, command=C.MAV_CMD_NAV_RALLY_POINT,
                         x=-353620000, y=1491620000, z=80.0, mission_type=MissionType.RALLY)]
    return VehiclePlan(name, firmware, items, fence, rally)


@pytest.fixture
def mock():
    """``mock(config, ...)`` -> (vehicle, client) on a running fleet; everything closed afterwards."""
    opened: list = []

    def make(*configs: MockVehicleConfig, timing: Timing = MOCK_TIMING, target_system=None, signing_key=None,
             share_port: bool = False):
        fleet = MockFleet(list(configs), share_port=share_port).start()
        opened.append(fleet)
        link = Link(fleet.urls[0], signing_key=signing_key)
        opened.append(link)
        return fleet, MissionClient(link, target_system=target_system, timing=timing)

    yield make
    for thing in reversed(opened):
        thing.close() if isinstance(thing, Link) else thing.stop()


@pytest.mark.parametrize("firmware", FIRMWARES, ids=lambda f: f.value)
def test_mock_upload_verify_download_set_current_clear(mock, firmware):
    fleet, client = mock(mock_config(firmware))
    vehicle = fleet.vehicles[0]
    plan = flight_plan(firmware)
    result = client.upload_plan(plan)
    assert result.verified, result.error
    assert result.autopilot == mavlink.enums["MAV_AUTOPILOT"][firmware.mav_autopilot].name
    stored = vehicle.items(MissionType.MISSION)
    assert compare_plans(plan.mission, stored, firmware.mav_autopilot) == []
    assert [i.command for i in stored] == [i.command for i in plan.mission]
    assert [repr(i) for i in client.download(MissionType.MISSION)] == [repr(i) for i in stored]  # NaN-safe

    client.set_current(3)
    assert vehicle.current_seq == 3 and client.set_current_via == "MAV_CMD_DO_SET_MISSION_CURRENT"
    with pytest.raises(MissionError, match="MAV_RESULT_DENIED"):
        client.set_current(len(plan.mission) + 5)
    assert vehicle.current_seq == 3

    client.clear(MissionType.MISSION)
    home_only = 1 if firmware is Firmware.ARDUPILOT else 0
    assert len(vehicle.items(MissionType.MISSION)) == home_only
    assert len(client.download(MissionType.MISSION)) == home_only


@pytest.mark.parametrize("firmware", FIRMWARES, ids=lambda f: f.value)
def test_heartbeat_is_requested_rather_than_waited_for(mock, firmware):
    """The client asks for a HEARTBEAT (REQUEST_MESSAGE): no wait for the vehicle's next 1 Hz beat."""
    fleet, client = mock(mock_config(firmware, heartbeat_interval_s=3600.0))
    replies = client.link.subscribe(1)
    client.wait_heartbeat(2.0)  # the first: the regular beat or the requested one
    while (reply := replies.get(timeout=2.0)).get_type() != "COMMAND_ACK":
        pass  # the requested heartbeat goes out before this ack: none is left in flight for the next client
    assert (reply.command, reply.result) == (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_RESULT_ACCEPTED)
    again = MissionClient(client.link, target_system=1, timing=MOCK_TIMING)
    assert again.wait_heartbeat(2.0).system_id == 1  # the next regular beat is an hour away


@pytest.mark.parametrize("firmware", FIRMWARES, ids=lambda f: f.value)
def test_mock_fence_and_rally_are_stored_in_their_own_slots(mock, firmware):
    fleet, client = mock(mock_config(firmware))
    vehicle = fleet.vehicles[0]
    plan = flight_plan(firmware)
    assert client.upload_plan(plan).verified
    fence = vehicle.items(MissionType.FENCE)
    rally = vehicle.items(MissionType.RALLY)
    assert [i.command for i in fence] == [i.command for i in plan.fence]
    assert [(i.x, i.y) for i in fence] == [(i.x, i.y) for i in plan.fence]
    assert [(i.command, i.x, i.y, i.z) for i in rally] == [(i.command, i.x, i.y, i.z) for i in plan.rally]
    assert len(vehicle.items(MissionType.MISSION)) == len(plan.mission)
    client.clear(MissionType.FENCE)
    assert vehicle.items(MissionType.FENCE) == [] and len(vehicle.items(MissionType.RALLY)) == 1


@pytest.mark.parametrize("firmware", FIRMWARES, ids=lambda f: f.value)
def test_mock_200_items_upload_and_verify_on_loopback(mock, firmware):
    fleet, client = mock(mock_config(firmware, retry_s=None, timeout_s=None))
    plan = flight_plan(firmware, n_waypoints=200 - 4)
    result = client.upload_plan(plan)
    assert result.verified, result.error
    assert len(fleet.vehicles[0].items(MissionType.MISSION)) == 200 - (firmware is Firmware.PX4)


REJECTIONS = [code for code in mavlink.enums["MAV_MISSION_RESULT"] if 0 < code < mavlink.MAV_MISSION_RESULT_ENUM_END]


@pytest.mark.parametrize("code", REJECTIONS, ids=lambda c: mavlink.enums["MAV_MISSION_RESULT"][c].name[12:])
@pytest.mark.parametrize("firmware", FIRMWARES, ids=lambda f: f.value)
def test_mock_rejection_of_an_item_is_reported_by_name_and_nothing_is_claimed(mock, firmware, code):
    fleet, client = mock(mock_config(firmware, reject=Rejection(code, seq=4, mission_type=MissionType.MISSION)))
    vehicle = fleet.vehicles[0]
    before = vehicle.items(MissionType.MISSION)
    result = client.upload_plan(flight_plan(firmware))
    assert not result.verified
    assert mavlink.enums["MAV_MISSION_RESULT"][code].name in result.error
    if firmware is Firmware.PX4:
        assert vehicle.items(MissionType.MISSION) == before  # atomic: the old plan stays


@pytest.mark.parametrize("code", [mavlink.MAV_MISSION_NO_SPACE, mavlink.MAV_MISSION_UNSUPPORTED, mavlink.MAV_MISSION_DENIED])
def test_mock_rejection_of_mission_count_is_reported_by_name(mock, code):
    fleet, client = mock(mock_config(Firmware.ARDUPILOT, reject=Rejection(code, seq=None)))
    before = fleet.vehicles[0].items(MissionType.MISSION)
    result = client.upload_plan(flight_plan(Firmware.ARDUPILOT))
    assert not result.verified
    assert mavlink.enums["MAV_MISSION_RESULT"][code].name in result.error and "mission upload" in result.error
    assert "not atomic" not in result.error  # refused at MISSION_COUNT: ArduPilot changed nothing
    assert fleet.vehicles[0].items(MissionType.MISSION) == before


def test_mock_too_many_items_is_no_space(mock):
    fleet, client = mock(mock_config(Firmware.ARDUPILOT, max_items=20))
    result = client.upload_plan(flight_plan(Firmware.ARDUPILOT, n_waypoints=30))
    assert not result.verified and "MAV_MISSION_NO_SPACE" in result.error


def test_mock_plan_for_px4_is_refused_by_an_ardupilot_vehicle(mock):
    fleet, client = mock(mock_config(Firmware.ARDUPILOT))
    result = client.upload_plan(flight_plan(Firmware.PX4))
    assert not result.verified and "runs ardupilot" in result.error
    assert fleet.vehicles[0].transfers() == []


@pytest.mark.parametrize("firmware", FIRMWARES, ids=lambda f: f.value)
def test_mock_vehicle_that_reboots_mid_upload_is_not_claimed(mock, firmware):
    fleet, client = mock(mock_config(firmware, reboot_at=5, reboot_s=1.0))
    result = client.upload_plan(flight_plan(firmware))
    assert not result.verified
    assert "stopped requesting mission items after seq 5 of" in result.error
    assert fleet.vehicles[0].reboots == 1
    if firmware is Firmware.ARDUPILOT:  # items 0..4 replaced the old ones: say so
        assert "not atomic" in result.error and "upload again before flying" in result.error


def test_mock_vehicle_that_never_answers_fails_with_a_clear_message(mock):
    fleet, client = mock(mock_config(Firmware.PX4, silent=True))
    result = client.upload_plan(flight_plan(Firmware.PX4))
    assert not result.verified
    assert "never requested mission item 0" in result.error
    assert fleet.vehicles[0].items(MissionType.MISSION) == []


def test_mock_wrong_system_id_on_the_link_is_not_the_target(mock):
    fleet, client = mock(mock_config(Firmware.PX4, sysid=2), target_system=1,
                         timing=replace(MOCK_TIMING, heartbeat_timeout=0.5))
    result = client.upload_plan(flight_plan(Firmware.PX4))
    assert not result.verified
    assert "no heartbeat from system 1" in result.error and "heard system 2" in result.error
    assert fleet.vehicles[0].transfers() == []


def test_mock_two_vehicles_on_one_port_keep_their_own_missions(mock):
    configs = [mock_config(Firmware.ARDUPILOT, sysid=1, mode=LinkMode.CONNECT),
               mock_config(Firmware.ARDUPILOT, sysid=2, mode=LinkMode.CONNECT)]
    fleet, first = mock(*configs, target_system=1, share_port=True)
    second = MissionClient(first.link, target_system=2, timing=MOCK_TIMING)
    plan1, plan2 = flight_plan(Firmware.ARDUPILOT, 8, alt=100), flight_plan(Firmware.ARDUPILOT, 12, alt=150)
    results = {}
    threads = [threading.Thread(target=lambda: results.__setitem__(1, first.upload_plan(plan1))),
               threading.Thread(target=lambda: results.__setitem__(2, second.upload_plan(plan2)))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert results[1].verified and results[2].verified, (results[1].error, results[2].error)
    assert len(fleet.vehicle(1).items(MissionType.MISSION)) == len(plan1.mission)
    assert len(fleet.vehicle(2).items(MissionType.MISSION)) == len(plan2.mission)
    assert fleet.vehicle(2).items(MissionType.MISSION)[2].z == pytest.approx(150.0, abs=0.01)


@pytest.mark.parametrize("firmware", FIRMWARES, ids=lambda f: f.value)
def test_mock_signing_with_the_key_is_accepted(mock, firmware):
    fleet, client = mock(mock_config(firmware, signing_key=KEY), signing_key=KEY)
    result = client.upload_plan(flight_plan(firmware))
    assert result.verified, result.error
    assert fleet.vehicles[0].rejected_signatures == 0


def test_mock_signing_vehicle_refuses_an_unsigned_client(mock):
    fleet, client = mock(mock_config(Firmware.ARDUPILOT, signing_key=KEY))
    result = client.upload_plan(flight_plan(Firmware.ARDUPILOT))
    assert not result.verified and "needs --signing-key" in result.error
    assert fleet.vehicles[0].rejected_signatures > 0 and fleet.vehicles[0].transfers() == []


def test_mock_signing_with_a_wrong_key_is_refused_both_ways(mock):
    fleet, client = mock(mock_config(Firmware.ARDUPILOT, signing_key=KEY), signing_key=bytes(32),
                         timing=replace(MOCK_TIMING, heartbeat_timeout=0.5))
    result = client.upload_plan(flight_plan(Firmware.ARDUPILOT))
    assert not result.verified and "missing or wrong signature" in result.error
    assert client.link.rejected_signatures > 0
    assert fleet.vehicles[0].transfers() == []


# --------------------------------------------------------------------------- a lossy link, 100 uploads
#
# The vehicles run in a child process so that the client and the vehicles do
# not share one interpreter lock (2 cores); the test asks the child what each
# vehicle really stored after every upload.


def _fleet_worker(configs, pipe) -> None:
    with MockFleet(configs) as fleet:
        pipe.send(fleet.urls)
        while (sysid := pipe.recv()) is not None:
            pipe.send({t: fleet.vehicle(sysid).items(t) for t in MissionType})


def expected_storage(plan: VehiclePlan, home: tuple[float, float, float]) -> dict[MissionType, list[str]]:
    """What the firmware model stores for ``plan``, per plan type, as exact reprs (NaN-safe).

    Built from the mock's firmware item models, not from the client's
    read-back tolerances, so a verdict of the client is checked against an
    independent expectation.  ``current`` is left out (PX4 marks its current item).
    """
    from mavplan.link.mock_vehicle import (
        ardupilot_fence_item,
        ardupilot_mission_item,
        ardupilot_rally_item,
        px4_item,
    )
    from mavplan.mission.items import deg_to_e7

    def stored(item: MissionItem, mission_type: MissionType) -> MissionItem:
        item = replace(item, mission_type=int(mission_type))
        if plan.firmware is Firmware.PX4:
            result, kept = px4_item(item, int(mission_type), True)
        elif mission_type is MissionType.MISSION and item.seq == 0:  # reads back as the vehicle's home
            result, kept = mavlink.MAV_MISSION_ACCEPTED, MissionItem(
                seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_WAYPOINT, autocontinue=1,
                x=deg_to_e7(home[0]), y=deg_to_e7(home[1]), z=_f32(home[2]))
        else:
            model = {MissionType.MISSION: ardupilot_mission_item, MissionType.FENCE: ardupilot_fence_item,
                     MissionType.RALLY: ardupilot_rally_item}[mission_type]
            result, kept = model(item)
        assert result == mavlink.MAV_MISSION_ACCEPTED and kept is not None
        return replace(kept, seq=item.seq, current=0, mission_type=int(mission_type))

    return {t: [repr(stored(i, t)) for i in plan.items_of(t)] for t in MissionType}


def as_stored(items: dict[MissionType, list[MissionItem]]) -> dict[MissionType, list[str]]:
    return {t: [repr(replace(i, current=0)) for i in items[t]] for t in MissionType}


LOSSY = LinkFaults(loss=0.2, duplicate=0.1, reorder=0.1, reorder_hold_s=0.001)
# Short waits keep 100 lossy uploads to seconds; the retry count and both ends' give-up time leave ~2 s for a
# busy machine to reschedule either side (30 retries and 0.3 s lost 2 of 12 PX4 uploads on a 2-core machine at load 6).
LOSSY_TIMING = Timing(ack_timeout=0.02, item_timeout=0.002, retries=100, vehicle_timeout=1.5, heartbeat_timeout=10.0)
LOSSY_VEHICLE_TIMEOUT_S = 1.5


@pytest.mark.parametrize(
    "firmware, n_vehicles, uploads_each",
    [(Firmware.ARDUPILOT, 1, 100), (Firmware.PX4, 4, 3)],
    ids=["ardupilot-100-uploads", "px4-12-uploads"],
)
def test_lossy_link_uploads_of_200_items_are_verified_or_fail_clearly_never_wrongly_verified(
    firmware, n_vehicles, uploads_each
):
    """20 % loss, 10 % duplication, 10 % reordering in both directions.

    ArduPilot (not atomic, spurious acks): one vehicle takes 100 consecutive
    uploads over one lossy link.  PX4 (download aborted by a late
    duplicate request, busy after a lost final ack): 12, to keep the test short.  Every upload carries
    different altitudes, so a stale read-back can never pass for the new
    mission.  A verified upload must be what the vehicle stores; a failed one
    must say what failed.
    """
    import multiprocessing

    configs = [mock_config(firmware, sysid=i + 1, faults_in=LOSSY, faults_out=LOSSY, seed=17 * i,
                           retry_s=0.002, timeout_s=LOSSY_VEHICLE_TIMEOUT_S) for i in range(n_vehicles)]
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe()
    worker = ctx.Process(target=_fleet_worker, args=(configs, child), daemon=True)
    worker.start()
    pipe_lock = threading.Lock()
    #: (verified, error, stored == expected) per upload, the vehicle's storage read right after the upload returned
    outcomes: list[tuple[bool, str | None, bool]] = []
    crashed: list[BaseException] = []
    try:
        assert parent.poll(30), "mock fleet did not start"
        urls = parent.recv()

        def stored(sysid: int) -> dict[MissionType, list[MissionItem]]:
            with pipe_lock:
                parent.send(sysid)
                return parent.recv()

        def fly(index: int) -> None:
            try:
                with Link(urls[index]) as link:
                    client = MissionClient(link, timing=LOSSY_TIMING)
                    for k in range(uploads_each):
                        plan = flight_plan(firmware, n_waypoints=200 - 3 - (firmware is Firmware.ARDUPILOT),
                                           alt=100.0 + 10 * index + 0.5 * k)
                        assert len(plan.mission) == 200
                        result = client.upload_plan(plan)
                        on_vehicle = as_stored(stored(index + 1))
                        outcomes.append((result.verified, result.error,
                                         on_vehicle == expected_storage(plan, configs[index].home)))
            except BaseException as exc:  # an exception in a thread would otherwise vanish
                crashed.append(exc)

        threads = [threading.Thread(target=fly, args=(i,)) for i in range(n_vehicles)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(240)
    finally:
        parent.send(None)
        worker.join(10)
        if worker.is_alive():
            worker.terminate()
    assert crashed == []
    assert len(outcomes) == n_vehicles * uploads_each
    wrongly_verified = [k for k, (verified, _, exact) in enumerate(outcomes) if verified and not exact]
    assert wrongly_verified == []
    for verified, error, _ in outcomes:
        if not verified:
            assert error and ("mission" in error or "fence" in error or "rally" in error), error
    n_verified = sum(verified for verified, _, _ in outcomes)
    n_exact = sum(exact for _, _, exact in outcomes)
    print(f"lossy link, {firmware.value}: {n_verified}/{len(outcomes)} uploads verified, "
          f"{n_exact} left the exact plan on the vehicle")
    assert n_verified >= 0.9 * len(outcomes)  # a lossy link slows uploads, rarely defeats them


def test_signing_client_drops_an_unsigned_vehicle(make_vehicle, connect):
    vehicle = make_vehicle()  # sends unsigned
    client = connect(vehicle, signing_key=KEY, timing=replace(FAST, heartbeat_timeout=0.6))
    with pytest.raises(MissionError, match=r"no heartbeat from any autopilot .* dropped for a missing or wrong signature"):
        client.wait_heartbeat()
    assert vehicle.count_messages == 0
