"""The mock vehicle, driven over real loopback sockets by a raw pymavlink GCS and by MAVSDK.

Each test starts its own vehicles on OS-assigned ports and talks MAVLink to
them; assertions are on what came back over the wire and on what the vehicle
really stored (``MockVehicle.items()``).
"""

from __future__ import annotations

import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavplan.link.connection import mavlink, open_connection
from mavplan.link.mock_vehicle import (
    SITL_HOME,
    FaultInjector,
    LinkFaults,
    LinkMode,
    MockFleet,
    MockVehicleConfig,
    Rejection,
    Transport,
    ardupilot_mission_item,
    mission_result_name,
    parse_mission_result,
    px4_item,
)
from mavplan.mission.items import Firmware, MissionItem, MissionType, deg_to_e7

AP, PX4 = Firmware.ARDUPILOT, Firmware.PX4
R = mavlink  # MAV_MISSION_* result codes
C = mavlink  # MAV_CMD_* / MAV_FRAME_*
KEY = bytes(range(32))
LAT, LON, _ = SITL_HOME


# --------------------------------------------------------------------------- a small raw GCS


@dataclass
class Upload:
    """What a raw upload saw: the final ack (None if none), each request, every ack."""

    ack: object | None
    requests: list[tuple[str, int]] = field(default_factory=list)
    acks: list[int] = field(default_factory=list)

    @property
    def result(self) -> int | None:
        return None if self.ack is None else self.ack.type


class Gcs:
    """A ground station written with plain pymavlink: enough of the protocol to drive the mock."""

    def __init__(self, url: str, *, sysid: int = 255, compid: int = 190, key: bytes | None = None):
        self.conn = open_connection(url, source_system=sysid, source_component=compid, signing_key=key)
        self.mav = self.conn.mav
        self.sysid = sysid

    def close(self) -> None:
        self.conn.close()

    def hello(self) -> None:
        """Send a heartbeat so a listening vehicle learns our address."""
        self.mav.heartbeat_send(C.MAV_TYPE_GCS, C.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(self, *types: str, timeout: float = 2.0, src: int | None = None):
        deadline = time.monotonic() + timeout
        while (remaining := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type=list(types), blocking=True, timeout=remaining)
            if msg is None:
                return None
            if getattr(msg, "target_system", 0) not in (0, self.sysid):
                continue  # addressed to another ground station on the same link
            if src is None or msg.get_srcSystem() == src:
                return msg
        return None

    def send_item(self, target: int, item: MissionItem, mission_type: int = 0) -> None:
        self.mav.mission_item_int_send(
            target, 1, item.seq, item.frame, item.command, item.current, item.autocontinue,
            item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z, mission_type)

    def upload(self, target: int, items: list[MissionItem], mission_type: int = 0, *, timeout: float = 4.0,
               duplicate_items: bool = False, retry_s: float = 0.4) -> Upload:
        """MISSION_COUNT, answer every request with MISSION_ITEM_INT; re-send COUNT / last item on silence.

        Returns at the first ack other than ArduPilot's spurious INVALID_SEQUENCE.
        """
        out = Upload(ack=None)
        self.mav.mission_count_send(target, 1, len(items), mission_type)
        deadline = time.monotonic() + timeout
        answered = -1
        while time.monotonic() < deadline:
            msg = self.recv("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", timeout=retry_s, src=target)
            if msg is None:
                if not out.requests:
                    self.mav.mission_count_send(target, 1, len(items), mission_type)
                elif answered == len(items) - 1:
                    self.send_item(target, items[answered], mission_type)
                continue
            if msg.get_type() == "MISSION_ACK":
                out.acks.append(msg.type)
                if msg.type == R.MAV_MISSION_INVALID_SEQUENCE:
                    continue
                out.ack = msg
                return out
            out.requests.append((msg.get_type(), msg.seq))
            self.send_item(target, items[msg.seq], mission_type)
            if duplicate_items:
                self.send_item(target, items[msg.seq], mission_type)
            answered = msg.seq
        return out

    def download(self, target: int, mission_type: int = 0, *, as_int: bool = True) -> list:
        self.mav.mission_request_list_send(target, 1, mission_type)
        count = self.recv("MISSION_COUNT", src=target)
        assert count is not None, "no MISSION_COUNT"
        items = []
        for seq in range(count.count):
            if as_int:
                self.mav.mission_request_int_send(target, 1, seq, mission_type)
                msg = self.recv("MISSION_ITEM_INT", src=target)
            else:
                self.mav.mission_request_send(target, 1, seq, mission_type)
                msg = self.recv("MISSION_ITEM", src=target)
            assert msg is not None and msg.seq == seq
            items.append(msg)
        self.mav.mission_ack_send(target, 1, R.MAV_MISSION_ACCEPTED, mission_type)
        return items


@contextmanager
def vehicle(firmware: Firmware = AP, **options):
    """One mock vehicle and a GCS connected to it: yields (vehicle, gcs)."""
    config = MockVehicleConfig(firmware=firmware, **options)
    with MockFleet([config]) as fleet:
        gcs = Gcs(fleet.urls[0])
        try:
            gcs.hello()
            yield fleet.vehicles[0], gcs
        finally:
            gcs.close()


# --------------------------------------------------------------------------- items


def wp(seq: int, *, north_m: float = 0.0, alt: float = 100.0, frame: int = C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
       **fields) -> MissionItem:
    """A NAV_WAYPOINT ``north_m`` metres north of the SITL home."""
    values = dict(seq=seq, frame=frame, command=C.MAV_CMD_NAV_WAYPOINT, autocontinue=1,
                  x=deg_to_e7(LAT + north_m / 111_320.0), y=deg_to_e7(LON), z=alt)
    values.update(fields)
    return MissionItem(**values)


def home_item() -> MissionItem:
    """The dummy seq-0 item an ArduPilot upload starts with (it is replaced by the real home)."""
    return wp(0, frame=C.MAV_FRAME_GLOBAL_INT, alt=0.0, north_m=5000.0)


def mission(firmware: Firmware, n: int) -> list[MissionItem]:
    """``n`` real waypoints, numbered as the firmware stores them (ArduPilot: after a home item)."""
    offset = 1 if firmware is AP else 0
    items = [home_item()] if firmware is AP else []
    items += [wp(i + offset, north_m=100.0 * (i + 1), current=1 if i == 0 else 0) for i in range(n)]
    return items


def speed(seq: int, frame: int = C.MAV_FRAME_MISSION) -> MissionItem:
    return MissionItem(seq=seq, frame=frame, command=C.MAV_CMD_DO_CHANGE_SPEED, param1=0, param2=18.0, param3=-1)


# --------------------------------------------------------------------------- identity, heartbeats, links


@pytest.mark.parametrize("firmware, autopilot", [(AP, C.MAV_AUTOPILOT_ARDUPILOTMEGA), (PX4, C.MAV_AUTOPILOT_PX4)])
def test_heartbeat_announces_a_fixed_wing_of_the_named_firmware(firmware, autopilot):
    with vehicle(firmware, sysid=7, heartbeat_interval_s=0.1) as (v, gcs):
        hb = gcs.recv("HEARTBEAT", src=7)
        assert hb is not None
        assert (hb.type, hb.autopilot, hb.get_srcComponent()) == (C.MAV_TYPE_FIXED_WING, autopilot, 1)
        assert hb.get_msgbuf()[0] == mavlink.PROTOCOL_MARKER_V2


def test_connect_mode_sends_heartbeats_to_a_listening_gcs_without_being_asked():
    config = MockVehicleConfig(mode=LinkMode.CONNECT, heartbeat_interval_s=0.1)
    with MockFleet([config]) as fleet:
        assert fleet.urls[0].startswith("udpin:127.0.0.1:")
        gcs = Gcs(fleet.urls[0])  # listens; never sends before the heartbeat arrives
        try:
            assert gcs.recv("HEARTBEAT", src=1, timeout=3.0) is not None
            assert gcs.upload(1, mission(AP, 2)).result == R.MAV_MISSION_ACCEPTED
        finally:
            gcs.close()


def test_tcp_listen_mode_serves_a_gcs_connecting_with_tcp():
    with MockFleet([MockVehicleConfig(firmware=PX4, transport=Transport.TCP)]) as fleet:
        assert fleet.urls[0].startswith("tcp:127.0.0.1:")
        gcs = Gcs(fleet.urls[0])
        try:
            assert gcs.upload(1, mission(PX4, 3)).result == R.MAV_MISSION_ACCEPTED
            assert [it.seq for it in fleet.vehicles[0].items()] == [0, 1, 2]
        finally:
            gcs.close()


def test_vehicles_sharing_one_port_answer_only_for_their_own_system_id():
    configs = [MockVehicleConfig(sysid=1, firmware=AP), MockVehicleConfig(sysid=2, firmware=PX4)]
    with MockFleet(configs, share_port=True) as fleet:
        assert fleet.urls[0] == fleet.urls[1]
        gcs = Gcs(fleet.urls[0])
        try:
            gcs.hello()
            assert gcs.upload(2, mission(PX4, 2)).result == R.MAV_MISSION_ACCEPTED
            assert gcs.upload(1, mission(AP, 4)).result == R.MAV_MISSION_ACCEPTED
            assert len(fleet.vehicle(2).items()) == 2
            assert len(fleet.vehicle(1).items()) == 5
        finally:
            gcs.close()


def test_fleet_gives_each_vehicle_its_own_port_by_default():
    with MockFleet([MockVehicleConfig(sysid=s) for s in (1, 2, 3)]) as fleet:
        assert len(set(fleet.urls)) == 3
        assert fleet.url(2) == fleet.urls[1]


# --------------------------------------------------------------------------- transfer conventions


def test_ardupilot_requests_with_float_mission_request_and_accepts_item_int():
    with vehicle(AP) as (v, gcs):
        up = gcs.upload(1, mission(AP, 3))
        assert up.result == R.MAV_MISSION_ACCEPTED
        assert up.requests == [("MISSION_REQUEST", s) for s in range(4)]


def test_px4_requests_with_mission_request_int():
    with vehicle(PX4) as (v, gcs):
        up = gcs.upload(1, mission(PX4, 3))
        assert up.result == R.MAV_MISSION_ACCEPTED
        assert up.requests == [("MISSION_REQUEST_INT", s) for s in range(3)]


def test_ardupilot_seq0_reads_back_as_the_vehicle_home_not_the_uploaded_item():
    with vehicle(AP) as (v, gcs):
        assert gcs.upload(1, mission(AP, 2)).result == R.MAV_MISSION_ACCEPTED
        item0 = gcs.download(1)[0]
        assert (item0.x, item0.y) == (deg_to_e7(LAT), deg_to_e7(LON))
        assert item0.z == pytest.approx(SITL_HOME[2])
        assert item0.x != home_item().x


def test_ardupilot_read_back_normalises_frames_altitude_and_packed_params():
    items = [
        home_item(),
        wp(1, alt=100.0099, param2=300.0, param3=12.7, autocontinue=0),  # frame 6
        speed(2),  # frame 2
    ]
    with vehicle(AP) as (v, gcs):
        assert gcs.upload(1, items).result == R.MAV_MISSION_ACCEPTED
        got = gcs.download(1)
    waypoint, change_speed = got[1], got[2]
    assert waypoint.frame == C.MAV_FRAME_GLOBAL_RELATIVE_ALT  # 6 -> 3
    assert waypoint.z == pytest.approx(100.0, abs=1e-4)  # truncated to whole cm
    assert (waypoint.param2, waypoint.param3) == (255.0, 12.0)  # clamped / whole metres
    assert waypoint.autocontinue == 1
    assert (change_speed.frame, change_speed.x, change_speed.y) == (C.MAV_FRAME_GLOBAL, 0, 0)  # DO item: frame 0
    assert (change_speed.param1, change_speed.param2) == (0.0, 18.0)


def test_px4_read_back_keeps_int_frames_drops_waypoint_param3_and_wraps_yaw():
    items = [wp(0, param3=30.0, param4=-90.0, current=1), speed(1)]
    with vehicle(PX4) as (v, gcs):
        assert gcs.upload(1, items).result == R.MAV_MISSION_ACCEPTED
        got = gcs.download(1)
    assert got[0].frame == C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert (got[0].param3, got[0].param4) == (0.0, pytest.approx(270.0, abs=1e-3))
    assert got[0].current == 1
    assert (got[1].frame, got[1].command, got[1].param2) == (C.MAV_FRAME_MISSION, C.MAV_CMD_DO_CHANGE_SPEED, 18.0)


@pytest.mark.parametrize("firmware", [AP, PX4])
def test_legacy_mission_request_is_answered_with_float_mission_item(firmware):
    with vehicle(firmware) as (v, gcs):
        assert gcs.upload(1, mission(firmware, 2)).result == R.MAV_MISSION_ACCEPTED
        got = gcs.download(1, as_int=False)
    assert got[-1].get_type() == "MISSION_ITEM"
    assert got[-1].frame == C.MAV_FRAME_GLOBAL_RELATIVE_ALT  # float frames in float messages
    assert got[-1].x == pytest.approx(LAT + 200.0 / 111_320.0, abs=1e-5)  # float32 degrees: ~1 m


# --------------------------------------------------------------------------- validation


BAD_ITEMS = [
    # (firmware, mission_type, bad item, expected MAV_MISSION_RESULT)
    (AP, 0, wp(1, param1=math.nan), R.MAV_MISSION_INVALID_PARAM1),
    (AP, 0, wp(1, param3=math.inf), R.MAV_MISSION_INVALID_PARAM3),
    (AP, 0, MissionItem(1, C.MAV_FRAME_MISSION, C.MAV_CMD_DO_CHANGE_SPEED, param4=math.nan), R.MAV_MISSION_INVALID_PARAM4),
    (AP, 0, wp(1, x=deg_to_e7(91.0)), R.MAV_MISSION_INVALID_PARAM5_X),
    (AP, 0, wp(1, y=deg_to_e7(-181.0)), R.MAV_MISSION_INVALID_PARAM6_Y),
    (AP, 0, wp(1, z=math.nan), R.MAV_MISSION_INVALID_PARAM7),
    (AP, 0, wp(1, frame=C.MAV_FRAME_LOCAL_NED), R.MAV_MISSION_UNSUPPORTED_FRAME),
    (AP, 0, MissionItem(1, C.MAV_FRAME_MISSION, C.MAV_CMD_COMPONENT_ARM_DISARM), R.MAV_MISSION_UNSUPPORTED),
    (AP, 1, wp(1), R.MAV_MISSION_UNSUPPORTED),  # a waypoint in a fence
    (AP, 2, wp(1, command=C.MAV_CMD_NAV_LOITER_UNLIM), R.MAV_MISSION_UNSUPPORTED),  # not a rally point
    (PX4, 0, wp(1, command=C.MAV_CMD_NAV_LOITER_TURNS), R.MAV_MISSION_UNSUPPORTED),
    (PX4, 0, speed(1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT), R.MAV_MISSION_UNSUPPORTED),
    (PX4, 0, wp(1, frame=C.MAV_FRAME_MISSION), R.MAV_MISSION_UNSUPPORTED),
    (PX4, 0, wp(1, frame=C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT), R.MAV_MISSION_UNSUPPORTED_FRAME),
    (PX4, 0, wp(1, frame=C.MAV_FRAME_LOCAL_ENU), R.MAV_MISSION_UNSUPPORTED_FRAME),
    (PX4, 0, wp(1, command=C.MAV_CMD_NAV_RALLY_POINT), R.MAV_MISSION_ERROR),  # rally inside a mission
    (PX4, 0, wp(1, command=C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, param1=50), R.MAV_MISSION_ERROR),
    (PX4, 1, wp(1, command=C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, param1=2), R.MAV_MISSION_ERROR),
    (PX4, 0, wp(1, x=deg_to_e7(-95.0)), R.MAV_MISSION_INVALID_PARAM5_X),
]


@pytest.mark.parametrize("firmware, mission_type, bad, expected", BAD_ITEMS,
                         ids=[f"{f.value}-type{t}-{mission_result_name(e)}" for f, t, _, e in BAD_ITEMS])
def test_invalid_item_is_answered_with_the_firmwares_error_ack(firmware, mission_type, bad, expected):
    if mission_type == 0:
        first = home_item() if firmware is AP else wp(0, current=1)
    elif mission_type == 1:
        first = wp(0, command=C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, param1=500.0)
    else:
        first = wp(0, command=C.MAV_CMD_NAV_RALLY_POINT, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT)
    with vehicle(firmware) as (v, gcs):
        up = gcs.upload(1, [first, bad, wp(2)], mission_type)
        assert up.result == expected, mission_result_name(up.result)
        assert up.requests[-1][1] == 1  # rejected on the bad item, nothing after it was asked for
        record = v.wait_transfer("upload", mission_type)
        assert record.result == expected and not record.ok


def test_ardupilot_accepts_nan_in_param4_of_waypoint_land_and_takeoff():
    items = [home_item(), wp(1, command=C.MAV_CMD_NAV_TAKEOFF, param4=math.nan), wp(2, param4=math.nan),
             wp(3, command=C.MAV_CMD_NAV_LAND, param4=math.nan, alt=0.0)]
    with vehicle(AP) as (v, gcs):
        assert gcs.upload(1, items).result == R.MAV_MISSION_ACCEPTED


@pytest.mark.parametrize("firmware", [AP, PX4])
def test_more_items_than_the_vehicle_holds_is_refused_with_no_space(firmware):
    with vehicle(firmware, max_items=5) as (v, gcs):
        up = gcs.upload(1, mission(firmware, 6))
        assert up.result == R.MAV_MISSION_NO_SPACE
        assert up.requests == []
        assert gcs.upload(1, mission(firmware, 4)).result == R.MAV_MISSION_ACCEPTED


# --------------------------------------------------------------------------- atomicity


def test_px4_failed_upload_leaves_the_previous_mission_intact():
    with vehicle(PX4) as (v, gcs):
        old = mission(PX4, 3)
        assert gcs.upload(1, old).result == R.MAV_MISSION_ACCEPTED
        before = v.items()
        new = mission(PX4, 5)
        new[3] = wp(3, command=C.MAV_CMD_NAV_LOITER_TURNS)
        assert gcs.upload(1, new).result == R.MAV_MISSION_UNSUPPORTED
        assert v.items() == before


def test_ardupilot_failed_upload_leaves_a_truncated_mix_of_old_and_new_items():
    with vehicle(AP) as (v, gcs):
        old = [home_item()] + [wp(s, north_m=1000.0 + s) for s in range(1, 5)]  # 5 items
        assert gcs.upload(1, old).result == R.MAV_MISSION_ACCEPTED
        new = [home_item(), wp(1, north_m=2000.0), wp(2, param1=math.nan), wp(3, north_m=2003.0)]
        assert gcs.upload(1, new).result == R.MAV_MISSION_INVALID_PARAM1
        stored = v.items()
    assert len(stored) == 4  # MISSION_COUNT 4 truncated the 5-item mission at once
    assert stored[1].x == new[1].x  # replaced before the failure
    assert stored[2].x == old[2].x and stored[3].x == old[3].x  # old items still there


# --------------------------------------------------------------------------- retries, duplicates, timeouts


def test_ardupilot_duplicated_item_draws_invalid_sequence_ack_and_upload_continues():
    with vehicle(AP) as (v, gcs):
        items = mission(AP, 4)
        up = gcs.upload(1, items, duplicate_items=True)
        assert up.result == R.MAV_MISSION_ACCEPTED
        assert up.acks.count(R.MAV_MISSION_INVALID_SEQUENCE) >= 4
        assert [it.x for it in v.items()[1:]] == [it.x for it in items[1:]]


@pytest.mark.parametrize("firmware, interval", [(AP, 1.0), (PX4, 0.25)])
def test_vehicle_re_requests_an_unanswered_item_after_its_firmware_interval(firmware, interval):
    with vehicle(firmware) as (v, gcs):
        gcs.mav.mission_count_send(1, 1, 2, 0)
        first = gcs.recv("MISSION_REQUEST", "MISSION_REQUEST_INT", src=1)
        t0 = time.monotonic()
        again = gcs.recv("MISSION_REQUEST", "MISSION_REQUEST_INT", src=1, timeout=3.0)
        elapsed = time.monotonic() - t0
        assert first.seq == again.seq == 0
        assert interval * 0.8 <= elapsed <= interval + 1.0


def test_ardupilot_cancels_a_silent_upload_with_operation_cancelled():
    with vehicle(AP, timeout_s=0.5) as (v, gcs):
        gcs.mav.mission_count_send(1, 1, 3, 0)
        ack = gcs.recv("MISSION_ACK", src=1, timeout=3.0)
        assert ack.type == R.MAV_MISSION_OPERATION_CANCELLED
        assert "Mission upload timeout" in v.statustexts()
        assert not v.upload_in_progress()


def test_px4_abandons_a_silent_upload_with_a_statustext_and_no_ack():
    with vehicle(PX4, timeout_s=0.5) as (v, gcs):
        gcs.mav.mission_count_send(1, 1, 3, 0)
        text = gcs.recv("STATUSTEXT", src=1, timeout=3.0)
        assert text is not None and text.text.startswith("Operation timeout")
        assert v.wait_transfer("upload").result == R.MAV_MISSION_OPERATION_CANCELLED
        assert gcs.recv("MISSION_ACK", src=1, timeout=0.3) is None


def test_px4_re_acks_a_re_sent_last_item_after_completion():
    with vehicle(PX4) as (v, gcs):
        items = mission(PX4, 2)
        assert gcs.upload(1, items).result == R.MAV_MISSION_ACCEPTED
        gcs.send_item(1, items[-1])  # as if our copy of the final ACK had been lost
        ack = gcs.recv("MISSION_ACK", src=1)
        assert ack.type == R.MAV_MISSION_ACCEPTED


def test_px4_re_sent_count_while_waiting_for_item0_requests_item0_again():
    with vehicle(PX4, retry_s=10.0) as (v, gcs):
        gcs.mav.mission_count_send(1, 1, 2, 0)
        assert gcs.recv("MISSION_REQUEST_INT", src=1).seq == 0
        gcs.mav.mission_count_send(1, 1, 2, 0)
        assert gcs.recv("MISSION_REQUEST_INT", src=1, timeout=1.0).seq == 0


@pytest.mark.parametrize("firmware, refusal", [(AP, R.MAV_MISSION_DENIED), (PX4, R.MAV_MISSION_ERROR)])
def test_second_gcs_mid_transfer_is_refused_and_first_upload_still_completes(firmware, refusal):
    with vehicle(firmware) as (v, gcs):
        other = Gcs(v.url, sysid=254)
        try:
            items = mission(firmware, 2)
            gcs.mav.mission_count_send(1, 1, len(items), 0)
            assert gcs.recv("MISSION_REQUEST", "MISSION_REQUEST_INT", src=1).seq == 0
            other.mav.mission_count_send(1, 1, 1, 0)
            assert other.recv("MISSION_ACK", src=1).type == refusal
            assert gcs.upload(1, items).result == R.MAV_MISSION_ACCEPTED
        finally:
            other.close()


def test_ardupilot_denies_a_download_during_an_upload():
    with vehicle(AP) as (v, gcs):
        gcs.mav.mission_count_send(1, 1, 3, 0)
        gcs.recv("MISSION_REQUEST", src=1)
        gcs.mav.mission_request_list_send(1, 1, 0)
        assert gcs.recv("MISSION_ACK", src=1).type == R.MAV_MISSION_DENIED


def test_px4_download_out_of_order_request_ends_it_with_error():
    with vehicle(PX4) as (v, gcs):
        assert gcs.upload(1, mission(PX4, 4)).result == R.MAV_MISSION_ACCEPTED
        gcs.mav.mission_request_list_send(1, 1, 0)
        assert gcs.recv("MISSION_COUNT", src=1).count == 4
        gcs.mav.mission_request_int_send(1, 1, 2, 0)
        assert gcs.recv("MISSION_ACK", src=1).type == R.MAV_MISSION_ERROR


# --------------------------------------------------------------------------- fence and rally


@pytest.mark.parametrize("firmware", [AP, PX4])
def test_fence_and_rally_upload_and_download_each_in_their_own_slot(firmware):
    polygon = [wp(s, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                  param1=3, north_m=300.0 * s, alt=0.0) for s in range(3)]
    circle = [wp(3, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                 param1=80.0, north_m=150.0, alt=0.0)]
    rally = [wp(0, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_RALLY_POINT, alt=80.7)]
    with vehicle(firmware) as (v, gcs):
        assert gcs.upload(1, polygon + circle, MissionType.FENCE).result == R.MAV_MISSION_ACCEPTED
        assert gcs.upload(1, rally, MissionType.RALLY).result == R.MAV_MISSION_ACCEPTED
        fence = gcs.download(1, MissionType.FENCE)
        points = gcs.download(1, MissionType.RALLY)
        assert [f.command for f in fence] == [p.command for p in polygon + circle]
        assert fence[3].param1 == 80.0 and fence[0].param1 == 3
        assert all(f.mission_type == MissionType.FENCE for f in fence)
        assert points[0].z == (80.0 if firmware is AP else pytest.approx(80.7, abs=1e-4))  # AP: whole metres
        assert len(v.items(MissionType.MISSION)) == (1 if firmware is AP else 0)  # mission slot untouched


def test_ardupilot_refuses_a_fence_with_a_broken_polygon_on_completion_and_keeps_the_old_fence():
    good = [wp(s, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
               param1=3, north_m=300.0 * s) for s in range(3)]
    broken = [wp(s, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                 param1=4, north_m=300.0 * s) for s in range(3)]
    with vehicle(AP) as (v, gcs):
        assert gcs.upload(1, good, MissionType.FENCE).result == R.MAV_MISSION_ACCEPTED
        up = gcs.upload(1, broken, MissionType.FENCE)
        assert up.result == R.MAV_MISSION_ERROR and len(up.requests) == 3
        assert len(v.items(MissionType.FENCE)) == 3 and v.items(MissionType.FENCE)[0].param1 == 3


# --------------------------------------------------------------------------- clear, set current, MISSION_CURRENT


@pytest.mark.parametrize("firmware, left", [(AP, 1), (PX4, 0)])
def test_clear_all_empties_the_mission_but_ardupilot_keeps_home(firmware, left):
    with vehicle(firmware) as (v, gcs):
        assert gcs.upload(1, mission(firmware, 3)).result == R.MAV_MISSION_ACCEPTED
        gcs.mav.mission_clear_all_send(1, 1, 0)
        assert gcs.recv("MISSION_ACK", src=1).type == R.MAV_MISSION_ACCEPTED
        assert len(gcs.download(1)) == left
        assert v.wait_transfer("clear").ok


def test_px4_clear_all_with_mission_type_all_clears_every_plan():
    fence = [wp(0, command=C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, param1=500.0)]
    with vehicle(PX4) as (v, gcs):
        assert gcs.upload(1, mission(PX4, 2)).result == R.MAV_MISSION_ACCEPTED
        assert gcs.upload(1, fence, MissionType.FENCE).result == R.MAV_MISSION_ACCEPTED
        gcs.mav.mission_clear_all_send(1, 1, C.MAV_MISSION_TYPE_ALL)
        assert gcs.recv("MISSION_ACK", src=1).type == R.MAV_MISSION_ACCEPTED
        assert v.items(MissionType.MISSION) == [] and v.items(MissionType.FENCE) == []


@pytest.mark.parametrize("firmware", [AP, PX4])
def test_mission_set_current_is_confirmed_by_mission_current(firmware):
    with vehicle(firmware) as (v, gcs):
        assert gcs.upload(1, mission(firmware, 4)).result == R.MAV_MISSION_ACCEPTED
        gcs.mav.mission_set_current_send(1, 1, 3)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            current = gcs.recv("MISSION_CURRENT", src=1)
            if current.seq == 3:
                break
        assert current.seq == 3 and v.current_seq == 3


@pytest.mark.parametrize("message", ["COMMAND_LONG", "COMMAND_INT"])
def test_do_set_mission_current_command_is_acked_and_out_of_range_is_denied(message):
    def send(seq: float) -> None:
        if message == "COMMAND_LONG":
            gcs.mav.command_long_send(1, 1, C.MAV_CMD_DO_SET_MISSION_CURRENT, 0, seq, 0, 0, 0, 0, 0, 0)
        else:
            gcs.mav.command_int_send(1, 1, C.MAV_FRAME_MISSION, C.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 0,
                                     seq, 0, 0, 0, 0, 0, 0)

    with vehicle(PX4) as (v, gcs):
        assert gcs.upload(1, mission(PX4, 4)).result == R.MAV_MISSION_ACCEPTED
        send(2)
        ack = gcs.recv("COMMAND_ACK", src=1)
        assert (ack.command, ack.result) == (C.MAV_CMD_DO_SET_MISSION_CURRENT, C.MAV_RESULT_ACCEPTED)
        assert v.current_seq == 2
        send(9)
        assert gcs.recv("COMMAND_ACK", src=1).result == C.MAV_RESULT_DENIED
        assert v.current_seq == 2


@pytest.mark.parametrize("firmware, total", [(AP, 3), (PX4, 3)])
def test_mission_current_is_streamed_with_the_total_excluding_ardupilot_home(firmware, total):
    with vehicle(firmware, mission_current_interval_s=0.1) as (v, gcs):
        empty = gcs.recv("MISSION_CURRENT", src=1)
        assert empty.total == 65535 and empty.mission_state == C.MISSION_STATE_NO_MISSION
        assert gcs.upload(1, mission(firmware, 3)).result == R.MAV_MISSION_ACCEPTED
        current = gcs.recv("MISSION_CURRENT", src=1)
        assert current.total == total and current.mission_state == C.MISSION_STATE_NOT_STARTED


# --------------------------------------------------------------------------- signing


def test_signed_vehicle_serves_a_gcs_with_the_same_key():
    with MockFleet([MockVehicleConfig(firmware=PX4, signing_key=KEY)]) as fleet:
        gcs = Gcs(fleet.urls[0], key=KEY)
        try:
            assert gcs.upload(1, mission(PX4, 2)).result == R.MAV_MISSION_ACCEPTED
            hb = gcs.recv("HEARTBEAT", src=1)
            assert hb.get_signed()
        finally:
            gcs.close()


@pytest.mark.parametrize("gcs_key", [None, bytes(32)], ids=["unsigned", "wrong-key"])
def test_signed_vehicle_ignores_unsigned_and_wrongly_signed_messages(gcs_key):
    with MockFleet([MockVehicleConfig(firmware=PX4, signing_key=KEY)]) as fleet:
        gcs = Gcs(fleet.urls[0], key=gcs_key)
        try:
            gcs.mav.mission_count_send(1, 1, 2, 0)
            assert gcs.recv("MISSION_REQUEST_INT", "MISSION_ACK", timeout=0.6) is None
            v = fleet.vehicles[0]
            v.wait_for(lambda veh: veh.rejected_signatures >= 1, timeout=1.0)
            assert not v.upload_in_progress() and v.transfers() == []
        finally:
            gcs.close()


# --------------------------------------------------------------------------- fault injection


def test_fault_injector_is_reproducible_for_a_seed_and_differs_between_seeds():
    faults = LinkFaults(loss=0.3, duplicate=0.2, reorder=0.2, delay_s=0.01)
    names = [f"MSG{i % 5}" for i in range(200)]

    def decisions(seed):
        injector = FaultInjector(faults, seed)
        return [injector.decide(n) for n in names], injector.log

    a, log_a = decisions(7)
    b, log_b = decisions(7)
    c, _ = decisions(8)
    assert a == b and log_a == log_b
    assert a != c
    actions = [action for _, action in log_a]
    assert 30 <= actions.count("drop") <= 90  # ~60 of 200
    assert any("duplicate" in x for x in actions) and any(x.startswith("reorder") for x in actions)


def test_inbound_loss_drops_the_same_messages_for_the_same_seed_on_a_live_link():
    def run(seed):
        config = MockVehicleConfig(firmware=AP, faults_in=LinkFaults(loss=0.5), seed=seed)
        with MockFleet([config]) as fleet:
            gcs = Gcs(fleet.urls[0])
            try:
                for _ in range(16):
                    gcs.mav.mission_request_list_send(1, 1, 0)
                answers = 0
                while gcs.recv("MISSION_COUNT", src=1, timeout=0.5) is not None:
                    answers += 1
                return answers, fleet.vehicles[0].fault_log()
            finally:
                gcs.close()

    answers, log = run(3)
    answers_again, log_again = run(3)
    assert log == log_again and answers == answers_again
    assert [name for name, _ in log] == ["MISSION_REQUEST_LIST"] * 16
    assert answers == sum(action != "drop" for _, action in log)
    assert 0 < answers < 16
    assert run(4)[1] != log


def test_inbound_delay_delays_every_answer():
    with vehicle(PX4, faults_in=LinkFaults(delay_s=0.2), faults_out=LinkFaults(delay_s=0.1)) as (v, gcs):
        gcs.recv("HEARTBEAT", src=1, timeout=2.0)
        t0 = time.monotonic()
        gcs.mav.mission_request_list_send(1, 1, 0)
        assert gcs.recv("MISSION_COUNT", src=1) is not None
        assert time.monotonic() - t0 >= 0.29


def test_upload_completes_over_a_lossy_reordering_duplicating_link_thanks_to_retries():
    faults = LinkFaults(loss=0.15, duplicate=0.15, reorder=0.15, delay_s=0.005)
    with vehicle(PX4, faults_in=faults, faults_out=faults, seed=11) as (v, gcs):
        items = mission(PX4, 12)
        up = gcs.upload(1, items, timeout=15.0, retry_s=0.3)
        assert up.result == R.MAV_MISSION_ACCEPTED
        assert [it.x for it in v.items()] == [it.x for it in items]
        actions = {a.split("+")[0] for _, a in v.fault_log()}
        assert {"drop", "reorder"} <= actions


def test_rejection_on_count_and_at_a_given_seq_is_answered_with_that_result():
    with vehicle(PX4, reject=Rejection(result=R.MAV_MISSION_DENIED, times=1)) as (v, gcs):
        assert gcs.upload(1, mission(PX4, 3)).result == R.MAV_MISSION_DENIED
        assert gcs.upload(1, mission(PX4, 3)).result == R.MAV_MISSION_ACCEPTED
    with vehicle(AP, reject=Rejection(result=R.MAV_MISSION_INVALID_PARAM7, seq=2)) as (v, gcs):
        up = gcs.upload(1, mission(AP, 3))
        assert up.result == R.MAV_MISSION_INVALID_PARAM7
        assert up.requests[-1] == ("MISSION_REQUEST", 2)


@pytest.mark.parametrize("firmware", [PX4, AP])
def test_reboot_mid_upload_drops_the_transfer_goes_quiet_then_heartbeats_again(firmware):
    old, new = mission(firmware, 2), mission(firmware, 5)
    with vehicle(firmware, reboot_at=3, reboot_s=1.5, heartbeat_interval_s=0.1) as (v, gcs):
        assert gcs.upload(1, old).result == R.MAV_MISSION_ACCEPTED
        up = gcs.upload(1, new, timeout=0.5, retry_s=0.2)
        assert up.ack is None and up.requests[-1][1] == 3  # item 3 was asked for, then silence
        assert v.reboots == 1 and v.rebooting
        assert gcs.recv("HEARTBEAT", src=1, timeout=0.3) is None  # no heartbeats while rebooting
        assert gcs.recv("HEARTBEAT", src=1, timeout=3.0) is not None  # then they resume
        assert not v.rebooting and not v.upload_in_progress()
        stored = v.items()
        if firmware is PX4:
            assert [it.x for it in stored] == [it.x for it in old]  # atomic: old plan whole
        else:
            # not atomic: what arrived before the reboot (items 0..2 of 6) is what the vehicle now holds
            assert [it.x for it in stored[1:]] == [it.x for it in new[1:3]]
        assert gcs.upload(1, mission(firmware, 3)).result == R.MAV_MISSION_ACCEPTED  # alive again


def test_silent_vehicle_sends_heartbeats_but_never_answers():
    with vehicle(AP, silent=True, heartbeat_interval_s=0.1) as (v, gcs):
        assert gcs.recv("HEARTBEAT", src=1) is not None
        gcs.mav.mission_count_send(1, 1, 2, 0)
        gcs.mav.mission_request_list_send(1, 1, 0)
        assert gcs.recv("MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT", timeout=0.5) is None


def test_mission_result_names_parse_both_ways():
    assert parse_mission_result("no_space") == R.MAV_MISSION_NO_SPACE
    assert parse_mission_result("MAV_MISSION_INVALID_PARAM7") == R.MAV_MISSION_INVALID_PARAM7
    assert parse_mission_result("13") == R.MAV_MISSION_INVALID_SEQUENCE
    assert mission_result_name(R.MAV_MISSION_DENIED) == "DENIED"
    with pytest.raises(ValueError):
        parse_mission_result("BOGUS")


# --------------------------------------------------------------------------- MAVSDK as an independent client


def _mavsdk_items(items: list[MissionItem], mission_type: int = 0):
    from mavsdk.plugins.mission_raw.mission_raw import MissionItem as RawItem

    return [RawItem(it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2,
                    it.param3, it.param4, it.x, it.y, it.z, mission_type) for it in items]


@contextmanager
def mavsdk_gcs(url: str):
    from mavsdk import ComponentType, Configuration, Mavsdk

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(url.replace("udpout:", "udpout://").replace("udpin:", "udpin://"))
        system = sdk.first_autopilot(5.0)
        assert system is not None, "MAVSDK did not discover the mock vehicle"
        yield system
    finally:
        sdk.destroy()


@pytest.mark.parametrize("firmware", [AP, PX4])
def test_mavsdk_mission_raw_uploads_and_downloads_what_the_vehicle_stored(firmware):
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    items = mission(firmware, 3) + [speed(4 if firmware is AP else 3)]
    with MockFleet([MockVehicleConfig(firmware=firmware, heartbeat_interval_s=0.2)]) as fleet:
        with mavsdk_gcs(fleet.urls[0]) as system:
            raw = MissionRaw(system)
            raw.upload_mission(_mavsdk_items(items))
            downloaded = raw.download_mission()
        stored = fleet.vehicles[0].items()
    assert len(stored) == len(items)
    assert [(d.seq, d.command, d.frame, d.x, d.y) for d in downloaded] == [
        (s.seq, s.command, s.frame, s.x, s.y) for s in stored]
    assert [d.z for d in downloaded] == pytest.approx([s.z for s in stored], abs=1e-4)
    assert stored[-1].command == C.MAV_CMD_DO_CHANGE_SPEED
    if firmware is AP:
        assert stored[0].x == deg_to_e7(LAT)  # home, not the uploaded dummy
    assert fleet.vehicles[0].transfers()[0].partner == (245, 190)  # MAVSDK's ground-station ids


def test_mavsdk_geofence_upload_lands_in_the_fence_slot_of_a_px4_mock():
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    polygon = [wp(s, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                  param1=3, north_m=300.0 * s, alt=0.0) for s in range(3)]
    with MockFleet([MockVehicleConfig(firmware=PX4, heartbeat_interval_s=0.2)]) as fleet:
        with mavsdk_gcs(fleet.urls[0]) as system:
            MissionRaw(system).upload_geofence(_mavsdk_items(polygon, MissionType.FENCE))
        fence = fleet.vehicles[0].items(MissionType.FENCE)
    assert [f.command for f in fence] == [C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 3
    assert fleet.vehicles[0].items(MissionType.MISSION) == []


def test_mavsdk_upload_rejected_by_the_vehicle_raises_with_its_reason():
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw, MissionRawError, MissionRawResult

    items = [wp(0, current=1), wp(1, command=C.MAV_CMD_NAV_LOITER_TURNS)]
    with MockFleet([MockVehicleConfig(firmware=PX4, heartbeat_interval_s=0.2)]) as fleet:
        with mavsdk_gcs(fleet.urls[0]) as system:
            with pytest.raises(MissionRawError) as info:
                MissionRaw(system).upload_mission(_mavsdk_items(items))
        record = fleet.vehicles[0].wait_transfer("upload")
    assert record.result == R.MAV_MISSION_UNSUPPORTED
    assert info.value.result == MissionRawResult.UNSUPPORTED


# --------------------------------------------------------------------------- command line


REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _cli_env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([REPO, os.environ.get("PYTHONPATH", "")]))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cli_runs_vehicles_prints_their_urls_and_logs_each_transfer():
    port = _free_port()
    cmd = [sys.executable, "-c", "from mavplan.cli import main; main()", "mock-vehicle",
           "--udp", f"127.0.0.1:{port}", "--firmware", "px4", "--count", "2", "--duration", "60"]
    # started with SIGINT ignored, as a non-interactive shell starts a background job: Ctrl-C must still stop it
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_cli_env(),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        lines = [proc.stdout.readline() for _ in range(2)]
        assert all(f"udpout:127.0.0.1:{port}" in line for line in lines), lines
        assert "sysid 1 px4" in lines[0] and "sysid 2 px4" in lines[1]
        gcs = Gcs(f"udpout:127.0.0.1:{port}")
        try:
            assert gcs.upload(2, mission(PX4, 3)).result == R.MAV_MISSION_ACCEPTED
        finally:
            gcs.close()
        proc.send_signal(signal.SIGINT)  # Ctrl-C: the vehicles stop, the command exits 0
        out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert re.search(r"sysid 2: upload mission 3 items from 255/190: ACCEPTED", out), out


def test_cli_rejects_a_bad_rejection_spec_with_exit_2():
    cmd = [sys.executable, "-c", "from mavplan.cli import main; main()", "mock-vehicle", "--reject", "BOGUS@1"]
    done = subprocess.run(cmd, capture_output=True, text=True, env=_cli_env(), timeout=30)
    assert done.returncode == 2
    assert "--reject" in done.stderr and "Traceback" not in done.stderr


def test_ardupilot_refuses_fence_transfers_over_mavlink1_framing():
    with vehicle(AP) as (v, gcs):
        count = mavlink.MAVLink_mission_count_message(1, 1, 3, MissionType.FENCE)
        gcs.conn.write(count.pack(gcs.mav, force_mavlink1=True))  # a v1 frame still carrying the type byte
        ack = gcs.recv("MISSION_ACK", src=1)
        assert (ack.type, ack.mission_type) == (R.MAV_MISSION_UNSUPPORTED, MissionType.FENCE)
        assert "Need mavlink2 for item transfer" in v.statustexts()
        gcs.mav.mission_count_send(1, 1, 3, MissionType.FENCE)  # the same over MAVLink 2 is served
        assert gcs.recv("MISSION_REQUEST", src=1).mission_type == MissionType.FENCE


def test_firmware_defaults_for_limits_retries_and_timeouts():
    ap, px4 = MockVehicleConfig(firmware=AP), MockVehicleConfig(firmware=PX4)
    assert (ap.item_limit, ap.retry_interval_s, ap.transfer_timeout_s) == (700, 1.0, 8.0)
    assert (px4.item_limit, px4.retry_interval_s, px4.transfer_timeout_s) == (65534, 0.25, 5.0)
    with pytest.raises(ValueError):
        MockVehicleConfig(mode=LinkMode.CONNECT, transport=Transport.TCP)
    with pytest.raises(ValueError):
        LinkFaults(loss=1.5)


def replace_frame(item: MissionItem, frame: int) -> MissionItem:
    return replace(item, frame=frame)


def _answer_with_float_items(gcs: Gcs, items: list[MissionItem]) -> object:
    """Upload answering every request with the deprecated float MISSION_ITEM."""
    gcs.mav.mission_count_send(1, 1, len(items), 0)
    while True:
        msg = gcs.recv("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", src=1)
        if msg is None or msg.get_type() == "MISSION_ACK":
            return msg
        it = items[msg.seq]
        gcs.mav.mission_item_send(1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                  it.param1, it.param2, it.param3, it.param4, it.x / 1e7, it.y / 1e7, it.z, 0)


def test_ardupilot_accepts_float_mission_item_answers_with_a_warning():
    items = [replace_frame(home_item(), C.MAV_FRAME_GLOBAL), replace_frame(wp(1), C.MAV_FRAME_GLOBAL_RELATIVE_ALT)]
    with vehicle(AP) as (v, gcs):
        assert _answer_with_float_items(gcs, items).type == R.MAV_MISSION_ACCEPTED
        assert "got MISSION_ITEM; GCS should send MISSION_ITEM_INT" in v.statustexts()
        assert abs(v.items()[1].x - items[1].x) <= 20  # float32 degrees: within ~2 m


def test_px4_float_mission_item_takes_only_float_frames():
    with vehicle(PX4) as (v, gcs):
        ok = [replace_frame(wp(0, current=1), C.MAV_FRAME_GLOBAL_RELATIVE_ALT)]
        assert _answer_with_float_items(gcs, ok).type == R.MAV_MISSION_ACCEPTED
        assert _answer_with_float_items(gcs, [wp(0, current=1)]).type == R.MAV_MISSION_UNSUPPORTED_FRAME  # frame 6


# --------------------------------------------------------------------------- item models (no sockets)

finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False, width=32)


def _item(**fields) -> MissionItem:
    values = dict(seq=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_WAYPOINT,
                  x=deg_to_e7(SITL_HOME[0]), y=deg_to_e7(SITL_HOME[1]), z=100.0)
    values.update(fields)
    return MissionItem(**values)


@settings(max_examples=200, deadline=None)
@given(z=st.floats(min_value=-8000, max_value=8000, allow_nan=False, width=32))
def test_ardupilot_altitude_reads_back_truncated_to_whole_centimetres(z):
    result, stored = ardupilot_mission_item(_item(z=z))
    assert result == C.MAV_MISSION_ACCEPTED
    ulp = max(abs(z), 1.0) * 2.0**-22  # two float32 steps at this magnitude
    assert abs(stored.z) <= abs(z) + ulp  # truncated toward zero
    assert abs(z - stored.z) < 0.01 + ulp  # by less than a centimetre
    assert abs(stored.z * 100 - round(stored.z * 100)) <= 100 * ulp  # a whole number of cm, as a float32


@settings(max_examples=200, deadline=None)
@given(p2=finite, p3=finite)
def test_ardupilot_waypoint_radii_read_back_as_whole_metres_0_to_255(p2, p3):
    result, stored = ardupilot_mission_item(_item(param2=p2, param3=p3))
    assert result == C.MAV_MISSION_ACCEPTED
    for sent, got in ((p2, stored.param2), (p3, stored.param3)):
        assert 0 <= got <= 255 and got == int(got)
        if 0 <= sent < 256:
            assert got == math.floor(sent)


@settings(max_examples=100, deadline=None)
@given(p4=finite)
def test_px4_waypoint_yaw_reads_back_within_0_to_360_degrees(p4):
    result, stored = px4_item(_item(seq=0, param4=p4), C.MAV_MISSION_TYPE_MISSION, True)
    assert result == C.MAV_MISSION_ACCEPTED
    assert 0.0 <= stored.param4 <= 360.0
    assert math.isclose(math.cos(math.radians(stored.param4)), math.cos(math.radians(p4)), abs_tol=1e-3)


@pytest.mark.parametrize("firmware", [AP, PX4])
def test_plan_id_changes_with_the_plan_and_is_zero_without_one(firmware):
    with vehicle(firmware) as (v, gcs):
        assert v.plan_id() == 0
        assert gcs.upload(1, mission(firmware, 2)).result == R.MAV_MISSION_ACCEPTED
        first = v.plan_id()
        assert gcs.upload(1, mission(firmware, 3)).result == R.MAV_MISSION_ACCEPTED
        assert first != 0 and v.plan_id() not in (0, first)
        gcs.mav.mission_clear_all_send(1, 1, 0)
        assert gcs.recv("MISSION_ACK", src=1).type == R.MAV_MISSION_ACCEPTED
        assert v.plan_id() == 0
